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
from styler.robot.arm import CATEGORIES, JOINTS, load_arm
from styler.style import amplitude as amplitude_part
from styler.style.components.holds import HoldsParams
from styler.style.components.posture import PostureParams
from styler.style.components.tempo import TempoParams
from styler.style.components.texture import TextureParams
from styler.style.speed import TEMPO_CAP, SpeedTemplate
from styler.style.transform import Transform

AMPLITUDE_CAP = amplitude_part.RATIO_CAP
"""Largest amplitude factor (and inverse) of a group, given or accumulated over tunings: the
cap of the learned amplitude ratios. The tempo factor is held to the learned TEMPO_CAP."""


def max_lean() -> float:
    """Largest lean, rad: the chest's whole range of flexion in the arm model (1 rad); more is
    no lean the arm can make, and a number without a unit that large was surely meant in
    degrees."""
    arm = load_arm()
    k = JOINTS.index("sternum_flex")
    return float(arm.upper[k] - arm.lower[k])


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
    if m.group(2) is None and math.isfinite(value) and abs(value) > max_lean():
        raise InputError(f"{value:g} is not a plausible lean in radians (degrees given? "
                         f"write e.g. {value:g}deg)", field="lean")
    return math.radians(value) if m.group(2) == "deg" else value


def _factor(value: float, field: str, cap: float, before: float = 1.0, what: str = "") -> float:
    """`value` if it and the product with the tunings `before` lie in [1/cap, cap]: beyond,
    the styled motion is absurd (a tempo of 1e-6 lasts days) or its file unusable."""
    what = what or field
    if not np.isfinite(value) or value <= 0:
        raise InputError(f"{what} must be a positive number, not {value:g}", field=field)
    for f, whose in ((value, ""), (value * before, " combined with the other tunings")):
        if not 1 / cap <= f <= cap:
            raise InputError(f"{what} factor {f:g}{whose} is outside [1/{cap:g}, {cap:g}]",
                             field=field)
    return float(value)


def tune(transform: Transform, *, tempo: float = 1.0,
         amplitude: Mapping[str, float] | None = None, lean: float = 0.0,
         note: str = "") -> Transform:
    """The transform with its pace, group amplitudes and chest lean adjusted (see the module);
    `note` (default: a summary of the change) is appended to its provenance's tuning."""
    components = transform.components
    tempo = _factor(tempo, "tempo", TEMPO_CAP,
                    1.0 if components is None else components["tempo"].tuned)
    gains = dict.fromkeys(CATEGORIES, 1.0)
    before = transform.amplitude_tuned or {}
    for group, f in (amplitude or {}).items():
        if group not in GROUPS:
            raise InputError(f"unknown joint group {group!r}; use {', '.join(GROUPS)}",
                             field="amplitude")
        for c in GROUPS[group]:
            gains[c] *= _factor(f, "amplitude", AMPLITUDE_CAP,
                                gains[c] * float(before.get(c, 1.0)), f"{group}")
    limit = max_lean()
    if not (np.isfinite(lean) and abs(lean) <= limit):
        raise InputError(f"lean must be an angle within ±{limit:g} rad "
                         f"({math.degrees(limit):.0f}deg), not {lean:g} rad "
                         f"({math.degrees(lean):.0f}deg)", field="lean")
    e = transform.speed_emotional
    speed_e = SpeedTemplate(e.rho / tempo, e.rate, e.path_length)
    amp = {c: float(before.get(c, 1.0)) * gains[c] for c in CATEGORIES}
    amp_tuned = None if all(abs(v - 1) < 1e-12 for v in amp.values()) else amp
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
        if abs(shift[JOINTS.index("sternum_flex")]) > limit:
            raise InputError(f"lean {shift[JOINTS.index('sternum_flex')]:g} rad with the "
                             f"earlier tunings is beyond ±{limit:g} rad", field="lean")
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
