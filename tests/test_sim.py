"""Simulated servo playback against servo physics worked out by hand."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest
from conftest import keyed_motion

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.physics.sim import simulate
from styler.robot.arm import JOINTS

J = {name: i for i, name in enumerate(JOINTS)}
G = 9.81


def _servo_numbers(arm, joint):
    s = arm.servos[J[joint]]
    ticks_per_rad = 4096 / (2 * math.pi)
    kp = s.position_p_gain / 128 * ticks_per_rad / 885 * s.stall_torque
    no_load = s.no_load_speed_rpm * 2 * math.pi / 60
    return kp, s.stall_torque / no_load, no_load, s


def _hold(pose, duration):
    t = np.linspace(0.0, duration, round(duration * 100) + 1)
    return Trajectory(t, np.tile(pose, (len(t), 1)))


def _elbow_gravity(arm, elbow: float) -> float:
    """m·g·d·sin θ of everything beyond the elbow, upper arm hanging, wrist straight."""
    model = arm.model
    data = mujoco.MjData(model)
    q = np.zeros(9)
    q[J["elbow_flex"]] = elbow
    data.qpos[arm.qpos_index] = q
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    forearm = model.body("forearm").id
    lever = data.subtree_com[forearm][0] - data.xanchor[model.joint("elbow_flex").id][0]
    return model.body_subtreemass[forearm] * G * lever


def test_servo_sags_by_gravity_over_kp(arm):
    """Holding the forearm horizontal, a P servo settles where kp·error = gravity torque."""
    pose = np.zeros(9)
    pose[J["elbow_flex"]] = math.pi / 2
    kp, _, _, _ = _servo_numbers(arm, "elbow_flex")
    sag = _elbow_gravity(arm, math.pi / 2) / kp
    assert sag > 0.01  # large enough to see
    from_goal = simulate(_hold(pose, 2.0), arm, start=pose)  # starts at the goal and sags
    settled = pose[J["elbow_flex"]] - from_goal.qpos[-1, J["elbow_flex"]]
    # dry friction can hold the joint anywhere within f/kp of the frictionless balance
    assert settled == pytest.approx(sag, abs=0.03 / kp + 1e-3)
    assert np.abs(from_goal.qvel[:20, J["elbow_flex"]]).max() > 0.05  # it visibly fell
    at_rest = simulate(_hold(pose, 1.0), arm)  # default start: the equilibrium itself
    assert np.abs(at_rest.qvel).max() < 1e-3
    assert pose[J["elbow_flex"]] - at_rest.qpos[0, J["elbow_flex"]] == pytest.approx(sag,
                                                                                     rel=0.02)


def test_ramp_lags_by_damping_over_kp_plus_half_a_period(arm):
    """At constant speed v a P servo with back-EMF damping b trails by (b·v + f)/kp; the goal
    held for a control period T trails the ramp by v·T/2 more on average."""
    kp, b, _, s = _servo_numbers(arm, "sternum_twist")
    v = -0.8
    t = np.linspace(0.0, 1.5, 151)
    q = np.tile(arm.rest_pose(), (len(t), 1))
    q[:, J["sternum_twist"]] = 0.6 + v * t
    sim = simulate(Trajectory(t, q), arm, control_rate=100.0, contacts=False)
    window = (sim.times >= 0.6) & (sim.times < 1.4)  # whole control periods, transient over
    error = (sim.qpos - Trajectory(t, q).at(sim.times))[window, J["sternum_twist"]]
    expected = (b * abs(v) + s.friction) / kp + abs(v) * 0.01 / 2  # trailing a falling ramp
    assert error.mean() == pytest.approx(expected, rel=0.03)


def test_slow_motion_tracks_closely(arm):
    slow = keyed_motion([{}, {"sternum_twist": -0.4, "wrist_pron": 0.5}, {}], [0, 2.0, 4.0])
    sim = simulate(slow, arm)
    error = np.abs(sim.qpos - slow.at(sim.times))
    assert error.max() < 0.04
    assert not sim.saturated.any()


def test_step_saturates_and_is_speed_limited(arm):
    """A 0.6 rad goal step: kp·0.6 exceeds stall, so the drive clamps at +τs, and the joint
    cannot beat its no-load speed, so it needs at least 0.6/ω0 to get there."""
    kp, _, no_load, s = _servo_numbers(arm, "sternum_twist")
    assert kp * 0.6 > s.stall_torque
    t = np.linspace(0, 1.0, 101)
    q = np.tile(arm.rest_pose(), (len(t), 1))
    q[:, J["sternum_twist"]] = np.where(t < 0.2, 0.0, -0.6)
    sim = simulate(Trajectory(t, q), arm)
    j = J["sternum_twist"]
    first = np.flatnonzero(sim.goals[:, j] < -0.3)[0]
    assert sim.force[first, j] == pytest.approx(-s.stall_torque)
    assert sim.saturated[first: first + 10, j].all()
    assert np.abs(sim.qvel[:, j]).max() <= no_load * 1.001
    half = 0.5 * 0.6 / no_load
    later = np.searchsorted(sim.times, sim.times[first] + half)
    assert sim.qpos[later, j] > -0.3  # still at most half way
    assert sim.qpos[-1, j] == pytest.approx(-0.6, abs=0.02)


@pytest.mark.parametrize("rate", [100.0, 50.0, 30.0])
def test_goals_change_only_at_control_ticks(arm, rate):
    traj = keyed_motion([{}, {"wrist_pron": 0.8}], [0, 1.0])
    sim = simulate(traj, arm, control_rate=rate)
    changed = np.flatnonzero(np.any(np.diff(sim.goals, axis=0) != 0, axis=1)) + 1
    # each new goal is applied at the first physics step at or after its tick k/rate
    k = np.arange(1, len(changed) + 1)
    assert np.all(sim.times[changed - 1] < k / rate - 1e-9)
    assert np.all(sim.times[changed] >= k / rate - 1e-9)
    assert sim.goals[changed] == pytest.approx(traj.at(k / rate))
    assert np.all(np.diff(changed) >= math.floor(1.0 / rate / sim.timestep))
    assert sim.timestep == arm.model.opt.timestep


def test_forces_are_what_mujoco_computes(arm):
    traj = keyed_motion([{}, {"sternum_twist": -0.4, "wrist_pron": 0.6}], [0, 0.5])
    sim = simulate(traj, arm)
    data = mujoco.MjData(arm.model)
    data.qpos[arm.qpos_index] = sim.qpos[0]
    for i in range(len(sim.times) - 1):
        assert data.qpos[arm.qpos_index] == pytest.approx(sim.qpos[i], abs=1e-12)
        data.ctrl[:] = sim.goals[i]
        mujoco.mj_step(arm.model, data)
        assert data.actuator_force == pytest.approx(sim.force[i], abs=1e-9)


def test_contacts_stop_the_arm_unless_disabled(arm):
    into = keyed_motion([{}, {"sternum_flex": 0.68, "shoulder_flex": 0.8, "elbow_flex": 0.1}],
                        [0, 1.5])
    with_table = simulate(into, arm, hold=0.5)
    without = simulate(into, arm, hold=0.5, contacts=False)
    j = J["shoulder_flex"]
    assert without.qpos[-1, j] == pytest.approx(0.8, abs=0.03)
    top = arm.model.geom("table").pos[2] + arm.model.geom("table").size[2]
    low_free = arm.site_path(without.qpos, "hand")[:, 2].min()
    low_table = arm.site_path(with_table.qpos, "hand")[:, 2].min()
    assert low_free < top  # without contacts the hand centre goes below the table top
    assert low_table > low_free + 0.02  # the table holds the hand up
    assert with_table.times[-1] == pytest.approx(2.0)


def test_bad_arguments(arm):
    traj = _hold(arm.rest_pose(), 0.2)
    with pytest.raises(InputError):
        simulate(traj, arm, control_rate=0.0)
    with pytest.raises(InputError):
        simulate(traj, arm, start=np.zeros(3))
