"""Warnings about a capture pair before learning: the wrong arm, two actions, swapped takes."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import keyed_motion, minjerk, mocap_dir, swing

from styler.motion.mocap import import_bvh
from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS, load_arm
from styler.style.pair_warnings import pair_warnings

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]


def sweep(ramp: dict[str, float], bump: dict[str, float], duration: float = 2.0) -> Trajectory:
    """One basic period: the `ramp` joints move by their angles (rad) while the `bump` joints
    swing out by theirs and back, away from the chord, the wrist never stopping."""
    t = np.linspace(0.0, duration, round(duration * 100) + 1)
    u = t / duration
    q = np.tile(load_arm().rest_pose(), (len(t), 1))
    for joint, angle in ramp.items():
        q[:, JOINTS.index(joint)] += angle * minjerk(u)
    for joint, angle in bump.items():
        q[:, JOINTS.index(joint)] += angle * np.sin(np.pi * u) ** 2
    return Trajectory(t, q)


def still(duration=3.2):
    """A barely moving arm: a 1 cm sway of the chest."""
    return keyed_motion([{}, {"sternum_flex": 0.01}, {}], [0.0, duration / 2, duration])


def test_a_good_pair_gives_no_warning():
    neutral, slow = swing(KEYS), swing([1.6 * k for k in KEYS])
    assert pair_warnings(neutral, slow, name="sad", others=[still(), still(5.12)],
                         files=["wave_normal.csv", "wave_sad.csv"]) == []


def test_one_take_given_as_both_says_it_changes_nothing():
    take = swing([0.0, 0.6, 1.2, 1.8])
    again = Trajectory(take.times.copy(), take.positions.copy())
    found = pair_warnings(take, again, name="x", files=("a.csv", "a.csv"))
    assert found == ["the neutral and the emotional take are the same motion (a.csv): the "
                     "emotion learned from them changes nothing"]
    slower = take.replace(times=take.times * 1.3)
    assert not any("same motion" in w for w in pair_warnings(take, slower, name="x"))


def test_the_other_arm_moving_says_use_side_left():
    takes = still(), still(4.0)
    others = swing(KEYS), swing([1.25 * k for k in KEYS])
    (warning,) = pair_warnings(*takes, others=others)
    assert warning.startswith("the right arm barely moves (wrist path 0.0")
    assert "while the left moves" in warning and warning.endswith("use --side left")
    assert "use --side right" in pair_warnings(*takes, side="left", others=others)[0]


def test_two_different_actions_are_named_by_the_joints_they_move():
    reach = sweep({"shoulder_flex": 0.9}, {"elbow_flex": 1.0})
    bow = sweep({"sternum_flex": 0.5}, {"sternum_twist": 0.4}, 2.5)
    assert pair_warnings(reach, sweep({"shoulder_flex": 1.1}, {"elbow_flex": 1.3}, 1.6)) == []
    warnings = pair_warnings(reach, bow)
    assert any(w.startswith("the takes move different joints: from neutral to emotional the "
                            "sternum swings") and w.endswith("two different actions?")
               for w in warnings), warnings


def test_swapped_takes_by_tempo_and_by_file_name():
    neutral, fast = swing([1.6 * k for k in KEYS]), swing(KEYS)
    (warning,) = pair_warnings(neutral, fast, name="sad")
    assert warning.startswith("the 'emotional' take is 1.6× faster than the 'neutral' one "
                              "(5.12 s neutral, 3.20 s sad), but sad takes are 1.60–2.28× as "
                              "long as neutral ones")
    assert warning.endswith("swapped?")
    assert pair_warnings(neutral, fast, name="angry") == []  # an angry take may well be faster
    assert pair_warnings(fast, neutral, name="my-angry")[0].startswith(
        "the 'neutral' take is 1.6× faster than the 'emotional' one")
    (by_name,) = pair_warnings(fast, neutral, files=["bye_sad_001.bvh", "bye_normal_001.bvh"])
    assert "bye_normal_001.bvh" in by_name and by_name.endswith("swapped?")


# ---- real captures (STYLER_MOCAP) -----------------------------------------------------------


def take(name: str, side: str = "right"):
    data = mocap_dir()
    (path,) = data.rglob(name)
    return import_bvh(path, side=side)


def other(name: str, side: str = "right"):
    return take(name, "left" if side == "right" else "right")


@pytest.mark.parametrize("side, expected", [("right", "use --side left"), ("left", None)])
def test_a_left_hand_capture_learned_as_a_right_one(side, expected):
    names = ["dataset-2_raise-up-left-hand_normal_001.bvh",
             "dataset-2_raise-up-left-hand_elderly_001.bvh"]
    warnings = pair_warnings(*(take(n, side) for n in names), name="elderly", side=side,
                             others=[other(n, side) for n in names], files=names)
    if expected is None:
        assert warnings == []
    else:
        assert len(warnings) == 1 and warnings[0].endswith(expected)


def test_captures_of_a_wave_and_a_bow_are_two_actions():
    names = ["dataset-1_bye_normal_001.bvh", "dataset-1_bow_tired_001.bvh"]
    warnings = pair_warnings(*(take(n) for n in names), name="tired",
                             others=[other(n) for n in names], files=names)
    assert len(warnings) == 1 and "move different joints" in warnings[0]


def test_captures_of_sad_and_neutral_swapped():
    names = ["dataset-1_bye_sad_001.bvh", "dataset-1_bye_normal_001.bvh"]
    warnings = pair_warnings(*(take(n) for n in names), name="sad",
                             others=[other(n) for n in names], files=names)
    assert len(warnings) == 2 and all(w.endswith("swapped?") for w in warnings)
    assert pair_warnings(*(take(n) for n in reversed(names)), name="sad",
                         others=[other(n) for n in reversed(names)], files=names[::-1]) == []
