"""The physics check against hand-computed physics and trajectories built to pass or fail."""

from __future__ import annotations

import json
import math

import mujoco
import numpy as np
import pytest
from conftest import keyed_motion
from hypothesis import given, settings
from hypothesis import strategies as st

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.physics.check import (
    CheckLimits,
    check,
    format_report,
    required_torques,
)
from styler.robot.arm import JOINTS
from styler.robot.servos import SERVOS

G = 9.81
FAST = CheckLimits(simulate=False)
J = {name: i for i, name in enumerate(JOINTS)}


def _sine(joint: str, centre: float, amplitude: float, omega: float, duration: float,
          base: np.ndarray, rate: float = 100.0) -> Trajectory:
    t = np.linspace(0.0, duration, round(duration * rate) + 1)
    q = np.tile(base, (len(t), 1))
    q[:, J[joint]] = centre + amplitude * np.sin(omega * t)
    return Trajectory(t, q)


def _hold(pose: np.ndarray, duration: float = 2.0, rate: float = 100.0) -> Trajectory:
    t = np.linspace(0.0, duration, round(duration * rate) + 1)
    return Trajectory(t, np.tile(pose, (len(t), 1)))


def _servo(arm, joint: str):
    return arm.servos[J[joint]]


def _chain_origin(model, body: int) -> np.ndarray:
    """Body origin at the all-zero pose, summing body_pos up the tree (all frames unrotated)."""
    p = np.zeros(3)
    while body:
        assert np.allclose(model.body_quat[body], [1, 0, 0, 0])
        p += model.body_pos[body]
        body = model.body_parentid[body]
    return p


def _subtree(model, root: int) -> list[int]:
    return [b for b in range(model.nbody) if _descends(model, b, root)]


def _descends(model, b: int, root: int) -> bool:
    while b:
        if b == root:
            return True
        b = model.body_parentid[b]
    return False


def _elbow_lumped(model):
    """Mass moment Σm·d (kg·m) and inertia Σ(I_yy + m·d²) (kg·m²) about the elbow axis of the
    bodies beyond it, at zero wrist angles (their COMs lie on the forearm axis)."""
    forearm = model.body("forearm").id
    first, inertia = 0.0, 0.0
    origin = _chain_origin(model, forearm)
    for b in _subtree(model, forearm):
        assert np.allclose(model.body_iquat[b], [1, 0, 0, 0])
        com = _chain_origin(model, b) + model.body_ipos[b] - origin
        assert abs(com[0]) < 1e-12 and abs(com[1]) < 1e-12
        d = -com[2]
        first += model.body_mass[b] * d
        inertia += model.body_inertia[b, 1] + model.body_mass[b] * d**2
    return first, inertia


def _twist_inertia(arm, pose) -> float:
    """Inertia (kg·m²) about the vertical sternum_twist axis at `pose`: Σ R·I·Rᵀ + m·r² over the
    bodies the joint carries, from their COM frames (forward kinematics only)."""
    model = arm.model
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_index] = pose
    mujoco.mj_kinematics(model, data)
    axis = data.xanchor[model.joint("sternum_twist").id]
    total = 0.0
    for b in _subtree(model, model.body("chest").id):
        rot = data.ximat[b].reshape(3, 3)
        inertia = rot @ np.diag(model.body_inertia[b]) @ rot.T
        r = data.xipos[b] - axis
        total += inertia[2, 2] + model.body_mass[b] * (r[0] ** 2 + r[1] ** 2)
    return total


# --- required torque against hand-computed dynamics ------------------------------------------


def test_elbow_torque_is_gravity_plus_inertia_plus_friction(arm):
    model = arm.model
    first, inertia = _elbow_lumped(model)
    s = _servo(arm, "elbow_flex")
    inertia += s.armature
    omega = math.pi
    traj = _sine("elbow_flex", 0.8, 0.5, omega, 4.0, np.zeros(9))
    p = required_torques(traj, arm)
    theta = 0.8 + 0.5 * np.sin(omega * p.times)
    qd = 0.5 * omega * np.cos(omega * p.times)
    qdd = -0.5 * omega**2 * np.sin(omega * p.times)
    expected = inertia * qdd + first * G * np.sin(theta) + s.friction * np.sign(qd)
    sel = (p.times > 0.1) & (p.times < 3.9) & (np.abs(qd) > 0.05)
    peak = np.abs(expected[sel]).max()
    assert np.abs(p.torque[sel, J["elbow_flex"]] - expected[sel]).max() < 0.01 * peak
    assert p.torque[sel, J["elbow_flex"]].max() == pytest.approx(expected[sel].max(), rel=0.01)
    # the actuator (PWM) side adds back-EMF damping b·ω on top of the mechanical torque
    b = s.stall_torque / (s.no_load_speed_rpm * 2 * math.pi / 60)
    assert model.dof_damping[arm.dof_index[J["elbow_flex"]]] == pytest.approx(b, rel=1e-3)


