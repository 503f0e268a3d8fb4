"""The built-in gestures: each compiles, is physically sound on the arm, and does what it says."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cache
from itertools import pairwise
from pathlib import Path

import mujoco
import numpy as np
import pytest
from scipy.signal import find_peaks

from styler.motion.keyframes import load_gesture
from styler.motion.trajectory import Trajectory
from styler.resources import gestures_dir
from styler.robot.arm import JOINTS, load_arm

EXPECTED = ("beckon", "bow", "cheer", "drink", "idle", "knock", "offer", "point", "think", "wave")
ARM = load_arm()
MODEL = ARM.model
J = {name: i for i, name in enumerate(JOINTS)}
LIMB = ("upper_arm", "forearm", "hand")
BODY = ("chest", "head", "pelvis", "table")
MIN_MARGIN = 0.1  # rad from either end of a joint's range
MIN_CLEARANCE = 0.01  # m between the arm and the torso, the head or the table
SPEED_FRACTION = 0.5  # of each servo's no-load speed


def _excluded(a: str, b: str) -> bool:
    """Whether the model excludes contacts between the bodies of geoms a and b."""
    ba, bb = MODEL.geom_bodyid[MODEL.geom(a).id], MODEL.geom_bodyid[MODEL.geom(b).id]
    pairs = {(int(s) >> 16, int(s) & 0xFFFF) for s in MODEL.exclude_signature}
    return (ba, bb) in pairs or (bb, ba) in pairs


PAIRS = (*((a, b) for a in LIMB for b in BODY if not _excluded(a, b)), ("hand", "upper_arm"))


@dataclass(frozen=True)
class Frames:
    """What MuJoCo says about every frame of a gesture."""

    traj: Trajectory
    ncon: np.ndarray  # (n,) contacts at each frame
    clearance: dict[tuple[str, str], np.ndarray]  # (n,) signed distance per geom pair
    hand: np.ndarray  # (n, 3) hand site
    palm: np.ndarray  # (n, 3) palm normal (the hand's +y: it faces the thigh at zero pose)
    head: np.ndarray  # (n, 3) head centre


@cache
def frames(name: str) -> Frames:
    traj = load_gesture(gestures_dir() / f"{name}.json")
    data = mujoco.MjData(MODEL)
    n = len(traj)
    ncon = np.zeros(n, dtype=int)
    clearance = {pair: np.empty(n) for pair in PAIRS}
    hand, palm, head = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    ids = {g: MODEL.geom(g).id for g in (*LIMB, *BODY)}
    for k, q in enumerate(traj.positions):
        data.qpos[ARM.qpos_index] = q
        mujoco.mj_forward(MODEL, data)
        ncon[k] = data.ncon
        for a, b in PAIRS:
            clearance[a, b][k] = mujoco.mj_geomDistance(MODEL, data, ids[a], ids[b], 1.0, None)
        hand[k] = data.site_xpos[MODEL.site("hand").id]
        palm[k] = data.xmat[MODEL.body("hand").id].reshape(3, 3)[:, 1]
        head[k] = data.geom_xpos[ids["head"]]
    return Frames(traj, ncon, clearance, hand, palm, head)


def test_the_library_has_the_gestures():
    names = sorted(p.stem for p in gestures_dir().glob("*.json"))
    assert set(EXPECTED) <= set(names)


@pytest.fixture(params=EXPECTED)
def gesture(request) -> Frames:
    return frames(request.param)


def test_metadata_and_natural_duration(gesture):
    traj = gesture.traj
    assert traj.metadata["name"] == Path(traj.metadata["source"]).stem
    assert traj.metadata["description"]
    assert 2.0 <= traj.duration <= 6.0


def test_starts_and_ends_at_rest(gesture):
    q = gesture.traj.positions
    dt = 1.0 / gesture.traj.rate
    np.testing.assert_allclose(q[0], ARM.rest_pose(), atol=1e-12)
    np.testing.assert_allclose(q[-1], ARM.rest_pose(), atol=1e-12)
    # leaving rest with bounded jerk j covers j·dt³/6 in the first frame: speed ≈ 0
    first = np.abs(q[1] - q[0]) / dt
    last = np.abs(q[-1] - q[-2]) / dt
    assert np.all(first <= _jerk_limit() * dt**2 / 6)
    assert np.all(last <= _jerk_limit() * dt**2 / 6)


def _jerk_limit() -> np.ndarray:
    """Fastest change of acceleration a servo's position loop can follow, per joint (rad/s³).

    The loop (gain kp on the rotor's inertia, the armature) has natural frequency
    ω = √(kp/armature); the largest acceleration the servo can give is its stall torque on the
    rotor alone. Building that acceleration up within one loop time constant 1/ω gives
    τs/armature·ω: a reference with more jerk asks for torque faster than the servo can follow.
    Both figures are upper bounds (the links add inertia), so this bound is generous.
    """
    return np.array([s.stall_torque / s.armature * np.sqrt(s.kp / s.armature)
                     for s in ARM.servos])


def test_smooth(gesture):
    traj = gesture.traj
    dt = 1.0 / traj.rate
    jerk = np.abs(np.diff(traj.positions, 3, axis=0)) / dt**3
    assert np.all(jerk.max(axis=0) < _jerk_limit())


def test_inside_the_joint_ranges_with_margin(gesture):
    q = gesture.traj.positions
    margin = np.minimum(q - ARM.lower, ARM.upper - q).min(axis=0)
    assert np.all(margin >= MIN_MARGIN), dict(zip(JOINTS, margin.round(3), strict=True))


def test_no_collision_at_any_frame(gesture):
    assert gesture.ncon.max() == 0
    worst = {pair: float(c.min()) for pair, c in gesture.clearance.items()}
    assert min(worst.values()) >= MIN_CLEARANCE, worst


def test_peak_joint_speed_under_half_no_load(gesture):
    traj = gesture.traj
    speed = np.abs(np.gradient(traj.positions, traj.times, axis=0)).max(axis=0)
    no_load = np.array([s.no_load_speed for s in ARM.servos])
    assert np.all(speed < SPEED_FRACTION * no_load), dict(zip(JOINTS, (speed / no_load).round(2),
                                                              strict=True))


# --- each gesture does what it says --------------------------------------------------------------


def _peaks(signal: np.ndarray, prominence: float) -> np.ndarray:
    return find_peaks(signal, prominence=prominence)[0]


def _at(f: Frames, t: float) -> int:
    return int(np.argmin(np.abs(f.traj.times - t)))


def test_knock_strikes_three_times_in_front():
    f = frames("knock")
    elbow = f.traj.positions[:, J["elbow_flex"]]
    windups = _peaks(elbow, 0.1)
    strikes = _peaks(-elbow, 0.1)
    assert len(windups) >= 3 and len(strikes) >= 3
    # each strike is a hand thrust forward, in front of the chest and above the shoulder's middle
    for k in strikes:
        before = windups[windups < k]
        assert len(before) and f.hand[k, 0] > f.hand[before[-1], 0] + 0.02
        assert f.hand[k, 0] > 0.25 and f.hand[k, 2] > 0.2


def test_drink_has_four_phases_cup_to_mouth_and_back():
    f = frames("drink")
    bounds = f.traj.boundaries
    assert bounds is not None and len(bounds) == 3
    edges = [f.traj.times[0], *bounds, f.traj.times[-1]]
    for a, b in pairwise(edges):
        seg = f.hand[_at(f, a) : _at(f, b) + 1]
        assert np.linalg.norm(np.diff(seg, axis=0), axis=1).sum() > 0.1  # each phase moves
    grasp, mouth, down = (_at(f, t) for t in bounds)
    for k in (grasp, down):  # hand at the cup: just above the table, in front of the body
        assert f.clearance["hand", "table"][k] < 0.06 and f.hand[k, 0] > 0.2
    # at the mouth: near the head's front, not into it
    assert 0.01 < f.clearance["hand", "head"][mouth] < 0.05
    assert f.hand[mouth, 0] > f.head[mouth, 0]
    assert f.clearance["hand", "head"].min() > 0.01


def test_wave_swings_the_raised_hand():
    f = frames("wave")
    shoulder_z = 0.35
    up = f.hand[:, 2] > shoulder_z + 0.05
    assert up.sum() / f.traj.rate > 1.5
    elbow = np.where(up, f.traj.positions[:, J["elbow_flex"]], np.nan)
    inside = elbow[up]
    assert len(_peaks(inside, 0.2)) >= 2 and len(_peaks(-inside, 0.2)) >= 2


def test_point_holds_a_straight_arm_forward():
    f = frames("point")
    k = int(np.argmax(f.hand[:, 0]))
    assert f.hand[k, 0] > 0.4
    assert f.traj.positions[k, J["elbow_flex"]] < 0.3
    held = f.hand[:, 0] > f.hand[k, 0] - 0.02
    assert held.sum() / f.traj.rate > 0.5


def test_offer_holds_the_palm_up_in_front():
    f = frames("offer")
    out = (f.hand[:, 0] > 0.3) & (f.palm[:, 2] > 0.8)
    assert out.sum() / f.traj.rate > 0.8


def test_beckon_curls_a_palm_up_hand_three_times():
    f = frames("beckon")
    wrist = f.traj.positions[:, J["wrist_flex"]]
    curls, opens = _peaks(wrist, 0.2), _peaks(-wrist, 0.2)
    assert len(curls) >= 3
    assert np.all(f.palm[opens, 2] > 0.8)  # the open hand's palm faces up
    assert np.all(f.palm[curls, 2] > 0.5)  # and the curl turns it toward the body, still up
    assert np.all(f.palm[curls, 0] < f.palm[opens[0], 0] - 0.3)


def test_cheer_raises_the_hand_above_the_head():
    f = frames("cheer")
    top = f.head[:, 2] + MODEL.geom("head").size[0]
    assert (f.hand[:, 2] > top).sum() / f.traj.rate > 0.5


def test_bow_leans_the_chest_forward():
    f = frames("bow")
    assert f.traj.positions[:, J["sternum_flex"]].max() > 0.4
    assert f.head[:, 0].max() - f.head[0, 0] > 0.1


def test_think_brings_the_hand_to_the_chin():
    f = frames("think")
    near = f.clearance["hand", "head"] < 0.05
    below = f.hand[:, 2] < f.head[:, 2]
    assert (near & below).sum() / f.traj.rate > 1.0


def test_idle_is_short_and_subtle():
    f = frames("idle")
    assert f.traj.duration <= 4.0
    assert np.abs(f.traj.positions - ARM.rest_pose()).max() < 0.2
    assert np.linalg.norm(f.hand - f.hand[0], axis=1).max() < 0.08
    assert np.linalg.norm(f.hand - f.hand[0], axis=1).max() > 0.01  # it does move
