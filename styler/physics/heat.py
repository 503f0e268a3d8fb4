"""Servo heat over a session: a first-order thermal estimate that carries over from one motion to
the next, instead of an RMS limit applied to each motion as if it were a whole duty cycle.

Motor heat follows the square of its current, so of its torque. Per joint, the *heat* h is the
first-order low-pass of (τ/τc)², τc the servo's continuous rating:

    dh/dt = ((τ/τc)² − h) / TIME_CONSTANT,     h ≤ 1 ⇔ within the continuous rating.

Holding a torque τ for long settles at h = (τ/τc)²; a burst above the rating heats by little if
it is short. Constants: ROBOTIS publishes no thermal data for its servos. DC motors of their
size (Maxon RE 30–40 class) have a winding time constant of 30–40 s and a whole-motor one of
15–20 min; a single node at TIME_CONSTANT = 60 s sits between them: it allows a few seconds at
twice the rating (the windings take that), and is conservative for a minute or more, when the
motor's mass would still be warming. Treat h as an estimate, and the servos' own temperature
reading (Present Temperature, shutdown at the Temperature Limit) as the last word.
"""

from __future__ import annotations

import numpy as np
from scipy.signal import lfilter

TIME_CONSTANT = 60.0
"""s, the thermal time constant of the single-node estimate (see the module docstring)."""

COLD = "cold"
HOLD = "hold"
"""What a one-shot check assumes came before a motion: "hold" (the default): the servos held
its first pose long enough to settle (steady state); "cold": the arm rested unpowered (torque
off, on its stops), as before a session's first move."""


def steady(torque: np.ndarray, continuous: np.ndarray) -> np.ndarray:
    """The heat (per joint) that holding `torque` settles at."""
    return (np.asarray(torque, float) / continuous) ** 2


def heat(times: np.ndarray, torque: np.ndarray, continuous: np.ndarray,
         start: np.ndarray | float = 0.0, time_constant: float = TIME_CONSTANT) -> np.ndarray:
    """The heat (len(times), joints) along a motion sampled evenly at `times`, with required
    torques `torque` (same shape), from `start` (per joint) at times[0]: the exact solution for
    each sample's torque held over its step."""
    times = np.asarray(times, float)
    load = steady(torque, continuous)
    h0 = np.broadcast_to(np.asarray(start, float), load.shape[1:]).astype(float)
    if len(times) < 2:
        return h0[None].copy()
    a = float(np.exp(-(times[-1] - times[0]) / (len(times) - 1) / time_constant))
    after, _ = lfilter([1.0 - a], [1.0, -a], load[:-1], axis=0, zi=(a * h0)[None])
    return np.vstack([h0[None], after])


def initial(before: str | np.ndarray, first_torque: np.ndarray,
            continuous: np.ndarray) -> np.ndarray:
    """Heat at a motion's start: "hold" (steady at its first pose), "cold" (0), or given."""
    if isinstance(before, str):
        if before == HOLD:
            return steady(first_torque, continuous)
        if before == COLD:
            return np.zeros_like(np.asarray(first_torque, float))
        raise ValueError(f"unknown assumption {before!r}; use hold, cold or an array")
    return np.asarray(before, float)
