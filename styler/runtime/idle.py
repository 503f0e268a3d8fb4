"""The idle motion: a slow breath of the chest and shoulder around the rest pose, played when
nothing else is, and styled by the mood like any gesture (slower and lower when sad or tired).

One breath starts and ends at rest, still, so breaths chain smoothly and every gesture can
enter from any instant of one.
"""

from __future__ import annotations

import numpy as np

from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS, Arm

PERIOD = 4.0
"""s per breath (15 breaths a minute, a calm adult's rate)."""

AMPLITUDE = {"sternum_flex": 0.03, "shoulder_flex": 0.025, "shoulder_abd": 0.02,
             "elbow_flex": -0.02}
"""rad of the breath's peak, per joint: subtle, well inside every servo's speed and range."""


def breath(arm: Arm, rate: float = 100.0, period: float = PERIOD) -> Trajectory:
    """One breath from rest to rest: a raised-cosine swell of the chest and shoulder (zero
    velocity at both ends), one basic period."""
    t = np.linspace(0.0, period, round(period * rate) + 1)
    swell = 0.5 * (1.0 - np.cos(2.0 * np.pi * t / period))
    peak = np.array([AMPLITUDE.get(j, 0.0) for j in JOINTS])
    q = arm.rest_pose() + swell[:, None] * peak
    return Trajectory(t, q, metadata={"name": "breath"})
