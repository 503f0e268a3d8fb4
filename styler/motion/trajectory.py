"""Trajectory: an immutable joint trajectory of the arm, validated on construction."""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from scipy.interpolate import CubicSpline

from styler.errors import InputError
from styler.motion.numbers import finite_number, not_a_number
from styler.robot.arm import JOINTS

MAX_ABS_ANGLE = 2 * np.pi
"""Largest joint angle accepted, rad: larger values are almost surely degrees."""

MAX_RATE = 1000.0
"""Highest frame (or goal) rate accepted anywhere, Hz: ten times the servos' usual goal rate."""

MAX_FRAMES = 1_000_000
"""Most frames a motion may be sampled into (2.8 h at 100 Hz, 72 MB of positions): a gesture
that long means a time or a tempo off by orders of magnitude, and styling it would exhaust
memory."""


def check_rate(rate: float, field: str = "rate") -> float:
    """`rate` (Hz) if in (0, MAX_RATE], else InputError naming `field`."""
    if not (math.isfinite(rate) and 0 < rate <= MAX_RATE):
        raise InputError(f"must be in (0, {MAX_RATE:g}] Hz, got {rate:g}", field=field)
    return rate


def frame_count(duration: float, rate: float, what: str = "the motion",
                field: str = "duration") -> int:
    """Frames of `what`, `duration` s sampled at `rate` Hz, both ends included (at least 2);
    InputError naming `field` beyond MAX_FRAMES."""
    frames = duration * rate + 1
    if not frames <= MAX_FRAMES:  # NaN and infinity too
        raise InputError(f"{what} would last {duration:.4g} s: {frames:.3g} frames at {rate:g} Hz, "
                         f"more than {MAX_FRAMES:,} (a time or tempo off by orders of "
                         "magnitude?)", field=field)
    return max(2, round(duration * rate) + 1)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


def _diagnose(times: np.ndarray, positions: np.ndarray, steps: np.ndarray) -> None:
    """Raise the InputError naming the first bad time stamp or value."""
    if not np.all(np.isfinite(times)):
        raise InputError("non-finite time stamp", field="times")
    bad = ~np.isfinite(positions)
    if bad.any():
        k, j = np.argwhere(bad)[0]
        raise InputError(f"non-finite value at frame {k}", field=JOINTS[j])
    if np.any(steps <= 0):
        k = int(np.argmax(steps <= 0)) + 1
        raise InputError(f"time must strictly increase (frame {k}: {times[k]:g} s)",
                         field="times")
    k, j = np.argwhere(np.abs(positions) > MAX_ABS_ANGLE)[0]
    raise InputError(not_radians(positions[k, j], f" at frame {k}"), field=JOINTS[j])


def not_radians(value: float, where: str = "") -> str:
    """The problem of an angle beyond MAX_ABS_ANGLE, one wording for every file that has some."""
    return f"{value:g}{where} is not a plausible angle in radians (degrees given?)"


def _boundaries(values: Any) -> tuple[float, ...]:
    """Sorted boundary times from a list of numbers, else InputError naming the field."""
    if isinstance(values, str | bytes | Mapping) or not hasattr(values, "__iter__"):
        raise InputError("must be a list of times in seconds", field="boundaries")
    values = list(values)
    if not all(finite_number(b) for b in values):
        raise InputError("must be a list of times in seconds", field="boundaries")
    return tuple(sorted(float(b) for b in values))


def _check_metadata(metadata: Any, start: float, end: float) -> None:
    """Refuse metadata styling would trip on later: not an object, `markers` / `anchors` that
    are not lists of [name, t] / [start, end] (seconds), or a marker outside the motion's time
    span [start, end], naming the bad field."""
    if not isinstance(metadata, Mapping):
        raise InputError("must be an object", field="metadata")
    markers, anchored = metadata.get("markers", ()), metadata.get("anchors", ())
    if not isinstance(markers, list | tuple) or not all(
            isinstance(m, list | tuple) and len(m) == 2 and isinstance(m[0], str)
            and finite_number(m[1]) for m in markers):
        raise InputError("must be a list of [name, time in seconds]", field="metadata.markers")
    if not isinstance(anchored, list | tuple) or not all(
            isinstance(a, list | tuple) and len(a) == 2 and all(map(finite_number, a))
            and a[0] <= a[1] for a in anchored):
        raise InputError("must be a list of [start, end] in seconds, start <= end",
                         field="metadata.anchors")
    for name, t in markers:
        if not start <= t <= end:
            raise InputError(f"{name!r} at {t:g} s is outside the motion ({start:g} to {end:g} s)",
                             field="metadata.markers")


