"""Transform: an emotion learned from a neutral and an emotional capture, and how to apply it.

`learn(neutral, emotional)` extracts the speed templates (frame distributions of each take's
longest basic period) and the per-category amplitudes (chord deviations); `learn([(N1, E1),
(N2, E2), ...])` learns each pair so and pools them (`pool`): every feature shrunk toward no
change where the pairs disagree (styler.style.pooling). `style(motion, emotion)`
applies one emotion, or a blend such as `angry@0.6+tired@0.4`, to any neutral motion.

Intensity: 0 is the neutral input, 1 the learned emotion, values in between interpolate and values
above 1 extrapolate, up to MAX_INTENSITY. Both parts take intensity as an exponent (density
ratios, duration ratio and amplitude ratios are raised to the power w), so intensity 0 is exactly
the identity and no intensity can produce a negative ratio. A blend multiplies its terms.

Methods. `method="paper"` is the faithful method: the two parts above and nothing else.
`method="styler"` (the default) adds the components beyond the paper, each learned from the same
pair and each switchable by name (`COMPONENTS`): tempo, holds, posture, reach, phase, texture,
gating, saturation (one module each behind one interface, styler.style.components). Ratios enter
as powers of the weight, offsets and lags in proportion to it; gating multiplies each term's
weight by the similarity of the new motion to the transform's source, per category. With no
component the styler method is the paper method, bit for bit. With any, a gesture's anchors
(poses where the hand meets the world, styler.style.anchors) are kept exactly.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Literal, get_args

import numpy as np

from styler.errors import InputError
from styler.motion.numbers import is_real, kind
from styler.motion.trajectory import Trajectory, check_rate
from styler.robot.arm import CATEGORIES, Arm, load_arm, per_joint
from styler.style import amplitude, anchors, speed
from styler.style.alignment import align, map_time
from styler.style.components import REGISTRY, pipeline, tempo
from styler.style.components.base import GATES, Component, Pair, Stage, Styling, Term
from styler.style.interpolation import FrameSpline
from styler.style.periods import (
    Segmentation,
    characteristic_time,
    longest,
    segment,
    wrist_path,
    wrist_speed,
)
from styler.style.pooling import Shrinkage, log_pool, shrink
from styler.style.speed import SpeedMode, SpeedTemplate

WARP_SMOOTHING = 0.5
"""Low-pass of the time warp, in characteristic times τc of the motion (see speed.retime)."""

MAX_INTENSITY = 2.0
"""Largest intensity (weight) accepted for one emotion: beyond it extrapolation is unreliable."""

PARTS = ("speed", "amplitude")
"""The parts of a transform that `style` can apply."""

COMPONENTS = tuple(REGISTRY)
"""The components beyond the paper that `style` can add (method "styler"): tempo, holds, posture,
reach, phase, texture, gating, saturation."""

DEFAULT_COMPONENTS = ("tempo", "posture", "texture", "gating", "saturation")
"""The components method "styler" applies unless told otherwise, chosen by measurement on the
leave-one-content-out experiment (docs/validation.md): holds, reach and phase, alone or added
to these, did not bring the styled motion closer to the captured emotion there; band gains
(alone, or before texture) and the shrinkage priors lost narrowly to these on all contents
(styler.library.evaluate.CANDIDATES, DEFAULT_CANDIDATE)."""

METHODS = ("paper", "styler")

AmplitudeSource = Literal["mean", "longest"]
TemplatePeriod = Literal["matched", "longest"]
Method = Literal["paper", "styler"]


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
    tempo_source: tempo.TempoSource = "both"  # see styler.style.components.tempo

    def __post_init__(self) -> None:
        if self.tempo_source not in get_args(tempo.TempoSource):
            raise InputError(f"unknown tempo source {self.tempo_source!r}; use "
                             f"{', '.join(get_args(tempo.TempoSource))}", field="tempo_source")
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
    tuning: tuple[str, ...] = ()  # hand adjustments after learning, in order (styler tune)


Components = Mapping[str, Any]
"""What the components beyond the paper learned from a take pair: their params by name (see
each module)."""


def learn_components(neutral: Trajectory, emotional: Trajectory, speeds: tuple[np.ndarray, ...],
                     source: tempo.TempoSource = "both",
                     periods: tuple[int, int] = (1, 1),
                     bounds: tuple[np.ndarray, np.ndarray] | None = None) -> Components:
    """The components' parameters from a pair; `speeds` are the takes' wrist speeds per frame,
    `periods` their numbers of basic periods, `bounds` the periods themselves."""
    pair = Pair(neutral, emotional, (speeds[0], speeds[1]), periods, source, bounds)
    return {name: c.learn(pair) for name, c in REGISTRY.items()}


@dataclass(frozen=True, eq=False)
class Transform:
    """An emotional transform: speed templates and per-category amplitudes of a take pair, and
    the components beyond the paper, by name (None for a transform read from a version-1
    file: it can only be applied with the paper method)."""

    name: str
    speed_neutral: SpeedTemplate
    speed_emotional: SpeedTemplate
    amplitude_neutral: dict[str, float]  # d_N per category (rad)
    amplitude_emotional: dict[str, float]  # d_E per category (rad)
    settings: LearnSettings = LearnSettings()
    provenance: Provenance = Provenance()
    description: str = ""
    components: Components | None = None
    pooling: Mapping[str, Any] | None = None  # pairs and shrinkage of a pooled transform
    amplitude_tuned: Mapping[str, float] | None = None  # swing factor per category set by hand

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


def _check_intensity(value: float, field: str, what: str = "intensity") -> float:
    if not is_real(value):
        raise InputError(f"{what} must be a number, not {kind(value)}", field=field)
    if not np.isfinite(value) or value < 0 or value > MAX_INTENSITY:
        raise InputError(f"{what} {value:.10g} outside [0, {MAX_INTENSITY:g}]", field=field)
    return float(value)


def check_intensity(emotion: Transform | Blend | None, intensity: float) -> Blend:
    """The emotion at `intensity` as a blend, its weights added × intensity within
    [0, MAX_INTENSITY] (InputError naming both, field "intensity", if not): a blend
    extrapolates no further than one emotion may."""
    blend = as_blend(emotion)
    intensity = _check_intensity(intensity, "intensity")
    for t, w in blend.terms:
        _check_intensity(w, "emotion", f"{t.name}'s weight")
    total = sum(w for _, w in blend.terms)
    if total > MAX_INTENSITY:  # angry@2+angry@2 is angry at 4
        raise InputError(f"the weights of {blend.name} add up to {total:g}, above "
                         f"{MAX_INTENSITY:g}", field="emotion")
    if total * intensity > MAX_INTENSITY:
        weights = (f"{blend.terms[0][0].name}'s weight" if len(blend.terms) == 1 else
                   f"the weights of {blend.name}, added,")
        raise InputError(f"{intensity:g} × {weights} {total:g} = {total * intensity:g}, above "
                         f"{MAX_INTENSITY:g}", field="intensity")
    return blend.scaled(intensity)


_TERM = re.compile(r"^\s*([^@+]+?)\s*(?:@\s*([-+0-9.eE]+))?\s*$")


def parse_blend(spec: str, resolve: Callable[[str], Transform | None]) -> Blend:
    """Parse `angry`, `angry@0.6+tired@0.4` or `neutral`; `resolve` maps a name or path to a
    Transform (None for the identity emotion `neutral`)."""
    terms: list[tuple[Transform, float]] = []
    for part in spec.split("+"):
        m = _TERM.match(part)
        if not m:
            where = ("an empty term" if not part.strip() else
                     f"at {part.strip()!r}" if part.strip() != spec.strip() else "")
            raise InputError(f"cannot read {spec!r}{': ' + where if where else ''}; write NAME "
                             "or NAME@WEIGHT joined by +", field="emotion")
        name, weight_text = m.group(1), m.group(2)
        try:
            weight = float(weight_text) if weight_text else 1.0
        except ValueError:
            raise InputError(f"weight {weight_text!r} is not a number", field="emotion") from None
        weight = _check_intensity(weight, "emotion", f"{name}'s weight")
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


TakePairs = Sequence[tuple[Trajectory, Trajectory]]

DEFAULT_SETTINGS = LearnSettings()
"""How `learn` learns each pair unless told otherwise."""

DEFAULT_SHRINKAGE = Shrinkage()
"""How `learn` pools several pairs unless told otherwise: no prior (one pair is taken as it
is), the agreement factor between pairs; the priors tried (styler.library.evaluate.PRIORS) lost
on the leave-one-content-out experiment (docs/validation.md)."""


def learn(
    neutral: Trajectory | TakePairs,
    emotional: Trajectory | None = None,
    *,
    name: str,
    settings: LearnSettings = DEFAULT_SETTINGS,
    provenance: Provenance = Provenance(),
    description: str = "",
    arm: Arm | None = None,
    shrinkage: Shrinkage = DEFAULT_SHRINKAGE,
) -> Transform:
    """Learn the emotional transform that turns `neutral` into `emotional` (same action), or,
    given a list of (neutral, emotional) pairs of one emotion (other actions, other takes) as
    `neutral`, learn each and pool them (`pool`).

    The takes' basic periods need not correspond one to one: the speed templates come from each
    take's longest period, the amplitudes from all its periods (or the longest, per settings).
    """
    if emotional is not None:
        pairs: list[tuple[Trajectory, Trajectory]] = [(neutral, emotional)]  # type: ignore[list-item]
    else:
        pairs = list(neutral)  # type: ignore[arg-type]
    if not pairs:
        raise InputError("learning needs at least one neutral/emotional pair", field="pairs")
    arm = arm or load_arm()
    singles = [learn_pair(n, e, name=name, settings=settings, arm=arm) for n, e in pairs]
    return pool(singles, shrinkage=shrinkage, name=name, provenance=provenance,
                description=description)


def learn_pair(neutral: Trajectory, emotional: Trajectory, *, name: str,
               settings: LearnSettings = LearnSettings(), arm: Arm | None = None) -> Transform:
    """One pair's transform, nothing pooled or shrunk."""
    arm = arm or load_arm()
    seg = settings.segmentation
    templates, amps = [], []
    spans, speeds, periods, cuts = [], [], [], []
    for take in (neutral, emotional):
        path = wrist_path(take, arm, seg.smoothing)
        speeds.append(wrist_speed(take, arm, seg.smoothing, path))
        bounds = segment(take, arm, seg, path=path)
        cuts.append(bounds)
        periods.append(len(bounds) - 1)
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
        components=learn_components(neutral, emotional, tuple(speeds), settings.tempo_source,
                                    tuple(periods), (cuts[0], cuts[1])),
    )


