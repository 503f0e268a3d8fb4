"""Anchors: a gesture's contact poses survive styling exactly, and only near them."""

import json

import numpy as np
import pytest
from conftest import swing

from styler.motion.keyframes import load_gesture
from styler.style import anchors
from styler.style.transform import COMPONENTS, learn, style

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]
REACH = {"shoulder_flex": 0.6, "elbow_flex": 0.5}


def gesture(tmp_path, anchored: bool):
    doc = {"format": "styler.gesture", "version": 1, "name": "touch",
           "description": "touch something in front", "interpolation": "minjerk",
           "keyframes": [{"t": 0.0, "pose": "rest"},
                         {"t": 1.0, "pose": REACH, "hold": 0.3, "anchor": anchored},
                         {"t": 2.5, "pose": "rest"}]}
    path = tmp_path / f"touch-{anchored}.json"
    path.write_text(json.dumps(doc))
    return load_gesture(path)


@pytest.fixture(scope="module")
def wide():
    """A transform that leans the chest and widens the arm's swings."""
    neutral = swing(KEYS)
    q = neutral.positions.copy()
    q[:, 0] += 0.2
    return learn(neutral, neutral.replace(positions=q), name="lean")


def test_an_anchored_key_keeps_its_pose_and_the_rest_still_changes(tmp_path, wide):
    free, pinned = gesture(tmp_path, False), gesture(tmp_path, True)
    assert pinned.metadata["anchors"] == [[1.0, 1.3]]
    out_free = style(free, wide, components=["posture"], parts=())
    out_pinned = style(pinned, wide, components=["posture"], parts=())
    during = (pinned.times >= 1.0) & (pinned.times <= 1.3)
    assert np.abs(out_free.positions[during] - free.positions[during]).max() > 0.05
    assert np.allclose(out_pinned.positions[during], pinned.positions[during], atol=1e-12)
    far = np.abs(pinned.times - 1.15) > 0.15 + anchors.WIDTH
    assert np.allclose(out_pinned.positions[far], out_free.positions[far])


@pytest.fixture(scope="module")
def lively():
    """A transform every component acts on: faster, wider, leaning, lagging, jittery."""
    neutral, fast = swing(KEYS), swing([0.8 * k for k in KEYS])
    q = fast.positions[0] + 1.4 * (fast.positions - fast.positions[0])
    q[:, 0] += 0.2
    q += 0.03 * np.sin(2 * np.pi * 4 * fast.times)[:, None]
    return learn(neutral, fast.replace(positions=q), name="lively")


@pytest.mark.parametrize("components", [[c] for c in COMPONENTS] + [list(COMPONENTS)],
                         ids=[*COMPONENTS, "all"])
def test_the_anchored_pose_is_exact_after_every_component(tmp_path, lively, components):
    """However the motion is re-timed (the paper's speed part too), shaped and textured, it
    passes through the anchored key's pose exactly: the anchors are pinned after every component
    but saturation (which leaves a pose inside the range alone)."""
    pinned = gesture(tmp_path, True)
    pose = pinned.positions[np.argmin(np.abs(pinned.times - 1.15))]  # the held anchored key
    out = style(pinned, lively, components=components)
    exact = np.abs(out.positions - pose).max(axis=1) <= 1e-12
    assert exact.sum() >= 5  # the middle of the anchored hold


def test_the_paper_method_ignores_anchors(tmp_path, wide):
    pinned, free = gesture(tmp_path, True), gesture(tmp_path, False)
    assert np.array_equal(style(pinned, wide, method="paper").positions,
                          style(free, wide, method="paper").positions)


def test_weights_are_one_inside_zero_beyond_and_monotone_between():
    t = np.linspace(0, 4, 401)
    w = anchors.weights(t, [(1.0, 1.5)], width=0.5)
    assert np.all(w[(t >= 1.0) & (t <= 1.5)] == 1.0)
    assert np.all(w[(t <= 0.5) | (t >= 2.0)] == 0.0)
    rise = w[(t >= 0.5) & (t <= 1.0)]
    assert np.all(np.diff(rise) >= 0)


def test_a_bad_anchor_value_names_its_field(tmp_path):
    doc = {"format": "styler.gesture", "version": 1, "name": "x", "description": "x",
           "keyframes": [{"t": 0.0, "pose": "rest"}, {"t": 1.0, "pose": REACH, "anchor": "yes"},
                         {"t": 2.0, "pose": "rest"}]}
    (tmp_path / "x.json").write_text(json.dumps(doc))
    from styler.errors import InputError

    with pytest.raises(InputError, match="true or false") as e:
        load_gesture(tmp_path / "x.json")
    assert e.value.field == "keyframes[1].anchor"
