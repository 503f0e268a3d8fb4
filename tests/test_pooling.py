"""Learning from several pairs, tempo per matched stroke, band gains, the posture on the chords,
and tuning by hand (styler.style.pooling, .transform.learn/pool, .components, .tuning)."""

import json

import numpy as np
import pytest
from conftest import keyed_motion, swing
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import butter, sosfiltfilt

from styler.cli.main import main
from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import CATEGORY_INDEX, JOINTS, load_arm
from styler.style import amplitude
from styler.style.components import bands, gating, posture, tempo
from styler.style.pooling import Shrinkage, log_pool, shrink
from styler.style.transform import LearnSettings, learn, pool, style
from styler.style.transform_file import read_transform, write_transform
from styler.style.tuning import angle, tune

STERNUM = JOINTS.index("sternum_flex")
KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]
UP = {"shoulder_flex": 0.9, "elbow_flex": 1.2}
OUT = {**UP, "elbow_flex": 0.6}

values = st.lists(st.floats(-2, 2), min_size=1, max_size=6)


@given(values, st.floats(0, 10))
def test_shrinkage_never_flips_or_grows_a_change(ys, rho):
    y = np.array(ys)
    got = float(shrink(y, rho))
    mean = float(y.mean())
    assert abs(got) <= abs(mean) + 1e-12
    assert got * mean >= 0  # toward no change, never past it


@given(st.floats(-2, 2), st.integers(1, 6))
def test_pairs_that_agree_are_kept_and_opposite_ones_cancel(y, n):
    assert float(shrink(np.full(n, y))) == pytest.approx(y)  # agreement: nothing shrunk
    assert float(shrink(np.array([y, -y]))) == pytest.approx(0.0, abs=1e-12)
    assert float(shrink(np.array([y]), 1.0)) == pytest.approx(y / 2)  # the prior, one pair


def test_disagreeing_pairs_shrink_more_than_agreeing_ones():
    assert abs(float(shrink(np.array([0.5, 0.1])))) < 0.3  # mean 0.3, shrunk by disagreement
    assert float(shrink(np.array([0.31, 0.29]))) == pytest.approx(0.3, rel=0.01)
    assert float(log_pool([2.0, 2.0])) == pytest.approx(2.0)
    assert float(log_pool([2.0, 0.5])) == pytest.approx(1.0)


def test_one_pair_learned_as_a_list_is_the_single_pair_call():
    neutral, slower = swing(KEYS), swing([1.5 * k for k in KEYS])
    a, b = learn(neutral, slower, name="s"), learn([(neutral, slower)], name="s")
    assert a.duration_ratio == b.duration_ratio
    assert a.components["tempo"].ratio == b.components["tempo"].ratio
    assert np.array_equal(a.components["posture"].offset, b.components["posture"].offset)
    assert a.pooling is None  # one pair, no prior: not pooled at all
    with pytest.raises(InputError, match="at least one"):
        learn([], name="none")


def test_pooling_keeps_what_pairs_agree_on_and_drops_what_they_do_not():
    neutral = swing(KEYS)
    slower, faster = swing([1.5 * k for k in KEYS]), swing([k / 1.5 for k in KEYS])
    same = learn([(neutral, slower), (neutral, slower)], name="s")
    assert same.components["tempo"].ratio == pytest.approx(
        learn(neutral, slower, name="s").components["tempo"].ratio)
    assert same.pooling["pairs"] == 2
    split = learn([(neutral, slower), (neutral, faster)], name="s")
    assert split.components["tempo"].ratio == pytest.approx(1.0, abs=1e-9)
    assert split.duration_ratio == pytest.approx(1.0, abs=1e-3)  # shrunk per bin
    out = style(neutral, split)
    assert out.duration == pytest.approx(neutral.duration, rel=1e-3)


def test_a_pooled_transform_gates_by_its_nearest_source(tmp_path):
    near, far = swing(KEYS), keyed_motion([{}, {"shoulder_abd": 1.2}, {}], [0, 1, 2])
    t = learn([(near, near), (far, far)], name="two")
    d = t.components["gating"]
    assert d.mean.shape == (2, len(JOINTS))
    here = gating.describe(far.times, far.positions)
    assert gating.gates(d, here)["arm"] == pytest.approx(1.0)  # the second source matches
    write_transform(t, tmp_path / "two.json")
    back = read_transform(tmp_path / "two.json")
    assert np.allclose(back.components["gating"].spread, d.spread, atol=1e-9)
    assert back.pooling["pairs"] == 2