def pool(transforms: Sequence[Transform], *, shrinkage: Shrinkage = DEFAULT_SHRINKAGE,
         name: str | None = None, provenance: Provenance | None = None,
         description: str | None = None) -> Transform:
    """One transform from several pairs' transforms of one emotion (same settings), each feature
    pooled and shrunk toward no change (styler.style.pooling): the amplitude ratios (family
    "amplitude"), the speed templates' density ratio per bin ("tempo"), and every component's
    own (`Component.pool`). One transform and no prior gives that transform unchanged."""
    first = transforms[0]
    name = first.name if name is None else name
    provenance = first.provenance if provenance is None else provenance
    description = first.description if description is None else description
    if len(transforms) == 1 and not any(shrinkage.prior.values()):
        return replace(first, name=name, provenance=provenance, description=description)
    ag = shrinkage.agreement
    amp_n = {c: float(np.mean([t.amplitude_neutral[c] for t in transforms])) for c in CATEGORIES}
    ratio = log_pool([[t.amplitude_ratio[c] for c in CATEGORIES] for t in transforms],
                     shrinkage.rho("amplitude"), ag)
    amp_e = {c: amp_n[c] * float(r) for c, r in zip(CATEGORIES, ratio, strict=True)}
    rate = first.speed_neutral.rate
    seconds_n = np.log([t.speed_neutral.rho / t.speed_neutral.rate for t in transforms])
    seconds_e = np.log([t.speed_emotional.rho / t.speed_emotional.rate for t in transforms])
    log_n = seconds_n.mean(axis=0)
    log_e = log_n + shrink(seconds_e - seconds_n, shrinkage.rho("tempo"), ag)
    length = float(np.exp(np.mean(np.log([max(t.speed_neutral.path_length, 1e-12)
                                           for t in transforms]))))
    length_e = float(np.exp(np.mean(np.log([max(t.speed_emotional.path_length, 1e-12)
                                             for t in transforms]))))
    moving = [t.speed_neutral.path_length > 0 for t in transforms]
    components = None
    if all(t.components is not None for t in transforms):
        components = {n: c.pool([t.components[n] for t in transforms], shrinkage)  # type: ignore[index]
                      for n, c in REGISTRY.items()}
    return Transform(
        name=name,
        speed_neutral=SpeedTemplate(rate * np.exp(log_n), rate, length if any(moving) else 0.0),
        speed_emotional=SpeedTemplate(rate * np.exp(log_e), rate,
                                      length_e if any(moving) else 0.0),
        amplitude_neutral=amp_n,
        amplitude_emotional=amp_e,
        settings=first.settings,
        provenance=provenance,
        description=description,
        components=components,
        pooling={"pairs": len(transforms), **shrinkage.to_json()},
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


def _components(method: str, components: Iterable[str] | None) -> tuple[str, ...]:
    """The components to apply, checked, in the registry's order."""
    if method not in METHODS:
        raise InputError(f"unknown method {method!r}; use {' or '.join(METHODS)}",
                         field="method")
    if components is None:
        return DEFAULT_COMPONENTS if method == "styler" else ()
    chosen = tuple(components)
    unknown = set(chosen) - set(REGISTRY)
    if unknown:
        raise InputError(f"unknown component {sorted(unknown)[0]!r}; use "
                         f"{', '.join(REGISTRY)}", field="components")
    if method == "paper" and chosen:
        raise InputError("the paper method has no components", field="components")
    return tuple(c for c in REGISTRY if c in chosen)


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
    method: Method = "styler",
    components: Iterable[str] | None = None,
) -> Trajectory:
    """Apply an emotion (or blend) at `intensity` to a neutral motion; returns a new Trajectory.

    The motion is cut into basic periods (its own boundaries if it has them, else with the
    segmentation it was learned with); amplitude scales each period's chord deviation, then
    speed re-times each period along the wrist path. `rate` sets the output frame rate (default:
    the input's). The styled trajectory carries its new period boundaries.

    `method` "paper" applies only those two parts; "styler" adds `components` (default
    `DEFAULT_COMPONENTS`; an empty list gives the paper method). A blend with a term learned
    without components (a version-1 file) falls back to the paper method, as its metadata says.
    """
    parts = tuple(parts)
    unknown = set(parts) - set(PARTS)
    if unknown:
        raise InputError(f"unknown part {sorted(unknown)[0]!r}; use {', '.join(PARTS)}",
                         field="parts")
    if speed_mode not in ("ratio", "replace"):
        raise InputError(f"unknown speed mode {speed_mode!r}; use ratio or replace",
                         field="speed_mode")
    if rate is not None:
        check_rate(rate)
    chosen = _components(method, components)
    blend = check_intensity(emotion, intensity)
    if any(t.components is None for t, _ in blend.terms):
        chosen = ()
    label = {"emotion": blend.name, "intensity": float(intensity), "parts": list(parts),
             "speed_mode": speed_mode, "method": "styler" if chosen else "paper",
             "components": list(chosen)}
    meta = {**motion.metadata, "styled": label}
    if blend.is_identity:
        out = motion.replace(metadata=meta)
        return out.resample(rate) if rate else out
    arm = arm or load_arm()
    seg = segmentation or (blend.terms[0][0].settings.segmentation)
    path, speed_profile, bounds, tau_c, kept = analysis(motion, arm, seg)
    steps = pipeline(chosen)
    at = Styling(motion, bounds, speed_profile, tau_c, arm, motion.times, kept)
    gates = _gates(steps, blend, at)
    positions = motion.positions
    if "amplitude" in parts:
        ratio = amplitude.blend_ratios([(_gated(t.amplitude_ratio, g), w)
                                        for (t, w), g in zip(blend.terms, gates, strict=True)])
        chord = at.input_fact("chord", lambda: amplitude.chords(motion.times, motion.positions,
                                                                bounds))
        positions = amplitude.scale(motion.times, positions, bounds, ratio, chord)
        if steps:
            positions = _tuned(motion.times, positions, blend)
    positions = _run(Stage.SPATIAL, positions, steps, blend, gates, at)
    shaped = np.clip(positions, -np.pi, np.pi)  # angles stay angles
    timed = any(c.stage is Stage.TIMING for c in steps)
    if "speed" not in parts and not timed:
        finished = _finish(motion.times, shaped, motion.times, steps, blend, gates, at)
        out = motion.replace(positions=finished, boundaries=_inner(motion.times, bounds),
                             metadata=meta)
        return out.resample(rate) if rate else out
    terms = ([speed.SpeedTerm(t.speed_neutral, t.speed_emotional, w * g["arm"])
              for (t, w), g in zip(blend.terms, gates, strict=True)] if "speed" in parts else [])
    duration, gain = (1.0, _run(Stage.TIMING, np.ones(len(motion) - 1), steps, blend, gates,
                                at)) if timed else (None, None)
    frames = at.input_fact("intervals", lambda: speed.intervals(motion.times, path, bounds))
    try:
        out_times, source, new_times = speed.correspondence(
            motion.times, path, bounds, terms, speed_mode,
            rate or at.input_fact("rate", lambda: motion.rate),
            smoothing=WARP_SMOOTHING * at.tau_c, duration=duration, gain=gain, frames=frames,
        )
    except InputError as exc:  # a tempo far out of range: say whose
        gesture = motion.metadata.get("name", "the motion")
        raise exc.at(source=f"emotion {blend.name!r} on {gesture!r}") from None
    t0 = float(motion.times[0])
    if meta.get("markers"):  # a marker keeps its moment of the gesture, in styled time
        meta["markers"] = [[name, float(np.interp(t, source, t0 + out_times))]
                           for name, t in meta["markers"]]
    spline = at.input_fact("frame_spline", lambda: FrameSpline(motion.times))
    times = t0 + out_times
    return Trajectory(
        times=times,
        positions=_finish(times, spline(shaped, source), source, steps, blend, gates, at),
        boundaries=_inner(t0 + new_times, bounds),
        metadata=meta,
    )


