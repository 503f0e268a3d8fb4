"""Transforms end to end: learning on synthetic pairs whose answer is known exactly."""

import numpy as np
import pytest
from conftest import keyed_motion, swing
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.errors import InputError
from styler.robot.arm import CATEGORIES, JOINTS
from styler.style import amplitude
from styler.style.periods import segment
from styler.style.transform import (
    COMPONENTS,
    MAX_INTENSITY,
    METHODS,
    Blend,
    learn,
    parse_blend,
    style,
)

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]


def target_motion():
    """A different neutral motion to apply transforms to (a reach with two periods)."""
    return keyed_motion([{}, {"shoulder_flex": 1.1, "elbow_flex": 0.9, "wrist_pron": 0.4}, {}],
                        [0.0, 1.2, 2.6])


@pytest.fixture(scope="module")
def slowdown():
    """A pure uniform slow-down by 1.5: same path, every instant 1.5x later."""
    return learn(swing(KEYS), swing([1.5 * t for t in KEYS]), name="slow")


@pytest.mark.parametrize("method", METHODS)
def test_intensity_zero_returns_the_input(method):
    motion = target_motion()
    out = style(motion, learn(swing(KEYS), swing([2 * t for t in KEYS]), name="x"), 0.0,
                method=method)
    assert np.array_equal(out.times, motion.times)
    assert np.array_equal(out.positions, motion.positions)


@pytest.mark.parametrize("method", METHODS)
def test_transform_of_a_motion_with_itself_is_the_identity(method):
    motion = target_motion()
    same = learn(swing(KEYS), swing(KEYS), name="same")
    assert same.duration_ratio == pytest.approx(1.0)
    assert all(r == pytest.approx(1.0) for r in same.amplitude_ratio.values())
    out = style(motion, same, method=method, components=COMPONENTS if method == "styler"
                else None)
    assert out.duration == pytest.approx(motion.duration, abs=1e-9)
    assert np.abs(out.at(motion.times) - motion.positions).max() < 1e-6


def test_slowdown_is_learned_and_applied(slowdown):
    assert slowdown.duration_ratio == pytest.approx(1.5, rel=0.02)
    # boundaries fall on whole frames (231 vs 346.5): a few percent on small deviations
    assert all(r == pytest.approx(1.0, abs=0.04) for r in slowdown.amplitude_ratio.values())
    motion = target_motion()
    out = style(motion, slowdown, method="paper")
    assert out.duration == pytest.approx(1.5 * motion.duration, rel=0.02)
    # the same path, only later: joint angles at 1.5 t equal the input at t
    assert np.abs(out.at(1.5 * motion.times) - motion.positions).max() < 0.02


def test_amplitude_ratio_exactly_as_built():
    neutral = swing(KEYS)
    bounds = segment(neutral)
    built = {"sternum": 1.0, "shoulder": 1.6, "elbow": 0.5, "wrist": 2.0}
    wide = neutral.replace(positions=amplitude.scale(neutral.times, neutral.positions, bounds,
                                                     built),
                           boundaries=tuple(neutral.times[bounds[1:-1]]))
    t = learn(neutral.replace(boundaries=tuple(neutral.times[bounds[1:-1]])), wide, name="wide")
    for c in ("shoulder", "elbow", "wrist"):
        assert t.amplitude_ratio[c] == pytest.approx(built[c], rel=1e-9)
    assert t.amplitude_ratio["sternum"] == 1.0  # the sternum does not move: ratio 1


def test_styled_keeps_period_endpoints():
    motion = target_motion()
    wide = learn(swing(KEYS), swing([0.7 * t for t in KEYS]), name="fast")
    out = style(motion, wide, 1.0, parts=("amplitude",), method="paper")
    bounds = segment(motion)
    assert np.allclose(out.positions[bounds], motion.positions[bounds])
    styled = style(motion, wide)
    assert np.allclose(styled.positions[0], motion.positions[0])
    assert np.allclose(styled.positions[-1], motion.positions[-1])


@settings(max_examples=10, deadline=None)
@given(st.floats(0.0, MAX_INTENSITY))
def test_intensity_scales_the_tempo_as_a_power(slowdown, w):
    motion = target_motion()
    out = style(motion, slowdown, w, parts=("speed",), method="paper")
    assert out.duration == pytest.approx(motion.duration * slowdown.duration_ratio**w, rel=1e-6)


def test_blend_of_halves_equals_the_whole(slowdown):
    motion = target_motion()
    whole = style(motion, slowdown, 1.0)
    halves = style(motion, Blend(((slowdown, 0.5), (slowdown, 0.5))), 1.0)
    assert np.allclose(whole.positions, halves.positions)


@pytest.mark.parametrize(("method", "components", "ratio"), [
    pytest.param("paper", None, lambda t: t.duration_ratio, id="speed-part"),
    pytest.param("styler", ["tempo"], lambda t: t.components["tempo"].ratio, id="tempo"),
])
def test_a_blend_multiplies_its_terms_ratios(slowdown, speedup, method, components, ratio):
    """slow@0.6+fast@0.4 lasts r_slow^0.6 · r_fast^0.4 as long: a weighted mean of the ratios
    (0.6 r_slow + 0.4 r_fast) would be 7 % longer with these two."""
    r_slow, r_fast = ratio(slowdown), ratio(speedup)
    assert r_slow == pytest.approx(1.5, rel=0.02) and r_fast == pytest.approx(0.7, rel=0.02)
    blend = parse_blend("slow@0.6+fast@0.4", {"slow": slowdown, "fast": speedup}.get)
    motion = target_motion()
    out = style(motion, blend, parts=("speed",), method=method, components=components)
    assert out.duration == pytest.approx(motion.duration * r_slow**0.6 * r_fast**0.4, rel=1e-6)
    assert out.duration != pytest.approx(motion.duration * (0.6 * r_slow + 0.4 * r_fast),
                                         rel=0.05)


