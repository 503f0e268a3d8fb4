"""Basic periods: the units of motion that both transforms work on.

A basic period ends where the wrist changes direction, in practice at a local minimum of the
wrist's speed (mode "speed"), or at an extremum of one joint's angle, which separates flexion
from extension (mode "extremum"). User-given boundary times override both.

Robustness: the wrist path (or the angle) is low-passed with a Gaussian of `smoothing` seconds
(the paper's kernel is 5 frames at 120 Hz, about 0.04 s); a speed minimum counts only if it dips
by `depth` of the lower of its two flanking peaks (a slow wave between fast reaches still
segments) and by more than the noise floor `floor` (m/s); a joint extremum counts if the angle
turns back by `depth` of its range (and `floor` rad). Periods shorter than
`min_period` characteristic times are merged into a neighbour. The characteristic time is the
motion's own time scale, τc = rms(wrist speed)/rms(wrist acceleration) (1/(2πf) for a sinusoid
of frequency f): it grows by k when the motion is played k times slower. So nothing is counted in
frames, the same motion sampled at another rate segments the same way, and a slowed copy does too
(up to detail finer than the absolute noise filter). A motion with no interior boundary is one
period.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.signal import find_peaks

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS, Arm, load_arm

Mode = Literal["speed", "extremum"]


@dataclass(frozen=True)
class Segmentation:
    """How basic periods are found (all sizes in seconds or fractions, never frames)."""

    mode: Mode = "speed"
    smoothing: float = 0.04  # s, Gaussian sigma of the low-pass
    min_period: float = 0.5  # shortest basic period kept, in characteristic times τc
    depth: float = 0.3  # how deep a speed minimum dips below its lower flanking peak (fraction)
    floor: float = 0.02  # m/s (speed) or rad (extremum): smaller dips are noise
    joint: str = "elbow_flex"  # the joint whose extrema bound periods in "extremum" mode

    def __post_init__(self) -> None:
        if self.mode not in ("speed", "extremum"):
            raise InputError(f"unknown mode {self.mode!r}; use speed or extremum", field="mode")
        if self.joint not in JOINTS:
            raise InputError(f"unknown joint {self.joint!r}", field="joint")
        if not (self.smoothing >= 0 and self.min_period >= 0 and 0 <= self.depth < 1
                and self.floor >= 0):
            raise InputError("smoothing, min_period and floor must be >= 0, depth in [0, 1)",
                             field="segmentation")


def smooth(signal: np.ndarray, times: np.ndarray, sigma: float) -> np.ndarray:
    """Gaussian low-pass along axis 0 with a width of `sigma` seconds."""
    step = float(np.median(np.diff(times)))
    if sigma <= 0 or len(signal) < 3:
        return np.asarray(signal, dtype=float)
    return gaussian_filter1d(np.asarray(signal, dtype=float), sigma / step, axis=0, mode="nearest")


def wrist_path(traj: Trajectory, arm: Arm | None = None, smoothing: float = 0.04) -> np.ndarray:
    """The wrist's path (frames, 3) by the model's forward kinematics, low-passed."""
    arm = arm or load_arm()
    return smooth(arm.site_path(traj.positions, "wrist"), traj.times, smoothing)


def wrist_speed(traj: Trajectory, arm: Arm | None = None, smoothing: float = 0.04,
                path: np.ndarray | None = None) -> np.ndarray:
    """Speed of the wrist (m/s) per frame, from `wrist_path` (computed unless given)."""
    path = wrist_path(traj, arm, smoothing) if path is None else path
    velocity = np.gradient(path, traj.times, axis=0)
    return np.linalg.norm(velocity, axis=1)


def segment(
    traj: Trajectory,
    arm: Arm | None = None,
    settings: Segmentation = Segmentation(),
    boundaries: tuple[float, ...] | None = None,
    path: np.ndarray | None = None,
) -> np.ndarray:
    """Frame indices bounding the basic periods: [0, b1, ..., n-1], strictly increasing.

    Boundaries given here, or stored in the trajectory, override automatic segmentation.
    `path` is the low-passed wrist path if the caller already has it.
    """
    n = len(traj)
    given = boundaries if boundaries is not None else traj.boundaries
    if given is not None:
        inner = np.searchsorted(traj.times, np.asarray(given, dtype=float))
        inner = inner[(inner > 0) & (inner < n - 1)]
        return np.unique(np.concatenate(([0], inner, [n - 1])))
    speed = wrist_speed(traj, arm, settings.smoothing, path)
    if settings.mode == "speed":
        minima = _dips(speed, settings.depth, settings.floor)
    else:
        angle = smooth(traj.positions[:, JOINTS.index(settings.joint)], traj.times,
                       settings.smoothing)
        turn = max(settings.depth * float(np.ptp(angle)), settings.floor)
        minima = np.union1d(_turns(angle, turn), _turns(-angle, turn))
    min_period = settings.min_period * characteristic_time(speed, traj.times)
    return _merge_short(np.concatenate(([0], minima, [n - 1])).astype(int), traj.times,
                        min_period)


def characteristic_time(speed: np.ndarray, times: np.ndarray) -> float:
    """τc = rms(speed)/rms(d speed/dt): the motion's own time scale in seconds (∞ if still)."""
    accel = np.gradient(speed, times)
    rms_a = float(np.sqrt(np.mean(accel**2)))
    rms_v = float(np.sqrt(np.mean(speed**2)))
    return rms_v / rms_a if rms_a > 0 else float(times[-1] - times[0])


def _dips(speed: np.ndarray, depth: float, floor: float) -> np.ndarray:
    """Interior speed minima that dip by `depth` of the lower flanking peak and by `floor`."""
    idx, props = find_peaks(-speed, prominence=floor)
    p = props["prominences"]
    flank = speed[idx] + p  # the lower of the two flanking peaks
    keep = (p >= depth * flank) & (idx > 0) & (idx < len(speed) - 1)
    return idx[keep]


def _turns(angle: np.ndarray, turn: float) -> np.ndarray:
    """Interior minima of an angle it climbs back out of by at least `turn` on both sides."""
    if turn <= 0 or float(np.ptp(angle)) < turn:
        return np.empty(0, dtype=int)
    idx, _ = find_peaks(-angle, prominence=turn)
    return idx[(idx > 0) & (idx < len(angle) - 1)]


def _merge_short(bounds: np.ndarray, times: np.ndarray, min_period: float) -> np.ndarray:
    """Drop interior boundaries until every period lasts at least `min_period` seconds.

    The shortest period goes first; it merges with the shorter of its neighbours.
    """
    bounds = list(np.unique(bounds))
    while len(bounds) > 2:
        lengths = np.diff(times[bounds])
        k = int(np.argmin(lengths))
        if lengths[k] >= min_period:
            break
        if k == 0:
            drop = 1
        elif k == len(lengths) - 1:
            drop = k
        else:
            drop = k if lengths[k - 1] <= lengths[k + 1] else k + 1
        del bounds[drop]
    return np.asarray(bounds, dtype=int)


def period_pairs(bounds: np.ndarray) -> list[tuple[int, int]]:
    """The (first frame, last frame) of each period; neighbours share their boundary frame."""
    return list(zip(bounds[:-1].tolist(), bounds[1:].tolist(), strict=True))


def longest(bounds: np.ndarray, times: np.ndarray) -> tuple[int, int]:
    """The longest basic period (the paper's choice for the speed template)."""
    k = int(np.argmax(np.diff(times[bounds])))
    return int(bounds[k]), int(bounds[k + 1])
