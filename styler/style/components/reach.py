"""Reach: how far each joint group strays from the line between the motion's first and last pose.

The per-period amplitude transform keeps every period's endpoints, and periods end at the
extreme poses, so the extremes never change. Reach measures a category's excursion from the
chord of the *whole take* (its rest-to-rest line) as an RMS over time and frames, and scales it:
θ' = chord + k·(θ − chord). The first and last pose stay; every pose in between moves.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from styler.robot.arm import CATEGORIES, CATEGORY_INDEX, per_joint
from styler.style.components.base import (
    Component,
    Pair,
    Stage,
    Styling,
    Term,
    by_category,
    product,
    rounded,
)
from styler.style.pooling import Shrinkage, log_pool

MIN_SPREAD = 1e-3
"""RMS excursion (rad) below which a category counts as still: its ratio is 1."""

RATIO_CAP = 3.0
"""Largest reach ratio (and inverse) learned."""


def chord(times: np.ndarray, positions: np.ndarray) -> np.ndarray:
    """The straight line from the first to the last pose, per frame."""
    u = ((times - times[0]) / (times[-1] - times[0]))[:, None]
    return positions[0] * (1 - u) + positions[-1] * u


def spreads(times: np.ndarray, positions: np.ndarray) -> dict[str, float]:
    """RMS over time of each category's distance from the whole-take chord (rad)."""
    off = positions - chord(times, positions)
    dt = np.gradient(times)
    return {c: float(np.sqrt(np.sum(np.sum(off[:, idx] ** 2, axis=1) * dt) / np.sum(dt)))
            for c, idx in CATEGORY_INDEX.items()}


def ratios(neutral: Mapping[str, float], emotional: Mapping[str, float]) -> dict[str, float]:
    """Spread ratio E/N per category, within [1/RATIO_CAP, RATIO_CAP]; 1 where N is still."""
    return {c: (float(np.clip(emotional[c] / neutral[c], 1 / RATIO_CAP, RATIO_CAP))
                if neutral[c] > MIN_SPREAD else 1.0) for c in CATEGORIES}


def scale(times: np.ndarray, positions: np.ndarray, gain: np.ndarray) -> np.ndarray:
    """Positions with their excursion from the whole-take chord scaled per joint by `gain`."""
    line = chord(times, positions)
    return line + (positions - line) * gain[None, :]


@dataclass(frozen=True)
class ReachParams:
    """The whole-take spread ratio E/N per category."""

    ratio: dict[str, float]


class Reach(Component[ReachParams]):
    """Scales each joint's excursion from the whole-take chord; the first spatial component."""

    name = "reach"
    stage = Stage.SPATIAL

    def learn(self, pair: Pair) -> ReachParams:
        """The ratio of the takes' spreads."""
        n, e = pair.neutral, pair.emotional
        return ReachParams(ratios(spreads(n.times, n.positions), spreads(e.times, e.positions)))

    def apply(self, value: np.ndarray, terms: Sequence[Term[ReachParams]],
              at: Styling) -> np.ndarray:
        """Excursions scaled by Π ratio^w per joint (w gated per joint)."""
        gain = product((per_joint(t.params.ratio) for t in terms), (t.joints for t in terms))
        return scale(at.times, value, gain)

    def pool(self, params: Sequence[ReachParams], shrinkage: Shrinkage) -> ReachParams:
        """Each category's ratio pooled in log space (family "amplitude")."""
        r = log_pool([[p.ratio[c] for c in CATEGORIES] for p in params],
                     shrinkage.rho("amplitude"), shrinkage.agreement)
        return ReachParams({c: float(v) for c, v in zip(CATEGORIES, r, strict=True)})

    def to_json(self, params: ReachParams) -> dict[str, Any]:
        """A ratio per category."""
        return rounded(params.ratio)

    def from_json(self, doc: Any, source: str) -> ReachParams:
        """A positive ratio per category."""
        return ReachParams(by_category(doc, source, self.field, positive=True))
