"""BVH reading, skeleton forward kinematics and retargeting onto the arm.

Synthetic captures are written here with poses whose robot angles follow from arm9.xml's sign
conventions by hand; real captures (STYLER_MOCAP) are checked against MuJoCo's forward kinematics
of the retargeted angles, so a sign error in the decomposition cannot hide.
"""

from __future__ import annotations

import dataclasses
import hashlib
from functools import cache
from pathlib import Path

import mujoco
import numpy as np
import pytest
from conftest import mocap_dir
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from styler.errors import InputError
from styler.motion.mocap import (
    END_SUFFIX,
    global_transforms,
    import_bvh,
    parse_bvh,
    read_bvh,
    retarget,
)
from styler.robot.arm import JOINTS, load_arm

J = {name: k for k, name in enumerate(JOINTS)}
DEG = np.pi / 180

# --- synthetic captures -----------------------------------------------------------------------
# Y up, facing +Z, the character's left is +X (as in the Bandai Namco files). At zero rotations
# the pose is the robot's zero pose: arms hanging, elbows straight, fingers down; the elbows bend
# about local X, so the palm (the hinge's medial side) faces the body and the thumb points +Z.
SKELETON: dict[str, tuple[str | None, tuple[float, float, float]]] = {
    "Hips": (None, (0.0, 90.0, 0.0)),
    "Spine": ("Hips", (0.0, 10.0, 0.0)),
    "Chest": ("Spine", (0.0, 15.0, 1.0)),
    "Neck": ("Chest", (0.0, 20.0, 0.0)),
    "Shoulder_L": ("Chest", (3.0, 17.0, 0.0)),
    "UpperArm_L": ("Shoulder_L", (14.0, 0.0, 0.0)),
    "LowerArm_L": ("UpperArm_L", (0.0, -28.0, 0.0)),
    "Hand_L": ("LowerArm_L", (0.0, -25.0, 0.0)),
    "Shoulder_R": ("Chest", (-3.0, 17.0, 0.0)),
    "UpperArm_R": ("Shoulder_R", (-14.0, 0.0, 0.0)),
    "LowerArm_R": ("UpperArm_R", (0.0, -28.0, 0.0)),
    "Hand_R": ("LowerArm_R", (0.0, -25.0, 0.0)),
    "UpperLeg_L": ("Hips", (9.0, -5.0, 0.0)),
    "LowerLeg_L": ("UpperLeg_L", (0.0, -42.0, 0.0)),
    "UpperLeg_R": ("Hips", (-9.0, -5.0, 0.0)),
    "LowerLeg_R": ("UpperLeg_R", (0.0, -42.0, 0.0)),
}
END_SITES = {"Neck": (0.0, 10.0, 0.0), "Hand_L": (0.0, -8.0, 0.0), "Hand_R": (0.0, -8.0, 0.0),
             "LowerLeg_L": (0.0, -40.0, 0.0), "LowerLeg_R": (0.0, -40.0, 0.0)}
ZXY = ("Z", "X", "Y")
Pose = dict[str, tuple[float, float, float]]  # joint -> (Z, X, Y) rotation in degrees, R = Rz·Rx·Ry


