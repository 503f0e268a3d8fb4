"""The servo heat estimate (styler.physics.heat): a first-order low-pass of (τ/τc)²."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.physics import heat


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 3.0), st.floats(0.0, 4.0), st.floats(1.0, 300.0))
def test_a_held_torque_approaches_its_steady_heat_exponentially(torque, start, duration):
    t = np.linspace(0.0, duration, 501)
    h = heat.heat(t, np.full((len(t), 1), torque), np.array([1.5]), start=[start])
    target = (torque / 1.5) ** 2
    expected = target + (start - target) * np.exp(-t / heat.TIME_CONSTANT)
    np.testing.assert_allclose(h[:, 0], expected, rtol=1e-9, atol=1e-12)


@settings(max_examples=50, deadline=None)
@given(st.lists(st.floats(-5.0, 5.0), min_size=2, max_size=60))
def test_heat_stays_between_its_start_and_the_largest_load(torques):
    tau = np.array(torques)[:, None]
    t = np.arange(len(tau)) * 0.01
    h = heat.heat(t, tau, np.array([2.0]), start=[0.5])[:, 0]
    top = max(0.5, float(np.max((tau / 2.0) ** 2)))
    low = min(0.5, float(np.min((tau / 2.0) ** 2)))
    assert np.all(h <= top + 1e-12) and np.all(h >= low - 1e-12)


def test_the_assumptions_before_a_motion():
    first, continuous = np.array([1.0, 3.0]), np.array([2.0, 2.0])
    np.testing.assert_allclose(heat.initial("hold", first, continuous), [0.25, 2.25])
    np.testing.assert_array_equal(heat.initial("cold", first, continuous), [0.0, 0.0])
    with pytest.raises(ValueError, match="unknown"):
        heat.initial("warm", first, continuous)
