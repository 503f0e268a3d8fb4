"""Warnings about a capture pair before an emotion is learned from it: the wrong arm, two
different actions, neutral and emotional swapped.

Each check gives the figure that gave it away and the range it was judged against. The ranges
come from the Bandai Namco Research Motion Dataset (the first take of every content's normal
and emotional styles, retargeted as `styler learn` does); every threshold leaves a margin past
what that dataset's same-action pairs reach, so a warning means "look again", not "wrong".
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.robot.arm import CATEGORIES, Arm, load_arm
from styler.style.alignment import RATE, dtw
from styler.style.amplitude import deviations
from styler.style.periods import Segmentation, segment, wrist_path

OTHER_ARM_FACTOR = 3.0
"""The other arm's wrist path, summed over both takes, this many times the learned arm's: the
wrong arm. In the dataset the idle arm of a one-handed action moves at most 0.26 times as far
as the active one, and the two arms of a two-handed action stay within 1.2× of each other."""

OTHER_ARM_MIN_PATH = 0.3
"""m: below this the other arm moves too little for its motion to be the action."""

GROUP_SPREAD = 45.0
"""Largest quotient of two joint groups' amplitude ratios (d_E/d_N) for one action: the
dataset's same-action pairs stay within 27× (old and not-confident move whole groups much
less), pairs of different actions reach 370×."""

MIN_GROUP_AMPLITUDE = 0.01
"""rad: a joint group whose chord deviation stays below this in both takes is left out."""

SHAPE_DTW = 0.8
"""Largest DTW distance of the two wrist paths, each centred and scaled to unit RMS size,
per step at `RATE` Hz, for one action: the dataset's same-action pairs reach 0.74 (median
0.48)."""

SHAPE_DTW_TYPICAL = 0.48
"""The dataset's median shape DTW distance of same-action pairs, quoted in the warning."""

MIN_SHAPE_SIZE = 0.01
"""m: a wrist path of a smaller RMS size is too still for its shape to be compared."""

TEMPO = {
    "angry": ("faster", 0.45, 0.99),
    "sad": ("slower", 1.60, 2.28),
    "tired": ("slower", 1.20, 2.50),
    "exhausted": ("slower", 1.86, 1.89),
    "elderly": ("slower", 2.49, 2.50),
    "old": ("slower", 1.01, 1.27),
}
"""Emotions whose takes are faster or slower than neutral in every content of the dataset:
the range of T_emotional/T_neutral over the contents."""

SWAPPED_TEMPO = 1.25
"""A take this much faster (or slower) than the other, against its emotion's `TEMPO`, warns."""

_NEUTRAL_WORD = re.compile(r"(?<![a-z])(normal|neutral)(?![a-z])")


def pair_warnings(neutral: Trajectory, emotional: Trajectory, *, name: str = "",
                  side: str = "right", others: Sequence[Trajectory | None] | None = None,
                  files: Sequence[str] = ("", ""),
                  segmentation: Segmentation | None = None,
                  arm: Arm | None = None) -> list[str]:
    """Every warning for learning emotion `name` from this pair, one line each.

    `others` are the same takes retargeted from the other arm (BVH only; None where unknown),
    `files` the takes' file names.
    """
    arm = arm or load_arm()
    takes = (neutral, emotional)
    if same_take(neutral, emotional):
        return [f"the neutral and the emotional take are the same motion"
                f"{' (' + files[0] + ')' if files[0] and files[0] == files[1] else ''}: "
                "the emotion learned from them changes nothing"]
    found = []
    if others is not None and all(o is not None for o in others):
        found.append(wrong_arm(takes, others, side, arm))
    if not any(found):  # the still arm's takes say nothing about the action
        found += different_actions(neutral, emotional, segmentation or Segmentation(), arm)
    found += swapped(neutral, emotional, name, files)
    return [w for w in found if w]


def same_take(a: Trajectory, b: Trajectory) -> bool:
    """Whether two takes are one motion (the same file given twice, say)."""
    return np.array_equal(a.times, b.times) and np.array_equal(a.positions, b.positions)


def path_length(take: Trajectory, arm: Arm) -> float:
    """How far the wrist travels over the take, m (low-passed as for segmentation)."""
    return float(np.linalg.norm(np.diff(wrist_path(take, arm), axis=0), axis=1).sum())