def test_twist_torque_is_pure_inertia(arm):
    inertia = _twist_inertia(arm, arm.rest_pose()) + _servo(arm, "sternum_twist").armature
    omega = 2 * math.pi
    traj = _sine("sternum_twist", 0.0, 0.3, omega, 3.0, arm.rest_pose())
    p = required_torques(traj, arm)
    qd = 0.3 * omega * np.cos(omega * p.times)
    expected = -inertia * 0.3 * omega**2 * np.sin(omega * p.times) + 0.03 * np.sign(qd)
    sel = (p.times > 0.1) & (p.times < 2.9) & (np.abs(qd) > 0.05)
    assert np.abs(p.torque[sel, J["sternum_twist"]] - expected[sel]).max() < (
        0.01 * inertia * 0.3 * omega**2)


@settings(max_examples=8, deadline=None)
@given(k=st.floats(1.0, 4.0))
def test_slowing_down_divides_inertial_torque_by_k_squared(arm, k):
    """sternum_twist is vertical: its torque is inertia plus friction, so k-times slower needs
    1/k² of the inertial part at the corresponding instant."""
    base = _sine("sternum_twist", 0.0, 0.3, 2 * math.pi, 2.0, arm.rest_pose())
    slow = base.replace(times=k * base.times)
    fast_p = required_torques(base, arm)
    slow_p = required_torques(slow, arm)
    t = np.linspace(0.2, 1.8, 33)
    j = J["sternum_twist"]
    moving = np.abs(np.interp(t, fast_p.times, fast_p.velocity[:, j])) > 0.5
    friction = 0.03 * np.sign(np.interp(t, fast_p.times, fast_p.velocity[:, j]))
    fast_tau = np.interp(t, fast_p.times, fast_p.torque[:, j]) - friction
    slow_tau = np.interp(k * t, slow_p.times, slow_p.torque[:, j]) - friction
    assert slow_tau[moving] == pytest.approx(fast_tau[moving] / k**2, abs=0.02)


def test_band_is_the_derated_torque_speed_line(arm):
    traj = _sine("wrist_pron", 0.0, 0.8, 4.0, 2.0, arm.rest_pose())
    limits = CheckLimits(derate=0.7, simulate=False)
    p = required_torques(traj, arm, limits=limits)
    spec = SERVOS["XL430-W250"]  # 1.5 N·m stall, 61 rpm at 12 V
    ratio = p.velocity[:, J["wrist_pron"]] / (61 * 2 * math.pi / 60)
    assert spec.stall_torque == 1.5
    assert p.band_hi[:, J["wrist_pron"]] == pytest.approx(0.7 * 1.5 * (1 - ratio))
    assert p.band_lo[:, J["wrist_pron"]] == pytest.approx(-0.7 * 1.5 * (1 + ratio))
    times, tau, lo, hi = p  # the plot's torque panel
    assert tau is p.torque and lo is p.band_lo and hi is p.band_hi and times is p.times


def test_smoothing_removes_quantisation_noise(arm):
    t = np.arange(0.0, 4.0001, 0.01)
    q = np.zeros((len(t), 9))
    theta = 0.8 + 0.5 * np.sin(math.pi * t)
    tick = 2 * math.pi / 4096
    q[:, J["elbow_flex"]] = np.round(theta / tick) * tick
    first, inertia = _elbow_lumped(arm.model)
    inertia += _servo(arm, "elbow_flex").armature

    def error(limits):
        p = required_torques(Trajectory(t, q), arm, limits=limits)
        qd = 0.5 * math.pi * np.cos(math.pi * p.times)
        th = 0.8 + 0.5 * np.sin(math.pi * p.times)
        expected = (-inertia * 0.5 * math.pi**2 * np.sin(math.pi * p.times)
                    + first * G * np.sin(th) + 0.03 * np.sign(qd))
        sel = (p.times > 0.2) & (p.times < 3.8) & (np.abs(qd) > 0.05)
        return np.abs(p.torque[sel, J["elbow_flex"]] - expected[sel]).max() / first / G

    assert error(CheckLimits(smoothing_cutoff=5.0)) < 0.03
    assert error(CheckLimits()) > 0.3  # interpolating every tick step: why smoothing exists


