"""The styler.gesture keyframe format and its compiler (styler.motion.keyframes)."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.errors import InputError
from styler.motion.keyframes import (
    GestureSpec,
    Keyframe,
    compile_keyframes,
    evaluate_keyframes,
    gesture_spec_to_dict,
    load_gesture,
    read_gesture_spec,
    write_gesture_spec,
)
from styler.robot.arm import JOINTS, load_arm

ARM = load_arm()
REST = ARM.rest_pose()
J = {name: i for i, name in enumerate(JOINTS)}


def doc(**changes) -> dict:
    """A valid gesture document: rest, a raised forearm (held), a second pose, rest."""
    d = {
        "format": "styler.gesture",
        "version": 1,
        "name": "lift",
        "description": "lift the forearm twice",
        "rate": 100,
        "interpolation": "minjerk",
        "keyframes": [
            {"t": 0.0, "pose": "rest"},
            {"t": 0.8, "pose": {"shoulder_flex": 0.5, "elbow_flex": 1.5}, "hold": 0.2},
            {"t": 1.5, "pose": {"elbow_flex": 1.0, "wrist_flex": 0.3}},
            {"t": 2.4, "pose": "rest"},
        ],
        "boundaries": [0.8, 1.5],
    }
    d.update(changes)
    return d


def write(tmp_path: Path, data, name: str = "g.json") -> Path:
    path = tmp_path / name
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def spec_of(keys, interpolation="minjerk", rate=100.0) -> GestureSpec:
    """A spec from (t, {joint: rad}, hold) triples, unnamed joints at rest."""
    frames = []
    for t, pose, hold in keys:
        q = REST.copy()
        for name, v in pose.items():
            q[J[name]] = v
        frames.append(Keyframe(t=t, pose=tuple(q), hold=hold))
    return GestureSpec(name="s", description="d", keyframes=tuple(frames),
                       interpolation=interpolation, rate=rate)


# --- errors -----------------------------------------------------------------------------------


def _with(mutate):
    d = doc()
    mutate(d)
    return d


def _set_key(i, **fields):
    return lambda d: d["keyframes"][i].update(fields)


def _del_key(i, field):
    return lambda d: d["keyframes"][i].pop(field)


ERRORS = {
    "unknown joint": (_set_key(1, pose={"elbow_flx": 1.0}), "keyframes[1].pose.elbow_flx",
                      "elbow_flex"),
    "equal times": (_set_key(2, t=0.8), "keyframes[2].t", "increase"),
    "decreasing times": (_set_key(2, t=0.5), "keyframes[2].t", "increase"),
    "time inside the previous hold": (_set_key(2, t=0.9), "keyframes[2].t", "held until 1"),
    "missing t": (_del_key(1, "t"), "keyframes[1].t", "missing"),
    "missing pose": (_del_key(1, "pose"), "keyframes[1].pose", "missing"),
    "missing name": (lambda d: d.pop("name"), "name", "missing"),
    "missing description": (lambda d: d.pop("description"), "description", "missing"),
    "missing keyframes": (lambda d: d.pop("keyframes"), "keyframes", "missing"),
    "missing version": (lambda d: d.pop("version"), "version", "missing"),
    "missing format": (lambda d: d.pop("format"), "format", "missing"),
    "unknown interpolation": (lambda d: d.update(interpolation="cubic"), "interpolation",
                              "minjerk"),
    "wrong version": (lambda d: d.update(version=2), "version", "not supported"),
    "version as text": (lambda d: d.update(version="1"), "version", "not supported"),
    "wrong format": (lambda d: d.update(format="styler.trajectory"), "format", "styler.gesture"),
    "unknown field": (lambda d: d.update(boundries=[1.0]), "boundries", "valid fields"),
    "unknown keyframe field": (_set_key(1, hlod=0.2), "keyframes[1].hlod", "valid keyframe"),
    "both pose and deg": (_set_key(1, deg={"elbow_flex": 80}), "keyframes[1]", "not both"),
    "negative hold": (_set_key(1, hold=-0.1), "keyframes[1].hold", "≥ 0"),
    "boolean time": (_set_key(1, t=True), "keyframes[1].t", "number"),
    "pose as text": (_set_key(1, pose="ready"), "keyframes[1].pose", "rest"),
    "first key not at 0": (_set_key(0, t=0.1), "keyframes[0].t", "t = 0"),
    "not starting at rest": (_set_key(0, pose={"elbow_flex": 0.5}), "keyframes[0].pose",
                             "start at the rest pose"),
    "not ending at rest": (_set_key(3, pose={"elbow_flex": 0.5}), "keyframes[3].pose",
                           "end at the rest pose"),
    "boundary outside": (lambda d: d.update(boundaries=[0.8, 2.4]), "boundaries[1]", "inside"),
    "boundaries not increasing": (lambda d: d.update(boundaries=[1.5, 0.8]), "boundaries[1]",
                                  "increase"),
    "one keyframe": (lambda d: d.update(keyframes=[{"t": 0.0, "pose": "rest"}]), "keyframes",
                     "at least 2"),
    "zero rate": (lambda d: d.update(rate=0), "rate", "Hz"),
    "rate beyond any servo's": (lambda d: d.update(rate=1e9), "rate", "1000] Hz"),
    "a last time in milliseconds": (_set_key(3, t=2400.0 * 1000), "keyframes",
                                    "orders of magnitude"),  # refused before it is sampled
    "description on two lines": (lambda d: d.update(description="a\nb"), "description",
                                 "one line"),
}


@pytest.mark.parametrize("case", list(ERRORS))
def test_bad_file_names_file_field_and_problem(tmp_path, case):
    mutate, field, words = ERRORS[case]
    path = write(tmp_path, _with(mutate))
    with pytest.raises(InputError) as err:
        load_gesture(path)
    assert err.value.source == str(path)
    assert err.value.field == field
    assert words in err.value.problem
    assert str(path) in str(err.value) and field in str(err.value)


@pytest.mark.parametrize("joint", ["elbow_flex", "shoulder_rot", "wrist_dev"])
@pytest.mark.parametrize("side", ["lower", "upper"])
def test_pose_outside_the_models_range_is_an_error(tmp_path, joint, side):
    j = J[joint]
    limit = getattr(ARM, side)[j]
    beyond = limit + (0.01 if side == "upper" else -0.01)
    inside = limit - (0.01 if side == "upper" else -0.01)
    ok = write(tmp_path, _with(_set_key(1, pose={joint: inside})), "ok.json")
    assert load_gesture(ok).positions[:, j].max() <= ARM.upper[j]
    path = write(tmp_path, _with(_set_key(1, pose={joint: beyond})))
    with pytest.raises(InputError) as err:
        read_gesture_spec(path)
    assert err.value.field == f"keyframes[1].pose.{joint}"
    assert "range" in err.value.problem and "arm9.xml" in err.value.problem
    data = doc()
    data["keyframes"][1] = {"t": 0.8, "deg": {joint: math.degrees(beyond)}}
    deg = write(tmp_path, data, "deg.json")
    with pytest.raises(InputError) as err:
        read_gesture_spec(deg)
    assert err.value.field == f"keyframes[1].deg.{joint}"


def test_invalid_json_and_missing_file_name_the_file(tmp_path):
    path = write(tmp_path, '{"format": "styler.gesture", "version": 1,')
    with pytest.raises(InputError) as err:
        load_gesture(path)
    assert err.value.source == str(path) and "JSON" in err.value.problem
    with pytest.raises(InputError) as err:
        load_gesture(tmp_path / "absent.json")
    assert err.value.source == str(tmp_path / "absent.json")


def test_spec_built_in_code_is_checked_too():
    bad = spec_of([(0.0, {}, None), (1.0, {"elbow_flex": 9.0}, None), (2.0, {}, None)])
    with pytest.raises(InputError) as err:
        compile_keyframes(bad)
    assert err.value.field == "keyframes[1].pose.elbow_flex"


# --- reading ----------------------------------------------------------------------------------


def test_rest_and_omitted_joints(tmp_path):
    spec = read_gesture_spec(write(tmp_path, doc()))
    poses = np.array([k.pose for k in spec.keyframes])
    np.testing.assert_array_equal(poses[0], REST)
    np.testing.assert_array_equal(poses[3], REST)
    # key 1 names two joints, the others stay at rest
    expected1 = REST.copy()
    expected1[[J["shoulder_flex"], J["elbow_flex"]]] = [0.5, 1.5]
    np.testing.assert_array_equal(poses[1], expected1)
    # key 2 keeps key 1's shoulder_flex and changes the elbow and wrist
    expected2 = expected1.copy()
    expected2[[J["elbow_flex"], J["wrist_flex"]]] = [1.0, 0.3]
    np.testing.assert_array_equal(poses[2], expected2)
    assert spec.keyframes[1].hold == 0.2 and spec.keyframes[2].hold is None
    assert spec.duration == pytest.approx(2.4)


def test_load_gesture_metadata_and_boundaries(tmp_path):
    path = write(tmp_path, doc())
    traj = load_gesture(path)
    assert traj.metadata["name"] == "lift"
    assert traj.metadata["description"] == "lift the forearm twice"
    assert traj.metadata["source"] == str(path)
    assert traj.boundaries == (0.8, 1.5)
    assert traj.times[0] == 0.0 and traj.times[-1] == pytest.approx(2.4)
    assert traj.rate == pytest.approx(100.0)
    np.testing.assert_array_equal(traj.positions[0], REST)
    np.testing.assert_allclose(traj.positions[-1], REST, atol=1e-12)
    json.dumps(dict(traj.metadata))  # metadata is plain JSON, for the trajectory writers


def test_degrees_and_radians_give_the_same_trajectory(tmp_path):
    rad = doc()
    deg = copy.deepcopy(rad)
    for key in deg["keyframes"]:
        if isinstance(key["pose"], dict):
            key["deg"] = {j: math.degrees(v) for j, v in key.pop("pose").items()}
    a = load_gesture(write(tmp_path, rad, "rad.json"))
    b = load_gesture(write(tmp_path, deg, "deg.json"))
    np.testing.assert_allclose(a.positions, b.positions, atol=1e-12)


@st.composite
def specs(draw):
    n = draw(st.integers(1, 4))
    steps = draw(st.lists(st.floats(0.2, 1.5), min_size=n + 1, max_size=n + 1))
    holds = draw(st.lists(st.one_of(st.none(), st.floats(0.0, 0.5)), min_size=n, max_size=n))
    keys = [Keyframe(0.0, tuple(REST), draw(st.one_of(st.none(), st.floats(0.0, 0.5))))]
    for i in range(n + 1):
        t = round(keys[-1].until + steps[i], 6)
        if i == n:
            keys.append(Keyframe(t, tuple(REST), None))
            break
        pose = draw(st.lists(st.floats(0.0, 1.0), min_size=9, max_size=9))
        q = ARM.lower + np.array(pose) * (ARM.upper - ARM.lower)
        keys.append(Keyframe(t, tuple(float(v) for v in q), holds[i]))
    interp = draw(st.sampled_from(["minjerk", "spline"]))
    bounds = None
    if draw(st.booleans()):
        bounds = (round(keys[1].t, 6),)
    return GestureSpec("g", "random", tuple(keys), interp, draw(st.sampled_from([50.0, 100.0])),
                       bounds)


@settings(max_examples=40, deadline=None)
@given(spec=specs())
def test_round_trip(tmp_path_factory, spec):
    path = tmp_path_factory.mktemp("rt") / "g.json"
    write_gesture_spec(spec, path)
    back = read_gesture_spec(path)
    assert back == spec
    assert back.source == str(path)
    # written keys list only what changed from the previous key, rest as "rest"
    written = gesture_spec_to_dict(spec)["keyframes"]
    assert written[0]["pose"] == "rest" and written[-1]["pose"] == "rest"


# --- the curves -------------------------------------------------------------------------------


def _minjerk(u):
    return 10 * u**3 - 15 * u**4 + 6 * u**5


def test_minjerk_segments_are_minimum_jerk_moves_between_keys():
    e = J["elbow_flex"]
    spec = spec_of([(0.0, {}, None), (1.0, {"elbow_flex": 1.55}, 0.5), (2.5, {}, None)])
    traj = compile_keyframes(spec)
    t, q = traj.times, traj.positions
    # every sample is the analytic minimum-jerk blend between the keys
    u1 = np.clip(t / 1.0, 0, 1)
    u2 = np.clip((t - 1.5) / 1.0, 0, 1)
    expected = REST[e] + (1.55 - REST[e]) * (_minjerk(u1) - _minjerk(u2))
    np.testing.assert_allclose(q[:, e], expected, atol=1e-12)
    others = np.delete(np.arange(9), e)
    np.testing.assert_allclose(q[:, others], np.tile(REST[others], (len(t), 1)), atol=1e-15)


@pytest.mark.parametrize("interpolation", ["minjerk", "spline"])
def test_keys_are_hit_exactly(interpolation):
    keys = [(0.0, {}, None), (0.6, {"shoulder_flex": 0.6, "elbow_flex": 1.2}, None),
            (1.3, {"shoulder_flex": 0.9, "elbow_flex": 1.6, "wrist_pron": -0.5}, 0.3),
            (2.2, {"shoulder_flex": 0.4, "elbow_flex": 1.0}, None), (3.0, {}, None)]
    spec = spec_of(keys, interpolation)
    traj = compile_keyframes(spec)
    for key in spec.keyframes:
        k = round(key.t * 100)
        assert traj.times[k] == pytest.approx(key.t, abs=1e-12)
        np.testing.assert_allclose(traj.positions[k], key.pose, atol=1e-12)
    held = (traj.times >= 1.3 - 1e-9) & (traj.times <= 1.6 + 1e-9)
    np.testing.assert_allclose(traj.positions[held], np.tile(spec.keyframes[2].pose,
                                                             (held.sum(), 1)), atol=1e-12)


def _contact_order(spec, t0, side):
    """How fast the curve leaves its value at t0: deviation(ε)/deviation(ε/2) ≈ 2^order."""
    eps = np.array([2e-3, 1e-3])
    q0 = evaluate_keyframes(spec, [t0])[0]
    dev = np.abs(evaluate_keyframes(spec, t0 + side * eps) - q0).max(axis=1)
    return np.log2(dev[0] / dev[1])


def test_minjerk_stops_at_every_key_with_zero_velocity_and_acceleration():
    keys = [(0.0, {}, None), (0.7, {"shoulder_flex": 0.8, "elbow_flex": 1.2}, None),
            (1.4, {"shoulder_flex": 1.0, "elbow_flex": 1.6}, None), (2.4, {}, None)]
    spec = spec_of(keys, "minjerk")
    for key in spec.keyframes:
        for side in (-1, 1):
            if 0.0 <= key.t + side * 1e-3 <= 2.4:
                # zero velocity and acceleration: the deviation grows like ε³
                assert _contact_order(spec, key.t, side) == pytest.approx(3.0, abs=0.05)


def test_spline_passes_keys_without_stopping_and_stops_at_the_ends():
    # elbow and shoulder rise monotonically through the middle key: a spline keeps moving there
    keys = [(0.0, {}, None), (0.7, {"shoulder_flex": 0.5, "elbow_flex": 1.0}, None),
            (1.4, {"shoulder_flex": 1.0, "elbow_flex": 1.6}, None), (2.4, {}, None)]
    spec = spec_of(keys, "spline")
    assert _contact_order(spec, 0.7, 1) == pytest.approx(1.0, abs=0.05)
    assert _contact_order(spec, 0.0, 1) == pytest.approx(3.0, abs=0.05)
    assert _contact_order(spec, 2.4, -1) == pytest.approx(3.0, abs=0.05)
    traj = compile_keyframes(spec)
    v = np.gradient(traj.positions, traj.times, axis=0)
    assert np.abs(v[[0, -1]]).max() < 0.01 * np.abs(v).max()  # one frame from rest: ~jerk·dt²
    assert v[70, J["elbow_flex"]] > 0.5  # moving through the key at 0.7 s
    # C²: the acceleration jump across the key it passes vanishes with the stencil width h
    def jump(h):
        q = evaluate_keyframes(spec, 0.7 + h * np.arange(-3, 4))
        return np.abs((q[0] - 2 * q[1] + q[2]) - (q[4] - 2 * q[5] + q[6])).max() / h**2

    assert jump(1e-4) < 0.2 * jump(1e-3)


def test_spline_turns_back_at_a_key_without_overshooting():
    keys = [(0.0, {}, None), (0.8, {"elbow_flex": 1.8}, None), (1.6, {"elbow_flex": 1.0}, None),
            (2.4, {"elbow_flex": 1.7}, None), (3.4, {}, None)]
    traj = compile_keyframes(spec_of(keys, "spline"))
    e = traj.positions[:, J["elbow_flex"]]
    assert e.max() == pytest.approx(1.8, abs=1e-12)  # the peak is the key, not beyond it
    seg = (traj.times >= 0.8) & (traj.times <= 1.6)
    assert e[seg].min() == pytest.approx(1.0, abs=1e-12)


@settings(max_examples=60, deadline=None)
@given(spec=specs())
def test_every_joint_moves_monotonically_between_keys(spec):
    """Neither interpolation overshoots a key, so keys inside the ranges keep the curve inside."""
    traj = compile_keyframes(spec)
    q = traj.positions
    assert np.all(q >= ARM.lower - 1e-12) and np.all(q <= ARM.upper + 1e-12)
    for a, b in zip(spec.keyframes[:-1], spec.keyframes[1:], strict=True):
        seg = (traj.times >= a.until - 1e-9) & (traj.times <= b.t + 1e-9)
        lo = np.minimum(a.pose, b.pose) - 1e-9
        hi = np.maximum(a.pose, b.pose) + 1e-9
        assert np.all(q[seg] >= lo) and np.all(q[seg] <= hi)
        steps = np.diff(q[seg], axis=0) * np.sign(np.array(b.pose) - a.pose)
        assert np.all(steps >= -1e-9)
    np.testing.assert_allclose(q[0], REST, atol=1e-12)
    np.testing.assert_allclose(q[-1], REST, atol=1e-12)


def test_a_held_key_is_a_stop_in_a_spline():
    moving = [(0.0, {}, None), (0.7, {"elbow_flex": 1.0}, None),
              (1.4, {"elbow_flex": 1.6}, None), (2.4, {}, None)]
    stopped = [moving[0], (0.7, {"elbow_flex": 1.0}, 0.0), *moving[2:]]
    assert _contact_order(spec_of(moving, "spline"), 0.7, 1) == pytest.approx(1.0, abs=0.05)
    assert _contact_order(spec_of(stopped, "spline"), 0.7, 1) == pytest.approx(3.0, abs=0.05)


def test_a_shallow_segment_between_steep_ones_stays_monotone():
    """A long, shallow segment between short, steep ones: Fritsch–Carlson gives both of its keys
    about 2.6× its slope, and a quintic with more than 15/7× at both ends dips back. The cap
    keeps it monotone."""
    keys = [(0.0, {}, None), (0.2, {"elbow_flex": 1.0}, None), (1.2, {"elbow_flex": 1.1}, None),
            (1.4, {"elbow_flex": 1.8}, None), (2.4, {}, None)]
    traj = compile_keyframes(spec_of(keys, "spline", rate=1000.0))
    e = traj.positions[:, J["elbow_flex"]]
    rising = traj.times <= 1.4
    assert np.all(np.diff(e[rising]) >= -1e-12)
