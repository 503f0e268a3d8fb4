"""Anchors: poses where the hand meets the world (the cup on the table, the door), which styling
must pass through exactly.

An emotion moves poses (posture, reach, exaggerated swings); where the gesture touches
something, that would miss the cup or push the hand into the table. A gesture marks such keys
(`"anchor": true`, styler.motion.keyframes) and the styled motion is pulled back onto the neutral
one there: fully inside each anchored span [t, t + hold], fading out with a minimum-jerk weight
over `WIDTH` seconds (of the neutral's time) on either side, so timing still changes everywhere.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

WIDTH = 0.8
"""Seconds (neutral time) over which an anchor's pull fades out on each side."""


def spans(metadata: dict) -> list[tuple[float, float]]:
    """The anchored spans (start, end), seconds, of a motion's metadata (none if absent)."""
    return [(float(a), float(b)) for a, b in metadata.get("anchors", ())]


def weights(times: np.ndarray, anchored: Sequence[tuple[float, float]],
            width: float = WIDTH) -> np.ndarray:
    """Per time, how strongly the neutral pose is restored: 1 inside a span, 0 beyond width."""
    w = np.zeros(len(times))
    for a, b in anchored:
        gap = np.maximum(np.maximum(a - times, times - b), 0.0) / width
        u = np.clip(1.0 - gap, 0.0, 1.0)
        w = np.maximum(w, u**3 * (10 - 15 * u + 6 * u**2))
    return w


def pin(styled: np.ndarray, neutral: np.ndarray, source: np.ndarray,
        anchored: Sequence[tuple[float, float]]) -> np.ndarray:
    """Styled positions (frames, 9) pulled onto `neutral` (the neutral pose each frame reads
    from, same shape) at the anchors; `source` is each frame's time in the neutral motion."""
    if not anchored:
        return styled
    w = weights(source, anchored)[:, None]
    return styled + w * (neutral - styled)
