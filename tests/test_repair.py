"""Repair: the smallest slow-down, the largest intensity, and never an unchecked trajectory."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import keyed_motion

from styler.errors import InputError
from styler.library.repair import repair, slowed
from styler.physics.check import CheckLimits, check
from styler.robot.arm import JOINTS

J = {name: i for i, name in enumerate(JOINTS)}
FAST = CheckLimits(simulate=False)
TOL = 0.01


def test_slowed_scales_time_and_derivatives():
    traj = keyed_motion([{}, {"wrist_pron": 0.8}, {}], [0.5, 1.5, 2.5]).replace(
        boundaries=(1.5,), metadata={"name": "x"})
    k = 1.7
    slow = slowed(traj, k)
    assert slow.times[0] == 0.5 and slow.duration == pytest.approx(k * traj.duration)
    assert slow.boundaries == pytest.approx((0.5 + k * 1.0,))
    assert slow.metadata == {"name": "x", "slowdown": k}
    t = np.linspace(0.6, 2.4, 50)
    ts = 0.5 + k * (t - 0.5)
    assert slow.at(ts) == pytest.approx(traj.at(t))
    assert slow.spline()(ts, 1) == pytest.approx(traj.spline()(t, 1) / k)
    assert slow.spline()(ts, 2) == pytest.approx(traj.spline()(t, 2) / k**2)


def test_feasible_input_comes_back_unchanged(arm):
    traj = keyed_motion([{}, {"wrist_pron": 0.5}, {}], [0, 1.0, 2.0])
    result = repair(traj, arm=arm, limits=FAST)
    assert result.feasible and result.trajectory is traj
    assert result.slowdown == 1.0 and result.checks == 1


def test_speed_limited_motion_slows_by_the_analytic_factor(arm):
    """Min-jerk peak speed is 1.875·A/T; under an absolute speed cap w the smallest k is
    1.875·A/(T·w), found to 1 %."""
    amplitude, duration, cap = 0.6, 1.0, 0.5
    traj = keyed_motion([{}, {"sternum_twist": -amplitude}], [0, duration])
    limits = CheckLimits(simulate=False, velocity_limit=cap)
    result = repair(traj, arm=arm, limits=limits, tolerance=TOL)
    expected = 1.875 * amplitude / (duration * cap)
    assert result.feasible
    assert expected <= result.slowdown <= expected * (1 + TOL) * (1 + 1e-6)
    assert result.report.feasible and check(result.trajectory, arm, limits=limits).feasible
    assert result.trajectory.duration == pytest.approx(result.slowdown * duration)
    assert result.intensity is None and result.original.kinds == {"velocity"}


def test_dynamic_violations_get_the_minimal_slowdown(arm):
    """A fast wave fails on speed, torque and tracking; the repaired one passes the full check,
    and 1 % less slow-down does not."""
    up = {"shoulder_flex": 0.3, "shoulder_abd": 1.2, "elbow_flex": 1.7}
    left = {**up, "shoulder_rot": -0.35}
    right = {**up, "shoulder_rot": 0.35}
    keys = [{}, {"shoulder_abd": 0.8}, up, left, right, up, {"shoulder_abd": 0.8}, {}]
    times = np.cumsum([0, 0.4, 0.45, 0.2, 0.25, 0.2, 0.45, 0.4]).tolist()
    fast = keyed_motion(keys, times)
    result = repair(fast, arm=arm, tolerance=TOL)
    assert not result.original.feasible
    assert result.original.kinds & {"velocity", "torque", "tracking"}
    assert result.feasible and result.slowdown > 1.0
    assert check(result.trajectory, arm).feasible
    assert not check(slowed(fast, result.slowdown * (1 - TOL)), arm).feasible
    assert "slowed down" in result.reason


def _pronation(base_peak: float, extra: float):
    base = keyed_motion([{}, {"wrist_pron": base_peak}, {}], [0, 1.5, 3.0])
    bump = keyed_motion([{}, {"wrist_pron": extra}, {}], [0, 1.5, 3.0],
                        base=np.zeros(len(JOINTS)))

    def style(intensity: float):
        return base.replace(positions=base.positions + intensity * bump.positions)

    return style


def test_limit_needs_a_lower_intensity(arm):
    """Peak pronation base + x·extra must stay below upper − margin: x* = (upper − 0.02 −
    base)/extra, which no slow-down changes."""
    style = _pronation(1.0, 0.6)
    upper = arm.upper[J["wrist_pron"]]
    expected = (upper - 0.02 - 1.0) / 0.6
    result = repair(style(1.0), style, arm=arm, limits=FAST, tolerance=TOL)
    assert result.original.kinds == {"limit"}
    assert result.feasible and result.slowdown == 1.0
    assert expected - TOL <= result.intensity <= expected
    assert result.intensity_requested == 1.0
    assert check(result.trajectory, arm, limits=FAST).feasible
    assert "path" in result.reason


def test_non_monotone_feasibility_finds_the_largest_intensity(arm):
    """Feasible up to x* = (upper − 0.02 − 0.8)/0.5 ≈ 0.96 except in a band around 0.5 (say a
    component gating on there): plain bisection on [0, 1] tries 0.5 first and settles near 0.45;
    the descending scan passes at 0.9 and refines up to x*."""
    pronation = _pronation(0.8, 0.5)

    def style(intensity: float):
        return pronation(1.2 if 0.45 < intensity < 0.55 else intensity)

    upper = arm.upper[J["wrist_pron"]]
    expected = (upper - 0.02 - 0.8) / 0.5
    assert 0.9 < expected < 1.0 and not check(style(0.5), arm, limits=FAST).feasible
    result = repair(style(1.0), style, arm=arm, limits=FAST, tolerance=TOL)
    assert result.feasible and result.slowdown == 1.0
    assert expected - TOL <= result.intensity <= expected
    assert check(result.trajectory, arm, limits=FAST).feasible
    assert result.checks <= 12  # the scan stops at the first level that passes


def _tempo_gated(arm):
    """Pronation up to 0.8 + 0.5·x (past the limit above x* ≈ 0.96), in 3 s up to x1 = 0.93 and
    twice as fast above (a tempo component gating on), which a speed cap of 2 rad/s allows only
    slowed down about 1.5×."""
    pronation = _pronation(0.8, 0.5)
    limits = CheckLimits(simulate=False, velocity_limit=2.0)
    x1, x_star = 0.93, (arm.upper[J["wrist_pron"]] - 0.02 - 0.8) / 0.5

    def style(intensity: float):
        traj = pronation(intensity)
        return traj if intensity <= x1 else traj.replace(times=traj.times / 2)

    assert check(style(x1), arm, limits=limits).feasible
    assert not check(style(x1 + TOL / 2), arm, limits=limits).feasible
    return style, limits, x1, x_star


def test_a_slightly_lower_intensity_at_the_original_speed_is_preferred(arm):
    """x* needs a 1.5× slow-down; x1 is 3 % lower at the original speed: less change."""
    style, limits, x1, _x_star = _tempo_gated(arm)
    result = repair(style(1.0), style, arm=arm, limits=limits, tolerance=TOL)
    assert result.feasible and result.slowdown == 1.0
    assert x1 - TOL <= result.intensity <= x1
    assert check(result.trajectory, arm, limits=limits).feasible
    assert "slowed down" not in result.reason.split(";")[-1]


def test_without_the_margin_the_largest_intensity_is_slowed_down(arm):
    style, limits, _x1, x_star = _tempo_gated(arm)
    result = repair(style(1.0), style, arm=arm, limits=limits, tolerance=TOL, as_is_margin=0.0)
    assert result.feasible and 1.4 < result.slowdown < 1.7
    assert x_star - TOL <= result.intensity <= x_star
    assert check(result.trajectory, arm, limits=limits).feasible
    assert not check(slowed(style(result.intensity), result.slowdown * (1 - TOL)), arm,
                     limits=limits).feasible


def test_gravity_bound_rms_needs_a_lower_intensity(arm):
    """Leaning forward with the arm out loads sternum_flex with gravity beyond its continuous
    rating; slowing leaves gravity as it is, so only less lean helps."""
    leaning = {"sternum_flex": 0.6, "shoulder_flex": 1.57, "elbow_flex": 1.0}
    full = keyed_motion([{}, leaning, leaning], [0, 1.5, 4.5])  # lean over, then hold 3 s
    rest = np.tile(arm.rest_pose(), (len(full), 1))

    def style(intensity: float):
        return full.replace(positions=rest + intensity * (full.positions - rest))

    result = repair(full, style, arm=arm, limits=FAST, tolerance=TOL, max_slowdown=2.0)
    assert "heat" in result.original.kinds
    assert result.feasible and 0.0 < result.intensity < 1.0
    assert check(result.trajectory, arm, limits=FAST).feasible
    more = style(result.intensity + 2 * TOL)
    assert not check(more, arm, limits=FAST).feasible
    assert not check(slowed(more, 2.0), arm, limits=FAST).feasible


def test_nothing_works_returns_no_trajectory(arm):
    upper = arm.upper[J["wrist_pron"]]
    style = _pronation(upper + 0.05, 0.3)  # even intensity 0 is past the limit
    result = repair(style(1.0), style, arm=arm, limits=FAST)
    assert not result.feasible and result.trajectory is None
    assert result.intensity is None
    assert "intensity 0" in result.reason


def test_path_violation_without_style_function(arm):
    style = _pronation(1.0, 0.6)
    result = repair(style(1.0), arm=arm, limits=FAST)
    assert not result.feasible and result.trajectory is None
    assert result.checks == 1  # a path violation is not retried slower
    assert "style function" in result.reason


def test_bad_arguments(arm):
    traj = keyed_motion([{}, {"wrist_pron": 0.5}], [0, 1.0])
    with pytest.raises(InputError):
        repair(traj, arm=arm, max_slowdown=0.5)
    with pytest.raises(InputError):
        repair(traj, arm=arm, tolerance=0.0)
    with pytest.raises(InputError):
        repair(traj, arm=arm, as_is_margin=-0.1)
    with pytest.raises(InputError):
        slowed(traj, -1.0)
