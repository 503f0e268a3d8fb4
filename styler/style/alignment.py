"""Dynamic time warping: which instant of one take corresponds to which instant of another.

Used to find the emotional take's counterpart of a neutral basic period (the two takes need not
have the same number of periods), and by the evaluation as a pose distance.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from styler.motion.trajectory import Trajectory

RATE = 15.0
"""Hz at which takes are compared (DTW costs grow with the square of the rate)."""


@dataclass(frozen=True, eq=False)
class Alignment:
    """An optimal monotone correspondence between two sequences of poses."""

    distance: float  # accumulated step cost / (n + m), rad per step
    path_a: np.ndarray  # indices into a, non-decreasing
    path_b: np.ndarray  # indices into b, non-decreasing


def dtw(a: np.ndarray, b: np.ndarray) -> Alignment:
    """DTW of two (frames, joints) sequences with Euclidean step cost and symmetric steps."""
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
    n, m = cost.shape
    acc = np.full((n + 1, m + 1), np.inf)
    acc[0, 0] = 0.0
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            acc[i, j] = cost[i - 1, j - 1] + min(acc[i - 1, j], acc[i, j - 1], acc[i - 1, j - 1])
    i, j, path = n, m, [(n - 1, m - 1)]
    while (i, j) != (1, 1):
        moves = ((i - 1, j - 1), (i - 1, j), (i, j - 1))
        i, j = min(moves, key=lambda ij: acc[ij])
        path.append((i - 1, j - 1))
    pa, pb = np.array(path[::-1]).T
    return Alignment(float(acc[n, m] / (n + m)), pa, pb)


def align(a: Trajectory, b: Trajectory, rate: float = RATE) -> tuple[Alignment, np.ndarray,
                                                                     np.ndarray]:
    """DTW of two trajectories resampled at `rate`; returns the alignment and both time grids."""
    ra, rb = a.resample(rate), b.resample(rate)
    return dtw(ra.positions, rb.positions), ra.times, rb.times


def map_time(alignment: Alignment, times_a: np.ndarray, times_b: np.ndarray,
             t: float) -> float:
    """The instant of b that corresponds to instant `t` of a (mean over the matched frames)."""
    k = int(np.argmin(np.abs(times_a - t)))
    return float(np.mean(times_b[alignment.path_b[alignment.path_a == k]]))