def bvh_text(frames: list[Pose], order: str = "ZXY", rename: dict[str, str] | None = None,
             scale: dict[str, float] | None = None) -> str:
    """A BVH file of the synthetic skeleton; poses give each joint's Rz·Rx·Ry angles (degrees),
    written in the rotation channel `order` (converted exactly), bone offsets scaled per joint."""
    rename = rename or {}
    scale = scale or {}
    children: dict[str | None, list[str]] = {}
    for name, (parent, _) in SKELETON.items():
        children.setdefault(parent, []).append(name)
    lines: list[str] = ["HIERARCHY"]

    def emit(name: str, depth: int) -> None:
        pad = "\t" * depth
        offset = np.array(SKELETON[name][1]) * scale.get(name, 1.0)
        lines.append(f"{pad}{'ROOT' if depth == 0 else 'JOINT'} {rename.get(name, name)}")
        lines.append(pad + "{")
        lines.append(f"{pad}\tOFFSET {offset[0]:.6f} {offset[1]:.6f} {offset[2]:.6f}")
        rotations = " ".join(f"{a}rotation" for a in order)
        position = "Xposition Yposition Zposition " if depth == 0 else ""
        lines.append(f"{pad}\tCHANNELS {6 if depth == 0 else 3} {position}{rotations}")
        for child in children.get(name, []):
            emit(child, depth + 1)
        if name in END_SITES:
            e = END_SITES[name]
            lines.extend([f"{pad}\tEnd Site", pad + "\t{",
                          f"{pad}\t\tOFFSET {e[0]} {e[1]} {e[2]}", pad + "\t}"])
        lines.append(pad + "}")

    emit("Hips", 0)
    lines += ["MOTION", f"Frames: {len(frames)}", "Frame Time: 0.04"]
    for pose in frames:
        values = list(np.array(SKELETON["Hips"][1]) * scale.get("Hips", 1.0))
        for name in SKELETON:
            zxy = pose.get(name, (0.0, 0.0, 0.0))
            matrix = Rotation.from_euler("ZXY", zxy, degrees=True)
            values += list(matrix.as_euler(order, degrees=True)) if order != "ZXY" else list(zxy)
        lines.append(" ".join(f"{v:.9f}" for v in values))
    return "\n".join(lines) + "\n"


def write(tmp_path: Path, frames: list[Pose], name: str = "pose.bvh", **kw) -> Path:
    path = tmp_path / name
    path.write_text(bvh_text(frames, **kw))
    return path


def motion_to(target: Pose, steps: int = 12) -> list[Pose]:
    """From rest with the elbow bent 90° (so the elbow's axis shows) smoothly to `target`."""
    start: Pose = {"LowerArm_R": (0.0, -90.0, 0.0), "LowerArm_L": (0.0, -90.0, 0.0)}
    joints = set(start) | set(target)
    frames = []
    for u in np.linspace(0.0, 1.0, steps):
        frames.append({j: tuple((1 - u) * np.array(start.get(j, (0, 0, 0)))
                                + u * np.array(target.get(j, (0, 0, 0)))) for j in joints})
    return frames


def mirror(pose: Pose) -> Pose:
    """The pose reflected across the sagittal plane (x → −x), right and left swapped."""
    swap = {"_R": "_L", "_L": "_R"}
    out: Pose = {}
    for name, (z, x, y) in pose.items():
        side = name[-2:]
        out[name[:-2] + swap[side] if side in swap else name] = (-z, x, -y)
    return out


def angles_at_end(tmp_path: Path, target: Pose) -> dict[str, float]:
    q = import_bvh(write(tmp_path, motion_to(target))).positions[-1]
    return {name: float(q[k]) for name, k in J.items()}


def same_angle(a: float, b: float, tol: float = 1e-6) -> bool:
    return abs(np.angle(np.exp(1j * (a - b)))) < tol


# --- parsing and forward kinematics ---------------------------------------------------------


def test_parse_structure(tmp_path):
    bvh = read_bvh(write(tmp_path, [{}, {"Chest": (1.0, 2.0, 3.0)}]))
    assert bvh.names[0] == "Hips" and bvh.parents[0] == -1
    assert bvh.names[bvh.parents[bvh.names.index("Hand_R")]] == "LowerArm_R"
    end = bvh.names.index("Hand_R" + END_SUFFIX)
    assert bvh.channels[end] == () and np.allclose(bvh.offsets[end], END_SITES["Hand_R"])
    assert bvh.motion.shape == (2, 6 + 3 * (len(SKELETON) - 1))
    assert bvh.frame_time == 0.04
    assert bvh.channels[bvh.names.index("Chest")] == ("Zrotation", "Xrotation", "Yrotation")
    assert np.allclose(bvh.motion[1, bvh.columns(bvh.names.index("Chest"))], [1, 2, 3])


