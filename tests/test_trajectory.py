"""Trajectory validation and resampling."""

import numpy as np
import pytest
from conftest import swing

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import JOINTS


def test_immutable():
    traj = swing()
    with pytest.raises(ValueError):
        traj.positions[0, 0] = 1.0
    with pytest.raises(AttributeError):
        traj.times = np.zeros(3)  # type: ignore[misc]


@pytest.mark.parametrize(
    ("times", "positions", "field"),
    [
        ([0.0, 1.0, 1.0], np.zeros((3, 9)), "times"),
        ([0.0, 2.0, 1.0], np.zeros((3, 9)), "times"),
        ([0.0], np.zeros((1, 9)), "times"),
        ([[0.0, 1.0]], np.zeros((1, 9)), "times"),  # a row of times, not a list
        ([0.0, 1.0], np.zeros((2, 8)), "positions"),
        ([0.0, np.nan], np.zeros((2, 9)), "times"),
        ([0.0, 1.0, np.inf], np.zeros((3, 9)), "times"),  # increasing, yet not a time
        ([-np.inf, 0.0, 1.0], np.zeros((3, 9)), "times"),
        ([0.0, 1.0], np.array([[0.0] * 9, [0.0] * 8 + [np.nan]]), "wrist_dev"),
        ([0.0, 1.0], np.array([[0.0] * 9, [np.inf] + [0.0] * 8]), "sternum_flex"),
        ([0.0, 1.0], np.array([[0.0] * 5 + [120.0] + [0.0] * 3] * 2), "elbow_flex"),
    ],
)
def test_validation_names_the_field(times, positions, field):
    with pytest.raises(InputError) as e:
        Trajectory(np.array(times), positions)
    assert e.value.field == field


@pytest.mark.parametrize(
    ("times", "positions", "field", "words"),
    [
        ([0.0, True], np.zeros((2, 9)), "times", "true is not a number"),
        (["0", "1"], np.zeros((2, 9)), "times", "'0' is not a number"),
        ([0.0, 1.0], [[False] * 9, [0.0] * 9], "positions", "false is not a number"),
        ([0.0, 1.0], np.full((2, 9), "0.1"), "positions", "array of strings"),
    ],
)
def test_a_bool_or_a_string_is_no_number(times, positions, field, words):
    """NumPy reads True as 1 and "0.1" as 0.1: refused instead, naming what was given."""
    with pytest.raises(InputError, match=words) as e:
        Trajectory(times, positions)
    assert e.value.field == field
    with pytest.raises(InputError, match="boundaries"):
        Trajectory([0.0, 1.0, 2.0], np.zeros((3, 9)), boundaries=[True])


def test_joint_names_must_be_the_models():
    with pytest.raises(InputError, match="joints"):
        Trajectory(np.array([0.0, 1.0]), np.zeros((2, 9)), joints=tuple(reversed(JOINTS)))


def test_boundaries_inside():
    with pytest.raises(InputError, match="boundaries"):
        Trajectory(np.array([0.0, 1.0]), np.zeros((2, 9)), boundaries=(1.5,))


def test_resample_is_smooth_and_exact_on_polynomials():
    t = np.linspace(0, 2, 21)
    q = np.zeros((21, 9))
    q[:, 5] = 0.1 * t**3 - 0.2 * t**2 + 0.3
    traj = Trajectory(t, q)
    fine = traj.resample(250)
    assert len(fine) == 501 and fine.rate == pytest.approx(250)
    assert np.allclose(fine.positions[:, 5], 0.1 * fine.times**3 - 0.2 * fine.times**2 + 0.3)
    assert fine.times[0] == 0.0 and fine.times[-1] == 2.0


def test_shift_to_zero():
    traj = Trajectory(np.array([1.0, 2.0, 3.0]), np.zeros((3, 9)), boundaries=(2.0,),
                      metadata={"markers": [["tap", 2.5]], "anchors": [[1.5, 2.0]]})
    z = traj.shifted_to_zero()
    assert z.times[0] == 0.0 and z.boundaries == (1.0,)
    assert z.metadata["markers"] == [["tap", 1.5]] and z.metadata["anchors"] == [[0.5, 1.0]]


@pytest.mark.parametrize("t", [0.5, 3.5])
def test_a_marker_outside_the_motion_is_refused(t):
    with pytest.raises(InputError) as e:
        Trajectory(np.array([1.0, 2.0, 3.0]), np.zeros((3, 9)), metadata={"markers": [["tap", t]]})
    assert e.value.field == "metadata.markers" and "'tap'" in str(e.value.message)


@pytest.mark.parametrize("rate", [0.0, -5.0, np.nan, 1e9])
def test_resample_refuses_rates_out_of_range(rate):
    with pytest.raises(InputError) as e:
        swing().resample(rate)
    assert e.value.field == "rate"