_ANALYSES: dict[tuple, tuple] = {}
ANALYSES_KEPT = 64
"""How many neutral motions' analyses `analysis` keeps (the library styles the same gestures
again and again, with every emotion and intensity)."""


def analysis(motion: Trajectory, arm: Arm, seg: Segmentation
             ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, dict]:
    """A neutral motion's wrist path, wrist speed, basic periods, characteristic time and the
    components' figures of it (Styling.input_fact), computed once per motion (kept while the
    motion object is: keyed by its arrays' identity, which the cache holds on to, so an id is
    never reused for another motion)."""
    key = (id(motion.times), id(motion.positions), motion.boundaries, seg, id(arm))
    found = _ANALYSES.get(key)
    if found is not None and found[0] is motion.times and found[1] is motion.positions:
        return found[2]
    path = wrist_path(motion, arm, seg.smoothing)
    speed_profile = wrist_speed(motion, arm, seg.smoothing, path)
    bounds = segment(motion, arm, seg, path=path)
    value = (path, speed_profile, bounds, characteristic_time(speed_profile, motion.times), {})
    for a in value[:3]:
        a.setflags(write=False)
    if len(_ANALYSES) >= ANALYSES_KEPT:
        _ANALYSES.pop(next(iter(_ANALYSES)))
    _ANALYSES[key] = (motion.times, motion.positions, value)
    return value