# --- each check fires on a trajectory built to violate it, and not on its twin ---------------


def test_rest_hold_is_feasible(arm):
    report = check(_hold(arm.rest_pose(), 1.0), arm)
    assert report.feasible and report.violations == ()


def test_limit_margin(arm):
    upper = arm.upper[J["wrist_pron"]]
    inside_margin = keyed_motion([{}, {"wrist_pron": upper - 0.01}, {}], [0, 1.0, 2.0])
    clear = keyed_motion([{}, {"wrist_pron": upper - 0.05}, {}], [0, 1.0, 2.0])
    bad = check(inside_margin, arm, limits=FAST)
    good = check(clear, arm, limits=FAST)
    assert bad.kinds == {"limit"}
    (v,) = bad.violations
    assert v.joint == "wrist_pron" and v.limit == pytest.approx(upper - 0.02)
    assert v.value == pytest.approx(upper - 0.01, abs=1e-4)
    assert v.worst_time == pytest.approx(1.0, abs=0.01)
    assert bad.joint("wrist_pron").min_limit_margin == pytest.approx(0.01, abs=1e-4)
    assert bad.joint("wrist_pron").range_max == pytest.approx(upper - 0.01, abs=1e-4)
    assert good.feasible
    assert good.joint("wrist_pron").min_limit_margin == pytest.approx(0.05, abs=1e-4)


def test_outside_the_range_gives_negative_margin(arm):
    lower = arm.lower[J["wrist_dev"]]
    traj = keyed_motion([{}, {"wrist_dev": lower - 0.03}, {}], [0, 1.0, 2.0])
    report = check(traj, arm, limits=FAST)
    assert report.joint("wrist_dev").min_limit_margin == pytest.approx(-0.03, abs=1e-4)
    assert any(v.kind == "limit" and v.joint == "wrist_dev" and v.value < v.limit
               for v in report.violations)


def test_a_long_violation_is_one_episode(arm):
    upper = arm.upper[J["wrist_pron"]]
    traj = keyed_motion([{}, {"wrist_pron": upper - 0.01}, {"wrist_pron": upper - 0.01}, {}],
                        [0, 1.0, 4.0, 5.0])
    report = check(traj, arm, limits=FAST)
    (v,) = report.violations
    # min-jerk h(u) = 10u³ − 15u⁴ + 6u⁵ enters the margin zone at h = 1 − 0.01/(upper − 0.01)
    enter = 1 - 0.01 / (upper - 0.01)
    roots = np.roots([6, -15, 10, 0, 0, -enter])
    u = min(r.real for r in roots if abs(r.imag) < 1e-9 and 0 < r.real < 1)
    expected = 3.0 + 2 * (1 - u)
    assert v.duration == pytest.approx(expected, abs=2 / report.rate)
    assert v.count == pytest.approx(expected * report.rate, abs=2)
    lines = [line for line in format_report(report).splitlines() if "wrist_pron" in line]
    assert len(lines) == 2  # the table row and one violation line


def test_speed_against_no_load_speed(arm):
    s = _servo(arm, "wrist_pron")
    base = arm.rest_pose()
    amplitude = 0.6
    fast = _sine("wrist_pron", 0.0, amplitude, 1.2 * s.no_load_speed / amplitude, 2.0, base,
                 rate=200)
    slow = _sine("wrist_pron", 0.0, amplitude, 0.5 * s.no_load_speed / amplitude, 2.0, base)
    bad = check(fast, arm, limits=FAST)
    speeding = [v for v in bad.violations if v.kind == "velocity"]
    assert speeding and {v.joint for v in speeding} == {"wrist_pron"}
    assert max(v.value for v in speeding) == pytest.approx(1.2 * s.no_load_speed, rel=0.01)
    assert speeding[0].limit == pytest.approx(0.9 * s.no_load_speed)
    assert bad.joint("wrist_pron").peak_velocity == pytest.approx(1.2 * s.no_load_speed,
                                                                  rel=0.01)
    assert check(slow, arm, limits=FAST).feasible


def test_absolute_velocity_limit(arm):
    traj = _sine("wrist_pron", 0.0, 0.5, 2.0, 2.0, arm.rest_pose())  # peak 1 rad/s
    assert check(traj, arm, limits=CheckLimits(simulate=False, velocity_limit=1.2)).feasible
    capped = check(traj, arm, limits=CheckLimits(simulate=False, velocity_limit=0.8))
    assert capped.kinds == {"velocity"}
    assert capped.joint("wrist_pron").velocity_limit == 0.8