def _axis_rotation(axis: str, degrees: float) -> np.ndarray:
    c, s = np.cos(degrees * DEG), np.sin(degrees * DEG)
    return {"X": np.array([[1, 0, 0], [0, c, -s], [0, s, c]]),
            "Y": np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]),
            "Z": np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])}[axis]


def test_forward_kinematics_follows_channel_order_and_position_channels():
    text = """HIERARCHY
ROOT A
{
  OFFSET 1 2 3
  CHANNELS 6 Xposition Yposition Zposition Xrotation Yrotation Zrotation
  JOINT B
  {
    OFFSET 0 5 0
    CHANNELS 4 Yrotation Xposition Zrotation Yposition
    End Site
    {
      OFFSET 0 0 2
    }
  }
}
MOTION
Frames: 1
Frame Time: 0.1
10 20 30 30 -40 50 25 7 -60 9
"""
    bvh = parse_bvh(text, "inline.bvh")
    rot, pos = global_transforms(bvh)
    ra = _axis_rotation("X", 30) @ _axis_rotation("Y", -40) @ _axis_rotation("Z", 50)
    rb = _axis_rotation("Y", 25) @ _axis_rotation("Z", -60)
    assert np.allclose(rot[0, 0], ra) and np.allclose(rot[0, 1], ra @ rb)
    assert np.allclose(pos[0, 0], [10, 20, 30])  # position channels replace the root's OFFSET
    b = np.array([10, 20, 30]) + ra @ np.array([7, 9, 0])  # B: x and y from channels, z offset
    assert np.allclose(pos[0, 1], b)
    assert np.allclose(pos[0, 2], b + ra @ rb @ np.array([0, 0, 2]))


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("", "empty: not a BVH file"),
        ("time,sternum_flex\n0,0.1\n", "not a BVH file: it begins 'time,sternum_flex'"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\n}\n", "MOTION"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0\n}\nMOTION\nFrames: 1\nFrame Time: 0.1\n0\n", "OFFSET"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Wrotation\n}\nMOTION\nFrames: 1\n"
         "Frame Time: 0.1\n0\n", "channels"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\nMOTION\nFrames: 1\n"
         "Frame Time: 0.1\n0\n", "end of the hierarchy"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 2\n"
         "Frame Time: 0.1\n0\n", "1 lines"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xrotation Yrotation\n}\nMOTION\n"
         "Frames: 2\nFrame Time: 0.1\n0 0\n0\n", "frame 1 has 1 values"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\n"
         "Frame Time: 0.1\nabc\n", "not a number"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 1 Xrotation\n}\nMOTION\nFrames: 1\n"
         "Frame Time: -1\n0\n", "frame time"),
        ("HIERARCHY\nROOT A\n{\nOFFSET 0 0 0\nCHANNELS 2 Xposition Xrotation\n}\nMOTION\n"
         "Frames: 2\nFrame Time: 0.1\n1e9 0\n0 1e300\n", "frame 1, A Xrotation: 1e+300°"),
    ],
)
def test_malformed_files_name_the_file(tmp_path, text, words):
    path = tmp_path / "broken.bvh"
    path.write_text(text)
    with pytest.raises(InputError) as e:
        read_bvh(path)
    assert str(path) in str(e.value) and words in str(e.value)
    with pytest.raises(InputError) as e:
        import_bvh(path)
    assert str(path) in str(e.value)


def test_unreadable_file_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match=r"missing\.bvh"):
        import_bvh(tmp_path / "missing.bvh")


# --- retargeting synthetic poses --------------------------------------------------------------


def test_rest_pose_is_the_robot_zero(tmp_path):
    q = angles_at_end(tmp_path, {})
    assert np.allclose(list(q.values()), 0.0, atol=1e-9)


