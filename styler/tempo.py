"""Robust tempo: the emotional/neutral time ratio of a whole take pair.

The paper takes the duration ratio of one (the longest) basic period, which is often a different
phase of the action in the two takes. The whole take's ratio T_E/T_N, or the one of the span the
neutral take moves in matched to the emotional take by dynamic time warping, uses every period.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from styler.alignment import align, map_time
from styler.trajectory import Trajectory

TEMPO_CAP = 4.0
"""Largest time ratio (and inverse) learned from a pair."""

TempoSource = Literal["take", "matched"]


def take_ratio(neutral: Trajectory, emotional: Trajectory) -> float:
    """T_E/T_N of the whole takes, within [1/TEMPO_CAP, TEMPO_CAP]."""
    return float(np.clip(emotional.duration / neutral.duration, 1 / TEMPO_CAP, TEMPO_CAP))


def matched_ratio(neutral: Trajectory, emotional: Trajectory, moving: np.ndarray) -> float:
    """Time ratio of the neutral take's moving span (first to last moving frame, `moving` a
    boolean mask over its frames) and the emotional span DTW matches to it."""
    idx = np.flatnonzero(moving)
    if len(idx) < 2:
        return take_ratio(neutral, emotional)
    alignment, t_n, t_e = align(neutral, emotional)
    a, b = float(neutral.times[idx[0]]), float(neutral.times[idx[-1]])
    span = map_time(alignment, t_n, t_e, b) - map_time(alignment, t_n, t_e, a)
    if not b - a > 0 or not span > 0:
        return take_ratio(neutral, emotional)
    return float(np.clip(span / (b - a), 1 / TEMPO_CAP, TEMPO_CAP))