def test_peak_torque_from_inertia(arm):
    """A small fast twist needs I·A·ω² at rest-speed instants: 1.3× the derated stall fails,
    0.5× passes (sternum_twist is vertical, so gravity adds nothing)."""
    inertia = _twist_inertia(arm, arm.rest_pose()) + _servo(arm, "sternum_twist").armature
    stall = _servo(arm, "sternum_twist").stall_torque
    amplitude = 0.05

    def shake(fraction):
        omega = math.sqrt(fraction * 0.8 * stall / (inertia * amplitude))
        return _sine("sternum_twist", 0.0, amplitude, omega, 1.5, arm.rest_pose(), rate=200)

    peak = np.abs(required_torques(shake(1.3), arm).torque[:, J["sternum_twist"]]).max()
    assert peak == pytest.approx(1.3 * 0.8 * stall, rel=0.02)
    bad = check(shake(1.3), arm, limits=FAST)
    assert "torque" in bad.kinds and "velocity" not in bad.kinds
    torque = [v for v in bad.violations if v.kind == "torque"]
    assert {v.joint for v in torque} == {"sternum_twist"}
    assert all(v.value > v.limit and v.value <= peak + 1e-9 for v in torque)
    twist = bad.joint("sternum_twist")
    assert twist.peak_torque == pytest.approx(peak, rel=1e-9)
    assert twist.worst_torque > twist.worst_torque_limit
    good = check(shake(0.5), arm, limits=FAST)
    assert "torque" not in good.kinds
    calm = good.joint("sternum_twist")
    assert calm.worst_torque <= calm.worst_torque_limit


def _slow_swing(arm, duration: float = 2 * math.pi, rate: float = 100.0):
    """Shoulder raised and elbow bent by 0.2 rad over one 2π-s period from the rest pose, with
    its exact (q, q̇, q̈) as functions of time."""
    rest = arm.rest_pose()
    cols = [J["shoulder_flex"], J["elbow_flex"]]

    def motion(t):
        t = np.asarray(t, dtype=float)[:, None]
        s, c = np.sin(t), np.cos(t)
        q = np.tile(rest, (len(t), 1))
        qd, qdd = np.zeros_like(q), np.zeros_like(q)
        q[:, cols] = rest[cols] + 0.2 * np.hstack([s, 1 - c])
        qd[:, cols] = 0.2 * np.hstack([c, s])
        qdd[:, cols] = 0.2 * np.hstack([-s, c])
        return q, qd, qdd

    t = np.linspace(0.0, duration, round(duration * rate) + 1)
    return Trajectory(t, motion(t)[0]), motion


def _mechanical_torque(arm, q, qd, qdd) -> np.ndarray:
    """mj_inverse of the full model (limits, contacts, frictionloss off) less the back-EMF
    damper b·q̇, plus Coulomb friction f·tanh(q̇/0.01): the torque the check documents."""
    model = mujoco.MjModel.from_xml_path(str(arm.path))
    off = mujoco.mjtDisableBit
    model.opt.disableflags |= (int(off.mjDSBL_LIMIT) | int(off.mjDSBL_CONTACT)
                               | int(off.mjDSBL_FRICTIONLOSS))
    data = mujoco.MjData(model)
    dof = [model.jnt_dofadr[model.joint(name).id] for name in JOINTS]
    qadr = [model.jnt_qposadr[model.joint(name).id] for name in JOINTS]
    out = np.empty_like(q)
    for k in range(len(q)):
        data.qpos[qadr], data.qvel[dof], data.qacc[dof] = q[k], qd[k], qdd[k]
        mujoco.mj_inverse(model, data)
        out[k] = data.qfrc_inverse[dof]
    damping, friction = model.dof_damping[dof], model.dof_frictionloss[dof]
    return out - damping * qd + friction * np.tanh(qd / 0.01)