def wrong_arm(takes: Sequence[Trajectory], others: Sequence[Trajectory], side: str,
              arm: Arm) -> str | None:
    """A warning when the other arm of the captures is the one that performs the action."""
    mine = [path_length(t, arm) for t in takes]
    theirs = [path_length(t, arm) for t in others]
    if sum(theirs) < max(OTHER_ARM_MIN_PATH, OTHER_ARM_FACTOR * sum(mine)):
        return None
    other = "left" if side == "right" else "right"
    return (f"the {side} arm barely moves (wrist path {mine[0]:.2f} m neutral, {mine[1]:.2f} m "
            f"emotional) while the {other} moves {theirs[0]:.2f} m and {theirs[1]:.2f} m: "
            f"use --side {other}")


def different_actions(neutral: Trajectory, emotional: Trajectory, segmentation: Segmentation,
                      arm: Arm) -> list[str]:
    """A warning when the takes move different joints, else when the wrist moves along
    differently shaped paths (at most one)."""
    d = [_group_amplitudes(t, segmentation, arm) for t in (neutral, emotional)]
    moving = [c for c in CATEGORIES if max(d[0][c], d[1][c]) >= MIN_GROUP_AMPLITUDE]
    ratio = {c: max(d[1][c], MIN_GROUP_AMPLITUDE) / max(d[0][c], MIN_GROUP_AMPLITUDE)
             for c in moving}
    if len(ratio) >= 2:
        hi, lo = max(ratio, key=ratio.get), min(ratio, key=ratio.get)
        spread = ratio[hi] / ratio[lo]
        if spread > GROUP_SPREAD:
            return [f"the takes move different joints: from neutral to emotional the {hi} "
                    f"swings {d[0][hi]:.2f} → {d[1][hi]:.2f} rad but the {lo} {d[0][lo]:.2f} → "
                    f"{d[1][lo]:.2f} rad (ratios {spread:.0f}× apart; one action stays within "
                    f"{GROUP_SPREAD:.0f}×): two different actions?"]
    shapes = [_shape(t, arm) for t in (neutral, emotional)]
    if any(s is None for s in shapes):
        return []
    shape = dtw(*shapes).distance
    if shape > SHAPE_DTW:
        return [f"the takes differ as actions: the wrist paths' shapes are {shape:.2f} apart "
                f"(DTW per step, paths scaled to unit size) against typically "
                f"{SHAPE_DTW_TYPICAL:.2f}, at most {SHAPE_DTW:.2f}, for one action: two "
                "different actions?"]
    return []


def swapped(neutral: Trajectory, emotional: Trajectory, name: str,
            files: Sequence[str]) -> list[str]:
    """Warnings when the emotional take looks like the neutral one: by its file name, or by
    a tempo against its emotion's (`TEMPO`)."""
    found = []
    words = [bool(_NEUTRAL_WORD.search(f.lower())) for f in files]
    if words[1] and not words[0]:
        found.append(f"the emotional take's file name says neutral ({files[1]}) and the "
                     f"neutral's does not ({files[0]}): swapped?")
    emotion = next((w for w in re.split(r"[^a-z]+", name.lower()) if w in TEMPO), None)
    if emotion:
        way, lo, hi = TEMPO[emotion]
        ratio = emotional.duration / neutral.duration
        if (way == "slower" and ratio < 1 / SWAPPED_TEMPO) or (
                way == "faster" and ratio > SWAPPED_TEMPO):
            quick, slow = ("emotional", "neutral") if ratio < 1 else ("neutral", "emotional")
            times = max(ratio, 1 / ratio)
            found.append(f"the '{quick}' take is {times:.1f}× faster than the '{slow}' one "
                         f"({neutral.duration:.2f} s neutral, {emotional.duration:.2f} s "
                         f"{emotion}), but {emotion} takes are {lo:.2f}–{hi:.2f}× as long as "
                         "neutral ones in the Bandai Namco captures: swapped?")
    return found


def _group_amplitudes(take: Trajectory, segmentation: Segmentation,
                      arm: Arm) -> dict[str, float]:
    """Mean chord deviation per joint group over the take's basic periods (as `learn`)."""
    bounds = segment(take, arm, segmentation)
    mean = deviations(take.times, take.positions, bounds).mean(axis=0)
    return dict(zip(CATEGORIES, map(float, mean), strict=True))


def _shape(take: Trajectory, arm: Arm) -> np.ndarray | None:
    """The wrist path at `RATE` Hz, centred on its mean and scaled to unit RMS distance (None
    when it is too still to have a shape)."""
    path = wrist_path(take.resample(RATE), arm)
    path = path - path.mean(axis=0)
    size = float(np.sqrt((path**2).sum(axis=1).mean()))
    return path / size if size >= MIN_SHAPE_SIZE else None
