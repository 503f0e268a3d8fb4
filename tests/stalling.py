"""Backends for the control loop's tests, which live here (the loop imports them in its own
process): one that takes every goal at once, except the first whose first joint reaches
`stall_at` rad: there it stalls (a bus or a machine held the loop up); one whose first safe
stop is held."""

from __future__ import annotations

import os
import time

import numpy as np

from styler.runtime.backends import Feedback, SimBackend


class StallingBackend:
    name = "stalling"
    max_rate = 1000.0

    def __init__(self, joints: int, stall_at: float, seconds: float):
        self.joints, self.stall_at, self.seconds = joints, stall_at, seconds
        self.stalled = False

    def open(self) -> np.ndarray:
        return np.zeros(self.joints)

    def send(self, goal: np.ndarray, tick: int | None = None) -> Feedback:
        if goal[0] >= self.stall_at and not self.stalled:
            self.stalled = True
            time.sleep(self.seconds)
        return Feedback(goal.copy())

    def safe_stop(self) -> str:
        return "holding position"

    def close(self) -> None:
        pass


class HeldStopBackend(SimBackend):
    """The arm in MuJoCo whose first safe stop is held until the file `release` exists (a
    stuck bus, say); each safe stop says which one it was."""

    def __init__(self, release: str):
        super().__init__()
        self.release, self.stops = release, 0

    def safe_stop(self) -> str:
        self.stops += 1
        while self.stops == 1 and not os.path.exists(self.release):
            time.sleep(0.01)
        super().safe_stop()
        return f"safe stop {self.stops}"
