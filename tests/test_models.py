"""The MJCF model agrees with the servo registry (`models/servos.toml`), every figure of which
names its source, and is read in radians."""

from __future__ import annotations

import dataclasses
import math
import xml.etree.ElementTree as ET

import mujoco
import numpy as np
import pytest

from styler.resources import data_dir
from styler.robot.arm import JOINTS, load_arm
from styler.robot.servos import PWM_LIMIT, SERVOS, TICKS_PER_TURN, Servo, read_registry

REL = 1e-3


@pytest.fixture(scope="module")
def spec_and_model():
    arm = load_arm()
    spec = mujoco.MjSpec.from_file(str(arm.path))
    return arm, spec, arm.model


def _classes(spec) -> dict[str, str]:
    return {j.name: j.classname.name for j in spec.joints}


def test_nine_hinge_joints_in_order(spec_and_model):
    _, _, model = spec_and_model
    assert tuple(model.joint(i).name for i in range(model.njnt)) == JOINTS
    assert all(model.jnt_type[i] == mujoco.mjtJoint.mjJNT_HINGE for i in range(model.njnt))
    assert model.nu == len(JOINTS)


def test_every_joint_class_is_a_registry_servo(spec_and_model):
    _, spec, _ = spec_and_model
    assert set(_classes(spec).values()) <= set(SERVOS)


@pytest.mark.parametrize("joint", JOINTS)
def test_joint_and_actuator_match_registry(spec_and_model, joint):
    _, spec, model = spec_and_model
    s = SERVOS[_classes(spec)[joint]]
    j = model.joint(joint).id
    dof = model.jnt_dofadr[j]
    actuators = [a for a in range(model.nu) if model.actuator_trnid[a, 0] == j]
    assert len(actuators) == 1
    a = actuators[0]
    # kp from the datasheet numbers, computed here from the firmware's PWM law
    kp = s.position_p_gain / 128 * (TICKS_PER_TURN / (2 * math.pi)) / PWM_LIMIT * s.stall_torque
    assert model.actuator_gainprm[a, 0] == pytest.approx(kp, rel=REL)
    assert -model.actuator_biasprm[a, 1] == pytest.approx(kp, rel=REL)
    assert model.actuator_biasprm[a, 2] == 0.0  # no derivative gain: damping is the back-EMF
    assert model.actuator_forcelimited[a]
    assert model.actuator_forcerange[a] == pytest.approx([-s.stall_torque, s.stall_torque],
                                                         rel=REL)
    assert model.dof_armature[dof] == pytest.approx(s.armature, rel=REL)
    no_load = s.no_load_speed_rpm * 2 * math.pi / 60
    assert model.dof_damping[dof] == pytest.approx(s.stall_torque / no_load, rel=REL)
    assert model.dof_frictionloss[dof] == pytest.approx(s.friction, rel=REL)
    assert model.actuator_gear[a, 0] == 1.0


def test_ranges_are_radians_as_written(spec_and_model):
    arm, _, model = spec_and_model
    root = ET.parse(arm.path).getroot()
    compiler = root.find("compiler")
    assert compiler is not None and compiler.get("angle") == "radian"
    written = {j.get("name"): [float(v) for v in j.get("range").split()]
               for j in root.iter("joint") if j.get("name")}
    for name in JOINTS:
        lo, hi = model.jnt_range[model.joint(name).id]
        assert (lo, hi) == pytest.approx(written[name], abs=1e-12)  # not converted from degrees
        assert hi - lo < 2 * np.pi and abs(lo) < 2 * np.pi and abs(hi) < 2 * np.pi
        assert lo < hi
        assert model.jnt_limited[model.joint(name).id]


def test_actuator_ctrlrange_is_the_joint_range(spec_and_model):
    _, _, model = spec_and_model
    for a in range(model.nu):
        j = model.actuator_trnid[a, 0]
        assert model.actuator_ctrlrange[a] == pytest.approx(model.jnt_range[j], abs=1e-12)


SHOULDER = np.array([0.0, -0.16, 0.31])  # m, above the sternum_flex axis, at zero angles
STERNUM_AXIS = np.array([0.0, 0.0, 0.04])  # m, above the pelvis top
UPPER_ARM, FOREARM, HAND = 0.22, 0.175, 0.09  # m: to the elbow, the wrist centre, the hand site


