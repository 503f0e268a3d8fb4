"""Transform: an emotion learned from a neutral and an emotional capture, and how to apply it.

`learn(neutral, emotional)` extracts the speed templates (frame distributions of each take's
longest basic period) and the per-category amplitudes (chord deviations). `style(motion, emotion)`
applies one emotion, or a blend such as `angry@0.6+tired@0.4`, to any neutral motion.

Intensity: 0 is the neutral input, 1 the learned emotion, values in between interpolate and values
above 1 extrapolate, up to MAX_INTENSITY. Both parts take intensity as an exponent (density
ratios, duration ratio and amplitude ratios are raised to the power w), so intensity 0 is exactly
the identity and no intensity can produce a negative ratio. A blend multiplies its terms.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field, replace
from typing import Literal

import numpy as np

from styler import amplitude, speed
from styler.alignment import align, map_time
from styler.arm import CATEGORIES, Arm, load_arm
from styler.errors import InputError
from styler.periods import (
    Segmentation,
    characteristic_time,
    longest,
    segment,
    wrist_path,
    wrist_speed,
)
from styler.speed import SpeedMode, SpeedTemplate
from styler.trajectory import Trajectory

WARP_SMOOTHING = 0.5
"""Low-pass of the time warp, in characteristic times τc of the motion (see speed.retime)."""

MAX_INTENSITY = 2.0
"""Largest intensity (weight) accepted for one emotion: beyond it extrapolation is unreliable."""

PARTS = ("speed", "amplitude")
"""The parts of a transform that `style` can apply."""

AmplitudeSource = Literal["mean", "longest"]
TemplatePeriod = Literal["matched", "longest"]


@dataclass(frozen=True)
class LearnSettings:
    """How a transform was learned: segmentation, which periods give the speed templates and
    the amplitude ratio.

    `template_period`: "longest" takes each take's own longest basic period; "matched" takes the
    neutral take's longest period and, in the emotional take, the same phase of the action
    (found by dynamic time warping of the two takes and snapped to its period boundaries). The
    paper's takes had one-to-one periods, where both readings agree.
    """

    segmentation: Segmentation = Segmentation()
    amplitude_source: AmplitudeSource = "mean"  # mean of d over all periods, or the longest one
    template_period: TemplatePeriod = "matched"

    def __post_init__(self) -> None:
        if self.amplitude_source not in ("mean", "longest"):
            raise InputError(f"unknown amplitude source {self.amplitude_source!r}; use mean or "
                             "longest", field="amplitude_source")
        if self.template_period not in ("matched", "longest"):
            raise InputError(f"unknown template period {self.template_period!r}; use matched "
                             "or longest", field="template_period")


@dataclass(frozen=True)
class Source:
    """One capture a transform was learned from."""

    role: str  # "neutral" or "emotional"
    file: str
    sha256: str


@dataclass(frozen=True)
class Provenance:
    """Where a transform comes from, and under which terms it may be used."""

    sources: tuple[Source, ...] = ()
    styler_version: str = ""
    attribution: str = ""
    license: str = ""
    command: str = ""


@dataclass(frozen=True, eq=False)
class Transform:
    """An emotional transform: speed templates and per-category amplitudes of a take pair."""

    name: str
    speed_neutral: SpeedTemplate
    speed_emotional: SpeedTemplate
    amplitude_neutral: dict[str, float]  # d_N per category (rad)
    amplitude_emotional: dict[str, float]  # d_E per category (rad)
    settings: LearnSettings = LearnSettings()
    provenance: Provenance = Provenance()
    description: str = ""

    @property
    def amplitude_ratio(self) -> dict[str, float]:
        """d_E/d_N per category (1 where the neutral category is still)."""
        return amplitude.ratios(self.amplitude_neutral, self.amplitude_emotional)

    @property
    def duration_ratio(self) -> float:
        """T_E/T_N of the speed templates: how much longer a basic period becomes."""
        return speed.duration_factor([speed.SpeedTerm(self.speed_neutral,
                                                      self.speed_emotional, 1.0)])


@dataclass(frozen=True)
class Blend:
    """Weighted emotions applied together; a single emotion is a blend of one term."""

    terms: tuple[tuple[Transform, float], ...] = field(default_factory=tuple)

    @property
    def name(self) -> str:
        """The blend in the `angry@0.6+tired@0.4` syntax (`neutral` when empty)."""
        parts = [f"{t.name}@{w:g}" for t, w in self.terms if w != 0]
        return "+".join(parts) or "neutral"

    def scaled(self, intensity: float) -> Blend:
        """Every weight multiplied by `intensity`."""
        return Blend(tuple((t, w * intensity) for t, w in self.terms))

    @property
    def is_identity(self) -> bool:
        """Whether applying it changes nothing (no term, or all weights 0)."""
        return all(w == 0 for _, w in self.terms)


def _check_intensity(value: float, what: str) -> float:
    if not np.isfinite(value) or value < 0 or value > MAX_INTENSITY:
        raise InputError(f"intensity {value:g} outside [0, {MAX_INTENSITY:g}]", field=what)
    return float(value)


_TERM = re.compile(r"^\s*([^@+]+?)\s*(?:@\s*([-+0-9.eE]+))?\s*$")


def parse_blend(spec: str, resolve: Callable[[str], Transform | None]) -> Blend:
    """Parse `angry`, `angry@0.6+tired@0.4` or `neutral`; `resolve` maps a name or path to a
    Transform (None for the identity emotion `neutral`)."""
    terms: list[tuple[Transform, float]] = []
    for part in spec.split("+"):
        m = _TERM.match(part)
        if not m:
            raise InputError(f"cannot read {part!r}; write NAME or NAME@WEIGHT joined by +",
                             field="emotion")
        name, weight_text = m.group(1), m.group(2)
        try:
            weight = float(weight_text) if weight_text else 1.0
        except ValueError:
            raise InputError(f"weight {weight_text!r} is not a number", field="emotion") from None
        weight = _check_intensity(weight, f"emotion {name}")
        transform = resolve(name)
        if transform is not None:
            terms.append((transform, weight))
    return Blend(tuple(terms))


def as_blend(emotion: Transform | Blend | None) -> Blend:
    """A Transform, a Blend or None (neutral) as a Blend."""
    if emotion is None:
        return Blend()
    if isinstance(emotion, Transform):
        return Blend(((emotion, 1.0),))
    return emotion


def learn(
    neutral: Trajectory,
    emotional: Trajectory,
    *,
    name: str,
    settings: LearnSettings = LearnSettings(),
    provenance: Provenance = Provenance(),
    description: str = "",
    arm: Arm | None = None,
) -> Transform:
    """Learn the emotional transform that turns `neutral` into `emotional` (same action).

    The takes' basic periods need not correspond one to one: the speed templates come from each
    take's longest period, the amplitudes from all its periods (or the longest, per settings).
    """
    arm = arm or load_arm()
    seg = settings.segmentation
    templates, amps = [], []
    spans = []
    for take in (neutral, emotional):
        path = wrist_path(take, arm, seg.smoothing)
        bounds = segment(take, arm, seg, path=path)
        if spans and settings.template_period == "matched":
            a, b = matched_period(neutral, take, bounds, *spans[0])
        else:
            a, b = longest(bounds, take.times)
        spans.append((a, b))
        templates.append(speed.template(take.times[a : b + 1], path[a : b + 1], take.rate))
        d = amplitude.deviations(take.times, take.positions, bounds)
        if settings.amplitude_source == "longest":
            row = d[min(int(np.searchsorted(bounds, a, side="right")) - 1, len(d) - 1)]
        else:
            row = d.mean(axis=0)
        amps.append({c: float(v) for c, v in zip(CATEGORIES, row, strict=True)})
    return Transform(
        name=name,
        speed_neutral=templates[0],
        speed_emotional=templates[1],
        amplitude_neutral=amps[0],
        amplitude_emotional=amps[1],
        settings=settings,
        provenance=provenance,
        description=description,
    )


def matched_period(neutral: Trajectory, emotional: Trajectory, bounds: np.ndarray,
                   a: int, b: int) -> tuple[int, int]:
    """The emotional take's frames spanning the same phase as neutral frames a..b: the
    DTW-corresponding instants, snapped to the emotional take's nearest period boundaries."""
    alignment, t_n, t_e = align(neutral, emotional)
    start = map_time(alignment, t_n, t_e, float(neutral.times[a]))
    end = map_time(alignment, t_n, t_e, float(neutral.times[b]))
    edges = emotional.times[bounds]
    i, j = int(np.argmin(np.abs(edges - start))), int(np.argmin(np.abs(edges - end)))
    if j > i:
        return int(bounds[i]), int(bounds[j])
    ia, ib = np.searchsorted(emotional.times, [start, end])
    ib = min(max(ib, ia + 2), len(emotional) - 1)
    return int(min(ia, ib - 2)), int(ib)


