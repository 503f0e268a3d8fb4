"""The paper's experiment on real captures, leave-one-content-out.

Learn an emotion from one content's neutral and emotional takes (e.g. bye), apply it to another
content's neutral take (e.g. byebye), and compare the result with that content's captured
emotional take, against leaving the neutral take unchanged. Never tested on the content it was
learned from. Errors (styled vs captured, and unchanged vs captured):
  * duration: |T_styled − T_captured| in seconds;
  * mean joint speed: |mean_t,j |θ̇| styled − same captured| in rad/s;
  * mean wrist speed: the same for the wrist's linear speed (the paper's path), m/s;
  * amplitude: mean over categories of |d̄_c styled − d̄_c captured|, d̄ the mean chord deviation
    of the category over its basic periods (eq. 5), in rad;
  * DTW: dynamic-time-warping distance between the joint-angle sequences (rad per step).
The table reports, per emotion and overall, the ratio mean error styled / mean error unchanged:
below 1 means the transform moved the motion toward the captured emotion, and how often a styled
motion leaves the arm's joint ranges. Each *variant* is one way of styling (`VARIANTS`: the
paper's method, each component beyond it alone, the default combination), all on the same cases.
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
from styler.style.transform import COMPONENTS, DEFAULT_COMPONENTS, learn, style

METRICS = ("duration", "mean_speed", "wrist_speed", "amplitude", "dtw")
NEUTRAL_STYLE = "normal"
DTW_RATE = 15.0  # Hz at which DTW compares sequences (cost grows with the square of the rate)

VARIANTS: dict[str, dict] = {
    "paper": {"method": "paper"},
    **{f"paper+{c}": {"method": "styler", "components": [c]} for c in COMPONENTS},
    "default": {"method": "styler"},
}
"""The ways of styling `styler evaluate` compares: name -> keyword arguments of `style`."""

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


def errors(candidate: Trajectory, captured: Trajectory, arm: Arm,
           seg: Segmentation) -> dict[str, float]:
    """The errors of a candidate motion against the captured emotional take, per METRICS."""
    a, b = candidate.resample(DTW_RATE), captured.resample(DTW_RATE)
    return {
        "duration": abs(candidate.duration - captured.duration),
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


def run(
    data: Path,
    *,
    emotions: Sequence[str] | None = None,
    contents: Sequence[str] | None = None,
    variants: Mapping[str, dict] | None = None,
    learn_kwargs: dict | None = None,
    arm: Arm | None = None,
) -> list[Case]:
    """All leave-one-content-out cases for the emotions present in at least two contents, for
    each variant (default: only "default", styler's default method)."""
    from styler.motion.mocap import import_bvh

    arm = arm or load_arm()
    variants = variants if variants is not None else {"default": VARIANTS["default"]}
    takes = first_takes(captures(data))
    loaded: dict[tuple[str, str], Trajectory] = {}

    def get(content: str, style_name: str) -> Trajectory:
        key = (content, style_name)
        if key not in loaded:
            cap = takes[key]
            loaded[key] = import_bvh(cap.path, side=cap.side)
        return loaded[key]

    by_style: dict[str, set[str]] = defaultdict(set)
    for content, style_name in takes:
        by_style[style_name].add(content)
    seg = Segmentation()
    cases = []
    for emotion in sorted(by_style):
        if emotion == NEUTRAL_STYLE or (emotions and emotion not in emotions):
            continue
        have = sorted(c for c in by_style[emotion] if (c, NEUTRAL_STYLE) in takes
                      and (not contents or c in contents))
        for source in have:
            transform = learn(get(source, NEUTRAL_STYLE), get(source, emotion), name=emotion,
                              arm=arm, **(learn_kwargs or {}))
            for target in (t for t in have if t != source):
                neutral, captured = get(target, NEUTRAL_STYLE), get(target, emotion)
                unchanged = errors(neutral, captured, arm, seg)
                outside = leaves_range(neutral, arm)
                for variant, kwargs in variants.items():
                    styled = style(neutral, transform, arm=arm, **kwargs)
                    cases.append(Case(emotion, source, target, variant,
                                      errors(styled, captured, arm, seg), unchanged,
                                      leaves_range(styled, arm), outside))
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


HEADER = ("| duration | mean joint speed | mean wrist speed | amplitude | DTW | leaves range |",
          "---:|---:|---:|---:|---:|---:|")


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


def overall(cases: Sequence[Case]) -> dict[str, dict[str, float]]:
    """The overall ratios per metric of every variant, in the order they were run."""
    return {name: ratios(group) for name, group in by_variant(cases).items()}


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
        f"(components: {', '.join(DEFAULT_COMPONENTS)}).",
        "",
        summary(cases),
        "",
    ]
    if figure_name:
        lines += [f"![overall ratios per variant]({figure_name})", ""]
    for name, group in groups.items():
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