def _down(angle):
    """Unit vector of a link swung forward by `angle` from hanging straight down."""
    return np.array([np.sin(angle), 0.0, -np.cos(angle)])


def _sites(arm, **angles):
    q = np.zeros(len(JOINTS))
    for name, value in angles.items():
        q[JOINTS.index(name)] = value
    return (arm.site_path_mujoco(q[None], "wrist")[0], arm.site_path_mujoco(q[None], "hand")[0])


@pytest.mark.parametrize("lean, flex, elbow, dev", [
    (0.0, 0.0, 0.0, 0.0), (0.0, 1.57, 0.0, 0.0), (0.4, 0.8, 1.2, 0.3), (-0.2, 2.5, 2.0, -0.4),
])
def test_wrist_and_hand_sites_end_the_chain(spec_and_model, lean, flex, elbow, dev):
    """In the sagittal plane the arm is a chain of known lengths: + sternum_flex leans the chest
    forward, + shoulder_flex raises the arm forward, + elbow_flex and + wrist_dev bend forward."""
    arm, _, _ = spec_and_model
    wrist, hand = _sites(arm, sternum_flex=lean, shoulder_flex=flex, elbow_flex=elbow,
                         wrist_dev=dev)
    shoulder = STERNUM_AXIS + np.array([SHOULDER[2] * np.sin(lean), SHOULDER[1],
                                        SHOULDER[2] * np.cos(lean)])
    expected = shoulder + UPPER_ARM * _down(flex - lean) + FOREARM * _down(flex + elbow - lean)
    assert wrist == pytest.approx(expected, abs=1e-9)
    assert hand == pytest.approx(expected + HAND * _down(flex + elbow + dev - lean), abs=1e-9)


def test_wrist_site_is_the_wrist_centre(spec_and_model):
    """The wrist site moves with every joint above the wrist (the elbow bent, so that
    shoulder_rot moves it too) and not with the wrist's own three joints; the hand site swings
    about it at a constant distance."""
    arm, _, _ = spec_and_model
    lower = arm.lower.copy()
    lower[JOINTS.index("elbow_flex")] = 0.5
    wrist_joints = ("wrist_pron", "wrist_flex", "wrist_dev")
    for q in np.random.default_rng(7).uniform(lower, arm.upper, size=(5, len(JOINTS))):
        wrist, hand = _sites(arm, **dict(zip(JOINTS, q, strict=True)))
        for k, name in enumerate(JOINTS):
            moved = q.copy()
            moved[k] = q[k] + 0.2 if q[k] + 0.2 <= arm.upper[k] else q[k] - 0.2
            w, h = _sites(arm, **dict(zip(JOINTS, moved, strict=True)))
            if name in wrist_joints:
                assert w == pytest.approx(wrist, abs=1e-12), name
            else:
                assert np.linalg.norm(w - wrist) > 1e-3, name
            assert np.linalg.norm(h - w) == pytest.approx(HAND, abs=1e-12)
            if name in ("wrist_flex", "wrist_dev"):
                assert np.linalg.norm(h - hand) > 1e-3, name


def test_rest_pose_inside_ranges(spec_and_model):
    arm, _, _ = spec_and_model
    rest = arm.rest_pose()
    assert np.all(rest >= arm.lower) and np.all(rest <= arm.upper)


def test_every_servo_figure_names_its_source():
    fields = {f.name for f in dataclasses.fields(Servo)} - {"name", "sources"}
    for s in SERVOS.values():
        named = [f.strip() for k, _ in s.sources for f in k.split(",")]
        assert sorted(named) == sorted(fields), s.name
        assert all(text and "{" not in text for _, text in s.sources), s.name


def test_a_registry_file_with_a_figure_left_unsourced_is_refused(tmp_path):
    text = (data_dir("models") / "servos.toml").read_text()
    unsourced = text.replace('"friction" = "estimate"\n', "", 1)
    assert unsourced != text
    (tmp_path / "servos.toml").write_text(unsourced)
    with pytest.raises(ValueError, match="XM540-W270"):
        read_registry(tmp_path / "servos.toml")
