"""Figures in the style of the paper's figure 11: joint angles over time, basic periods shaded."""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS

DEFAULT_JOINTS = ("shoulder_flex", "elbow_flex")


def plot_angles(
    path: str | Path,
    neutral: Trajectory,
    styled: Trajectory | None = None,
    reference: Trajectory | None = None,
    *,
    joints: Sequence[str] = DEFAULT_JOINTS,
    bounds_times: Sequence[float] | None = None,
    torque: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None,
    title: str = "",
) -> Path:
    """Write a PNG: one panel per joint (degrees over seconds) for the neutral input, the styled
    result and an optional captured reference; the styled motion's basic periods are shaded.

    `torque` = (times, required (n, 9), band low (n, 9), band high (n, 9)) adds a torque panel
    per joint. Written atomically.
    """
    path = Path(path)
    if path.suffix.lower() != ".png":
        raise InputError("plots are written as .png", source=str(path))
    for j in joints:
        if j not in JOINTS:
            raise InputError(f"unknown joint {j!r} (joints: {', '.join(JOINTS)})",
                             field="joints")
    plt = pyplot()
    rows = len(joints) * (2 if torque is not None else 1)
    fig, axes = plt.subplots(rows, 1, figsize=(9, 2.6 * rows), sharex=True, squeeze=False)
    shade = styled if styled is not None else neutral
    edges = [shade.times[0], *(bounds_times or shade.boundaries or ()), shade.times[-1]]
    for r, joint in enumerate(joints):
        ax = axes[r * (2 if torque is not None else 1), 0]
        j = JOINTS.index(joint)
        for k, (a, b) in enumerate(itertools.pairwise(edges)):
            if k % 2 == 0:
                ax.axvspan(a, b, color="0.92", lw=0)
        curves = [(neutral, "neutral input", "0.45", "--"), (styled, "styled", "C3", "-"),
                  (reference, "captured reference", "C0", ":")]
        for traj, label, colour, style in curves:
            if traj is not None:
                t = traj.times - traj.times[0]
                ax.plot(t, np.degrees(traj.positions[:, j]), style, color=colour, label=label)
        ax.set_ylabel(f"{joint} (deg)")
        ax.legend(loc="upper right", fontsize=8)
        if torque is not None:
            tq = axes[r * 2 + 1, 0]
            times, tau, lo, hi = torque
            tq.fill_between(times, lo[:, j], hi[:, j], color="C2", alpha=0.15,
                            label="servo band")
            tq.plot(times, tau[:, j], color="C3", label="required torque")
            tq.set_ylabel(f"{joint} (N·m)")
            tq.legend(loc="upper right", fontsize=8)
    axes[-1, 0].set_xlabel("time (s)")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    return save_figure(fig, path)


def pyplot():
    """matplotlib.pyplot on the headless Agg backend (imported on first use: it is slow)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig, path: str | Path) -> Path:
    """Save a Matplotlib figure as PNG through a temporary file, then rename; closes it."""
    from styler.motion.files import atomic_path

    path = Path(path)
    try:
        with atomic_path(path, suffix=".png") as tmp:
            fig.savefig(tmp, dpi=110)
    finally:
        pyplot().close(fig)
    return path


def ratio_bars(ratios: Mapping[str, Mapping[str, float]], path: str | Path) -> Path:
    """Bar chart of error ratios (below 1: closer to the capture), one group of bars per
    metric and one bar per variant (`ratios[variant][metric]`), as PNG, written atomically."""
    metrics = list(next(iter(ratios.values()), {}))
    fig, ax = pyplot().subplots(figsize=(10, 4))
    width = 0.8 / max(len(ratios), 1)
    x = np.arange(len(metrics))
    for k, (name, r) in enumerate(ratios.items()):
        ax.bar(x + k * width, [r[m] for m in metrics], width, label=name)
    ax.axhline(1.0, color="k", lw=0.8)
    ax.set_xticks(x + 0.4 - width / 2, metrics)
    ax.set_ylabel("error ratio vs unchanged (below 1: closer)")
    ax.legend(fontsize=7, ncol=2)
    fig.tight_layout()
    return save_figure(fig, path)
