"""Robust tempo: the emotional/neutral time ratio of a take pair, from every period.

The paper takes the duration ratio of one (the longest) basic period, which is often a different
phase of the action in the two takes. Estimates that use every period (`TempoSource`):
  take     the whole takes' ratio T_E/T_N: counts repetitions too (an excited take that waves
           five times more is "slower"), which a transform of a fixed gesture cannot copy;
  periods  the ratio of the mean basic-period durations (T_E/n_E)/(T_N/n_N): free of the
           repetition count, but only as good as the two segmentations;
  both     (default) their geometric mean: the two fail in unrelated ways, and on the
           leave-one-content-out experiment it beat either alone on speed and amplitude
           (duration error 0.96 vs 0.93 for take alone, docs/validation.md);
  matched  the neutral take's moving span against the emotional span DTW matches to it.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.style.alignment import align, map_time

TEMPO_CAP = 4.0
"""Largest time ratio (and inverse) learned from a pair."""

TempoSource = Literal["both", "take", "periods", "matched"]


def take_ratio(neutral: Trajectory, emotional: Trajectory) -> float:
    """T_E/T_N of the whole takes, within [1/TEMPO_CAP, TEMPO_CAP]."""
    return float(np.clip(emotional.duration / neutral.duration, 1 / TEMPO_CAP, TEMPO_CAP))


def ratio(neutral: Trajectory, emotional: Trajectory, periods: tuple[int, int],
          source: TempoSource = "both") -> float:
    """The tempo by `source` ("take", "periods" or "both"; see above), within the caps;
    `periods` are the numbers of basic periods of the neutral and the emotional take."""
    take = take_ratio(neutral, emotional)
    if source == "take":
        return take
    per = float(np.clip(take * max(periods[0], 1) / max(periods[1], 1), 1 / TEMPO_CAP,
                        TEMPO_CAP))
    return per if source == "periods" else float(np.sqrt(take * per))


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
