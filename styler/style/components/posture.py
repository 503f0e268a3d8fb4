"""Posture: the shift of the mean pose an emotion brings (a sad slump, a proud upright chest).

The amplitude transform keeps every period's endpoints, so it never moves the overall posture.
Learned as the difference of the two takes' time-averaged poses, per joint (grouped by category
where it is gated); applied as an offset that rides on the period chords (styler.style.amplitude):
0 at the motion's first and last frame, the full offset at every interior period boundary, and
between boundaries the difference of the chords with and without it (the chord is
monotone-cubic, not linear, so it is not simply the offset times a fade). So the motion still
starts and ends where it did, the offset is constant in the periods between, and in *every*
period each swing keeps its chord deviation exactly (the shifted motion's chord is the chord
plus the offset curve, its deviation the same). On the
leave-one-content-out experiment this took the pooled amplitude error from 0.85 to 0.81 against
a minimum-jerk fade over the first and last period (docs/validation.md). A motion of a single
period fades in and out with a minimum-jerk ramp over `RAMP` of its duration instead.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from scipy import sparse

from styler.robot.arm import JOINTS
from styler.style.amplitude import hermite, hermite_basis, pchip_slopes
from styler.style.components.base import (
    Component,
    Pair,
    Stage,
    Styling,
    Term,
    angles,
    rounded,
    weighted_sum,
)
from styler.style.pooling import Shrinkage, shrink

STERNUM = np.array([j.startswith("sternum") for j in JOINTS])
"""The joints whose offset pools by family "posture" (the others: "posture_arm")."""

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
    """0 at both ends, 1 in the middle: a minimum-jerk fade over RAMP of the duration at each
    end (for a motion of a single period)."""
    span = times[-1] - times[0]
    edge = np.clip(np.minimum((times - times[0]) / (RAMP * span),
                              (times[-1] - times) / (RAMP * span)), 0.0, 1.0)
    return edge**3 * (10 - 15 * edge + 6 * edge**2)


def ramped(times: np.ndarray, positions: np.ndarray, shift: np.ndarray,
           bounds: np.ndarray | None = None, basis: sparse.csr_matrix | None = None) -> np.ndarray:
    """Positions with `shift` (9,) added on the period chords (see the module): the chord
    through the positions with 0 added at the first and last boundary and `shift` at every
    interior one, minus the positions' own chord. Every period keeps its chord deviation
    exactly; a single period (or no `bounds`) gets the minimum-jerk `ramp` instead. `basis`,
    if given, is `hermite_basis(times[bounds], times)`."""
    if bounds is None or len(bounds) < 3:
        return positions + ramp(times)[:, None] * shift[None, :]
    knots, values = times[bounds], positions[bounds]
    added = np.zeros_like(values)
    added[1:-1] = shift
    # the chord is a Hermite curve, linear in its knot values and slopes: one curve for the
    # difference of the two chords (both chords' slopes in one pass, column by column)
    shifted, own = np.hsplit(pchip_slopes(knots, np.hstack([values + added, values])), 2)
    slopes = shifted - own
    return positions + hermite(knots, added, slopes, times, basis)


@dataclass(frozen=True, eq=False)
class PostureParams:
    """The mean-pose offset E − N per joint (9,), rad, and an offset set by hand (9,) (at the
    blend weight, not gated; `styler tune --lean`)."""

    offset: np.ndarray
    tuned: np.ndarray | None = None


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
        shift = shift + sum(t.weight * t.params.tuned for t in terms if t.params.tuned is not None)
        basis = None
        if len(at.bounds) >= 3 and at.times is at.motion.times:  # the input's chord weights
            basis = at.input_fact("chord_basis",
                                  lambda: hermite_basis(at.times[at.bounds], at.times))
        return ramped(at.times, value, shift, at.bounds, basis)

    def pool(self, params: Sequence[PostureParams], shrinkage: Shrinkage) -> PostureParams:
        """Each joint's offset pooled: the sternum's by family "posture", the other joints' by
        "posture_arm" (default: the same prior); across actions the sternum's offset carries
        over (r ≈ 0.7 in the research notes), the shoulder's does not (r ≈ 0)."""
        rho = np.where(STERNUM, shrinkage.rho("posture"),
                       shrinkage.prior.get("posture_arm", shrinkage.rho("posture")))
        values = np.array([p.offset for p in params])
        tuned = [p.tuned for p in params if p.tuned is not None]
        return PostureParams(np.array([shrink(values[:, j], float(rho[j]), shrinkage.agreement)
                                       for j in range(len(JOINTS))]),
                             np.sum(tuned, axis=0) if tuned else None)

    def to_json(self, params: PostureParams) -> dict[str, Any]:
        """A number per joint, and "tuned" (a number per joint) when tuned."""
        tuned = {"tuned": rounded(params.tuned)} if params.tuned is not None else {}
        return {**rounded(params.offset), **tuned}

    def from_json(self, doc: Any, source: str) -> PostureParams:
        """A number per joint (and optionally "tuned", a number per joint)."""
        tuned = (angles(doc["tuned"], source, f"{self.field}.tuned")
                 if isinstance(doc, dict) and "tuned" in doc else None)
        return PostureParams(angles(doc, source, self.field, others=("tuned",)), tuned)
