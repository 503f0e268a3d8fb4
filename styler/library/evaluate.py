"""The paper's experiment on real captures, leave-one-content-out.

Learn an emotion from one content's neutral and emotional takes (e.g. bye), apply it to another
content's neutral take (e.g. byebye), and compare the result with that content's captured
emotional take, against leaving the neutral take unchanged. Never tested on the content it was
learned from. Errors (styled vs captured, and unchanged vs captured):
  * duration: |T_styled − T_captured| in seconds;
  * stroke time: the same for the time per basic period (duration / number of periods): the
    tempo without the repetitions (an emotional take that waves more often is longer, but
    not slower per wave; a gesture's strokes are fixed, its tempo is not);
  * mean joint speed: |mean_t,j |θ̇| styled − same captured| in rad/s;
  * mean wrist speed: the same for the wrist's linear speed (the paper's path), m/s;
  * amplitude: mean over categories of |d̄_c styled − d̄_c captured|, d̄ the mean chord deviation
    of the category over its basic periods (eq. 5), in rad;
  * DTW: dynamic-time-warping distance between the joint-angle sequences (rad per step).
The table reports, per emotion and overall, the ratio mean error styled / mean error unchanged:
below 1 means the transform moved the motion toward the captured emotion, and how often a styled
motion leaves the arm's joint ranges. Each *variant* is one way of styling (`VARIANTS`: the
paper's method, each component beyond it alone, the default combination), all on the same cases.

Pooled variants learn each emotion from every other content's pair at once (styler.style
.transform.pool): one case per (emotion, target content). Nested variants choose among
`CANDIDATES` (components and learning settings) by leave-one-content-out *inside* the contents
other than the target (every case whose source and target both differ from it), and score the
chosen one on the target: the selection never sees the content it is scored on (`nested`).

"New action" variants hold out the target's whole family (`FAMILIES`): the dataset has pairs of
near-duplicate contents (a wave and a double wave, the left and the right hand raised), and
leave-one-content-out lets one of them judge an emotion learned on the other. Holding both out
is the stricter test of carrying an emotion over to an action it was never learned on.
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.robot.arm import Arm, load_arm
from styler.style.alignment import dtw
from styler.style.amplitude import deviations
from styler.style.components.texture import mean_speed
from styler.style.periods import Segmentation, segment
from styler.style.pooling import Shrinkage
from styler.style.transform import (
    COMPONENTS,
    DEFAULT_COMPONENTS,
    DEFAULT_SETTINGS,
    DEFAULT_SHRINKAGE,
    LearnSettings,
    Transform,
    learn_pair,
    pool,
    style,
)

METRICS = ("duration", "stroke_time", "mean_speed", "wrist_speed", "amplitude", "dtw")
NEUTRAL_STYLE = "normal"
DTW_RATE = 15.0  # Hz at which DTW compares sequences (cost grows with the square of the rate)

SCORE_METRICS = ("duration", "stroke_time", "mean_speed", "amplitude", "dtw")
"""What selection minimises: the mean of these error ratios (wrist speed follows mean speed)."""


@dataclass(frozen=True)
class Candidate:
    """One way of learning and styling that selection may choose: keyword arguments of `style`,
    the learning settings of each pair, and how pairs are pooled."""

    style: Mapping[str, object]
    settings: LearnSettings = DEFAULT_SETTINGS
    shrinkage: Shrinkage = DEFAULT_SHRINKAGE


PRIORS: dict[str, Shrinkage] = {
    "": Shrinkage(),
    "+arm-posture-prior": Shrinkage({"posture_arm": 4.0}),
    "+notes-prior": Shrinkage({"tempo": 2.0, "speed": 0.7, "amplitude": 1.0, "posture": 0.25,
                               "posture_arm": 4.0, "other": 1.0}),
}
"""Shrinkage settings selection may choose: none (pairs pooled by their agreement only); a
strong prior on the arm joints' posture offsets only (the notes: r ≈ 0 across actions); every
family's prior from the research notes' cross-content transfer (β = 1/(1 + ρ) for one pair:
about 0.3 for tempo, 0.6 for speed, 0.5 for spread, 0.8 for the sternum's posture, 0.2 for the
arm's)."""

DETAIL: dict[str, tuple[str, ...]] = {
    "texture": ("texture",),
    "bands": ("bands",),
    "bands+texture": ("bands", "texture"),
}
"""How the motion's detail reaches the emotion's speed: one detail gain to the mean joint speed
(texture), 1–8 Hz band gains per joint group (bands), or both (bands first)."""


def _candidates() -> dict[str, Candidate]:
    out = {}
    for tempo_source in ("both", "periods", "stroke"):
        for detail in ("texture", "bands+texture"):
            for prior_name in ("", "+arm-posture-prior"):
                out[f"{tempo_source}/{detail}{prior_name}"] = Candidate(
                    {"method": "styler",
                     "components": ["tempo", "posture", *DETAIL[detail], "gating",
                                    "saturation"]},
                    LearnSettings(tempo_source=tempo_source), PRIORS[prior_name])
    return out


CANDIDATES: dict[str, Candidate] = _candidates()

DEFAULT_CANDIDATE = "both/texture"
"""The candidate styler's defaults are (DEFAULT_COMPONENTS, DEFAULT_SETTINGS, DEFAULT_SHRINKAGE):
tests/test_evaluate.py keeps the two in step."""
"""What nested selection chooses among, named tempo/detail+prior: the tempo estimate (`both`:
whole take and periods; `periods`: mean period; `stroke`: per DTW-matched stroke), how detail is
shaped (texture, or band gains then texture), and the shrinkage (none, or the arm-posture prior);
always with posture, gating and saturation. A first, wider search (bands alone, the notes' prior
on every family, gating off) lost on every score and is left out (docs/validation.md)."""

FAMILIES: dict[str, str] = {"byebye": "bye", "raise-up-right-hand": "raise-up-left-hand"}
"""Contents that are the same action as another one (by its name): a double wave is a wave, the
right hand raised is the left hand raised. Any other content is its own family."""


def family(content: str) -> str:
    """The action a content is a variant of (itself unless FAMILIES says otherwise)."""
    return FAMILIES.get(content, content)


VARIANTS: dict[str, dict] = {
    "paper": {"method": "paper"},
    **{f"paper+{c}": {"method": "styler", "components": [c]} for c in COMPONENTS},
    "default": {"method": "styler"},
    "paper, pooled": {"method": "paper", "pooled": True},
    "default, pooled": {"method": "styler", "pooled": True},
    "nested, one pair": {"nested": "one"},
    "nested, pooled": {"nested": "pooled"},
    "paper, new action": {"method": "paper", "new_action": True},
    "default, new action": {"method": "styler", "new_action": True},
    "paper, new action, pooled": {"method": "paper", "pooled": True, "new_action": True},
    "default, new action, pooled": {"method": "styler", "pooled": True, "new_action": True},
}
"""The ways of styling `styler evaluate` compares: name -> keyword arguments of `style`, with
"pooled": True to learn from every other content's pair at once, or "nested": "one"/"pooled" for
nested selection among CANDIDATES (learned from one pair, or pooled); "new_action": True learns
only from other families (FAMILIES) than the target's."""

_NAME = re.compile(r"^(dataset-\d)_(?P<content>.+)_(?P<style>[a-z-]+)_(?P<take>\d+)\.bvh$")


@dataclass(frozen=True)
class Capture:
    """One BVH take of the dataset: its content (action), style (emotion) and take number."""

    path: Path
    content: str
    style: str
    take: int

    @property
    def side(self) -> str:
        """The arm that performs the action (the left-hand contents are mirrored)."""
        return "left" if "left" in self.content else "right"


def captures(data: Path) -> list[Capture]:
    """Every take in a Bandai-Namco-style folder, from the file names."""
    found = []
    for p in sorted(Path(data).rglob("*.bvh")):
        m = _NAME.match(p.name)
        if m:
            found.append(Capture(p, m["content"], m["style"], int(m["take"])))
    return found


def first_takes(caps: Iterable[Capture]) -> dict[tuple[str, str], Capture]:
    """The lowest-numbered take per (content, style)."""
    out: dict[tuple[str, str], Capture] = {}
    for c in sorted(caps, key=lambda c: c.take):
        out.setdefault((c.content, c.style), c)
    return out


def wrist_speed(traj: Trajectory, arm: Arm) -> float:
    """Mean linear speed of the wrist along its path, m/s."""
    path = arm.site_path(traj.positions, "wrist")
    return float(np.sum(np.linalg.norm(np.diff(path, axis=0), axis=1)) / traj.duration)


def stroke_time(traj: Trajectory, arm: Arm, seg: Segmentation) -> float:
    """Mean time per basic period (s): the duration over the number of periods."""
    return traj.duration / max(len(segment(traj, arm, seg)) - 1, 1)


def amplitudes(traj: Trajectory, arm: Arm, seg: Segmentation) -> np.ndarray:
    """Mean chord deviation per category over the motion's basic periods (rad)."""
    return deviations(traj.times, traj.positions, segment(traj, arm, seg)).mean(axis=0)


@dataclass(frozen=True)
class Case:
    """One transfer: emotion learned on `source`, applied to `target` by `variant`, its errors
    (and those of the unchanged neutral take) against the captured emotional take."""

    emotion: str
    source: str
    target: str
    variant: str
    styled: dict[str, float]
    unchanged: dict[str, float]
    out_of_range: bool  # the styled motion leaves a joint range somewhere
    neutral_out_of_range: bool  # the neutral take it was styled from already does
    chosen: str = ""  # for a nested variant: the candidate selection chose for this fold


def errors(candidate: Trajectory, captured: Trajectory, arm: Arm,
           seg: Segmentation) -> dict[str, float]:
    """The errors of a candidate motion against the captured emotional take, per METRICS."""
    a, b = candidate.resample(DTW_RATE), captured.resample(DTW_RATE)
    return {
        "duration": abs(candidate.duration - captured.duration),
        "stroke_time": abs(stroke_time(candidate, arm, seg) - stroke_time(captured, arm, seg)),
        "mean_speed": abs(mean_speed(candidate.times, candidate.positions)
                          - mean_speed(captured.times, captured.positions)),
        "wrist_speed": abs(wrist_speed(candidate, arm) - wrist_speed(captured, arm)),
        "amplitude": float(np.mean(np.abs(amplitudes(candidate, arm, seg)
                                          - amplitudes(captured, arm, seg)))),
        "dtw": dtw(a.positions, b.positions).distance,
    }


def leaves_range(traj: Trajectory, arm: Arm) -> bool:
    """Whether any joint goes outside the model's range at any frame."""
    return bool(np.any(traj.positions < arm.lower) or np.any(traj.positions > arm.upper))


class Experiment:
    """The takes of a dataset folder, with every learned pair and styled case cached, so that
    variants and nested selection share their work."""

    def __init__(self, data: Path, arm: Arm | None = None) -> None:
        self.arm = arm or load_arm()
        self.takes = first_takes(captures(data))
        self.seg = Segmentation()
        self._loaded: dict[tuple[str, str], Trajectory] = {}
        self._pairs: dict[tuple, Transform] = {}
        self._cases: dict[tuple, Case] = {}
        self.contents: dict[str, list[str]] = {}
        by_style: dict[str, set[str]] = defaultdict(set)
        for content, style_name in self.takes:
            by_style[style_name].add(content)
        for emotion in sorted(by_style):
            have = sorted(c for c in by_style[emotion] if (c, NEUTRAL_STYLE) in self.takes)
            if emotion != NEUTRAL_STYLE and len(have) >= 2:
                self.contents[emotion] = have

    def get(self, content: str, style_name: str) -> Trajectory:
        """A take, retargeted once."""
        from styler.motion.mocap import import_bvh

        key = (content, style_name)
        if key not in self._loaded:
            cap = self.takes[key]
            self._loaded[key] = import_bvh(cap.path, side=cap.side)
        return self._loaded[key]

    def transform(self, emotion: str, sources: tuple[str, ...], settings: LearnSettings,
                  shrinkage: Shrinkage) -> Transform:
        """The emotion learned from the sources' pairs (pooled when several)."""
        singles = []
        for source in sources:
            key = (emotion, source, settings)
            if key not in self._pairs:
                self._pairs[key] = learn_pair(self.get(source, NEUTRAL_STYLE),
                                              self.get(source, emotion), name=emotion,
                                              settings=settings, arm=self.arm)
            singles.append(self._pairs[key])
        return pool(singles, shrinkage=shrinkage)

    def case(self, emotion: str, sources: tuple[str, ...], target: str, label: str,
             kwargs: Mapping[str, object], settings: LearnSettings = DEFAULT_SETTINGS,
             shrinkage: Shrinkage = DEFAULT_SHRINKAGE, chosen: str = "") -> Case:
        """One transfer, cached by what defines it."""
        key = (emotion, sources, target, repr(sorted(kwargs.items())), settings, repr(shrinkage))
        if key not in self._cases:
            neutral, captured = self.get(target, NEUTRAL_STYLE), self.get(target, emotion)
            t = self.transform(emotion, sources, settings, shrinkage)
            styled = style(neutral, t, arm=self.arm, **kwargs)  # type: ignore[arg-type]
            self._cases[key] = Case(emotion, "+".join(sources), target, label,
                                    errors(styled, captured, self.arm, self.seg),
                                    errors(neutral, captured, self.arm, self.seg),
                                    leaves_range(styled, self.arm),
                                    leaves_range(neutral, self.arm))
        found = self._cases[key]
        return Case(found.emotion, found.source, found.target, label, found.styled,
                    found.unchanged, found.out_of_range, found.neutral_out_of_range, chosen)

    def folds(self, emotions: Sequence[str] | None, contents: Sequence[str] | None,
              pooled: bool, outside: Iterable[str] = (), new_action: bool = False
              ) -> list[tuple[str, tuple[str, ...], str]]:
        """(emotion, sources, target) of every leave-one-content-out case among the contents
        not in `outside`: one per source (or one with every other content, pooled); with
        `new_action`, the sources are of other families than the target's."""
        out = []
        skip = set(outside)
        for emotion, have in self.contents.items():
            if emotions and emotion not in emotions:
                continue
            have = [c for c in have if c not in skip and (not contents or c in contents)]
            for target in have:
                others = tuple(c for c in have if c != target
                               and not (new_action and family(c) == family(target)))
                if not others:
                    continue
                out += ([(emotion, others, target)] if pooled
                        else [(emotion, (s,), target) for s in others])
        return out

    def nested(self, pooled: bool, label: str, emotions: Sequence[str] | None = None,
               candidates: Mapping[str, Candidate] | None = None) -> list[Case]:
        """Outer leave-one-content-out: for each target content, the candidate with the best
        mean SCORE_METRICS ratio on the cases among the other contents, scored on the
        target's cases."""
        candidates = CANDIDATES if candidates is None else candidates
        out = []
        for target in sorted({c for have in self.contents.values() for c in have}):
            inner = self.folds(emotions, None, pooled, outside=[target])
            scores = {}
            for name, cand in candidates.items():
                cases = [self.case(e, s, t, name, cand.style, cand.settings, cand.shrinkage)
                         for e, s, t in inner]
                scores[name] = score(cases) if cases else float("inf")
            best = min(scores, key=lambda n: (scores[n], n))
            cand = candidates[best]
            for e, s, t in self.folds(emotions, None, pooled):
                if t == target:
                    out.append(self.case(e, s, t, label, cand.style, cand.settings,
                                         cand.shrinkage, chosen=best))
        return out

    def select(self, pooled: bool, candidates: Mapping[str, Candidate] | None = None
               ) -> dict[str, float]:
        """Every candidate's mean SCORE_METRICS ratio on all leave-one-content-out cases (what
        the shipped default is chosen by; nested() says how well such a choice holds out)."""
        candidates = CANDIDATES if candidates is None else candidates
        folds = self.folds(None, None, pooled)
        return {name: score([self.case(e, s, t, name, c.style, c.settings, c.shrinkage)
                             for e, s, t in folds]) for name, c in candidates.items()}


SELECTION: dict[str, dict[str, float]] = {}
"""Per nested variant of the last `run`: every candidate's score on all its cases (what the
shipped default is chosen by), for `report`."""


def score(cases: Sequence[Case]) -> float:
    """Mean of the SCORE_METRICS error ratios (what selection minimises)."""
    r = ratios(cases)
    return float(np.mean([r[m] for m in SCORE_METRICS]))


def run(
    data: Path,
    *,
    emotions: Sequence[str] | None = None,
    contents: Sequence[str] | None = None,
    variants: Mapping[str, dict] | None = None,
    learn_kwargs: dict | None = None,  # {"settings": LearnSettings(...)}
    arm: Arm | None = None,
    experiment: Experiment | None = None,
) -> list[Case]:
    """All leave-one-content-out cases for the emotions present in at least two contents, for
    each variant (default: only "default", styler's default method)."""
    ex = experiment or Experiment(data, arm)
    if not ex.contents:  # no pair of takes: no case (and no selection over none)
        return []
    variants = variants if variants is not None else {"default": VARIANTS["default"]}
    settings = (learn_kwargs or {}).get("settings", DEFAULT_SETTINGS)
    cases = []
    for variant, kwargs in variants.items():
        kwargs = dict(kwargs)
        nested = kwargs.pop("nested", None)
        if nested is not None:
            if kwargs:
                raise ValueError(f"variant {variant!r}: a nested variant takes no {sorted(kwargs)}")
            cases += ex.nested(nested == "pooled", variant, emotions)
            if not emotions:
                SELECTION[variant] = ex.select(nested == "pooled")
            continue
        pooled = bool(kwargs.pop("pooled", False))
        new_action = bool(kwargs.pop("new_action", False))
        for e, s, t in ex.folds(emotions, contents, pooled, new_action=new_action):
            cases.append(ex.case(e, s, t, variant, kwargs, settings))
    return cases


def ratios(cases: Sequence[Case]) -> dict[str, float]:
    """Mean error styled / mean error unchanged, per metric (below 1: closer to the capture)."""
    out = {}
    for m in METRICS:
        styled = np.mean([c.styled[m] for c in cases])
        unchanged = np.mean([c.unchanged[m] for c in cases])
        out[m] = float(styled / unchanged) if unchanged > 0 else float("nan")
    return out


def by_variant(cases: Sequence[Case]) -> dict[str, list[Case]]:
    """The cases grouped by variant, in the order they were run."""
    groups: dict[str, list[Case]] = defaultdict(list)
    for c in cases:
        groups[c.variant].append(c)
    return dict(groups)


HEADER = ("| duration | stroke time | mean joint speed | mean wrist speed | amplitude | DTW "
          "| leaves range |", "---:|---:|---:|---:|---:|---:|---:|")


def _row(label: str, group: Sequence[Case]) -> str:
    r = ratios(group)
    return (f"| {label} | {len(group)} | " + " | ".join(f"{r[m]:.2f}" for m in METRICS)
            + f" | {_share(c.out_of_range for c in group)} |")


def _share(flags: Iterable[bool]) -> str:
    flags = list(flags)
    return f"{sum(flags) / len(flags):.0%}" if flags else "—"


def table(cases: Sequence[Case]) -> str:
    """Markdown table of one variant's ratios per emotion and overall."""
    lines = ["| emotion | cases " + HEADER[0], "|---|---:|" + HEADER[1]]
    groups: dict[str, list[Case]] = defaultdict(list)
    for c in cases:
        groups[c.emotion].append(c)
    lines += [_row(name, group) for name, group in [*sorted(groups.items()),
                                                     ("**overall**", list(cases))]]
    return "\n".join(lines)


def summary(cases: Sequence[Case]) -> str:
    """Markdown table of the overall ratios of every variant."""
    lines = ["| variant | cases " + HEADER[0], "|---|---:|" + HEADER[1]]
    lines += [_row(name, group) for name, group in by_variant(cases).items()]
    return "\n".join(lines)


HEADLINE = ("paper", "default", "paper, pooled", "default, pooled", "nested, one pair",
            "nested, pooled")
"""The variants the report's figure shows when they were run (all fifteen are unreadable)."""


def overall(cases: Sequence[Case]) -> dict[str, dict[str, float]]:
    """The overall ratios per metric of the HEADLINE variants if any was run (else of every
    variant), in the order they were run."""
    groups = by_variant(cases)
    shown = {n: g for n, g in groups.items() if n in HEADLINE} or groups
    return {name: ratios(group) for name, group in shown.items()}


def _unseen(groups: Mapping[str, Sequence[Case]]) -> str:
    """The emotions the new-action variants have no case of (captured on one action only), as a
    clause of the report, or nothing."""
    def new_action(name: str) -> bool:
        return bool(VARIANTS.get(name, {}).get("new_action"))

    every = {c.emotion for name, g in groups.items() if not new_action(name) for c in g}
    new = [g for name, g in groups.items() if new_action(name)]
    missing = sorted(every - {c.emotion for g in new for c in g}) if new else []
    return (f" (so it has no case of {', '.join(missing)}: each was captured on one action "
            "only, and the new-action rows cover the other emotions)") if missing else ""


def report(cases: Sequence[Case], figure_name: str | None = None) -> str:
    """The Markdown report: how it was measured, the variants' summary, each variant's
    per-emotion table, and every case of the default."""
    groups = by_variant(cases)
    first = next(iter(groups.values()), [])
    lines = [
        "# Validation: emotional transforms on real captures, leave-one-content-out",
        "",
        "Generated by `styler evaluate --data DIR -o docs/validation.md` on the Bandai Namco "
        "Research Motion Dataset subset (CC BY-NC 4.0). Leave-one-content-out: each emotion is "
        "learned from one content's first neutral and emotional takes and applied to every "
        "other content's neutral take; the styled result and the unchanged neutral take are "
        "compared with that content's captured emotional take. Never tested on the content "
        "an emotion was learned from.",
        "",
        "Ratios are mean error of the styled motion / mean error of the unchanged neutral take "
        "(below 1: closer to the captured emotion). Duration in s, mean joint speed in rad/s, "
        "mean wrist speed in m/s, amplitude = mean over categories of the mean chord deviation "
        "per basic period (rad), DTW = dynamic-time-warping distance of joint angles at "
        f"{DTW_RATE:g} Hz. *Leaves range*: share of styled motions with a joint outside the "
        "arm model's range at some frame (the retargeted human takes are not bound by the "
        f"arm's ranges: {_share(c.neutral_out_of_range for c in first)} of the unchanged "
        "neutral takes leave them already).",
        "",
        "## Variants",
        "",
        "`paper` is the faithful method (`--method paper`); `paper+X` adds one component "
        "beyond the paper; `default` is styler's default method "
        f"(components: {', '.join(DEFAULT_COMPONENTS)}). `..., pooled` learns each emotion "
        "from every other content's pair at once (`styler learn N1 E1 N2 E2 ...`): one case "
        "per emotion and held-out content. `..., new action` learns only from contents that "
        "are not the held-out content's action (" + ", ".join(
            f"{a} is {b}" for a, b in FAMILIES.items()) + "): leave-one-content-out lets a "
        "near-duplicate judge an emotion learned on its twin, this does not" + _unseen(groups)
        + ". `nested, ...`: see below. *Stroke time* is the "
        "error of the time per basic period, the tempo without the repetitions (the "
        "emotional takes often repeat a wave more often than the neutral ones, which a "
        "gesture's fixed strokes cannot copy).",
        "",
        summary(cases),
        "",
    ]
    if figure_name:
        lines += [f"![overall ratios: the paper, the default and nested selection, from one "
                  f"pair and pooled]({figure_name})", ""]
    nested = {n: g for n, g in groups.items() if n.startswith("nested")}
    if nested:
        lines += [
            "## Nested selection: the held-out score",
            "",
            "The default's components and settings are *chosen* on this experiment, so its "
            "rows above are optimistic. The nested variants measure the choice itself: for "
            "each content, the candidate (`CANDIDATES` in styler.library.evaluate: tempo "
            "estimate / detail shaping / shrinkage prior) with the best mean of the "
            f"{', '.join(SCORE_METRICS)} ratios on the cases among the *other* contents is "
            "chosen, then scored on that content's cases, which the choice never saw. "
            "*one pair*: learned from one other content, as above; *pooled*: learned from "
            "every other content's pair at once.",
            "",
        ]
        for name, found in SELECTION.items():
            if name not in nested:
                continue
            ranked = sorted(found.items(), key=lambda kv: (kv[1], kv[0]))
            lines += [f"### {name}: every candidate on all contents (in-sample)", "",
                      "The shipped default is the best candidate on all pooled cases (the "
                      "shipped emotions are pooled); these scores are in-sample, the nested "
                      "outer scores below are the honest estimate of such a choice.", "",
                      "| candidate | mean ratio |", "|---|---:|",
                      *[f"| `{n}`{' (default)' if n == DEFAULT_CANDIDATE else ''} | {v:.3f} |"
                        for n, v in ranked], ""]
        for name, group in nested.items():
            picks = sorted({(c.target, c.chosen) for c in group})
            lines += [f"### {name}: chosen per held-out content", "",
                      "| held-out content | chosen |", "|---|---|",
                      *[f"| {t} | `{c}` |" for t, c in picks], "",
                      f"### {name}: outer score per emotion", "", table(group), ""]
    for name, group in groups.items():
        if name in nested:
            continue
        lines += [f"## Per emotion: {name}", "", table(group), ""]
    shown = groups.get("default") or first
    lines += [
        "## Cases" + (" (default)" if "default" in groups else ""),
        "",
        "| emotion | learned on | applied to | " + " | ".join(METRICS) + " |",
        "|---|---|---|" + "---:|" * len(METRICS),
    ]
    for c in shown:
        cells = " | ".join(f"{c.styled[m]:.3f} / {c.unchanged[m]:.3f}" for m in METRICS)
        lines.append(f"| {c.emotion} | {c.source} | {c.target} | {cells} |")
    lines += ["", "Each cell: error styled / error unchanged.", ""]
    return "\n".join(lines)

