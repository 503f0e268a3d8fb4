"""Speed transform: frame distributions along the wrist path, monotone per-period warps."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from styler.errors import InputError
from styler.style.speed import (
    BINS,
    TEMPO_CAP,
    SpeedTemplate,
    SpeedTerm,
    arc_length,
    correspondence,
    duration_factor,
    normalized_arc,
    template,
    warp_period,
)

RATE = 100.0


def line_path(times: np.ndarray, profile) -> np.ndarray:
    """A straight wrist path whose position along x follows `profile(u)`, u = normalised time."""
    u = (times - times[0]) / (times[-1] - times[0])
    return np.column_stack([profile(u), np.zeros_like(u), np.zeros_like(u)])


def smoothstep(u):
    return u**3 * (10 - 15 * u + 6 * u**2)


densities = arrays(np.float64, BINS, elements=st.floats(0.2, 5.0))


def tmpl(rho_shape: np.ndarray, duration: float) -> SpeedTemplate:
    rho = rho_shape / rho_shape.mean() * RATE * duration
    return SpeedTemplate(rho, RATE, 1.0)


def test_template_carries_the_period_duration():
    t = np.linspace(0, 1.7, 171)
    tp = template(t, line_path(t, smoothstep), RATE)
    assert np.isclose(tp.duration, 1.7)
    assert np.isclose(np.mean(tp.rho), RATE * 1.7)  # ∫ρ dŝ = n·T


def test_uniform_speed_has_a_flat_distribution():
    t = np.linspace(0, 2.0, 201)
    tp = template(t, line_path(t, lambda u: 0.3 * u), RATE)
    assert np.allclose(tp.rho, RATE * 2.0, rtol=1e-3)


def test_slow_ends_get_more_frames():
    t = np.linspace(0, 1.0, 101)
    tp = template(t, line_path(t, smoothstep), RATE)
    assert tp.rho[0] > 3 * tp.rho[BINS // 2] and tp.rho[-1] > 3 * tp.rho[BINS // 2]


@settings(max_examples=40, deadline=None)
@given(densities, densities, st.floats(0.3, 3.0), st.floats(0.3, 3.0), st.floats(0.0, 2.0))
def test_warps_are_monotone_and_scale_duration(n_shape, e_shape, tn, te, w):
    t = np.linspace(0, 1.2, 121)
    path = line_path(t, smoothstep)
    terms = [SpeedTerm(tmpl(n_shape, tn), tmpl(e_shape, te), w)]
    for mode in ("ratio", "replace"):
        new = warp_period(t, path, terms, mode)
        assert np.all(np.diff(new) > 0)
        assert new[0] == 0.0
        assert np.isclose(new[-1], 1.2 * np.clip(te / tn, 1 / TEMPO_CAP, TEMPO_CAP) ** w)


@settings(max_examples=30, deadline=None)
@given(densities, st.floats(0.3, 3.0))
def test_same_template_is_the_identity(shape, duration):
    t = np.linspace(0, 1.0, 101)
    same = tmpl(shape, duration)
    new = warp_period(t, line_path(t, smoothstep), [SpeedTerm(same, same, 1.0)])
    assert np.allclose(new, t - t[0], atol=1e-12)


def test_ratio_mode_keeps_the_profile_when_the_ratio_is_flat():
    t = np.linspace(0, 1.0, 101)
    flat = tmpl(np.ones(BINS), 1.0)
    slower = tmpl(np.ones(BINS), 2.0)
    new = warp_period(t, line_path(t, smoothstep), [SpeedTerm(flat, slower, 1.0)])
    assert np.allclose(new, 2.0 * t, atol=1e-12)  # pure slow-down by T_E/T_N


@pytest.fixture()
def no_taper(monkeypatch):
    """The pure method: the density ratio applied up to the period ends."""
    monkeypatch.setattr("styler.style.speed.TAPER", 1e-9)


def test_taper_keeps_the_own_timing_at_period_ends():
    from styler.style.speed import TAPER, stretch

    n, e = tmpl(np.ones(BINS), 1.0), tmpl(np.linspace(0.2, 5.0, BINS), 1.0)
    s = np.array([0.0, TAPER / 2, 0.5, 1 - TAPER / 2, 1.0])
    f = stretch(s, np.ones(5), [SpeedTerm(n, e, 1.0)])
    assert f[0] == pytest.approx(1.0) and f[-1] == pytest.approx(1.0)
    assert f[2] == pytest.approx(e.density(np.array([0.5]))[0])
    assert 1.0 > f[1] > e.density(np.array([TAPER / 2]))[0]


@pytest.mark.usefixtures("no_taper")
def test_replace_mode_gives_the_template_timing():
    t = np.linspace(0, 1.0, 401)
    path = line_path(t, smoothstep)
    target = template(t, line_path(t, lambda u: u**2), RATE)  # accelerating
    neutral = template(t, path, RATE)
    new = warp_period(t, path, [SpeedTerm(neutral, target, 1.0)], "replace")
    # the styled period: path position vs new time should follow u**2 (accelerating)
    s_hat, _ = normalized_arc(t, path)
    u_new = new / new[-1]
    assert np.allclose(s_hat, u_new**2, atol=0.03)


@pytest.mark.usefixtures("no_taper")
def test_ratio_mode_transfers_the_relative_change():
    t = np.linspace(0, 1.0, 401)
    base = line_path(t, smoothstep)
    n = template(t, base, RATE)
    e = template(t, line_path(t, lambda u: u**2), RATE)
    # applied to the very motion it was learned from, ratio mode reproduces the emotional timing
    new = warp_period(t, base, [SpeedTerm(n, e, 1.0)], "ratio")
    s_hat, _ = normalized_arc(t, base)
    assert np.allclose(s_hat, (new / new[-1]) ** 2, atol=0.03)


def test_still_period_and_still_template_stay_finite():
    t = np.linspace(0, 1.0, 101)
    still = np.zeros((101, 3))
    tp = template(t, still, RATE)
    assert not tp.moving and np.isclose(tp.duration, 1.0)
    moving = template(t, line_path(t, smoothstep), RATE)
    new = warp_period(t, still, [SpeedTerm(moving, tmpl(np.ones(BINS), 2.0), 1.0)])
    assert np.all(np.isfinite(new)) and np.all(np.diff(new) > 0)
    assert duration_factor([SpeedTerm(tp, moving, 1.0)]) == 1.0  # still template: no tempo


def test_still_period_is_scaled_uniformly():
    t = np.linspace(0, 1.0, 101)
    n, e = tmpl(np.ones(BINS), 1.0), tmpl(np.ones(BINS), 1.5)
    new = warp_period(t, np.zeros((101, 3)), [SpeedTerm(n, e, 1.0)])
    assert np.allclose(new, 1.5 * t)


def test_correspondence_maps_boundaries_onto_boundaries():
    t = np.linspace(0, 2.0, 201)
    path = line_path(t, lambda u: np.sin(2 * np.pi * u))
    bounds = np.array([0, 50, 150, 200])
    n, e = tmpl(np.ones(BINS), 1.0), tmpl(np.linspace(0.5, 2.0, BINS), 0.5)
    out_t, source, new_t = correspondence(t, path, bounds, [SpeedTerm(n, e, 1.0)], rate=RATE)
    assert np.isclose(new_t[-1], 1.0)
    assert np.all(np.diff(source) >= 0) and source[0] == 0.0 and np.isclose(source[-1], 2.0)
    assert np.allclose(np.diff(new_t[bounds]), 0.5 * np.diff(t[bounds]))
    assert np.isclose(np.median(np.diff(out_t)), 1 / RATE, rtol=0.02)


def test_a_tempo_off_by_orders_of_magnitude_is_refused_before_it_is_sampled():
    """A million-fold stretch of 2 s at 100 Hz is 2e8 frames: an InputError, not a MemoryError."""
    t = np.linspace(0, 2.0, 201)
    path = line_path(t, lambda u: np.sin(2 * np.pi * u))
    n = tmpl(np.ones(BINS), 1.0)
    with pytest.raises(InputError, match="orders of magnitude"):
        correspondence(t, path, np.array([0, 200]), [SpeedTerm(n, n, 1.0)], rate=RATE,
                       duration=1e6)
    out_t, _, _ = correspondence(t, path, np.array([0, 200]), [SpeedTerm(n, n, 1.0)],
                                 rate=RATE, duration=1e3)  # long, yet within MAX_FRAMES
    assert np.isclose(out_t[-1], 2e3)


def test_arc_length():
    p = np.array([[0, 0, 0], [3, 4, 0], [3, 4, 12]], dtype=float)
    assert np.allclose(arc_length(p), [0, 5, 17])


@pytest.mark.parametrize("w", [0.5, 1.0, 2.0])
def test_intensity_is_an_exponent_on_the_tempo(w):
    n, e = tmpl(np.ones(BINS), 1.0), tmpl(np.ones(BINS), 2.0)
    assert np.isclose(duration_factor([SpeedTerm(n, e, w)]), 2.0**w)


def test_tempo_is_capped():
    n, e = tmpl(np.ones(BINS), 1.0), tmpl(np.ones(BINS), 10.0)
    assert np.isclose(duration_factor([SpeedTerm(n, e, 1.0)]), TEMPO_CAP)
