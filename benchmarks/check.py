"""Physics check and simulation speed on a 10 s, 100 Hz wave (prints figures only)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))  # this checkout's styler
from styler.motion.trajectory import Trajectory
from styler.physics.check import (
    CheckLimits,
    _contacts_and_hand,
    _motion,
    _profile,
    _tracking,
    check,
)
from styler.physics.sim import simulate
from styler.robot.arm import JOINTS, load_arm

REPEATS = 5


def wave(duration: float = 10.0, rate: float = 100.0) -> Trajectory:
    """Arm up to the side, waving by shoulder rotation and wrist deviation, arm down: min-jerk
    moves between key poses, as many wave cycles as fit in `duration`."""
    arm = load_arm()
    j = {name: i for i, name in enumerate(JOINTS)}

    def pose(**angles: float) -> np.ndarray:
        q = arm.rest_pose()
        for name, value in angles.items():
            q[j[name]] = value
        return q

    up = dict(shoulder_flex=0.3, shoulder_abd=1.2, elbow_flex=1.7)
    side, high = pose(shoulder_abd=0.8), pose(**up)
    left = pose(**up, shoulder_rot=-0.35, wrist_dev=0.25)
    right = pose(**up, shoulder_rot=0.35, wrist_dev=-0.4)
    cycles = int((duration - 3.4) / 0.9)
    keys = [arm.rest_pose(), side, high] + [left, right] * cycles + [high, side, arm.rest_pose()]
    steps = [0.7, 0.8, 0.35] + [0.45] * (2 * cycles - 1) + [0.35, 0.8]
    steps.append(duration - sum(steps))
    edges = np.concatenate([[0.0], np.cumsum(steps)])
    t = np.linspace(0.0, duration, round(duration * rate) + 1)
    k = np.clip(np.searchsorted(edges, t, side="right") - 1, 0, len(steps) - 1)
    u = np.clip((t - edges[k]) / np.asarray(steps)[k], 0.0, 1.0)
    h = u**3 * (10 - 15 * u + 6 * u**2)
    a, b = np.asarray(keys)[k], np.asarray(keys)[k + 1]
    return Trajectory(t, a + (b - a) * h[:, None])


def best(fn, *args, **kwargs) -> float:
    """Median wall time of REPEATS calls, in ms."""
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        fn(*args, **kwargs)
        times.append(time.perf_counter() - start)
    return 1e3 * float(np.median(times))


def main() -> None:
    arm = load_arm()
    traj = wave()
    limits = CheckLimits()
    check(traj, arm)  # warm up
    report = check(traj, arm)
    times, q, qd, qdd = _motion(traj, limits)
    print(f"trajectory: {traj.duration:.1f} s at {traj.rate:.0f} Hz, checked at "
          f"{limits.check_rate:.0f} Hz ({len(times)} samples), feasible={report.feasible}")
    full = best(check, traj, arm)
    nosim = best(check, traj, arm, limits=CheckLimits(simulate=False))
    print(f"check, full:           {full:7.1f} ms")
    print(f"check, simulate=False: {nosim:7.1f} ms")
    print(f"  spline + samples:    {best(_motion, traj, limits):7.1f} ms")
    print(f"  mj_inverse torques:  {best(_profile, arm, times, q, qd, qdd, 0.8):7.1f} ms "
          f"({len(times)} calls)")
    print(f"  collisions + hand:   {best(_contacts_and_hand, arm, q, 0.002):7.1f} ms")
    sim_ms = best(simulate, traj, arm)
    print(f"  simulation:          {sim_ms:7.1f} ms "
          f"({traj.duration / sim_ms * 1e3:.0f}x real time, contacts on)")
    nocontact = best(simulate, traj, arm, contacts=False)
    print(f"  simulation, no contacts: {nocontact:5.1f} ms "
          f"({traj.duration / nocontact * 1e3:.0f}x real time, as the check runs it)")
    print(f"  tracking (sim + lag fit + sim-path collisions): "
          f"{best(_tracking, traj, arm, limits):5.1f} ms")


if __name__ == "__main__":
    main()
