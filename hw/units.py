"""Unit conversions between SI values and X-series register units, in one place.

Position: 4096 ticks per turn, 2048 = zero angle; a joint's `direction` (+1/−1) and `offset`
(ticks) map its angle onto the servo. Velocity: 0.229 rpm per unit. Current: the model's
`current_unit` (A per unit, from the servo registry). Registers are little-endian two's
complement on the wire; `to_signed`/`to_unsigned` convert raw unsigned register values.
All functions accept scalars or numpy arrays.
"""

from __future__ import annotations

import math

import numpy as np

from styler.robot.servos import TICKS_PER_TURN, Servo

CENTRE = TICKS_PER_TURN // 2
"""Tick value of the zero angle in position mode (the horn's centre)."""

TICKS_PER_RAD = TICKS_PER_TURN / (2.0 * math.pi)

VELOCITY_UNIT_RPM = 0.229
"""X-series velocity register unit (Present/Goal Velocity, Velocity Limit), rpm per unit."""

RAD_S_PER_VELOCITY_UNIT = VELOCITY_UNIT_RPM * 2.0 * math.pi / 60.0

LOAD_UNIT = 0.001
"""Present Load unit on models without current sensing (XL430): 0.1 % of stall torque."""


def round_half_away(x):
    """Round to the nearest integer, halves away from zero (symmetric for ±direction)."""
    x = np.asarray(x, dtype=float)
    return (np.sign(x) * np.floor(np.abs(x) + 0.5)).astype(np.int64)


def _out(a):
    """A 0-d array as a Python scalar, otherwise the array."""
    return a.item() if np.ndim(a) == 0 else a


def rad_to_ticks(rad, direction=1, offset=0):
    """Joint angle (rad) to a position register value (ticks).

    ticks = 2048 + offset + direction·round(angle·4096/2π), rounding halves away from zero so
    that a joint mounted with direction −1 mirrors exactly.
    """
    steps = round_half_away(np.asarray(rad, dtype=float) * TICKS_PER_RAD)
    return _out(CENTRE + np.asarray(offset) + np.asarray(direction) * steps)


def ticks_to_rad(ticks, direction=1, offset=0):
    """Position register value (ticks) to joint angle (rad); the inverse of `rad_to_ticks`."""
    steps = np.asarray(ticks, dtype=float) - CENTRE - np.asarray(offset)
    return _out(np.asarray(direction) * steps / TICKS_PER_RAD)


def rad_s_to_velocity_units(rad_s, direction=1):
    """Joint speed (rad/s) to a velocity register value (0.229 rpm units), rounded."""
    steps = round_half_away(np.asarray(rad_s) / RAD_S_PER_VELOCITY_UNIT)
    return _out(np.asarray(direction) * steps)


def velocity_units_to_rad_s(units, direction=1):
    """Velocity register value (0.229 rpm units) to joint speed (rad/s)."""
    return _out(np.asarray(direction) * np.asarray(units, dtype=float) * RAD_S_PER_VELOCITY_UNIT)


def _current_unit(servo: Servo) -> float:
    if servo.current_unit <= 0.0:
        raise ValueError(f"{servo.name} has no current sensing (it reports Present Load)")
    return servo.current_unit


def current_units_to_amps(units, servo: Servo):
    """Present/Goal Current register value to amperes, with the model's current unit."""
    return _out(np.asarray(units, dtype=float) * _current_unit(servo))


def amps_to_current_units(amps, servo: Servo):
    """Amperes to a current register value (rounded), with the model's current unit."""
    return _out(round_half_away(np.asarray(amps, dtype=float) / _current_unit(servo)))


def torque_constant(servo: Servo) -> float:
    """Joint-side torque constant in N·m/A, from the registry: Kt = V/ω0.

    An ideal DC motor's back-EMF constant equals its torque constant (SI), and at no load
    ω0 = V/Ke, so Kt = V/ω0 referred to the output shaft. Gear and winding losses are ignored,
    so currents derived from it run about 1.4-1.8× lower than datasheet stall currents.
    """
    return servo.voltage / servo.no_load_speed


def torque_to_amps(torque, servo: Servo):
    """Motor current (A) that produces a joint torque (N·m), by `torque_constant`."""
    return _out(np.asarray(torque, dtype=float) / torque_constant(servo))


def amps_to_torque(amps, servo: Servo):
    """Joint torque (N·m) produced by a motor current (A), by `torque_constant`."""
    return _out(np.asarray(amps, dtype=float) * torque_constant(servo))


def to_signed(raw, size: int):
    """Raw unsigned register value of `size` bytes to its two's-complement signed value."""
    raw = np.asarray(raw, dtype=np.int64)
    bits = 8 * size
    value = raw & ((1 << bits) - 1)
    return _out(np.where(value >= 1 << (bits - 1), value - (1 << bits), value))


def to_unsigned(value, size: int):
    """Signed value to the raw unsigned register value of `size` bytes (two's complement).

    Raises ValueError when the value does not fit in `size` bytes.
    """
    value = np.asarray(value, dtype=np.int64)
    bits = 8 * size
    if np.any(value < -(1 << (bits - 1))) or np.any(value >= 1 << bits):
        raise ValueError(f"value does not fit in {size} byte(s)")
    return _out(value & ((1 << bits) - 1))