def _run(stage: Stage, value: np.ndarray, steps: list[Component], blend: Blend,
         gates: list[dict[str, float]], at: Styling) -> np.ndarray:
    """`value` after the stage's components among `steps`, in their order (unchanged, the same
    object, when there is none)."""
    for c in steps:
        if c.stage is stage:
            terms = [Term(t.components[c.name], w, g)
                     for (t, w), g in zip(blend.terms, gates, strict=True)]
            value = c.apply(value, terms, at)
    return value


def _gates(steps: list[Component], blend: Blend, at: Styling) -> list[dict[str, float]]:
    """Per term, the gate per category and for the whole arm (all 1 without gating)."""
    ones = [dict.fromkeys(GATES, 1.0) for _ in blend.terms]
    value = _run(Stage.GATING, np.ones((len(blend.terms), len(GATES))), steps, blend, ones, at)
    return [dict(zip(GATES, row, strict=True)) for row in value.tolist()]


def _gated(ratio: dict[str, float], gate: dict[str, float]) -> dict[str, float]:
    """A ratio per category raised to its gate (r**1 is r exactly: no gate, no change)."""
    return {c: float(r ** gate[c]) for c, r in ratio.items()}


def _tuned(times: np.ndarray, positions: np.ndarray, blend: Blend) -> np.ndarray:
    """Positions with each joint's excursion from the whole motion's start-to-end line scaled
    by the blend's hand-set swing factors, Π factor^w per category (styler.style.tuning; not
    gated: the designer's intent for every gesture). Unchanged without any."""
    tuned = [(t.amplitude_tuned, w) for t, w in blend.terms if t.amplitude_tuned]
    if not tuned:
        return positions
    from styler.style.components.reach import scale

    gain = np.ones(len(CATEGORIES))
    for factors, w in tuned:
        gain *= np.array([float(factors.get(c, 1.0)) for c in CATEGORIES]) ** w
    return scale(times, positions, per_joint(dict(zip(CATEGORIES, gain, strict=True))))