def test_peak_torque_is_the_largest_torque_not_the_least_headroom(arm):
    """On a slow swing shoulder_flex needs most torque near the top (slow, gravity), and has
    least headroom while rising (torque along the motion, band edge lowered by the speed)."""
    traj, motion = _slow_swing(arm)
    report = check(traj, arm, limits=FAST)
    times = np.linspace(0.0, report.duration, round(report.duration * report.rate) + 1)
    q, qd, qdd = motion(times)
    j = J["shoulder_flex"]
    tau = _mechanical_torque(arm, q, qd, qdd)[:, j]
    s = _servo(arm, "shoulder_flex")
    ratio = qd[:, j] / s.no_load_speed
    edge = 0.8 * s.stall_torque * np.where(tau >= 0, 1 - ratio, 1 + ratio)
    peak, worst = np.argmax(np.abs(tau)), np.argmax(np.abs(tau) - edge)
    flex = report.joint("shoulder_flex")
    assert flex.peak_torque == pytest.approx(abs(tau[peak]), abs=2e-3)
    assert flex.peak_torque_time == pytest.approx(times[peak], abs=2.5 / report.rate)
    assert flex.worst_torque == pytest.approx(abs(tau[worst]), abs=2e-3)
    assert flex.worst_torque_limit == pytest.approx(edge[worst], abs=2e-3)
    assert flex.worst_torque_time == pytest.approx(times[worst], abs=2.5 / report.rate)
    assert flex.peak_torque > flex.worst_torque + 0.1  # different instants, different torques
    assert abs(flex.peak_torque_time - flex.worst_torque_time) > 0.5
    assert report.feasible


def _pron_inertia(model) -> float:
    """Inertia (kg·m²) about the wrist_pron axis at zero wrist angles: the carried bodies' COMs
    lie on that axis and their frames are unrotated, so it is the sum of their I_zz."""
    total = 0.0
    for b in _subtree(model, model.body("forearm_distal").id):
        assert np.allclose(model.body_iquat[b], [1, 0, 0, 0])
        assert np.allclose(model.body_quat[b], [1, 0, 0, 0])
        assert np.allclose(model.body_ipos[b][:2], 0.0)
        total += model.body_inertia[b, 2]
    return total


def _surge(arm, speed: float, rise: float, fall: float, start: float, rate: float = 200.0):
    """wrist_pron reaching `speed` in `rise` s, ω = W(1 − cos πt/rise)/2, then slowing to rest
    over `fall` s, ω = W(1 + cos π(t − rise)/fall)/2: the trajectory and exact (q, q̇, q̈)(t)."""

    def motion(t):
        t = np.asarray(t, dtype=float)
        u = t - rise
        up = t < rise
        q = start + speed / 2 * np.where(
            up, t - rise / np.pi * np.sin(np.pi * t / rise),
            rise + u + fall / np.pi * np.sin(np.pi * u / fall))
        qd = speed / 2 * np.where(up, 1 - np.cos(np.pi * t / rise), 1 + np.cos(np.pi * u / fall))
        qdd = speed * np.pi / 2 * np.where(up, np.sin(np.pi * t / rise) / rise,
                                           -np.sin(np.pi * u / fall) / fall)
        return q, qd, qdd

    t = np.linspace(0.0, rise + fall, round((rise + fall) * rate) + 1)
    positions = np.tile(arm.rest_pose(), (len(t), 1))
    positions[:, J["wrist_pron"]] = motion(t)[0]
    return Trajectory(t, positions), motion


@pytest.mark.parametrize("backwards", [False, True])
def test_each_side_of_the_torque_band(arm, backwards):
    """The band −d·τs(1 + ω/ω0) ≤ τ ≤ d·τs(1 − ω/ω0) limits torque along the motion more.
    wrist_pron is pure inertia, τ = I·q̈ + f·tanh(q̇/0.01). A fast surge (torque along the
    motion) is outside its side and would be inside the other; the same surge played backwards
    (a fast stop, torque against the motion) is inside its side and would be outside the other."""
    s = _servo(arm, "wrist_pron")
    inertia = _pron_inertia(arm.model) + s.armature
    derate = 0.8
    surge, motion = _surge(arm, 0.6 * s.no_load_speed, 0.08, 0.5, -0.55)
    traj = surge.replace(positions=surge.positions[::-1]) if backwards else surge

    def speed_and_torque(t):
        _, qd, qdd = motion(surge.duration - t if backwards else t)
        qd = -qd if backwards else qd
        return qd, inertia * qdd + s.friction * np.tanh(qd / 0.01)

    qd, tau = speed_and_torque(np.linspace(0.0, surge.duration, 20001))
    ratio = qd / s.no_load_speed
    band = derate * s.stall_torque
    own = band * (1 - np.sign(tau) * ratio)  # τ ≥ 0: τs(1 − ω/ω0); τ < 0: τs(1 + ω/ω0)
    swapped = band * (1 + np.sign(tau) * ratio)
    outside_own = np.max(np.abs(tau) - own)
    outside_swapped = np.max(np.abs(tau) - swapped)
    report = check(traj, arm, limits=CheckLimits(simulate=False, derate=derate))
    if backwards:
        assert outside_own < -0.1 and outside_swapped > 0.1  # inside, would be outside
        assert report.feasible
        assert report.joint("wrist_pron").peak_torque == pytest.approx(np.abs(tau).max(),
                                                                       rel=0.01)
    else:
        assert outside_own > 0.1 and outside_swapped < -0.1  # outside, would be inside
        assert report.kinds == {"torque"}
        (v,) = report.violations
        w, t = speed_and_torque(np.array([v.worst_time]))
        assert v.joint == "wrist_pron" and t[0] > 0 and w[0] > 0
        assert v.limit == pytest.approx(band * (1 - w[0] / s.no_load_speed), abs=0.01)
        assert v.value - v.limit == pytest.approx(outside_own, abs=0.02)


