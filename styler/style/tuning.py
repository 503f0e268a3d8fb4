"""Tuning a learned emotion by hand (`styler tune`): faster or slower, larger or smaller swings,
a chest leaning forward or back. Every change is recorded in the transform's provenance.

  tempo T        T× the pace: the tempo component's time stretch divided by T and the texture
                 component's speed target multiplied by T (so the sharpening does not undo
                 the new pace); the paper's speed templates and holds are divided by T too;
  amplitude G=F  F× the swings of the joint group G (a category, "arm" for shoulder, elbow and
                 wrist, or "all"): each joint's excursion from the motion's start-to-end line,
                 after the paper's amplitude part;
  lean A         A radians more forward lean of the chest (added to the posture offset of
                 sternum_flex; negative leans back, more upright).

The learned parameters are kept as they are: a tuning is stored beside them ("tuned" fields)
and applied at the blend's weight (intensity) but, unlike what was learned, not gated by the
gesture's similarity to the captures: it is the designer's intent for every gesture. Tunings
multiply (and leans add) when applied one after another, so tempo 1/T undoes tempo T.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import replace

import numpy as np

from styler.errors import InputError
from styler.robot.arm import CATEGORIES, JOINTS
from styler.style.components.holds import HoldsParams
from styler.style.components.posture import PostureParams
from styler.style.components.tempo import TempoParams
from styler.style.components.texture import TextureParams
from styler.style.speed import SpeedTemplate
from styler.style.transform import Transform

GROUPS: dict[str, tuple[str, ...]] = {
    **{c: (c,) for c in CATEGORIES},
    "arm": ("shoulder", "elbow", "wrist"),
    "all": tuple(CATEGORIES),
}
"""Names `amplitude` accepts, and the categories each scales."""

_ANGLE = re.compile(r"^\s*([-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)\s*(deg|rad)?\s*$")


def angle(text: str) -> float:
    """Radians from "-3deg", "0.05rad" or "0.05" (radians)."""
    m = _ANGLE.match(text)
    if not m:
        raise InputError(f"cannot read the angle {text!r}; write e.g. -3deg or 0.05rad",
                         field="lean")
    value = float(m.group(1))
    return math.radians(value) if m.group(2) == "deg" else value


def _factor(value: float, what: str) -> float:
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{what} must be a positive number, not {value:g}", field=what)
    return float(value)


def tune(transform: Transform, *, tempo: float = 1.0,
         amplitude: Mapping[str, float] | None = None, lean: float = 0.0,
         note: str = "") -> Transform:
    """The transform with its pace, group amplitudes and chest lean adjusted (see the module);
    `note` (default: a summary of the change) is appended to its provenance's tuning."""
    tempo = _factor(tempo, "tempo")
    gains = dict.fromkeys(CATEGORIES, 1.0)
    for group, f in (amplitude or {}).items():
        if group not in GROUPS:
            raise InputError(f"unknown joint group {group!r}; use {', '.join(GROUPS)}",
                             field="amplitude")
        for c in GROUPS[group]:
            gains[c] *= _factor(f, f"amplitude {group}")
    if not np.isfinite(lean):
        raise InputError("lean must be a finite angle", field="lean")
    e = transform.speed_emotional
    speed_e = SpeedTemplate(e.rho / tempo, e.rate, e.path_length)
    before = transform.amplitude_tuned or {}
    amp = {c: float(before.get(c, 1.0)) * gains[c] for c in CATEGORIES}
    amp_tuned = None if all(abs(v - 1) < 1e-12 for v in amp.values()) else amp
    components = transform.components
    if components is not None:
        components = dict(components)
        t = components["tempo"]
        components["tempo"] = TempoParams(t.ratio, t.source, _one(t.tuned * tempo))
        h = components["holds"]
        components["holds"] = HoldsParams(h.move_ratio / tempo, h.hold_ratio / tempo)
        x = components["texture"]
        components["texture"] = TextureParams(x.speed_ratio, _one(x.tuned * tempo))
        pose = components["posture"]
        shift = np.zeros(len(JOINTS)) if pose.tuned is None else pose.tuned.copy()
        shift[JOINTS.index("sternum_flex")] += lean
        components["posture"] = PostureParams(pose.offset, None if not np.any(np.abs(shift)
                                                                             > 1e-12) else shift)
    elif lean or tempo != 1:
        raise InputError("a version-1 transform has no components to tune (learn it again)",
                         field="tune")
    summary = note or describe(tempo, amplitude or {}, lean)
    prov = transform.provenance
    return replace(transform, speed_emotional=speed_e, amplitude_tuned=amp_tuned,
                   components=components,
                   provenance=replace(prov, tuning=(*prov.tuning, summary)))


def _one(value: float) -> float:
    """1 exactly when a product of factors comes back to 1 within rounding."""
    return 1.0 if abs(value - 1) < 1e-12 else float(value)


def describe(tempo: float, amplitude: Mapping[str, float], lean: float) -> str:
    """A change as one line: "tempo 1.2, amplitude arm=1.1, lean -3deg"."""
    parts = []
    if tempo != 1:
        parts.append(f"tempo {tempo:g}")
    parts += [f"amplitude {g}={f:g}" for g, f in amplitude.items()]
    if lean:
        parts.append(f"lean {math.degrees(lean):g}deg")
    return ", ".join(parts) or "no change"
