"""Spatial amplitude: chord deviations scaled per category, period endpoints kept."""

import numpy as np
from conftest import swing
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from styler.robot.arm import CATEGORIES, CATEGORY_INDEX
from styler.style.amplitude import Swing, blend_ratios, chords, deviations, ratios, scale

N = 60
positions = arrays(np.float64, (N, 9), elements=st.floats(-1.0, 1.0))
bounds_st = st.lists(st.integers(1, N - 2), max_size=5, unique=True).map(
    lambda b: np.array(sorted({0, N - 1, *b})))
ratio_st = st.fixed_dictionaries({c: st.floats(0.0, 2.0) for c in CATEGORIES})  # no clipping at ±π
TIMES = np.linspace(0.0, 1.0, N)


@settings(max_examples=60, deadline=None)
@given(positions, bounds_st)
def test_ratio_one_changes_nothing(q, bounds):
    out = scale(TIMES, q, bounds, dict.fromkeys(CATEGORIES, 1.0))
    assert np.allclose(out, q, atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(positions, bounds_st, ratio_st)
def test_period_endpoints_are_kept(q, bounds, r):
    out = scale(TIMES, q, bounds, r)
    assert np.allclose(out[bounds], q[bounds], atol=1e-12)


@settings(max_examples=60, deadline=None)
@given(positions, bounds_st, ratio_st)
def test_deviation_scales_by_the_ratio(q, bounds, r):
    d0 = deviations(TIMES, q, bounds)
    d1 = deviations(TIMES, scale(TIMES, q, bounds, r), bounds)
    expected = d0 * np.array([r[c] for c in CATEGORIES])
    assert np.allclose(d1, expected, atol=1e-9)


@settings(max_examples=60, deadline=None)
@given(positions, bounds_st, ratio_st)
def test_a_capped_swing_is_the_one_before_where_it_grew_and_untouched_elsewhere(q, bounds, r):
    after = scale(TIMES, q, bounds, r)  # each category swings r times as far
    capped = Swing(TIMES, bounds).capped(q, after.copy())
    was = deviations(TIMES, q, bounds).mean(axis=0)
    now = deviations(TIMES, capped, bounds).mean(axis=0)
    for k, (c, idx) in enumerate(CATEGORY_INDEX.items()):
        if r[c] > 1 and was[k] > 1e-3:  # it grew: back to the swing before
            assert np.isclose(now[k], was[k], rtol=1e-9), c
        elif r[c] <= 1:  # as scaled
            assert np.allclose(capped[:, idx], after[:, idx], rtol=0, atol=1e-12), c


def test_chord_passes_the_endpoints_monotone_and_starts_and_ends_at_rest():
    t = np.linspace(0, 1, 401)
    q = np.zeros((len(t), 9))
    q[:, 0] = np.interp(t, [0.0, 0.5, 1.0], [0.0, 2.0, 4.0])
    bounds = np.array([0, 200, 400])
    c = chords(t, q, bounds)
    assert np.allclose(c[bounds, 0], [0.0, 2.0, 4.0])
    assert np.all(np.diff(c[:, 0]) >= 0)  # no overshoot between monotone endpoints
    slope = np.gradient(c[:, 0], t)
    assert abs(slope[0]) < 0.05 and abs(slope[-1]) < 0.05  # leaves and arrives at rest
    single = chords(t, q, np.array([0, 400]))  # one period: the straight line
    assert np.allclose(single[:, 0], 4.0 * t)


def test_deviation_is_the_euclidean_norm_over_the_category():
    t = np.linspace(0, 1, 101)
    q = np.zeros((101, 9))
    idx = CATEGORY_INDEX["shoulder"]
    q[:, idx[0]] = 0.3 * np.sin(np.pi * t)
    q[:, idx[1]] = 0.4 * np.sin(np.pi * t)
    d = deviations(t, q, np.array([0, 100]))
    assert np.isclose(d[0, list(CATEGORIES).index("shoulder")], 0.5)
    assert d[0, list(CATEGORIES).index("elbow")] == 0.0


def test_still_category_gives_ratio_one():
    r = ratios(dict.fromkeys(CATEGORIES, 0.0), dict.fromkeys(CATEGORIES, 0.2))
    assert r == dict.fromkeys(CATEGORIES, 1.0)


def test_blend_multiplies_powers():
    a = dict.fromkeys(CATEGORIES, 2.0)
    b = dict.fromkeys(CATEGORIES, 0.5)
    assert np.allclose(list(blend_ratios([(a, 1.0), (b, 1.0)]).values()), 1.0)
    assert np.allclose(list(blend_ratios([(a, 0.5)]).values()), np.sqrt(2.0))
    assert np.allclose(list(blend_ratios([(a, 0.0)]).values()), 1.0)


def test_real_motion_endpoints_kept():
    traj = swing()
    bounds = np.array([0, 80, 130, 180, 230, len(traj) - 1])
    out = scale(traj.times, traj.positions, bounds, dict.fromkeys(CATEGORIES, 1.7))
    assert np.allclose(out[bounds], traj.positions[bounds])
    assert np.all(np.isfinite(out))


def test_ratios_are_capped_and_angles_stay_valid():
    from styler.style.amplitude import RATIO_CAP

    r = ratios(dict.fromkeys(CATEGORIES, 0.01), dict.fromkeys(CATEGORIES, 1.0))
    assert set(r.values()) == {RATIO_CAP}
    t = np.linspace(0, 1, 11)
    q = np.zeros((11, 9))
    q[:, 4] = 2.0 * np.sin(np.pi * t)
    out = scale(t, q, np.array([0, 10]), dict.fromkeys(CATEGORIES, RATIO_CAP))
    assert np.abs(out).max() <= np.pi
