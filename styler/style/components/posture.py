"""Posture: the shift of the mean pose an emotion brings (a sad slump, a proud upright chest).

The amplitude transform keeps every period's endpoints, so it never moves the overall posture.
Learned as the difference of the two takes' time-averaged poses, per joint (grouped by category
where it is gated); applied as an offset faded in over the motion's first basic period and out
over its last with a minimum-jerk ramp (over at most `RAMP` of the duration when the motion has
fewer than three periods), so the motion still starts and ends where it did, and in the periods
between, where the offset is constant, every swing keeps its shape and amplitude exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from styler.robot.arm import JOINTS
from styler.style.components.base import (
    Component,
    Pair,
    Stage,
    Styling,
    Term,
    numbers,
    rounded,
    weighted_sum,
)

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


def ramp(times: np.ndarray, bounds: np.ndarray | None = None) -> np.ndarray:
    """0 at both ends, 1 in the middle: minimum-jerk fades over the first and last basic
    period (frame indices `bounds`, first and last frame included), or over RAMP of the
    duration when there are fewer than three periods."""
    span = times[-1] - times[0]
    if bounds is not None and len(bounds) >= 4:
        rise, fall = times[bounds[1]] - times[0], times[-1] - times[bounds[-2]]
    else:
        rise = fall = RAMP * span
    edge = np.clip(np.minimum((times - times[0]) / rise, (times[-1] - times) / fall), 0.0, 1.0)
    return edge**3 * (10 - 15 * edge + 6 * edge**2)


def ramped(times: np.ndarray, positions: np.ndarray, shift: np.ndarray,
           bounds: np.ndarray | None = None) -> np.ndarray:
    """Positions with `shift` (9,) added, ramped in and out (see `ramp`)."""
    return positions + ramp(times, bounds)[:, None] * shift[None, :]


@dataclass(frozen=True, eq=False)
class PostureParams:
    """The mean-pose offset E − N per joint (9,), rad."""

    offset: np.ndarray


class Posture(Component[PostureParams]):
    """Adds the blended offset, ramped in and out; after reach, before phase."""

    name = "posture"
    stage = Stage.SPATIAL
    rank = 1

    def learn(self, pair: Pair) -> PostureParams:
        """The offset of the takes' mean poses."""
        n, e = pair.neutral, pair.emotional
        return PostureParams(offset((n.times, n.positions), (e.times, e.positions)))

    def apply(self, value: np.ndarray, terms: Sequence[Term[PostureParams]],
              at: Styling) -> np.ndarray:
        """Σ w·offset (w gated per joint), ramped over the first and last basic period."""
        shift = weighted_sum((t.params.offset for t in terms), (t.joints for t in terms))
        return ramped(at.times, value, shift, at.bounds)

    def to_json(self, params: PostureParams) -> dict[str, Any]:
        """A number per joint."""
        return rounded(params.offset)

    def from_json(self, doc: Any, source: str) -> PostureParams:
        """A number per joint."""
        return PostureParams(numbers(doc, JOINTS, source, self.field))