def _sternum_gravity(arm, pose) -> float:
    """|Gravity torque| about sternum_flex from the subtree's COM (kinematics only)."""
    model = arm.model
    data = mujoco.MjData(model)
    data.qpos[arm.qpos_index] = pose
    mujoco.mj_kinematics(model, data)
    mujoco.mj_comPos(model, data)
    b = model.body("sternum").id
    lever = data.subtree_com[b][0] - data.xanchor[model.joint("sternum_flex").id][0]
    return abs(model.body_subtreemass[b] * G * lever)


def _sternum_spring(arm, pose) -> float:
    """Backward pull (N·m) of the sternum's counterbalance spring, k·(q − q_spring)."""
    model = arm.model
    j = model.joint("sternum_flex")
    q = pose[J["sternum_flex"]]
    return float(model.jnt_stiffness[j.id] * (q - model.qpos_spring[j.qposadr[0]]))


def test_heat_of_a_gravity_hold(arm):
    """Holding a lean the sternum cannot sustain heats past its continuous rating: by default
    the check assumes the pose was held before and is held on after (CheckLimits.heat_*)."""
    leaning = arm.rest_pose()
    leaning[[J["sternum_flex"], J["shoulder_flex"], J["elbow_flex"]]] = [0.6, 1.57, 1.0]
    upright = leaning.copy()
    upright[J["sternum_flex"]] = 0.0
    continuous = _servo(arm, "sternum_flex").continuous_torque
    hold = _sternum_gravity(arm, leaning) - _sternum_spring(arm, leaning)
    assert 1.3 * continuous < hold < 0.8 * 0.8 * 10.6  # built to fail RMS, not peak
    assert abs(_sternum_gravity(arm, upright) - _sternum_spring(arm, upright)) < 0.9 * continuous
    bad = check(_hold(leaning), arm)
    assert bad.kinds == {"heat"}
    assert {v.joint for v in bad.violations} == {"sternum_flex"}
    for v in bad.violations:  # the equivalent continuous torque is the holding torque
        assert v.value == pytest.approx(hold, rel=0.01)
        assert v.limit == pytest.approx(0.2 * 10.6)
    assert bad.joint("sternum_flex").rms_torque == pytest.approx(hold, rel=0.01)
    assert bad.joint("sternum_flex").heat == pytest.approx((hold / continuous) ** 2, rel=0.02)
    assert check(_hold(upright), arm).feasible


def test_a_short_burst_from_cold_is_within_the_heat_budget(arm):
    """The same lean for a few seconds after the arm rested unpowered heats it by little: heat
    carries over time, it is not the RMS of one motion taken as a whole duty cycle."""
    leaning = arm.rest_pose()
    leaning[[J["sternum_flex"], J["shoulder_flex"], J["elbow_flex"]]] = [0.6, 1.57, 1.0]
    cold = CheckLimits(heat_before="cold", heat_after="none", simulate=False)
    brief = check(_hold(leaning), arm, limits=cold)
    assert "heat" not in brief.kinds
    h = brief.joint("sternum_flex")
    rise = 1 - np.exp(-brief.duration / 60.0)  # first order from 0 toward (τ/τc)²
    assert h.heat_end == pytest.approx((h.hold_torque / h.rms_limit) ** 2 * rise, rel=0.05)
    warm = check(_hold(leaning), arm, limits=cold, heat_start=np.full(9, 0.99))
    assert "heat" in warm.kinds  # the same seconds on servos that are already at their rating


TABLE_REACH = {"sternum_flex": 0.5, "shoulder_flex": 0.7, "elbow_flex": 0.1}
"""Leaning forward with the arm straight down-forward: the hand goes into the table top."""


