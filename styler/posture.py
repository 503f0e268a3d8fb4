"""Posture: the shift of the mean pose an emotion brings (a sad slump, a proud upright chest).

The amplitude transform keeps every period's endpoints, so it never moves the overall posture.
Learned as the difference of the two takes' time-averaged poses, per joint (grouped by category
where it is gated); applied as an offset faded in and out with a minimum-jerk ramp over
`RAMP` of the motion's duration at each end, so the motion still starts and ends where it did.
"""

from __future__ import annotations

import numpy as np

RAMP = 0.2
"""Share of the duration over which the offset fades in (and, at the end, out)."""


def mean_pose(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """Time-averaged pose (9,), trapezoidal: independent of the frame rate."""
    dt = np.diff(times)
    mid = 0.5 * (positions[1:] + positions[:-1])
    return (mid * dt[:, None]).sum(axis=0) / dt.sum()


def offset(neutral: tuple[np.ndarray, np.ndarray],
           emotional: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    """Mean pose of the emotional take minus that of the neutral one, per joint (rad)."""
    return mean_pose(*emotional) - mean_pose(*neutral)


def ramp(times: np.ndarray) -> np.ndarray:
    """0 at both ends, 1 in the middle; minimum-jerk fades over RAMP of the duration."""
    u = (times - times[0]) / (times[-1] - times[0])
    edge = np.clip(np.minimum(u, 1.0 - u) / RAMP, 0.0, 1.0)
    return edge**3 * (10 - 15 * edge + 6 * edge**2)


def apply(times: np.ndarray, positions: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """Positions with `shift` (9,) added, ramped in and out."""
    return positions + ramp(times)[:, None] * shift[None, :]
