"""The components beyond the paper, each on a synthetic pair whose effect is known exactly, and
the rule that switching them all off is the paper's method."""


import numpy as np
import pytest
from conftest import keyed_motion, swing
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.motion.trajectory import Trajectory
from styler.robot.arm import CATEGORY_INDEX, JOINTS, load_arm
from styler.style.amplitude import deviations, largest
from styler.style.components import (
    REGISTRY,
    gating,
    holds,
    phase,
    pipeline,
    posture,
    reach,
    saturation,
    texture,
)
from styler.style.components.base import Component, Stage, Styling, numbers, weighted_sum
from styler.style.periods import wrist_speed
from styler.style.transform import COMPONENTS, LearnSettings, learn, style
from styler.style.transform_file import read_transform, write_transform

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]
ELBOW, STERNUM = JOINTS.index("elbow_flex"), JOINTS.index("sternum_flex")


def shifted(motion: Trajectory, joint: int, offset: float) -> Trajectory:
    """The motion with one joint offset by a constant."""
    q = motion.positions.copy()
    q[:, joint] += offset
    return motion.replace(positions=q)


def only(component: str, motion: Trajectory, transform, **kw) -> Trajectory:
    return style(motion, transform, method="styler", components=[component], **kw)


def test_no_component_is_the_paper_method():
    t = learn(swing(KEYS), swing([1.4 * k for k in KEYS]), name="slow")
    motion = keyed_motion([{}, {"shoulder_flex": 1.0, "elbow_flex": 0.8}, {}], [0.0, 1.1, 2.4])
    paper = style(motion, t, method="paper")
    none = style(motion, t, method="styler", components=[])
    assert np.array_equal(paper.times, none.times)
    assert np.array_equal(paper.positions, none.positions)
    assert none.metadata["styled"]["method"] == "paper"


def test_tempo_of_a_pure_slowdown_is_exact():
    t = learn(swing(KEYS), swing([1.5 * k for k in KEYS]), name="slow")
    assert t.components["tempo"].ratio == pytest.approx(1.5, rel=1e-6)  # both estimates agree
    other = keyed_motion([{}, {"shoulder_flex": 0.7}, {}], [0.0, 0.9, 2.0])
    out = only("tempo", other, t)
    assert out.duration == pytest.approx(1.5 * other.duration, rel=1e-6)
    assert only("tempo", other, t, intensity=0.5).duration == pytest.approx(
        1.5**0.5 * other.duration, rel=1e-6)


def test_tempo_from_periods_ignores_the_number_of_repetitions():
    """The emotional take waves twice as often at the same pace: twice the duration, the same
    period length. `take` reads 2, `periods` 1, `both` (the default) their geometric mean."""
    up = {"shoulder_flex": 0.9, "elbow_flex": 1.2}
    out = {**up, "elbow_flex": 0.6}
    neutral = keyed_motion([{}, up, out, up, {}], [0.0, 0.6, 1.1, 1.6, 2.2])
    twice = keyed_motion([{}, up, out, up, out, up, out, up, {}],
                         [0.0, 0.6, 1.1, 1.6, 2.1, 2.6, 3.1, 3.6, 4.2])
    ratios = {source: learn(neutral, twice, name="more",
                            settings=LearnSettings(tempo_source=source)).components["tempo"].ratio
              for source in ("take", "periods", "both")}
    assert ratios["take"] == pytest.approx(twice.duration / neutral.duration)
    # 8 periods in 4.2 s against 4 in 2.2 s: the same strokes, only the rest moves are not doubled
    assert ratios["periods"] == pytest.approx((4.2 / 8) / (2.2 / 4), rel=1e-6)
    assert ratios["both"] == pytest.approx(np.sqrt(ratios["take"] * ratios["periods"]))