def test_tempo_per_stroke_ignores_repetitions_and_reads_slower_strokes():
    """Twice the waves at the same pace: 1 per stroke (the take reads 2); the same waves at
    1.5× the time: 1.5."""
    neutral = keyed_motion([{}, UP, OUT, UP, {}], [0.0, 0.6, 1.1, 1.6, 2.2])
    twice = keyed_motion([{}, UP, OUT, UP, OUT, UP, OUT, UP, {}],
                         [0.0, 0.6, 1.1, 1.6, 2.1, 2.6, 3.1, 3.6, 4.2])
    slow = keyed_motion([{}, UP, OUT, UP, {}], [0.0, 0.9, 1.65, 2.4, 3.3])
    stroke = LearnSettings(tempo_source="stroke")
    more = learn(neutral, twice, name="m", settings=stroke).components["tempo"].ratio
    slower = learn(neutral, slow, name="s", settings=stroke).components["tempo"].ratio
    assert more == pytest.approx(1.0, abs=0.15)
    assert slower == pytest.approx(1.5, rel=0.1)
    assert tempo.take_ratio(neutral, twice) == pytest.approx(4.2 / 2.2)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(-0.3, 0.3), min_size=9, max_size=9))
def test_posture_rides_on_the_chords_so_every_swing_keeps_its_amplitude(offset):
    motion = swing(KEYS)
    bounds = np.searchsorted(motion.times, KEYS)
    moved = posture.ramped(motion.times, motion.positions, np.array(offset), bounds)
    before = amplitude.deviations(motion.times, motion.positions, bounds)
    after = amplitude.deviations(motion.times, moved, bounds)
    assert np.allclose(before, after, atol=1e-9)
    assert np.allclose(moved[[0, -1]], motion.positions[[0, -1]])
    mid = np.searchsorted(motion.times, 1.55)
    assert np.allclose(moved[mid] - motion.positions[mid], offset)


def test_band_gains_are_learned_and_leave_the_slow_shape_alone():
    motion = swing(KEYS)
    t = motion.times
    shake = np.zeros_like(motion.positions)
    shake[:, JOINTS.index("elbow_flex")] = 0.05 * np.sin(2 * np.pi * 5.0 * t)
    calm, shaky = Trajectory(t, motion.positions + shake), Trajectory(t, motion.positions
                                                                      + 2 * shake)
    g = bands.Bands().learn(type("P", (), {"neutral": calm, "emotional": shaky})())
    elbow = list(CATEGORY_INDEX).index("elbow")
    assert g.gain[elbow, 2] == pytest.approx(2.0, rel=0.1)  # 4-8 Hz doubled
    assert g.gain[elbow, 0] == pytest.approx(1.0, rel=0.1)  # 1-2 Hz as it was
    tr = learn(calm, shaky, name="shaky")
    out = style(calm, tr, components=["bands"], parts=())
    sos = butter(2, 0.7, fs=100.0, output="sos")
    slow = [sosfiltfilt(sos, x.positions, axis=0) for x in (calm, out)]
    assert out.duration == pytest.approx(calm.duration)
    assert np.abs(out.positions - calm.positions).max() > 0.03  # the shake grew
    assert np.abs(slow[0] - slow[1]).max() < 0.01  # the slow shape barely changed
    same = learn(calm, calm, name="same")
    assert np.allclose(style(calm, same, components=["bands"], parts=()).positions,
                       calm.positions)