@pytest.mark.parametrize(
    ("target", "expected"),
    [
        ({"UpperArm_R": (0, -90, 0)}, {"shoulder_flex": 90}),  # raised forward
        ({"UpperArm_R": (0, -150, 0)}, {"shoulder_flex": 150}),
        ({"UpperArm_R": (-150, 0, 0)}, {"shoulder_abd": 150}),  # raised sideways overhead
        ({"UpperArm_R": (-40, 0, 0)}, {"shoulder_abd": 40}),
        ({"UpperArm_R": (0, 0, 40), "LowerArm_R": (0, -90, 0)},  # turned inward, elbow bent
         {"shoulder_rot": 40, "elbow_flex": 90}),
        ({"UpperArm_R": (0, -60, 0), "LowerArm_R": (0, -50, 0)},
         {"shoulder_flex": 60, "elbow_flex": 50}),
        ({"Hand_R": (0, 0, 30)}, {"wrist_pron": 30}),  # palm turns backward
        ({"Hand_R": (20, 0, 0)}, {"wrist_flex": 20}),  # toward the palm
        ({"Hand_R": (0, -15, 0)}, {"wrist_dev": 15}),  # toward the thumb
        ({"Chest": (0, 20, 0)}, {"sternum_flex": 20}),  # leans forward, arms follow the chest
        ({"Chest": (0, 0, 25)}, {"sternum_twist": 25}),  # turns to its left
        ({"Chest": (15, 0, 0)}, {}),  # lateral bend: not representable, dropped
    ],
)
def test_known_poses_give_known_angles(tmp_path, target, expected):
    q = angles_at_end(tmp_path, target)
    for name in JOINTS:
        assert same_angle(q[name], expected.get(name, 0.0) * DEG), (name, q[name])


def test_sideways_arm_is_abducted_90_degrees(tmp_path):
    # On the shoulder's singular axis only abd and rot − flex are defined (here 90° and 0).
    q = angles_at_end(tmp_path, {"UpperArm_R": (-90, 0, 0)})
    assert same_angle(q["shoulder_abd"], np.pi / 2)
    assert same_angle(q["shoulder_rot"] - q["shoulder_flex"], 0.0)


def test_elbow_is_the_angle_between_the_bones(tmp_path):
    frames = motion_to({"UpperArm_R": (-35, -70, 20), "LowerArm_R": (5, -80, 10)}, steps=30)
    path = write(tmp_path, frames)
    bvh = read_bvh(path)
    _, pos = global_transforms(bvh)
    idx = bvh.names.index
    upper = pos[:, idx("LowerArm_R")] - pos[:, idx("UpperArm_R")]
    fore = pos[:, idx("Hand_R")] - pos[:, idx("LowerArm_R")]
    cos = np.sum(_unit(upper) * _unit(fore), axis=1)
    assert np.allclose(retarget(bvh)[:, J["elbow_flex"]], np.arccos(np.clip(cos, -1, 1)), atol=1e-7)


GENERIC = [{"Chest": (4.0 * s, 12.0 * s, 18.0 * s), "UpperArm_R": (-30.0 * s, -55.0 * s, 25.0 * s),
            "LowerArm_R": (6.0 * s, -75.0 * s, 0.0), "Hand_R": (15.0 * s, -10.0 * s, 35.0 * s),
            "UpperArm_L": (10.0 * s, -20.0 * s, 0.0)} for s in np.linspace(0, 1, 25)]


def test_left_arm_mirrored_gives_the_right_arms_angles(tmp_path):
    right = import_bvh(write(tmp_path, GENERIC, "right.bvh"))
    left = import_bvh(write(tmp_path, [mirror(p) for p in GENERIC], "left.bvh"), side="left")
    assert left.metadata["side"] == "left"
    assert np.allclose(left.positions, right.positions, atol=1e-7)


@settings(max_examples=10, deadline=None)
@given(st.sampled_from(["XYZ", "YXZ", "ZYX", "XZY", "YZX"]))
def test_channel_order_does_not_matter(tmp_path_factory, order):
    tmp = tmp_path_factory.mktemp("order")
    zxy = import_bvh(write(tmp, GENERIC, "zxy.bvh")).positions
    other = import_bvh(write(tmp, GENERIC, "other.bvh", order=order)).positions
    assert np.allclose(zxy, other, atol=1e-6)


