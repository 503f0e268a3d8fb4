"""Transitions: a quintic bridge from wherever the arm is (pose, velocity, acceleration) to where
a motion starts, so that entering, cutting in and stopping never jump in position or speed.

A quintic per joint matches position, velocity and acceleration at both ends (C² joins). Its
duration is the shortest (at least a minimum) for which no joint exceeds its speed limit.

A motion to play must itself start and end at rest, since the servos hold still before and
after it: `eased_to_rest` brings a motion that does not (a styled one whose detail was sharpened,
a file that ends moving) to rest at its ends, over the last EASE s, keeping its endpoints.
"""

from __future__ import annotations

import math

import numpy as np

from styler.motion.trajectory import Trajectory

GROWTH = 1.15
"""Factor by which `bridge_duration` lengthens a bridge until it is slow enough."""

BRAKE_SHORTER = 0.7
"""Factor by which `smooth_stop` shortens a stop that would pass the edge of a range."""

EDGE = 0.01
"""rad from the edge of its range within which `smooth_stop` stops no joint."""

LONGEST = 30.0
"""Longest bridge, s: beyond it a speed limit is not met by waiting."""

EASE_FRAMES = 21
"""Fewest frames `eased_to_rest` works on (a shorter motion is resampled first), and the
narrowest fade, in frames, is a fifth of them (a boundary nearer an end than that is passed)."""

REST_SPEED = 0.02
"""rad/s: a motion whose first (last) step is slower than this on every joint is at rest."""

EASE = 0.25
"""s over which `eased_to_rest` brings a moving end to rest (less in a short motion, and never
past its first or last period boundary)."""


def quintic_coefficients(start: np.ndarray, end: np.ndarray, duration: float) -> np.ndarray:
    """Coefficients c (6, 9) of q(t) = Σ c_i t^i matching `start` and `end`, each (3, 9) =
    (position, velocity, acceleration), at t = 0 and t = duration."""
    q0, v0, a0 = start
    q1, v1, a1 = end
    T = duration
    d = q1 - (q0 + v0 * T + 0.5 * a0 * T**2)
    dv = v1 - (v0 + a0 * T)
    da = a1 - a0
    c3 = (10 * d - 4 * dv * T + 0.5 * da * T**2) / T**3
    c4 = (-15 * d + 7 * dv * T - da * T**2) / T**4
    c5 = (6 * d - 3 * dv * T + 0.5 * da * T**2) / T**5
    return np.stack([q0, v0, 0.5 * a0, c3, c4, c5])


def evaluate(coefficients: np.ndarray, t: np.ndarray, order: int = 0) -> np.ndarray:
    """The quintic's `order`-th derivative at times t: (len(t), 9)."""
    t = np.asarray(t, float)[:, None]
    out = np.zeros((len(t), coefficients.shape[1]))
    for i in range(order, 6):
        factor = math.factorial(i) / math.factorial(i - order)
        out += factor * coefficients[i] * t ** (i - order)
    return out


def bridge_duration(start: np.ndarray, end: np.ndarray, speed_limit: np.ndarray,
                    minimum: float) -> float:
    """The shortest duration ≥ `minimum` (grown by GROWTH) whose bridge keeps every joint within
    `speed_limit` (rad/s, per joint); raises ValueError past LONGEST."""
    duration = max(minimum, 1e-3)
    while duration <= LONGEST:
        c = quintic_coefficients(start, end, duration)
        v = evaluate(c, np.linspace(0.0, duration, 101), order=1)
        if np.all(np.abs(v) <= speed_limit):
            return duration
        duration *= GROWTH
    raise ValueError(f"no bridge within {LONGEST:g} s keeps to the speed limits")


def bridge(start: np.ndarray, end: np.ndarray, duration: float, rate: float,
           name: str = "transition") -> Trajectory:
    """The quintic bridge sampled at `rate` from t = 0 to `duration` (both ends included)."""
    n = max(2, math.ceil(duration * rate - 1e-9) + 1)
    t = np.linspace(0.0, duration, n)
    q = evaluate(quintic_coefficients(start, end, duration), t)
    return Trajectory(t, q, metadata={"name": name})


def stopping_point(state: np.ndarray, duration: float, lower: np.ndarray,
                   upper: np.ndarray) -> np.ndarray:
    """The rest state (3, 9) where a smooth stop over `duration` from `state` ends: half the
    present speed's travel on (a quintic from speed v to rest over T covers v·T/2 with a
    smooth-step deceleration), within the ranges."""
    return at_rest(np.clip(state[0] + 0.5 * duration * state[1], lower, upper))


def smooth_stop(start: np.ndarray, duration: float, lower: np.ndarray, upper: np.ndarray,
                rate: float, name: str = "transition") -> Trajectory:
    """A quintic from `start` to rest, over `duration` s or less (by BRAKE_SHORTER) where a
    joint heading for the edge of its range would come within EDGE of it (a stop clipped at
    the edge would run past it and back); raises ValueError if none is short enough."""
    q = start[0]
    lower, upper = np.minimum(lower + EDGE, q), np.maximum(upper - EDGE, q)
    while duration >= 2.0 / rate:
        stop = bridge(start, stopping_point(start, duration, lower, upper), duration, rate, name)
        if np.all(stop.positions >= lower) and np.all(stop.positions <= upper):
            return stop
        duration *= BRAKE_SHORTER
    raise ValueError("no smooth stop from here stays within the joint ranges")