def style(
    motion: Trajectory,
    emotion: Transform | Blend | None,
    intensity: float = 1.0,
    *,
    parts: Iterable[str] = PARTS,
    speed_mode: SpeedMode = "ratio",
    rate: float | None = None,
    segmentation: Segmentation | None = None,
    arm: Arm | None = None,
) -> Trajectory:
    """Apply an emotion (or blend) at `intensity` to a neutral motion; returns a new Trajectory.

    The motion is cut into basic periods (its own boundaries if it has them, else with the
    segmentation it was learned with); amplitude scales each period's chord deviation, then
    speed re-times each period along the wrist path. `rate` sets the output frame rate (default:
    the input's). The styled trajectory carries its new period boundaries.
    """
    parts = tuple(parts)
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise InputError(f"unknown part {sorted(unknown)[0]!r}; use {', '.join(PARTS)}",
                         field="parts")
    if speed_mode not in ("ratio", "replace"):
        raise InputError(f"unknown speed mode {speed_mode!r}; use ratio or replace",
                         field="speed_mode")
    blend = as_blend(emotion).scaled(_check_intensity(intensity, "intensity"))
    for t, w in blend.terms:
        _check_intensity(w, f"emotion {t.name}")
    label = {"emotion": blend.name, "intensity": float(intensity), "parts": list(parts),
             "speed_mode": speed_mode}
    meta = {**motion.metadata, "styled": label}
    if blend.is_identity:
        out = motion.replace(metadata=meta)
        return out.resample(rate) if rate else out
    arm = arm or load_arm()
    seg = segmentation or (blend.terms[0][0].settings.segmentation)
    path = wrist_path(motion, arm, seg.smoothing)
    speed_profile = wrist_speed(motion, arm, seg.smoothing, path)
    bounds = segment(motion, arm, seg, path=path)
    positions = motion.positions
    if "amplitude" in parts:
        ratio = amplitude.blend_ratios([(t.amplitude_ratio, w) for t, w in blend.terms])
        positions = amplitude.scale(motion.times, positions, bounds, ratio)
    shaped = motion.replace(positions=positions)
    if "speed" not in parts:
        out = shaped.replace(boundaries=_inner(motion.times, bounds), metadata=meta)
        return out.resample(rate) if rate else out
    terms = [speed.SpeedTerm(t.speed_neutral, t.speed_emotional, w) for t, w in blend.terms]
    tau_c = characteristic_time(speed_profile, motion.times)
    out_times, source, new_times = speed.correspondence(
        motion.times, path, bounds, terms, speed_mode, rate or motion.rate,
        smoothing=WARP_SMOOTHING * tau_c,
    )
    t0 = float(motion.times[0])
    return Trajectory(
        times=t0 + out_times,
        positions=shaped.at(source),
        boundaries=_inner(t0 + new_times, bounds),
        metadata=meta,
    )


def _inner(times: np.ndarray, bounds: np.ndarray) -> tuple[float, ...] | None:
    inner = tuple(float(times[b]) for b in bounds[1:-1])
    return inner or None


def with_provenance(transform: Transform, **changes: str) -> Transform:
    """A copy of the transform with provenance fields changed."""
    return replace(transform, provenance=replace(transform.provenance, **changes))