def _finish(times: np.ndarray, positions: np.ndarray, source: np.ndarray,
            steps: list[Component], blend: Blend, gates: list[dict[str, float]],
            at: Styling) -> np.ndarray:
    """The poses after the finishing components, the gesture's anchors, then the limits, on the
    re-timed motion at `times` (`source`: the input time each output frame reads from)."""
    at = replace(at, times=times, source=source)
    finished = _run(Stage.FINISH, positions, steps, blend, gates, at)
    if finished is not positions:  # angles stay angles (as after the spatial stage)
        finished = np.clip(finished, -np.pi, np.pi)
    anchored = anchors.spans(at.motion.metadata) if steps else []
    if anchored:
        neutral = at.input_fact("neutral_spline", at.motion.spline)  # as at.motion.at(source)
        start, end = at.motion.times[0], at.motion.times[-1]
        finished = anchors.pin(finished, neutral(np.clip(source, start, end)), source, anchored)
    return _run(Stage.LIMITS, finished, steps, blend, gates, at)


def _inner(times: np.ndarray, bounds: np.ndarray) -> tuple[float, ...] | None:
    inner = tuple(float(times[b]) for b in bounds[1:-1])
    return inner or None


def with_provenance(transform: Transform, **changes: str) -> Transform:
    """A copy of the transform with provenance fields changed."""
    return replace(transform, provenance=replace(transform.provenance, **changes))