@pytest.mark.parametrize(
    "scale",
    [{name: 1.7 for name in SKELETON}, {"LowerArm_R": 0.5}, {"Hand_R": 3.0, "UpperArm_R": 0.2}],
)
def test_bone_lengths_do_not_matter(tmp_path, scale):
    plain = import_bvh(write(tmp_path, GENERIC, "plain.bvh")).positions
    scaled = import_bvh(write(tmp_path, GENERIC, "scaled.bvh", scale=scale)).positions
    assert np.allclose(plain, scaled, atol=1e-9)


def test_common_joint_names_are_understood(tmp_path):
    names = {"UpperArm_R": "RightArm", "LowerArm_R": "RightForeArm",
             "Hand_R": "mixamorig:RightHand", "UpperArm_L": "LeftArm",
             "UpperLeg_L": "LeftUpLeg", "UpperLeg_R": "RightUpLeg",
             "Chest": "Spine2", "Shoulder_R": "RightShoulder", "Shoulder_L": "LeftShoulder"}
    plain = import_bvh(write(tmp_path, GENERIC, "plain.bvh")).positions
    renamed = import_bvh(write(tmp_path, GENERIC, "renamed.bvh", rename=names))
    assert np.allclose(plain, renamed.positions, atol=1e-12)
    assert renamed.metadata["skeleton"]["chest"] == "Spine2"


def test_missing_joints_are_named(tmp_path):
    path = write(tmp_path, GENERIC, "odd.bvh", rename={"Hand_R": "Paw_R", "Neck": "Throat"})
    with pytest.raises(InputError) as e:
        import_bvh(path)
    message = str(e.value)
    assert "odd.bvh" in message and "right hand" in message and "Hand_R" in message
    assert "neck" in message and "forearm" not in message
    with pytest.raises(InputError, match="neck"):
        import_bvh(path, side="left")


def test_bad_side_is_an_input_error(tmp_path):
    with pytest.raises(InputError, match="side"):
        import_bvh(write(tmp_path, GENERIC), side="middle")  # type: ignore[arg-type]


def test_trajectory_times_and_provenance(tmp_path):
    path = write(tmp_path, GENERIC)
    traj = import_bvh(path)
    assert np.allclose(traj.times, 0.04 * np.arange(len(GENERIC)))
    assert traj.metadata["source"] == "pose.bvh" and traj.metadata["side"] == "right"
    assert traj.metadata["frame_rate"] == pytest.approx(25.0)
    assert traj.metadata["sha256"] == hashlib.sha256(path.read_bytes()).hexdigest()


# --- real captures ----------------------------------------------------------------------------


@cache
def _captures(folder: str) -> list[Path]:
    return sorted(Path(folder).rglob("*.bvh"))


@pytest.fixture(scope="module")
def captures() -> list[Path]:
    files = _captures(str(mocap_dir()))
    if not files:
        pytest.skip(f"no .bvh files under STYLER_MOCAP={mocap_dir()}")
    return files


def _sides(path: Path) -> list[str]:
    return ["right", "left"] if "left-hand" in path.name else ["right"]


def _step(rotations: np.ndarray) -> np.ndarray:
    """Angle turned between consecutive frames, rad."""
    return Rotation.from_matrix(np.swapaxes(rotations[:-1], -1, -2) @ rotations[1:]).magnitude()


