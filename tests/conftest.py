"""Shared test helpers: synthetic motions whose structure is known exactly."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS, load_arm


def minjerk(u: np.ndarray) -> np.ndarray:
    """Minimum-jerk blend 0→1 on u ∈ [0, 1]: zero velocity and acceleration at both ends."""
    u = np.clip(u, 0.0, 1.0)
    return u**3 * (10 - 15 * u + 6 * u**2)


def keyed_motion(keys: list[dict[str, float]], times: list[float], rate: float = 100.0,
                 base: np.ndarray | None = None) -> Trajectory:
    """Rest-to-rest min-jerk moves through joint poses at the given key times.

    The wrist stops at every key, so the keys are the motion's basic-period boundaries.
    """
    base = load_arm().rest_pose() if base is None else base
    poses = []
    for k in keys:
        q = base.copy()
        for name, value in k.items():
            q[JOINTS.index(name)] = value
        poses.append(q)
    t = np.linspace(times[0], times[-1], round((times[-1] - times[0]) * rate) + 1)
    q = np.empty((len(t), len(JOINTS)))
    for i in range(len(times) - 1):
        sel = (t >= times[i]) & (t <= times[i + 1])
        u = minjerk((t[sel] - times[i]) / (times[i + 1] - times[i]))
        q[sel] = poses[i] + (poses[i + 1] - poses[i]) * u[:, None]
    return Trajectory(t, q)


def swing(times: list[float] | None = None, rate: float = 100.0) -> Trajectory:
    """A wave-like test motion: arm up, three elbow swings, arm down (5 basic periods)."""
    times = times or [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]
    up = {"shoulder_flex": 0.9, "shoulder_abd": 0.5, "elbow_flex": 1.2}
    out = {**up, "elbow_flex": 0.6, "wrist_flex": 0.3}
    keys = [{}, up, out, up, out, {}]
    return keyed_motion(keys, times, rate)


@pytest.fixture(scope="session")
def arm():
    return load_arm()


def mocap_dir() -> Path:
    """The capture folder named by STYLER_MOCAP, or skip the test with the reason."""
    value = os.environ.get("STYLER_MOCAP")
    if not value:
        pytest.skip("STYLER_MOCAP is not set: real-capture tests need the Bandai Namco folder "
                    "(e.g. STYLER_MOCAP=../shared/data/bandai)")
    path = Path(value)
    if not path.is_dir():
        pytest.skip(f"STYLER_MOCAP={value} is not a folder")
    return path


def run_cli(argv, capsys):
    """The `styler` command in-process: (exit status, stdout, stderr)."""
    from styler.cli import main

    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:  # argparse usage errors
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err
