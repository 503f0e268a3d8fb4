"""A backend for the control loop's tests: it takes every goal at once, except the first whose
first joint reaches `stall_at` rad: there it stalls (a bus or a machine held the loop up)."""

from __future__ import annotations

import time

import numpy as np

from styler.runtime.backends import Feedback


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