def test_tuning_is_applied_ungated_recorded_and_undone_by_its_inverse(tmp_path):
    neutral = swing(KEYS)
    t = learn(neutral, swing([1.2 * k for k in KEYS]), name="s")
    faster = tune(t, tempo=1.5, amplitude={"arm": 1.2}, lean=angle("-3deg"))
    assert faster.provenance.tuning == ("tempo 1.5, amplitude arm=1.2, lean -3deg",)
    assert faster.components["tempo"].ratio == t.components["tempo"].ratio  # learned kept
    far = keyed_motion([{}, {"shoulder_abd": 1.2, "elbow_flex": 1.0}, {}], [0, 1.5, 3.0])
    a, b = style(far, t), style(far, faster)
    assert b.duration == pytest.approx(a.duration / 1.5, rel=1e-6)  # not gated: the full 1.5
    mid_a, mid_b = a.positions[len(a) // 2], b.positions[len(b) // 2]
    assert mid_b[STERNUM] - mid_a[STERNUM] == pytest.approx(np.radians(-3), abs=0.01)
    back = tune(faster, tempo=1 / 1.5, amplitude={"arm": 1 / 1.2}, lean=angle("3deg"))
    assert np.allclose(style(far, back).positions, a.positions, atol=1e-9)
    write_transform(faster, tmp_path / "f.json")
    again = read_transform(tmp_path / "f.json")
    assert again.provenance.tuning == faster.provenance.tuning
    assert np.allclose(style(far, again).positions, b.positions, atol=1e-6)
    with pytest.raises(InputError, match="group"):
        tune(t, amplitude={"leg": 1.1})
    with pytest.raises(InputError, match="positive"):
        tune(t, tempo=0)
    assert angle("0.05") == 0.05 and angle("+2deg") == pytest.approx(np.radians(2))


@pytest.mark.parametrize(
    ("change", "field", "words"),
    [
        ({"tempo": 1e9}, "tempo", "outside [1/4, 4]"),  # its rho rounded to 0 in the file
        ({"tempo": 1e-6}, "tempo", "outside [1/4, 4]"),  # a styled motion lasting days
        ({"tempo": 3.0}, "tempo", "combined"),  # 3 × the 2 tuned before
        ({"amplitude": {"arm": 1e3}}, "amplitude", "arm factor 1000"),
        ({"amplitude": {"arm": 3.0, "all": 2.0}}, "amplitude", "combined"),
        ({"lean": np.radians(100)}, "lean", "within ±1 rad"),
    ],
)
def test_tuning_beyond_the_caps_is_refused_naming_the_option(change, field, words):
    t = tune(learn(swing(KEYS), swing([1.2 * k for k in KEYS]), name="s"), tempo=2.0)
    with pytest.raises(InputError) as e:
        tune(t, **change)
    assert e.value.field == field and words in e.value.problem
    assert tune(t, tempo=2.0).components["tempo"].tuned == 4.0  # up to the cap itself


def test_a_lean_without_a_unit_beyond_the_chests_range_is_taken_for_degrees():
    with pytest.raises(InputError, match="degrees given") as e:
        angle("3")  # 3 rad is 172°
    assert e.value.field == "lean"
    assert angle("-0.5") == -0.5 and angle("3deg") == pytest.approx(np.radians(3))


def test_pooled_shrinkage_prior_applies_to_one_pair_too():
    neutral, slower = swing(KEYS), swing([1.5 * k for k in KEYS])
    single = learn(neutral, slower, name="s")
    shrunk = pool([single], shrinkage=Shrinkage({"tempo": 1.0}))
    assert np.log(shrunk.components["tempo"].ratio) == pytest.approx(
        np.log(single.components["tempo"].ratio) / 2)


def _csv(path, traj: Trajectory):
    rows = ["time," + ",".join(JOINTS)]
    rows += [",".join(f"{v:.9g}" for v in (t, *q)) for t, q in zip(traj.times, traj.positions,
                                                                   strict=True)]
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def test_cli_learns_from_several_pairs_lists_every_source_and_tunes(tmp_path, capsys):
    n1 = _csv(tmp_path / "n1.csv", swing(KEYS))
    e1 = _csv(tmp_path / "e1.csv", swing([1.4 * k for k in KEYS]))
    n2 = _csv(tmp_path / "n2.csv", keyed_motion([{}, UP, OUT, UP, {}], [0, 0.6, 1.1, 1.6, 2.2]))
    e2 = _csv(tmp_path / "e2.csv", keyed_motion([{}, UP, OUT, UP, {}], [0, 0.8, 1.5, 2.2, 3.0]))
    out = tmp_path / "slow.json"
    assert main(["learn", n1, e1, n2, e2, "-o", str(out)]) == 0
    assert "pooled from 2 pairs" in capsys.readouterr().out
    t = read_transform(out)
    assert [s.file for s in t.provenance.sources] == ["n1.csv", "e1.csv", "n2.csv", "e2.csv"]
    assert [s.role for s in t.provenance.sources] == ["neutral", "emotional"] * 2
    assert t.components["tempo"].ratio > 1.2  # both pairs are slower
    stroke = tmp_path / "stroke.json"
    assert main(["learn", n1, e1, "-o", str(stroke), "--tempo-source", "stroke"]) == 0
    assert read_transform(stroke).components["tempo"].source == "stroke"
    assert main(["learn", n1, e1, n2, "-o", str(out)]) != 0  # an odd number of takes
    assert "in pairs" in capsys.readouterr().err
    tuned = tmp_path / "quick.json"
    assert main(["tune", str(out), "--tempo", "1.2", "--amplitude", "arm=1.1", "--lean",
                 "-3deg", "-o", str(tuned)]) == 0
    doc = json.loads(tuned.read_text())
    assert doc["provenance"]["tuning"][0].startswith("tempo 1.2, amplitude arm=1.1, lean -3deg")
    assert "styler tune" in doc["provenance"]["tuning"][0]
    assert doc["components"]["tempo"]["tuned"] == pytest.approx(1.2)


def test_arm_is_loaded_once():
    assert load_arm() is load_arm()
