"""Components beyond the paper: one file each, behind one interface (`base.Component`).

`REGISTRY` names them; a new component is a new file and one entry here. The transform applies
the enabled ones by stage, then rank (`pipeline`): gating; reach, posture, phase (on the input's
time base); holds, tempo (the time gain); bands, texture; the gesture's anchors; saturation.
"""

from collections.abc import Iterable

from styler.style.components import (
    bands,
    gating,
    holds,
    phase,
    posture,
    reach,
    saturation,
    tempo,
    texture,
)
from styler.style.components.base import Component

REGISTRY: dict[str, Component] = {c.name: c for c in (
    tempo.Tempo(),
    holds.Holds(),
    posture.Posture(),
    reach.Reach(),
    phase.Phase(),
    texture.Texture(),
    bands.Bands(),
    gating.Gating(),
    saturation.Saturation(),
)}
"""Every component by name, in the order they are listed (`--components`, transform files)."""


def pipeline(names: Iterable[str]) -> list[Component]:
    """The named components in the order the transform applies them: by stage, then rank."""
    return sorted((REGISTRY[n] for n in names), key=lambda c: (c.stage, c.rank))