def test_every_capture_imports_finite_and_continuous(captures):
    for path in captures:
        bvh = read_bvh(path)
        rot, pos = global_transforms(bvh)
        idx = bvh.names.index
        for side in _sides(path):
            traj = import_bvh(path, side=side)
            q = traj.positions
            assert q.shape == (bvh.frames, 9) and np.all(np.isfinite(q))
            assert np.allclose(np.diff(traj.times), bvh.frame_time) and traj.times[0] == 0
            s = side[0].upper()
            chest_t = np.swapaxes(rot[:, idx("Chest")], -1, -2)
            # A joint step beyond 0.5 rad per frame must be explained by the capture's own
            # segment turning fast (the shoulder amplifies by up to 1/sin 20° near its singular
            # axis, rot adds the arm's twist); a wrap or branch flip (≥ π/2) never is.
            upper = _step(chest_t @ rot[:, idx(f"UpperArm_{s}")])
            groups = {
                "sternum": ([0, 1], _step(np.swapaxes(rot[:, idx("Hips")], -1, -2)
                                          @ rot[:, idx("Chest")])),
                "shoulder": ([2, 3, 4], upper),
                "wrist": ([6, 7, 8], _step(chest_t @ rot[:, idx(f"Hand_{s}")]) + upper
                          + np.abs(np.diff(q[:, 5]))),
            }
            for group, (cols, segment) in groups.items():
                step = np.abs(np.diff(q[:, cols], axis=0)).max(axis=1)
                assert np.all(step < np.pi / 2), (path.name, side, group)
                assert np.all(step <= np.maximum(0.5, 4 * segment)), (path.name, side, group)
            fore = pos[:, idx(f"Hand_{s}")] - pos[:, idx(f"LowerArm_{s}")]
            upper_bone = pos[:, idx(f"LowerArm_{s}")] - pos[:, idx(f"UpperArm_{s}")]
            cos = np.sum(_unit(fore) * _unit(upper_bone), axis=1)
            assert np.allclose(q[:, J["elbow_flex"]], np.arccos(np.clip(cos, -1, 1)), atol=1e-6)


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def _frame(up: np.ndarray, left: np.ndarray) -> np.ndarray:
    """Columns forward, left, up (up kept)."""
    z = _unit(up)
    y = _unit(left - np.sum(left * z, axis=-1, keepdims=True) * z)
    return np.stack([np.cross(y, z), y, z], axis=-1)


def _robot(q: np.ndarray) -> dict[str, np.ndarray]:
    """MuJoCo FK of the arm: directions in the robot's chest frame, chest axes in the world."""
    arm = load_arm()
    model, data = arm.model, mujoco.MjData(arm.model)
    body = {name: model.body(name).id for name in ("chest", "upper_arm", "forearm", "hand")}
    site = {name: model.site(name).id for name in ("wrist", "hand")}
    out: dict[str, list[np.ndarray]] = {k: [] for k in ("upper", "fore", "hand", "palm", "chest")}
    for qk in q:
        data.qpos[arm.qpos_index] = qk
        mujoco.mj_kinematics(model, data)
        chest = data.xmat[body["chest"]].reshape(3, 3).copy()
        hand = data.xmat[body["hand"]].reshape(3, 3)
        out["upper"].append(chest.T @ (data.xpos[body["forearm"]] - data.xpos[body["upper_arm"]]))
        out["fore"].append(chest.T @ (data.site_xpos[site["wrist"]] - data.xpos[body["forearm"]]))
        out["hand"].append(chest.T @ (data.site_xpos[site["hand"]] - data.xpos[body["hand"]]))
        out["palm"].append(chest.T @ hand[:, 1])
        out["chest"].append(chest)
    return {k: np.array(v) for k, v in out.items()}


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.arctan2(np.linalg.norm(np.cross(a, b), axis=-1), np.sum(a * b, axis=-1))