def test_collision_with_the_table(arm):
    into = keyed_motion([{}, TABLE_REACH, {}], [0, 1.5, 3.0])
    short = keyed_motion([{}, {**TABLE_REACH, "shoulder_flex": 0.3}, {}], [0, 1.5, 3.0])
    bad = check(into, arm, limits=FAST)
    assert bad.kinds == {"collision"}
    assert {v.joint for v in bad.violations} == {"table/hand"}
    # an independent scan of the same instants with MuJoCo's full position pass
    data = mujoco.MjData(arm.model)
    deepest = 0.0
    for t in np.linspace(0, 3.0, 601):
        data.qpos[arm.qpos_index] = into.at(np.array([t]))[0]
        mujoco.mj_fwdPosition(arm.model, data)
        if data.ncon:
            deepest = max(deepest, -data.contact.dist[: data.ncon].min())
    assert max(v.value for v in bad.violations) == pytest.approx(deepest, rel=1e-6)
    assert check(short, arm, limits=FAST).feasible


BODY_AND_ARM_CONTACTS = {
    "chest/hand": ({"shoulder_flex": 0.9, "shoulder_rot": 1.3, "elbow_flex": 2.2},
                   {"elbow_flex": 1.9}),  # hand to the chest, and its twin short of it
    "pelvis/hand": ({"shoulder_flex": 0.0, "shoulder_rot": 0.8, "elbow_flex": 0.9},
                    {"shoulder_rot": 0.4}),  # forearm turned in: hand into the pelvis
    "upper_arm/hand": ({"elbow_flex": 2.57, "wrist_pron": 0.8, "wrist_flex": -1.27,
                        "wrist_dev": 0.32}, {"wrist_pron": 0.0}),  # hand folded onto upper arm
}
"""Poses (inside the joint margins) whose hand goes into the chest, the pelvis or its own upper
arm, and the change that keeps each clear."""


def _deepest(arm, traj, pair: str) -> float:
    """Deepest penetration (m) between the two named geoms along the trajectory (MuJoCo's full
    position pass at 200 Hz)."""
    model = arm.model
    ids = {model.geom(name).id for name in pair.split("/")}
    data = mujoco.MjData(model)
    deepest = 0.0
    for t in np.linspace(traj.times[0], traj.times[-1], round(traj.duration * 200) + 1):
        data.qpos[arm.qpos_index] = traj.at(np.array([t]))[0]
        mujoco.mj_fwdPosition(model, data)
        for c in data.contact[: data.ncon]:
            if set(c.geom) == ids:
                deepest = max(deepest, -c.dist)
    return deepest


@pytest.mark.parametrize("pair", list(BODY_AND_ARM_CONTACTS))
def test_collision_with_the_body_and_the_arm_itself(arm, pair):
    pose, clear = BODY_AND_ARM_CONTACTS[pair]
    into = keyed_motion([{}, pose, {}], [0, 1.5, 3.0])
    short = keyed_motion([{}, {**pose, **clear}, {}], [0, 1.5, 3.0])
    bad = check(into, arm, limits=FAST)
    assert bad.kinds == {"collision"}
    assert {v.joint for v in bad.violations} == {pair}
    depth = _deepest(arm, into, pair)
    assert depth > FAST.collision_tolerance
    assert max(v.value for v in bad.violations) == pytest.approx(depth, rel=1e-6)
    assert check(short, arm, limits=FAST).feasible


def test_collision_tolerance(arm):
    into = keyed_motion([{}, TABLE_REACH, {}], [0, 1.5, 3.0])
    depth = max(v.value for v in check(into, arm, limits=FAST).violations)
    tolerant = CheckLimits(simulate=False, collision_tolerance=depth + 1e-3)
    assert check(into, arm, limits=tolerant).feasible


def test_tracking_of_a_step_fails_and_of_a_slow_move_passes(arm):
    t = np.linspace(0, 1.5, 151)
    q = np.tile(arm.rest_pose(), (len(t), 1))
    q[:, J["sternum_twist"]] = np.where(t < 0.5, 0.0, -0.6)  # turning right: hand backward
    step = check(Trajectory(t, q), arm)
    assert "tracking" in step.kinds
    tracking = [v for v in step.violations if v.kind == "tracking"]
    # the servo cannot outrun its no-load speed: 0.6 rad takes ≥ 0.6/ω0, so half the step
    # remains as shape error whatever lag is removed
    assert max(v.value for v in tracking) > 0.3
    assert all(v.source == "simulated" for v in tracking)
    slow = keyed_motion([{}, {"sternum_twist": -0.4}, {}], [0, 2.0, 4.0])
    report = check(slow, arm)
    assert report.feasible
    twist = report.joint("sternum_twist")
    assert twist.tracking_shape < 0.03
    assert twist.tracking_max >= twist.tracking_shape - 1e-12
    assert 0.0 <= twist.tracking_lag <= 0.12