def braked_bridge(start: np.ndarray, end: np.ndarray, speed_limit: np.ndarray, minimum: float,
                  brake: float, lower: np.ndarray, upper: np.ndarray, rate: float) -> Trajectory:
    """A bridge that first stops smoothly (`smooth_stop` over `brake` s) and then goes from
    rest to `end`, at least `minimum` s long and within `speed_limit`: for a start too fast
    to join `end` by one quintic, which carries the present speed along the whole bridge
    (the longer, the further out of the ranges)."""
    stop = smooth_stop(start, brake, lower, upper, rate)
    rest = at_rest(stop.positions[-1])
    go_time = bridge_duration(rest, end, speed_limit, max(minimum - stop.duration, 2.0 / rate))
    go = bridge(rest, end, go_time, rate)
    times = np.concatenate([stop.times, stop.times[-1] + go.times[1:]])
    return Trajectory(times, np.vstack([stop.positions, go.positions[1:]]),
                      metadata={"name": "transition"})


def at_rest(pose: np.ndarray) -> np.ndarray:
    """The state (3, 9) of a joint pose held still."""
    pose = np.asarray(pose, float)
    return np.stack([pose, np.zeros_like(pose), np.zeros_like(pose)])


def state_at(samples: np.ndarray, k: int, rate: float) -> np.ndarray:
    """(position, velocity, acceleration) (3, 9) at sample k of goals sampled at `rate`, from
    the samples around it (one-sided at the ends; still beyond them)."""
    n = len(samples)
    k = min(max(k, 0), n - 1)
    q = samples[k]
    if n < 3:
        return at_rest(q)
    dt = 1.0 / rate
    i = min(max(k, 1), n - 2)
    v = (samples[i + 1] - samples[i - 1]) / (2 * dt)
    a = (samples[i + 1] - 2 * samples[i] + samples[i - 1]) / dt**2
    if k == 0 or k == n - 1:  # velocity at the very end: backward/forward difference
        j = 1 if k == 0 else n - 1
        v = (samples[j] - samples[j - 1]) / dt
    return np.stack([q, v, a])


def _ease(s: np.ndarray) -> np.ndarray:
    """s(1 − s)³ on [0, 1] and 0 beyond: slope 1 at 0; value, slope and curvature 0 at 1."""
    s = np.clip(s, 0.0, 1.0)
    return s * (1.0 - s) ** 3


def _speed_at_start(t: np.ndarray, q: np.ndarray) -> np.ndarray:
    """The velocity at the first frame, one-sided to second order (the first step alone
    would read a start from rest at acceleration a as a speed of a·dt/2)."""
    return (-3.0 * q[0] + 4.0 * q[1] - q[2]) / (t[2] - t[0])


def _start_eased(t: np.ndarray, q: np.ndarray, width: float) -> np.ndarray:
    """The correction that cancels the velocity at the first frame (as `_speed_at_start`
    reads it) and is 0, flat and straight from `width` s on."""
    shape = width * _ease((t - t[0]) / width)
    return -np.outer(shape, _speed_at_start(t, q) / _speed_at_start(t, shape))


def eased_to_rest(motion: Trajectory, window: float = EASE) -> Trajectory:
    """`motion` starting and ending at rest: an end faster than REST_SPEED on some joint gets
    a correction that cancels its velocity and fades out (value, speed and acceleration)
    within `window` s. The first and last pose, every period boundary (but one within a few
    frames of an end, see EASE_FRAMES) and everything farther than `window` from an end stay
    as they were; a motion at rest at both ends is returned as is, a very short one is
    resampled first."""
    t, q = motion.times, motion.positions
    back = t[-1] - t[::-1]  # the end, read backwards, is a start
    if len(t) < 3:  # two frames: a straight line, moving at both ends unless it stands still
        fast = [bool(np.abs(np.diff(q, axis=0)).max() / motion.duration > REST_SPEED)] * 2
    else:
        fast = [np.abs(_speed_at_start(t, q)).max() > REST_SPEED,
                np.abs(_speed_at_start(back, q[::-1])).max() > REST_SPEED]
    if not any(fast):
        return motion
    if len(t) < EASE_FRAMES:  # too few frames to fade over: resampled (by its spline) first
        times = np.linspace(t[0], t[-1], EASE_FRAMES)
        motion = motion.replace(times=times, positions=motion.at(times))
        t, q = motion.times, motion.positions
        back = t[-1] - t[::-1]
    inner = motion.boundaries or ()
    span = min(window, 0.5 * motion.duration)
    narrowest = (EASE_FRAMES // 5) * float(np.max(np.diff(t[:3])))
    head = min(span, inner[0] - t[0]) if inner else span
    tail = min(span, t[-1] - inner[-1]) if inner else span
    correction = np.zeros_like(q)
    if fast[0]:
        correction += _start_eased(t, q, max(head, min(narrowest, span)))
    if fast[1]:
        correction += _start_eased(back, q[::-1], max(tail, min(narrowest, span)))[::-1]
    # angles stay angles (as styling keeps them); the check refuses what leaves the ranges
    return motion.replace(positions=np.clip(q + correction, -np.pi, np.pi))
