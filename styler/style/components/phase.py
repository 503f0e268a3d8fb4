"""Phase: the time shift between joint groups (proximal-to-distal lag).

Each category's lag behind the shoulder is the shift that best correlates the category's
angular speed with the shoulder's (within ±`MAX_LAG` of the take's duration), as a fraction of
the take's duration. A pair gives the change of that lag, emotional minus neutral; applying it
delays each category's joints by that share of the new motion's duration (the shoulder stays).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.robot.arm import CATEGORIES, CATEGORY_INDEX, per_joint
from styler.style.components.base import (
    Component,
    Pair,
    Stage,
    Styling,
    Term,
    by_category,
    rounded,
    weighted_sum,
)
from styler.style.pooling import Shrinkage, shrink

REFERENCE = "shoulder"
"""The category every lag is measured against."""

MAX_LAG = 0.15
"""Largest lag searched, as a fraction of the take's duration."""

RATE = 30.0
"""Hz at which lags are measured."""


def lags(times: np.ndarray, positions: np.ndarray) -> dict[str, float]:
    """Per category, its lag behind the reference as a fraction of the duration (+ = later)."""
    grid = np.arange(times[0], times[-1], 1 / RATE)
    q = np.stack([np.interp(grid, times, positions[:, j]) for j in range(positions.shape[1])],
                 axis=1)
    velocity = np.gradient(q, grid, axis=0)
    speed = {c: np.linalg.norm(velocity[:, idx], axis=1) for c, idx in CATEGORY_INDEX.items()}
    ref = speed[REFERENCE] - speed[REFERENCE].mean()
    n = len(grid)
    k = max(1, int(MAX_LAG * n))
    out = {}
    for c, s in speed.items():
        s = s - s.mean()
        corr = np.correlate(s, ref, mode="full")[n - 1 - k: n + k]  # lags -k..k
        out[c] = 0.0 if c == REFERENCE or not np.any(s) else float((np.argmax(corr) - k) / n)
    return out


def shift(times: np.ndarray, positions: np.ndarray, fraction: np.ndarray,
          spline) -> np.ndarray:
    """Positions with each joint delayed by `fraction` (9,) of the duration, read from `spline`
    (the motion's interpolant); before the start it holds the first pose, after the end the
    last."""
    delay = fraction * (times[-1] - times[0])
    t = np.clip(times[:, None] - delay[None, :], times[0], times[-1])
    out = np.array(positions, dtype=float, copy=True)
    moved = np.flatnonzero(delay != 0)
    for j in moved:
        out[:, j] = spline(t[:, j])[:, j]
    return out


@dataclass(frozen=True)
class PhaseParams:
    """The change of each category's lag behind the shoulder, E − N, share of the duration."""

    lag: dict[str, float]


class Phase(Component[PhaseParams]):
    """Delays each joint group by its blended lag change; the last spatial component."""

    name = "phase"
    stage = Stage.SPATIAL
    rank = 2

    def learn(self, pair: Pair) -> PhaseParams:
        """The difference of the takes' lags."""
        n, e = (lags(t.times, t.positions) for t in (pair.neutral, pair.emotional))
        return PhaseParams({c: e[c] - n[c] for c in CATEGORIES})

    def apply(self, value: np.ndarray, terms: Sequence[Term[PhaseParams]],
              at: Styling) -> np.ndarray:
        """Each joint delayed by Σ w·lag (w gated per joint), read from the motion's spline."""
        lag = weighted_sum((per_joint(t.params.lag) for t in terms), (t.joints for t in terms))
        return shift(at.times, value, lag, Trajectory(at.times, value).spline())

    def pool(self, params: Sequence[PhaseParams], shrinkage: Shrinkage) -> PhaseParams:
        """Each category's lag change pooled (family "other")."""
        lag = shrink([[p.lag[c] for c in CATEGORIES] for p in params], shrinkage.rho("other"),
                     shrinkage.agreement)
        return PhaseParams({c: float(v) for c, v in zip(CATEGORIES, lag, strict=True)})

    def to_json(self, params: PhaseParams) -> dict[str, Any]:
        """A lag change per category."""
        return rounded(params.lag)

    def from_json(self, doc: Any, source: str) -> PhaseParams:
        """A number per category."""
        return PhaseParams(by_category(doc, source, self.field))
