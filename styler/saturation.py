"""Range-aware amplitude: a soft saturation near the joint limits instead of leaving the range.

Inside [lower + MARGIN + knee, upper − MARGIN − knee] a joint angle passes unchanged; beyond,
it bends smoothly (C¹, tanh) toward lower + MARGIN or upper − MARGIN, which it never reaches:
an exaggerated swing flattens against the limit instead of crossing it.
"""

from __future__ import annotations

import numpy as np

MARGIN = 0.02
"""rad kept clear of each limit (the physics check's default margin)."""

KNEE = 0.2
"""rad over which the saturation bends (at most a quarter of the joint's usable range)."""


def limit(positions: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Positions (frames, 9) softly saturated into (lower + MARGIN, upper − MARGIN)."""
    lo, hi = lower + MARGIN, upper - MARGIN
    knee = np.minimum(KNEE, 0.25 * (hi - lo))
    a, b = lo + knee, hi - knee
    above = b + knee * np.tanh((positions - b) / knee)
    below = a - knee * np.tanh((a - positions) / knee)
    return np.where(positions > b, above, np.where(positions < a, below, positions))