def test_a_blend_extrapolates_no_further_than_one_emotion_may(slowdown):
    """Weights add: slow@1+slow@1 is slow at 2 (allowed, the same motion); slow@2+slow@0.5
    is slow at 2.5 and slow@1+slow@0.5 at intensity 1.5 is slow at 2.25: both refused."""
    motion = target_motion()
    twice = style(motion, Blend(((slowdown, 1.0), (slowdown, 1.0))))
    assert np.allclose(twice.positions, style(motion, slowdown, 2.0).positions)
    for blend, intensity, field in ((Blend(((slowdown, 2.0), (slowdown, 0.5))), 1.0, "emotion"),
                                    (Blend(((slowdown, 1.0), (slowdown, 0.5))), 1.5,
                                     "intensity")):
        with pytest.raises(InputError, match="above 2") as e:
            style(motion, blend, intensity)
        assert e.value.field == field


def test_opposite_emotions_cancel(slowdown):
    fast = learn(swing([1.5 * t for t in KEYS]), swing(KEYS), name="fast")
    out = style(target_motion(), Blend(((slowdown, 1.0), (fast, 1.0))), parts=("speed",))
    assert out.duration == pytest.approx(target_motion().duration, rel=0.02)


@pytest.fixture(scope="module")
def speedup():
    """A pure uniform speed-up by 0.7, the opposite direction to `slowdown`."""
    return learn(swing(KEYS), swing([0.7 * t for t in KEYS]), name="fast")


def test_parse_blend(slowdown, speedup):
    b = parse_blend("slow@0.6+fast@0.4", {"slow": slowdown, "fast": speedup}.get)
    assert [(t.name, w) for t, w in b.terms] == [("slow", 0.6), ("fast", 0.4)]
    assert b.name == "slow@0.6+fast@0.4"
    assert parse_blend("neutral", lambda n: None).is_identity
    for bad in ("slow@x", "slow@3", "slow@-1", "@0.5"):
        with pytest.raises(InputError):
            parse_blend(bad, lambda n: slowdown)


def test_bad_arguments(slowdown):
    motion = target_motion()
    with pytest.raises(InputError, match="intensity"):
        style(motion, slowdown, MAX_INTENSITY + 0.1)
    for not_a_number, shown in (("1", "'1'"), (True, "true"), ([1.0], "a list")):
        with pytest.raises(InputError, match=f"must be a number, not {shown}"):
            style(motion, slowdown, not_a_number)
    with pytest.raises(InputError, match="part"):
        style(motion, slowdown, parts=("colour",))
    with pytest.raises(InputError, match="speed mode"):
        style(motion, slowdown, speed_mode="fast")


def test_degenerate_inputs_stay_finite():
    still = keyed_motion([{}, {}], [0.0, 1.0])
    t = learn(still, still, name="still")
    assert t.duration_ratio == 1.0 and set(t.amplitude_ratio.values()) == {1.0}
    out = style(target_motion(), t)
    assert np.all(np.isfinite(out.positions))
    moving = learn(swing(KEYS), swing([1.2 * t for t in KEYS]), name="m")
    assert np.all(np.isfinite(style(still, moving).positions))
    single = keyed_motion([{}, {"elbow_flex": 1.0}], [0.0, 1.0])
    assert np.all(np.isfinite(style(single, moving).positions))


def test_styled_motion_is_continuous_and_monotone_in_time(slowdown):
    out = style(target_motion(), slowdown, 1.7)
    assert np.all(np.diff(out.times) > 0)
    step = np.abs(np.diff(out.positions, axis=0)).max()
    assert step < 0.05  # no jumps at period boundaries
    assert set(CATEGORIES) == set(slowdown.amplitude_ratio)


def test_markers_follow_their_moment_into_styled_time():
    """A knock's contact markers are the elbow's turning points; styled slower or faster, each
    marker still falls on the styled elbow's turning point (and repair's slow-down keeps it)."""
    from styler.library import Library
    from styler.library.repair import slowed

    lib = Library()
    neutral = lib.gesture("knock")
    elbow = JOINTS.index("elbow_flex")
    for emotion in ("sad", "angry"):
        styled = lib.style("knock", emotion)
        for motion in (styled, slowed(styled, 1.7)):
            marks = [t for name, t in motion.metadata["markers"] if name == "contact"]
            assert len(marks) == 3
            assert marks != [t for _, t in neutral.metadata["markers"]]
            q = motion.positions[:, elbow]
            turning = motion.times[1:-1][(q[1:-1] < q[:-2]) & (q[1:-1] <= q[2:])]
            for t in marks:
                assert np.min(np.abs(turning - t)) <= 0.05  # s: within speech sync
