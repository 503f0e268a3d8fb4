"""Range-aware amplitude: a soft saturation near the joint limits instead of leaving the range.

Inside [lower + MARGIN + knee, upper − MARGIN − knee] a joint angle passes unchanged; beyond,
it bends smoothly (C¹, tanh) toward lower + MARGIN or upper − MARGIN, which it never reaches:
an exaggerated swing flattens against the limit instead of crossing it. A joint whose motion
stays inside (lower + MARGIN, upper − MARGIN) is left exactly as it is: saturation only ever
changes a joint that would otherwise come too close to a limit or leave its range.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from styler.style.components.base import Fixed, Stage, Styling, Term

MARGIN = 0.02
"""rad kept clear of each limit (the physics check's default margin)."""

KNEE = 0.2
"""rad over which the saturation bends (at most a quarter of the joint's usable range)."""


def limit(positions: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Positions (frames, 9) softly saturated into (lower + MARGIN, upper − MARGIN), joint by
    joint, only for the joints that leave that interval somewhere."""
    lo, hi = lower + MARGIN, upper - MARGIN
    by_joint = np.ascontiguousarray(positions.T)  # numpy reduces along rows much faster
    outside = np.flatnonzero((by_joint.min(axis=1) < lo) | (by_joint.max(axis=1) > hi))
    if not len(outside):
        return positions
    q = positions[:, outside]
    lo, hi = lo[outside], hi[outside]
    knee = np.minimum(KNEE, 0.25 * (hi - lo))
    a, b = lo + knee, hi - knee
    above = b + knee * np.tanh((q - b) / knee)
    below = a - knee * np.tanh((a - q) / knee)
    out = positions.copy()
    out[:, outside] = np.where(q > b, above, np.where(q < a, below, q))
    return out


class Saturation(Fixed):
    """Keeps the final motion inside the joint ranges; learns nothing, runs after the anchors."""

    name = "saturation"
    stage = Stage.LIMITS

    def apply(self, value: np.ndarray, terms: Sequence[Term[None]], at: Styling) -> np.ndarray:
        """`limit` within the arm's ranges."""
        return limit(value, at.arm.lower, at.arm.upper)