@dataclass(frozen=True, eq=False)
class Trajectory:
    """Joint positions of the 9-DOF arm over time.

    `times` (n,) in seconds, strictly increasing; `positions` (n, 9) in radians, columns in
    `styler.robot.arm.JOINTS` order. `boundaries` are optional user-given basic-period boundary
    times (interior instants, seconds); `metadata` is free-form provenance (name, source file, ...).
    """

    times: np.ndarray
    positions: np.ndarray
    boundaries: tuple[float, ...] | None = None
    metadata: Mapping[str, Any] = field(default_factory=dict)
    joints: tuple[str, ...] = JOINTS

    def __post_init__(self) -> None:
        for name in ("times", "positions"):
            if (bad := not_a_number(getattr(self, name))) is not None:
                raise InputError(f"{bad} is not a number", field=name)
        times = _frozen(self.times)
        positions = _frozen(self.positions)
        if tuple(self.joints) != JOINTS:
            raise InputError(f"joints must be {', '.join(JOINTS)} in this order", field="joints")
        if times.ndim != 1:
            raise InputError(f"must be a list of times (one dimension), got shape "
                             f"{times.shape}", field="times")
        if len(times) < 2:
            raise InputError("need at least 2 time stamps", field="times")
        if positions.shape != (len(times), len(JOINTS)):
            raise InputError(
                f"shape {positions.shape}, expected ({len(times)}, {len(JOINTS)})",
                field="positions",
            )
        steps = np.diff(times)
        # one pass each in the common case (NaN fails every comparison); diagnosed if not
        if not (np.isfinite(times[0]) and np.isfinite(times[-1]) and np.all(steps > 0)
                and np.abs(positions).max() <= MAX_ABS_ANGLE):
            _diagnose(times, positions, steps)
        bounds = None
        if self.boundaries is not None:
            bounds = _boundaries(self.boundaries)
            if any(not (times[0] < b < times[-1]) for b in bounds):
                raise InputError(
                    f"boundaries must lie inside ({times[0]:g}, {times[-1]:g}) s",
                    field="boundaries",
                )
        _check_metadata(self.metadata, times[0], times[-1])
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "positions", positions)
        object.__setattr__(self, "boundaries", bounds)
        object.__setattr__(self, "metadata", dict(self.metadata))
        object.__setattr__(self, "joints", JOINTS)

    @property
    def duration(self) -> float:
        """Length in seconds."""
        return float(self.times[-1] - self.times[0])

    @property
    def rate(self) -> float:
        """Frame rate in Hz (from the median frame step)."""
        return float(1.0 / np.median(np.diff(self.times)))

    def __len__(self) -> int:
        return len(self.times)

    def spline(self) -> CubicSpline:
        """C² cubic spline through the frames (not-a-knot), for values and derivatives."""
        return CubicSpline(self.times, self.positions, axis=0)

    def at(self, times: np.ndarray) -> np.ndarray:
        """Positions (len(times), 9) interpolated smoothly at arbitrary times."""
        t = np.clip(np.asarray(times, dtype=float), self.times[0], self.times[-1])
        return self.spline()(t)

    def resample(self, rate: float) -> Trajectory:
        """The same motion sampled at `rate` Hz, keeping the first and last instant."""
        n = frame_count(self.duration, check_rate(rate))
        times = np.linspace(self.times[0], self.times[-1], n)
        return self.replace(times=times, positions=self.at(times))

    def replace(self, **changes: Any) -> Trajectory:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def shifted_to_zero(self) -> Trajectory:
        """The same motion with time starting at 0 (boundaries, markers and anchors too)."""
        t0 = float(self.times[0])
        bounds = None if self.boundaries is None else tuple(b - t0 for b in self.boundaries)
        meta = dict(self.metadata)
        if "markers" in meta:
            meta["markers"] = [[name, t - t0] for name, t in meta["markers"]]
        if "anchors" in meta:
            meta["anchors"] = [[a - t0, b - t0] for a, b in meta["anchors"]]
        return self.replace(times=self.times - t0, boundaries=bounds, metadata=meta)