def test_raw_tracking_error_stays_inside_what_the_hardware_supervisor_allows(arm):
    """A brisk wrist swing the servo follows in shape (its lag only) but far behind: the raw
    error would trip the bus supervisor's limit (0.35 rad), so the check refuses it beyond
    tracking_limit; the same swing slower passes."""
    def swing(slow: float) -> Trajectory:
        t = np.linspace(0, 3 * slow, round(300 * slow) + 1)
        q = np.tile(arm.rest_pose(), (len(t), 1))
        q[:, J["wrist_dev"]] = -0.1 + 0.35 * np.sin(np.pi * t / t[-1]) ** 2 * np.sin(
            18 * t / slow)
        return Trajectory(t, q)

    fast = check(swing(1.0), arm)
    wrist = fast.joint("wrist_dev")
    assert wrist.tracking_shape < fast.limits.tracking_tolerance  # it keeps the shape
    assert wrist.tracking_max > fast.limits.tracking_limit == 0.30
    raw = [v for v in fast.violations if v.kind == "tracking" and v.joint == "wrist_dev"]
    assert raw and all(v.limit == 0.30 for v in raw)
    assert check(swing(1.0), arm, limits=CheckLimits(tracking_limit=None)).feasible
    slower = check(swing(1.3), arm)
    assert slower.feasible and slower.joint("wrist_dev").tracking_max <= 0.30


def test_simulation_can_be_skipped(arm):
    report = check(_hold(arm.rest_pose(), 0.5), arm, limits=FAST)
    assert report.control_rate is None
    assert all(j.tracking_rmse is None and j.saturation is None for j in report.joints)


def test_neutral_wave_is_comfortably_feasible(arm):
    side = {"shoulder_abd": 0.8}
    up = {"shoulder_flex": 0.3, "shoulder_abd": 1.2, "elbow_flex": 1.7}
    left = {**up, "shoulder_rot": -0.35, "wrist_dev": 0.25}
    right = {**up, "shoulder_rot": 0.35, "wrist_dev": -0.4}
    keys = [{}, side, up, left, right, left, right, up, side, {}]
    times = np.cumsum([0, 0.7, 0.8, 0.35, 0.45, 0.45, 0.45, 0.35, 0.8, 0.7]).tolist()
    report = check(keyed_motion(keys, times), arm)
    assert report.feasible, format_report(report)
    for j in report.joints:
        assert j.worst_torque < 0.9 * j.worst_torque_limit
        assert j.tracking_shape < 0.6 * report.limits.tracking_tolerance


# --- the report as data and text --------------------------------------------------------------


def test_report_to_dict_is_json_with_si_fields(arm):
    upper = arm.upper[J["wrist_pron"]]
    traj = keyed_motion([{}, {"wrist_pron": upper - 0.01}, {}], [0, 1.0, 2.0])
    report = check(traj, arm)
    data = json.loads(json.dumps(report.to_dict()))
    assert data["feasible"] is False
    assert [j["name"] for j in data["joints"]] == list(JOINTS)
    for key in ("name", "peak_torque", "peak_torque_time", "worst_torque", "worst_torque_limit",
                "worst_torque_time", "rms_torque", "peak_velocity", "velocity_limit",
                "min_limit_margin", "tracking_rmse"):
        assert key in data["joints"][0]
    for key in ("kind", "joint", "time", "value", "limit"):
        assert key in data["violations"][0]
    pron = data["joints"][J["wrist_pron"]]
    assert pron["min_limit_margin"] == pytest.approx(0.01, abs=1e-4)
    assert data["violations"][0]["kind"] == "limit"


def test_format_report_shows_each_joint_and_violation(arm):
    into = keyed_motion([{}, TABLE_REACH, {}], [0, 1.5, 3.0])
    text = format_report(check(into, arm))
    assert text.startswith("NOT feasible")
    for name in JOINTS:
        assert name in text
    assert "table/hand" in text and "mm" in text


@pytest.mark.parametrize("field, value", [
    ("derate", 0.0), ("derate", 1.5), ("margin", -0.1), ("check_rate", 0.0),
    ("velocity_limit", -1.0), ("tracking_tolerance", float("nan")), ("simulate", "yes"),
])
def test_bad_limits_raise_input_error(field, value):
    with pytest.raises(InputError) as err:
        CheckLimits(**{field: value})
    assert err.value.field == field
