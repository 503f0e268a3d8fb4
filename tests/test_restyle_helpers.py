"""The helpers that let styling reuse what depends on the input only: each gives what the direct
computation gives, exactly (the spline: to rounding, its factorisation differs from scipy's)."""

import numpy as np
import pytest
from conftest import swing
from scipy.interpolate import CubicSpline

from styler.motion.trajectory import Trajectory
from styler.style import amplitude, speed, transform
from styler.style.components import gating, saturation, texture
from styler.style.interpolation import FrameSpline


@pytest.mark.parametrize("n", [2, 3, 4, 5, 40, 1001])
def test_frame_spline_is_the_trajectorys_spline_to_rounding(n):
    rng = np.random.default_rng(n)
    times = np.cumsum(rng.uniform(0.005, 0.02, n))
    values = rng.uniform(-1, 1, (n, 9))
    at = np.concatenate([rng.uniform(times[0] - 0.1, times[-1] + 0.1, 300), times])
    spline = FrameSpline(times)
    expected = Trajectory(times, values).at(at)
    np.testing.assert_allclose(spline(values, at), expected, rtol=0, atol=1e-12)
    np.testing.assert_allclose(spline(values[:, :3], at), CubicSpline(
        times, values[:, :3], axis=0)(np.clip(at, times[0], times[-1])), rtol=0, atol=1e-12)


def _hermite_direct(knots, values, slopes, times):
    k = np.clip(np.searchsorted(knots, times, side="right") - 1, 0, len(knots) - 2)
    h = (knots[k + 1] - knots[k])[:, None]
    u = (times - knots[k])[:, None] / h
    u2, u3 = u * u, u * u * u
    return ((2 * u3 - 3 * u2 + 1) * values[k] + (u3 - 2 * u2 + u) * h * slopes[k]
            + (3 * u2 - 2 * u3) * values[k + 1] + (u3 - u2) * h * slopes[k + 1])


def test_hermite_basis_gives_the_direct_curve():
    rng = np.random.default_rng(1)
    knots = np.array([0.0, 0.4, 1.1, 1.5, 2.0])
    values, slopes = rng.normal(size=(5, 9)), rng.normal(size=(5, 9))
    times = np.linspace(0.0, 2.0, 201)
    basis = amplitude.hermite_basis(knots, times)
    expected = _hermite_direct(knots, values, slopes, times)
    np.testing.assert_allclose(amplitude.hermite(knots, values, slopes, times, basis), expected,
                               rtol=0, atol=1e-14)
    np.testing.assert_array_equal(amplitude.hermite(knots, values, slopes, times, basis),
                                  amplitude.hermite(knots, values, slopes, times))


def test_retime_with_kept_intervals_is_retime():
    motion = swing()
    path = transform.wrist_path(motion, transform.load_arm(), 0.0)
    bounds = np.array([0, len(motion) // 3, 2 * len(motion) // 3, len(motion) - 1])
    template = speed.template(motion.times[: bounds[1] + 1], path[: bounds[1] + 1], motion.rate)
    faster = speed.SpeedTemplate(template.rho * np.linspace(0.5, 1.5, speed.BINS), template.rate,
                                 template.path_length)
    terms = [speed.SpeedTerm(template, faster, 0.7)]
    frames = speed.intervals(motion.times, path, bounds)
    for options in ({}, {"smoothing": 0.1}, {"duration": 1.0, "gain": np.full(len(motion) - 1,
                                                                             1.2)}):
        np.testing.assert_array_equal(
            speed.retime(motion.times, path, bounds, terms, **options, frames=frames),
            speed.retime(motion.times, path, bounds, terms, **options))


def test_velocity_at_is_the_gradient_there():
    rng = np.random.default_rng(2)
    times = np.cumsum(rng.uniform(0.005, 0.02, 60))
    idx = np.arange(1, 59, 3)
    for x in (rng.normal(size=(60, 9)), rng.normal(size=(60, 9))):
        np.testing.assert_allclose(texture.velocity_at(times, x, idx),
                                   np.gradient(x, times, axis=0)[idx], rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("spacing", ["even", "uneven", "even, far from 0"])
def test_velocity_is_the_gradient(spacing):
    rng = np.random.default_rng(3)
    times = {"even": np.linspace(0.0, 13.0, 1301),
             "uneven": np.cumsum(rng.uniform(0.005, 0.02, 400)),
             "even, far from 0": 1e4 + np.arange(500) / 120}[spacing]
    x = rng.normal(size=(len(times), 9))
    expected = np.gradient(x, times, axis=0)
    np.testing.assert_allclose(texture.velocity(times, x), expected, rtol=0,
                               atol=1e-9 * np.abs(expected).max())


def test_fine_gains_refine_between_the_coarse_neighbours():
    for k in range(texture.COARSE):
        fine = texture.fine_gains(k)
        lo = texture.COARSE_GAINS[max(k - 1, 0)]
        hi = texture.COARSE_GAINS[min(k + 1, texture.COARSE - 1)]
        np.testing.assert_array_equal(fine, np.geomspace(lo, hi, texture.COARSE))
        assert not fine.flags.writeable


def test_saturation_leaves_a_motion_inside_the_ranges_as_it_is(arm):
    inside = np.tile(0.5 * (arm.lower + arm.upper), (50, 1))
    assert saturation.limit(inside, arm.lower, arm.upper) is inside
    outside = inside.copy()
    outside[10, 2] = arm.upper[2] + 0.5
    limited = saturation.limit(outside, arm.lower, arm.upper)
    assert limited[10, 2] < arm.upper[2] - saturation.MARGIN
    np.testing.assert_array_equal(np.delete(limited, 2, axis=1), np.delete(outside, 2, axis=1))


def test_restyling_reuses_the_kept_analysis_and_gives_the_same_motion():
    neutral = swing()
    emotional = neutral.replace(times=neutral.times * 1.3,
                                positions=neutral.positions * 1.1)
    learned = transform.learn(neutral, emotional, name="x")
    transform._ANALYSES.clear()
    cold = transform.style(neutral, learned)
    warm = transform.style(neutral, learned)
    np.testing.assert_array_equal(cold.times, warm.times)
    np.testing.assert_array_equal(cold.positions, warm.positions)
    kept = next(iter(transform._ANALYSES.values()))[2][4]
    assert any(name.startswith("gates ") for name in kept)
    source = learned.components["gating"]
    here = kept["descriptor"]
    assert kept[f"gates {id(source)}"] == (source, gating.gates(source, here))