def test_a_hold_is_timed_on_its_own():
    """The emotional take holds twice as long at the top and moves at the same pace."""
    up = {"shoulder_flex": 0.9, "elbow_flex": 1.0}
    neutral = keyed_motion([{}, up, up, {}], [0.0, 1.0, 1.5, 2.5])
    emotional = keyed_motion([{}, up, up, {}], [0.0, 1.0, 2.0, 3.0])
    t = learn(neutral, emotional, name="lingering")
    c = t.components["holds"]
    assert c.move_ratio == pytest.approx(1.0, abs=0.05)
    assert c.hold_ratio == pytest.approx(2.0, rel=0.15)
    out = only("holds", neutral, t, parts=())
    before, after, wanted = (holds.timing(wrist_speed(m), m.times)
                             for m in (neutral, out, emotional))
    assert after.held == pytest.approx(wanted.held, rel=0.1)  # the hold doubled
    assert after.moving == pytest.approx(before.moving, rel=0.1)  # the moves did not


def test_posture_of_a_pure_offset_is_exact_and_ramped():
    motion = swing(KEYS)
    t = learn(motion, shifted(motion, STERNUM, 0.15), name="slump")
    offset = t.components["posture"].offset
    assert offset[STERNUM] == pytest.approx(0.15, abs=1e-9)
    assert np.allclose(np.delete(offset, STERNUM), 0, atol=1e-9)
    out = only("posture", motion, t, parts=())
    delta = out.positions - motion.positions
    assert np.allclose(delta[[0, -1]], 0)  # starts and ends where it did
    assert delta[len(delta) // 2, STERNUM] == pytest.approx(0.15)
    assert np.allclose(np.delete(delta, STERNUM, axis=1), 0)


def test_phase_of_a_pure_lag_is_learned_and_applied():
    """The wrist moves 0.2 s behind the shoulder in the emotional take, in step in the neutral."""
    times = np.linspace(0, 4, 401)
    bump = lambda t: np.exp(-((t - 2.0) / 0.35) ** 2)  # noqa: E731
    rest = load_arm().rest_pose()

    def take(lag: float) -> Trajectory:
        q = np.tile(rest, (len(times), 1))
        q[:, JOINTS.index("shoulder_flex")] += 0.8 * bump(times)
        for j in CATEGORY_INDEX["wrist"]:
            q[:, j] += 0.3 * bump(times - lag)
        return Trajectory(times, q)

    t = learn(take(0.0), take(0.2), name="lagging")
    assert t.components["phase"].lag["wrist"] == pytest.approx(0.2 / 4.0, abs=1 / 30 / 4 + 1e-9)
    out = only("phase", take(0.0), t, parts=())
    wrist = CATEGORY_INDEX["wrist"][0]
    assert out.times[np.argmax(out.positions[:, wrist])] == pytest.approx(2.2, abs=0.05)


def test_reach_scales_the_whole_take_excursion():
    motion = swing(KEYS)
    rest = motion.positions[0]
    wide = motion.replace(positions=rest + 1.5 * (motion.positions - rest))
    t = learn(motion, wide, name="wide")
    for c in ("shoulder", "elbow", "wrist"):
        assert t.components["reach"].ratio[c] == pytest.approx(1.5, rel=1e-6)
    out = only("reach", motion, t, parts=())
    assert np.allclose(out.positions, wide.positions, atol=1e-9)


def swing_of(times: np.ndarray, positions: np.ndarray, bounds: np.ndarray) -> np.ndarray:
    """Per category, the mean over periods of the largest chord deviation (the amplitude
    transform's measure, styler.style.amplitude)."""
    return deviations(times, positions, bounds).mean(axis=0)


def wobbly_swing(times: list[float] = KEYS) -> tuple[Trajectory, np.ndarray, np.ndarray]:
    """The swing (through key `times`) with a 3 Hz wobble on every joint, and its basic periods
    (frame indices)."""
    motion = swing(times)
    wobble = 0.02 * np.sin(2 * np.pi * 3 * motion.times)[:, None] \
        * np.random.default_rng(0).uniform(0.5, 1, 9)
    return motion, motion.positions + wobble, np.searchsorted(motion.times, times)


def test_texture_reaches_the_learned_speed_where_it_can():
    motion, wobbly, _ = wobbly_swing()
    for ratio in (1.2, 0.9):
        target = texture.mean_speed(motion.times, wobbly) * ratio
        out, gain = texture.sharpen(motion.times, wobbly, target, 0.3)
        assert (gain > 1) == (ratio > 1)
        assert texture.mean_speed(motion.times, out) == pytest.approx(target, rel=0.03)


@pytest.mark.parametrize("seconds", [3.2, 24.0])  # 321 frames; 2401, searched on every 9th
def test_sharpening_keeps_each_groups_swing_and_smoothing_is_left_as_it_is(seconds):
    motion, wobbly, bounds = wobbly_swing([k * seconds / KEYS[-1] for k in KEYS])
    before = swing_of(motion.times, wobbly, bounds)
    speed = texture.mean_speed(motion.times, wobbly)
    free, free_gain = texture.sharpen(motion.times, wobbly, 1.3 * speed, 0.3)
    kept, gain = texture.sharpen(motion.times, wobbly, 1.3 * speed, 0.3, bounds)
    assert gain == free_gain > 1
    assert np.max(swing_of(motion.times, free, bounds) / before) > 1.02  # the overshoot
    assert swing_of(motion.times, kept, bounds) == pytest.approx(before, rel=1e-9)
    assert np.allclose(kept[[0, -1]], wobbly[[0, -1]], rtol=0, atol=1e-12)  # ends kept
    assert speed < texture.mean_speed(motion.times, kept) < texture.mean_speed(motion.times, free)
    smooth, smooth_gain = texture.sharpen(motion.times, wobbly, 0.85 * speed, 0.3, bounds)
    assert smooth_gain < 1
    assert np.array_equal(smooth, texture.sharpen(motion.times, wobbly, 0.85 * speed, 0.3)[0])


def test_styling_with_texture_keeps_the_swing_of_a_sharpened_gesture():
    motion, wobbly, bounds = wobbly_swing()
    neutral = Trajectory(motion.times, wobbly, boundaries=tuple(KEYS[1:-1]))
    jittery = neutral.replace(positions=motion.positions + 3 * (wobbly - motion.positions))
    t = learn(neutral, jittery, name="jittery")
    assert t.components["texture"].speed_ratio > 1.2
    out = only("texture", neutral, t, parts=())
    assert texture.mean_speed(out.times, out.positions) > 1.1 * texture.mean_speed(
        neutral.times, wobbly)
    assert swing_of(out.times, out.positions, bounds) == pytest.approx(
        swing_of(neutral.times, wobbly, bounds), rel=1e-9)


def test_frame_bounds_are_the_first_frames_reading_each_boundary(monkeypatch):
    """On the input's own frames, its periods; re-timed and resampled, the styled motion's own
    period boundaries (which style maps in time, not in frames)."""
    motion = swing(KEYS)
    bounds = np.searchsorted(motion.times, KEYS)
    at = Styling(motion, bounds, np.zeros(len(motion)), 0.3, load_arm(), motion.times)
    assert np.array_equal(at.frame_bounds(), bounds)
    seen = []
    real = texture.Texture.apply

    def apply(self, value, terms, at):
        seen.append(at.frame_bounds())
        return real(self, value, terms, at)

    monkeypatch.setattr(texture.Texture, "apply", apply)
    slow = learn(motion, swing([1.6 * k for k in KEYS]), name="slow")
    out = style(motion, slow, rate=77.0)
    inner = np.searchsorted(out.times, out.boundaries)  # the first frame at or after each
    assert np.array_equal(seen[-1], np.concatenate(([0], inner, [len(out) - 1])))
    assert out.duration > 1.3 * motion.duration  # re-timed, not only resampled


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_largest_is_the_largest_norm_per_category_and_period(seed):
    rng = np.random.default_rng(seed)
    off = rng.normal(size=(40, len(JOINTS)))
    starts = np.sort(rng.choice(np.arange(1, 40), 4, replace=False))
    starts = np.concatenate(([0], starts))
    ends = np.concatenate((starts[1:], [40]))
    expected = [[np.linalg.norm(off[a:b][:, idx], axis=1).max() for idx in CATEGORY_INDEX.values()]
                for a, b in zip(starts, ends, strict=True)]
    assert np.allclose(largest(off, starts), expected, rtol=1e-12)


@settings(max_examples=30, deadline=None)
@given(st.floats(-4.0, 4.0), st.floats(0.1, 3.0))
def test_saturation_never_leaves_the_range_and_spares_joints_inside(centre, swing_size):
    arm = load_arm()
    u = np.linspace(0, 2 * np.pi, 200)
    q = np.tile(arm.rest_pose(), (len(u), 1))
    q[:, ELBOW] = centre + swing_size * np.sin(u)
    out = saturation.limit(q, arm.lower, arm.upper)
    assert np.all(out >= arm.lower) and np.all(out <= arm.upper)
    assert np.array_equal(np.delete(out, ELBOW, axis=1), np.delete(q, ELBOW, axis=1))
    assert np.all(np.diff(out[:, ELBOW]) * np.diff(q[:, ELBOW]) >= -1e-12)  # order kept


def test_gating_is_one_on_the_learned_gesture_and_floors_far_from_it():
    motion = swing(KEYS)
    d = gating.describe(motion.times, motion.positions)
    assert set(gating.gates(d, d).values()) == {1.0}
    far = shifted(motion, ELBOW, 3.0)
    g = gating.gates(d, gating.describe(far.times, far.positions))
    assert g["elbow"] == pytest.approx(gating.GATE_FLOOR, abs=1e-6)
    assert g["sternum"] == 1.0
    assert gating.GATE_FLOOR < g["arm"] < 1.0


def test_gating_scales_a_component_by_the_similarity():
    motion = swing(KEYS)
    t = learn(motion, shifted(motion, STERNUM, 0.15), name="slump")
    other = shifted(motion, ELBOW, 0.3)
    gate = gating.gates(t.components["gating"], gating.describe(other.times, other.positions))
    out = style(other, t, method="styler", components=["posture", "gating"], parts=())
    mid = len(out) // 2
    change = out.positions[mid, STERNUM] - other.positions[mid, STERNUM]
    assert change == pytest.approx(0.15 * gate["sternum"])


def test_module_helpers_agree_with_their_definitions():
    motion = swing(KEYS)
    held_mask = holds.held(np.zeros(len(motion)), motion.times)
    assert held_mask.all()  # a still wrist holds throughout
    assert posture.ramp(motion.times)[[0, -1]].tolist() == [0.0, 0.0]
    still = reach.spreads(motion.times, np.tile(motion.positions[0], (len(motion), 1)))
    assert max(still.values()) < 1e-12
    assert phase.lags(motion.times, motion.positions)["shoulder"] == 0.0


def test_the_components_run_in_their_declared_order():
    """Listed (and stored) in the registry's order; applied by stage, then rank."""
    assert COMPONENTS == ("tempo", "holds", "posture", "reach", "phase", "texture", "bands",
                          "gating", "saturation")
    assert [c.name for c in pipeline(COMPONENTS)] == [
        "gating", "reach", "posture", "phase", "holds", "tempo", "bands", "texture",
        "saturation"]


class ElbowNudge(Component):
    """A component written only against the interface: the elbow's mean offset, added."""

    name = "nudge"
    stage = Stage.SPATIAL
    rank = 3

    def learn(self, pair):
        shift = pair.emotional.positions[:, ELBOW].mean() - pair.neutral.positions[:, ELBOW].mean()
        return float(shift)

    def apply(self, value, terms, at):
        out = value.copy()
        out[:, ELBOW] += weighted_sum((t.params for t in terms), (t.joints[ELBOW] for t in terms))
        return out

    def to_json(self, params):
        return {"shift": round(params, 9)}

    def from_json(self, doc, source):
        return float(numbers(doc, ("shift",), source, self.field)[0])


def test_a_new_component_is_one_class_and_its_registration(monkeypatch, tmp_path):
    """Registered, it is learned, stored, read back, chosen by name and applied at its weight."""
    monkeypatch.setitem(REGISTRY, "nudge", ElbowNudge())
    motion = swing(KEYS)
    t = learn(motion, shifted(motion, ELBOW, 0.1), name="nudged")
    assert t.components["nudge"] == pytest.approx(0.1)
    back = read_transform(write_transform(t, tmp_path / "nudged.json"))
    assert back.components["nudge"] == pytest.approx(0.1)
    for w in (1.0, 0.5):
        out = style(motion, back, w, components=["nudge"], parts=())
        assert out.metadata["styled"]["components"] == ["nudge"]
        assert np.allclose(out.positions[:, ELBOW] - motion.positions[:, ELBOW], 0.1 * w)
        assert np.array_equal(np.delete(out.positions, ELBOW, axis=1),
                              np.delete(motion.positions, ELBOW, axis=1))