def test_robot_forward_kinematics_reproduces_the_capture(captures):
    """Upper arm, forearm, hand and palm directions in the chest frame, and the chest in the
    pelvis frame: robot (MuJoCo bodies and sites) against capture (BVH joints), per frame.

    Tolerances: exact (1e-4 rad) wherever the arm is at least 20° from the shoulder's axis and
    the elbow bent 15° or more; within 20° of the axis (straight out sideways) the upper arm and
    forearm are off by at most the distance from the axis; with the elbow nearly straight the
    forearm by at most twice the bend (a slightly hyperextended capture elbow bends forward on
    the robot). The hand is always exact (the wrist makes up for the rest); the palm within 1°
    (its axis is estimated as the elbow's hinge, within 0.7° of the dataset's local ±Y). The chest
    is the capture's up axis projected onto the sagittal plane, its forward axis off by no more
    than the lateral bend the robot cannot make.
    """
    chosen = [p for k, p in enumerate(captures) if k % 12 == 0 or "left-hand_active" in p.name]
    for path in chosen:
        bvh = read_bvh(path)
        rot, pos = global_transforms(bvh)
        idx = bvh.names.index
        chest = _frame(pos[:, idx("Neck")] - pos[:, idx("Chest")],
                       pos[:, idx("Shoulder_L")] - pos[:, idx("Shoulder_R")])
        pelvis = _frame(pos[:, idx("Spine")] - pos[:, idx("Hips")],
                        pos[:, idx("UpperLeg_L")] - pos[:, idx("UpperLeg_R")])
        for side in _sides(path):
            s, flip = side[0].upper(), np.array([1.0, -1.0 if side == "left" else 1.0, 1.0])

            def seen(v: np.ndarray, chest=chest, flip=flip) -> np.ndarray:
                return _unit(np.einsum("nba,nb->na", chest, v) * flip)

            bone = -1.0 if side == "right" else 1.0  # the file's hands lie along local ∓X
            capture = {
                "upper": seen(pos[:, idx(f"LowerArm_{s}")] - pos[:, idx(f"UpperArm_{s}")]),
                "fore": seen(pos[:, idx(f"Hand_{s}")] - pos[:, idx(f"LowerArm_{s}")]),
                "hand": seen(rot[:, idx(f"Hand_{s}")] @ np.array([bone, 0.0, 0.0])),
                "palm": seen(rot[:, idx(f"Hand_{s}")] @ np.array([0.0, -bone, 0.0])),
            }
            q = retarget(bvh, side)
            robot = _robot(q)
            err = {k: _angle(_unit(robot[k]), capture[k]) for k in capture}
            reach = np.hypot(capture["upper"][:, 0], capture["upper"][:, 2])
            axis = np.arcsin(np.clip(reach, 0, 1))  # the arm's angle from the shoulder axis
            bend = q[:, J["elbow_flex"]]
            clear = axis >= 20 * DEG
            assert np.all(err["upper"][clear] < 1e-4), path.name
            assert np.all(err["upper"] <= axis + 1e-4), path.name
            allowed = np.where(bend >= 15 * DEG, 1e-4, 2 * bend + 1e-4)
            assert np.all(err["fore"][clear] <= allowed[clear]), path.name
            assert np.all(err["fore"] <= np.maximum(axis, allowed) + 1e-3), path.name
            assert np.all(err["hand"] < 1e-4), path.name
            assert np.all(err["palm"] < 1 * DEG), path.name

            relative = np.swapaxes(pelvis, -1, -2) @ chest
            up, forward = relative[..., 2], relative[..., 0]
            sagittal = _unit(up * [1.0, 0.0, 1.0])
            assert np.allclose(robot["chest"][..., 2], sagittal, atol=1e-9)
            lateral = np.arcsin(np.abs(up[:, 1]))
            forward_error = _angle(robot["chest"][..., 0], forward * flip)
            assert np.all(forward_error <= lateral + 1e-6), path.name


def test_real_bone_lengths_do_not_matter(captures):
    bvh = read_bvh(captures[0])
    positions = np.array([c.endswith("position") for joint in bvh.channels for c in joint])
    lower = bvh.names.index("LowerArm_R")
    one = np.zeros(bvh.motion.shape[1], bool)
    one[bvh.columns(lower)] = positions[bvh.columns(lower)]
    plain = retarget(bvh)
    for factor, columns, offsets in [(1.7, positions, slice(None)), (0.4, one, [lower])]:
        motion = bvh.motion.copy()
        motion[:, columns] *= factor
        offset = bvh.offsets.copy()
        offset[offsets] *= factor
        scaled = dataclasses.replace(bvh, motion=motion, offsets=offset)
        assert np.allclose(retarget(scaled), plain, atol=1e-9)
