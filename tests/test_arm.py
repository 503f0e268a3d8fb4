"""The arm: joint order, categories, and forward kinematics from the MuJoCo model."""

import mujoco
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.robot.arm import CATEGORIES, CATEGORY_INDEX, JOINTS, load_arm


def test_joint_order_and_categories():
    assert JOINTS == ("sternum_flex", "sternum_twist", "shoulder_flex", "shoulder_abd",
                      "shoulder_rot", "elbow_flex", "wrist_pron", "wrist_flex", "wrist_dev")
    assert [len(v) for v in CATEGORIES.values()] == [2, 3, 1, 3]
    flat = np.concatenate(list(CATEGORY_INDEX.values()))
    assert sorted(flat.tolist()) == list(range(9))


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 2**31 - 1), st.sampled_from(["wrist", "hand"]))
def test_vectorised_fk_equals_mujoco(seed, site):
    arm = load_arm()
    q = np.random.default_rng(seed).uniform(arm.lower, arm.upper, (50, 9))
    assert np.allclose(arm.site_path(q, site), arm.site_path_mujoco(q, site), atol=1e-12)


def test_sign_conventions():
    """Positive angles move the hand the way the model's header says."""
    arm = load_arm()
    zero = np.zeros((1, 9))

    def hand(**angles):
        q = zero.copy()
        for name, v in angles.items():
            q[0, JOINTS.index(name)] = v
        return arm.site_path(q, "hand")[0]

    rest = hand()
    assert hand(shoulder_flex=0.5)[0] > rest[0]  # forward
    assert hand(shoulder_abd=0.5)[1] < rest[1]  # out to the robot's right (-y)
    assert hand(shoulder_flex=0.3, elbow_flex=1.0)[2] > hand(shoulder_flex=0.3)[2]  # bends up
    chest = arm.site_path(np.array([[0.3] + [0.0] * 8]), "chest")[0]
    assert chest[0] > arm.site_path(zero, "chest")[0, 0]  # the chest leans forward
    assert hand(sternum_twist=0.3)[0] > rest[0]  # right shoulder turns forward when turning left
    assert hand(wrist_flex=0.5)[1] > rest[1]  # toward the palm (medial at rest)
    assert hand(wrist_dev=0.3)[0] > rest[0]  # toward the thumb (forward at rest)


def test_model_ranges_are_radians_and_rest_is_inside():
    arm = load_arm()
    assert np.all(arm.upper - arm.lower < 2 * np.pi)
    rest = arm.rest_pose()
    assert np.all((rest >= arm.lower) & (rest <= arm.upper))
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_index] = rest
    mujoco.mj_forward(arm.model, data)
    assert data.ncon == 0  # the rest pose touches nothing


def test_installed_data_is_found():
    from styler.resources import model_path

    assert model_path().name == "arm9.xml" and model_path().exists()
