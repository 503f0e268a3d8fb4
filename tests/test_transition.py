"""Transitions (styler.motion.transition): quintic bridges join states without a jump, a
braked bridge leaves a fast motion without leaving the ranges, and a motion to play is eased to
rest at its ends."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.motion.trajectory import Trajectory
from styler.motion.transition import (
    EASE,
    REST_SPEED,
    at_rest,
    braked_bridge,
    bridge,
    bridge_duration,
    eased_to_rest,
    evaluate,
    quintic_coefficients,
    smooth_stop,
    state_at,
)
from styler.robot.arm import load_arm

ARM = load_arm()
RATE = 100.0

unit = st.floats(-1.0, 1.0)


def a_state(draw, speed: float = 3.0) -> np.ndarray:
    """A state (3, 9) inside the ranges: some pose, speed and acceleration."""
    u = np.array([draw(st.floats(0.05, 0.95)) for _ in range(9)])
    q = ARM.lower + u * (ARM.upper - ARM.lower)
    v = speed * np.array([draw(unit) for _ in range(9)])
    a = 20.0 * np.array([draw(unit) for _ in range(9)])
    return np.stack([q, v, a])


@st.composite
def states(draw, speed: float = 3.0) -> np.ndarray:
    return a_state(draw, speed)


@settings(max_examples=50, deadline=None)
@given(states(), states(), st.floats(0.2, 3.0))
def test_a_quintic_matches_both_states(start, end, duration):
    c = quintic_coefficients(start, end, duration)
    for order in range(3):
        ends = evaluate(c, np.array([0.0, duration]), order)
        np.testing.assert_allclose(ends[0], start[order], atol=1e-9 * (1 + duration**3))
        np.testing.assert_allclose(ends[1], end[order], atol=1e-6 * (1 + abs(end[order]).max()))


@settings(max_examples=50, deadline=None)
@given(states(speed=0.0), states(speed=0.0), st.floats(0.05, 1.0))
def test_the_duration_found_keeps_every_joint_within_its_speed(start, end, minimum):
    limit = np.full(9, 1.0)
    start[2] = end[2] = 0.0
    duration = bridge_duration(start, end, limit, minimum)
    assert duration >= minimum
    motion = bridge(start, end, duration, RATE)
    speed = np.abs(np.diff(motion.positions, axis=0)) / np.diff(motion.times)[:, None]
    assert speed.max() <= 1.0 + 1e-9


def heading_for_the_edge(k: int, speed: float) -> np.ndarray:
    """Joint k 0.1 rad from its upper edge, moving at `speed` toward it; the rest still."""
    state = at_rest((ARM.lower + ARM.upper) / 2)
    state[0, k] = ARM.upper[k] - 0.1
    state[1, k] = speed
    return state


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 8), st.floats(1.0, 4.0), st.floats(0.3, 3.0))
def test_a_braked_bridge_stops_inside_the_ranges_and_joins_both_ends(k, speed, minimum):
    start = heading_for_the_edge(k, speed)
    end = at_rest((ARM.lower + ARM.upper) / 2)
    limit = np.full(9, max(1.0, 1.1 * speed))
    motion = braked_bridge(start, end, limit, minimum, 0.3, ARM.lower, ARM.upper, RATE)
    q = motion.positions
    assert np.all(q >= ARM.lower) and np.all(q <= ARM.upper)
    assert motion.duration >= minimum - 1e-9
    samples = motion.at(np.minimum(np.arange(0.0, motion.duration + 1 / RATE, 1 / RATE),
                                   motion.duration))
    first = state_at(samples, 0, RATE)
    np.testing.assert_allclose(first[0], start[0], atol=1e-12)
    # it leaves at the present speed, slowing: no jump up in speed, no turning back at once
    assert 0.0 < first[1][k] <= speed + 1e-9
    np.testing.assert_allclose(samples[-1], end[0], atol=1e-9)
    v = np.diff(samples, axis=0) * RATE
    assert np.all(np.abs(v) <= limit + 1e-9)
    # it stops before it goes on: the joint heading for the edge reverses once, at rest
    assert np.sum(np.diff(np.sign(v[np.abs(v[:, k]) > 1e-3, k])) != 0) == 1


def test_one_quintic_from_there_leaves_the_range_where_the_braked_bridge_does_not():
    """Why a braked bridge: a single quintic carries the present speed through its whole
    length, so one as long as the braked bridge runs the joint past its edge."""
    start = heading_for_the_edge(8, 3.5)
    end = at_rest((ARM.lower + ARM.upper) / 2)
    limit = np.full(9, 4.0)
    braked = braked_bridge(start, end, limit, 1.5, 0.3, ARM.lower, ARM.upper, RATE)
    single = evaluate(quintic_coefficients(start, end, braked.duration),
                      np.linspace(0, braked.duration, 200))
    assert single[:, 8].max() > ARM.upper[8]
    assert braked.positions[:, 8].max() <= ARM.upper[8]


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 8), st.floats(0.5, 4.0), st.floats(0.2, 0.8))
def test_a_smooth_stop_toward_an_edge_stops_short_of_it(k, speed, duration):
    """A stop clipped at the edge would run past it and back: the stop is shortened instead,
    and ends at rest inside the range."""
    start = heading_for_the_edge(k, speed)
    stop = smooth_stop(start, duration, ARM.lower, ARM.upper, RATE)
    assert stop.duration <= duration + 1e-12
    assert np.all(stop.positions >= ARM.lower) and np.all(stop.positions <= ARM.upper)
    v = np.diff(stop.positions[:, k]) / np.diff(stop.times)
    assert np.all(v >= -1e-9)  # it never turns back
    assert abs(v[-1]) < 0.2 * speed  # and comes to rest


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-2.0, 2.0), min_size=2, max_size=2), st.floats(0.4, 3.0),
       st.booleans())
def test_a_motion_eased_to_rest_keeps_its_ends_periods_and_middle(speeds, duration, periods):
    """A motion that starts at speed v0 and ends at v1 (per joint): eased, its first and last
    step are 0, its first and last pose and every period boundary are where they were, and
    nothing farther than EASE from an end moves."""
    t = np.linspace(0.0, duration, round(duration * RATE) + 1)
    k = np.arange(9)
    v0, v1 = speeds[0] * np.cos(k), speeds[1] * np.sin(k + 1)
    q = (0.3 * np.sin(k + 2 * t[:, None]) + np.outer(t, v0)
         + np.outer(t**2, (v1 - v0) / (2 * duration)))
    inner = (float(t[len(t) // 3]), float(t[2 * len(t) // 3])) if periods else None
    motion = Trajectory(t, q, boundaries=inner)
    eased = eased_to_rest(motion)
    e, dt = eased.positions, 1.0 / RATE
    start = (-3 * e[0] + 4 * e[1] - e[2]) / (2 * dt)
    end = (3 * e[-1] - 4 * e[-2] + e[-3]) / (2 * dt)
    was = (np.abs(-3 * q[0] + 4 * q[1] - q[2]).max() / (2 * dt),
           np.abs(3 * q[-1] - 4 * q[-2] + q[-3]).max() / (2 * dt))
    for v, before in zip((start, end), was, strict=True):  # at rest, to 2nd order
        assert np.abs(v).max() < (1e-9 if before > REST_SPEED else REST_SPEED)
    assert np.allclose(eased.positions[[0, -1]], q[[0, -1]], atol=1e-12)
    far = (t - t[0] > EASE) & (t[-1] - t > EASE)
    assert np.allclose(eased.positions[far], q[far], atol=1e-12)
    for b in inner or ():
        i = int(np.argmin(np.abs(t - b)))
        assert np.allclose(eased.positions[i], q[i], atol=1e-12)
    # the ease adds at most 6·v/width of acceleration (|h''| <= 6 for h(s) = s(1 - s)^3)
    moving = max(was)
    width = min(EASE, duration / 2, *([duration / 3 - dt] if periods else []))
    kink = np.abs(np.diff(e, 2, axis=0)).max() / dt**2
    assert kink < np.abs(np.diff(q, 2, axis=0)).max() / dt**2 + 7 * moving / width


def test_a_motion_at_rest_at_both_ends_is_not_eased():
    t = np.linspace(0.0, 1.0, 101)
    q = np.outer(0.5 - 0.5 * np.cos(2 * np.pi * t), np.ones(9))  # still at both ends
    motion = Trajectory(t, q)
    assert np.abs(np.diff(q[:2], axis=0)).max() * RATE > REST_SPEED  # its first step is not 0
    assert eased_to_rest(motion) is motion  # yet it starts at rest, accelerating


@pytest.mark.parametrize("frames", [2, 3, 4, 5, 10])
def test_a_short_motion_moving_at_its_ends_is_eased_on_finer_frames(frames):
    """Too few frames to fade over (a 3-frame file played a step of 1 rad/s): resampled by
    its spline first, then at rest at both ends, its end poses kept."""
    t = np.arange(frames) / RATE
    q = np.outer(t, np.linspace(0.2, 1.0, 9))  # 1 rad/s on the fastest joint
    eased = eased_to_rest(Trajectory(t, q))
    e, dt = eased.positions, eased.times[1] - eased.times[0]
    assert len(e) > frames and np.all(np.isfinite(e))
    assert np.abs(-3 * e[0] + 4 * e[1] - e[2]).max() / (2 * dt) < 1e-9
    assert np.abs(3 * e[-1] - 4 * e[-2] + e[-3]).max() / (2 * dt) < 1e-9
    assert np.allclose(e[[0, -1]], q[[0, -1]])


@pytest.mark.parametrize("last", [0.997, 0.988])
def test_a_boundary_a_frame_from_the_end_does_not_make_the_fade_a_spike(last):
    """A boundary 3 or 12 ms before the end: the fade passes it (0 width gave NaN, one frame
    a spike of v·dt/2 in a frame)."""
    t = np.linspace(0.0, 1.0, 101)
    q = np.outer(t, np.ones(9))  # 1 rad/s, moving at both ends
    eased = eased_to_rest(Trajectory(t, q, boundaries=[0.5, last]))
    assert np.all(np.isfinite(eased.positions))
    assert np.abs(np.diff(eased.positions, 2, axis=0)).max() * RATE**2 < 6 * 1.0 / 0.04 + 1


def test_an_eased_motion_stays_an_angle():
    """A violent file (a 20 Hz swing): the fade may carry it far, but to an angle, which the
    check then judges against the ranges, not to a value no file could hold."""
    t = np.linspace(0.0, 1.0, 101)
    q = np.zeros((101, 9))
    q[:, 5] = 1.0 + 0.5 * np.sin(2 * np.pi * 20 * t)
    eased = eased_to_rest(Trajectory(t, q))
    assert np.abs(eased.positions).max() <= np.pi
