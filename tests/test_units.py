"""Unit conversions between SI values and X-series register units (hw.units)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from hw import units
from styler.robot.servos import SERVOS

TICK = 2 * math.pi / 4096  # rad per tick, from the e-manual's 4096 ticks per turn


def test_zero_and_half_turns_hit_centre_and_ends():
    assert units.rad_to_ticks(0.0) == 2048
    assert units.rad_to_ticks(math.pi) == 4096
    assert units.rad_to_ticks(-math.pi) == 0
    assert units.ticks_to_rad(2048) == 0.0
    assert units.ticks_to_rad(0) == pytest.approx(-math.pi)
    assert units.ticks_to_rad(4095) == pytest.approx(math.pi - TICK)


def test_direction_mirrors_and_offset_shifts():
    assert units.rad_to_ticks(10 * TICK, direction=-1) == 2038
    assert units.rad_to_ticks(10 * TICK, direction=1, offset=-100) == 1958
    assert units.rad_to_ticks(10 * TICK, direction=-1, offset=7) == 2045
    assert units.ticks_to_rad(2045, direction=-1, offset=7) == pytest.approx(10 * TICK)


def test_halves_round_away_from_zero():
    np.testing.assert_array_equal(units.round_half_away([0.5, 1.5, 2.5, -0.5, -2.5, 0.49]),
                                  [1, 2, 3, -1, -3, 0])


@given(st.floats(-math.pi, math.pi), st.sampled_from([1, -1]), st.integers(-2048, 2047))
def test_angle_round_trip_within_half_a_tick(rad, direction, offset):
    back = units.ticks_to_rad(units.rad_to_ticks(rad, direction, offset), direction, offset)
    assert abs(back - rad) <= TICK / 2 + 1e-12


@given(st.floats(-math.pi, math.pi))
def test_mirrored_joint_is_exactly_symmetric(rad):
    assert units.rad_to_ticks(-rad) - 2048 == -(units.rad_to_ticks(rad) - 2048)
    assert units.rad_to_ticks(rad, direction=-1) == units.rad_to_ticks(-rad)


@given(st.integers(-1_048_575, 1_048_575), st.sampled_from([1, -1]), st.integers(-2048, 2047))
def test_ticks_round_trip_exactly(ticks, direction, offset):
    assert units.rad_to_ticks(units.ticks_to_rad(ticks, direction, offset), direction,
                              offset) == ticks


def test_arrays_convert_elementwise():
    rad = np.array([[0.0, TICK], [-TICK, 3 * TICK]])
    np.testing.assert_array_equal(units.rad_to_ticks(rad), [[2048, 2049], [2047, 2051]])


def test_velocity_units():
    unit = 0.229 * 2 * math.pi / 60  # rad/s per 0.229 rpm
    assert units.velocity_units_to_rad_s(1) == pytest.approx(unit)
    assert units.rad_s_to_velocity_units(-unit * 200) == -200
    # XM430-W350's no-load speed, 46 rpm = 200.87 units
    assert units.rad_s_to_velocity_units(SERVOS["XM430-W350"].no_load_speed) == 201
    assert units.rad_s_to_velocity_units(unit, direction=-1) == -1
    assert units.rad_s_to_velocity_units(0.5 * unit) == 1
    assert units.rad_s_to_velocity_units(0.0) == 0


@given(st.integers(-32767, 32767))
def test_velocity_round_trip(v):
    assert units.rad_s_to_velocity_units(units.velocity_units_to_rad_s(v)) == v


def test_current_units_per_model():
    xm = SERVOS["XM430-W350"]
    assert units.current_units_to_amps(1000, xm) == pytest.approx(2.69)
    assert units.amps_to_current_units(-2.69, xm) == -1000
    assert units.current_units_to_amps(910, SERVOS["XC330-T288"]) == pytest.approx(0.910)
    with pytest.raises(ValueError, match="XL430-W250"):
        units.current_units_to_amps(1, SERVOS["XL430-W250"])


@given(st.integers(-32768, 32767))
def test_current_round_trip(c):
    xm = SERVOS["XM540-W270"]
    assert units.amps_to_current_units(units.current_units_to_amps(c, xm), xm) == c


def test_torque_constant_from_voltage_and_no_load_speed():
    xm = SERVOS["XM430-W350"]
    kt = 12.0 / (46 * 2 * math.pi / 60)
    assert units.torque_constant(xm) == pytest.approx(kt)
    assert units.torque_to_amps(kt, xm) == pytest.approx(1.0)
    assert units.amps_to_torque(2.0, xm) == pytest.approx(2 * kt)


def test_twos_complement():
    assert units.to_signed(0xFF, 1) == -1
    assert units.to_signed(0x7F, 1) == 127
    assert units.to_signed(0x8000, 2) == -32768
    assert units.to_signed(0xFFFFFFFF, 4) == -1
    assert units.to_signed(0x80000000, 4) == -(2**31)
    assert units.to_unsigned(-1, 4) == 0xFFFFFFFF
    assert units.to_unsigned(-2048, 4) == 2**32 - 2048
    assert units.to_unsigned(0xFFFF, 2) == 0xFFFF
    with pytest.raises(ValueError):
        units.to_unsigned(2**32, 4)
    with pytest.raises(ValueError):
        units.to_unsigned(-129, 1)


@given(st.integers(1, 4).filter(lambda n: n != 3).flatmap(
    lambda n: st.tuples(st.just(n), st.integers(-(2 ** (8 * n - 1)), 2 ** (8 * n - 1) - 1))))
def test_signed_round_trip(case):
    size, value = case
    raw = units.to_unsigned(value, size)
    assert 0 <= raw < 2 ** (8 * size)
    assert units.to_signed(raw, size) == value
