"""Simulated playback: the arm's servos following a trajectory in MuJoCo, as the hardware would.

The hardware streams the trajectory's goal positions as they are, one per control period, and
each servo holds its goal until the next (zero-order hold). The simulation does exactly that:
goals sampled from the trajectory's spline at the control ticks, held, physics at the model's
timestep, with the model's servo-like position actuators (kp from the default P gain, force
clamped at ±stall torque like the PWM limit, joint damping = back-EMF slope).
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np
from mujoco import rollout

from styler.errors import InputError
from styler.motion.trajectory import Trajectory, check_rate
from styler.physics.variants import scratch, variant
from styler.robot.arm import JOINTS, Arm, load_arm

EQUILIBRIUM_ITERATIONS = 20
"""Fixed-point steps for the sag under gravity of servos holding the first goal."""


@dataclass(frozen=True, eq=False)
class SimResult:
    """Simulated servo playback, one sample per physics step, columns in JOINTS order.

    Sample i is the state at `times[i]`, the goal held from that instant (`goals[i]`) and the
    actuator force computed from both. The actuator force is the servo's drive (its PWM in
    torque units, clamped at ±stall torque); the torque at the output shaft is that force minus
    damping·qvel (back-EMF). `control_rate` is the goal update rate, `timestep` the physics step.
    """

    times: np.ndarray  # (n,) s, on the trajectory's clock
    goals: np.ndarray  # (n, 9) rad, zero-order held goals
    qpos: np.ndarray  # (n, 9) rad
    qvel: np.ndarray  # (n, 9) rad/s
    force: np.ndarray  # (n, 9) N·m, actuator force
    force_limit: np.ndarray  # (9,) N·m, actuator force clamp (stall torque)
    control_rate: float  # Hz
    timestep: float  # s

    @property
    def saturated(self) -> np.ndarray:
        """(n, 9) bool: the actuator is at its force clamp."""
        return np.abs(self.force) >= self.force_limit * (1.0 - 1e-9)


def simulate(
    trajectory: Trajectory,
    arm: Arm | None = None,
    *,
    control_rate: float = 100.0,
    start: np.ndarray | None = None,
    hold: float = 0.0,
    contacts: bool = True,
) -> SimResult:
    """Play `trajectory` on the simulated servos and record every physics step.

    Goals are the trajectory's spline at the control ticks t0 + k/control_rate, each held until
    the next tick (the goal stream the hardware sends). The arm starts at rest at `start` (9,)
    or, by default, where servos holding the first goal settle under gravity. `hold` seconds are
    simulated after the end with the last goal held. `contacts=False` lets the arm pass through
    the table and body (the check does, to see how the servos follow the path on its own).
    Goals outside a joint's range are clamped to it by MuJoCo; a real servo refuses them and
    keeps its last goal (the check reports them as limit violations either way).
    """
    arm = arm or load_arm()
    check_rate(control_rate, "control_rate")
    if not (np.isfinite(hold) and hold >= 0):
        raise InputError(f"must be non-negative, got {hold:g} s", field="hold")
    model = arm.model
    if not contacts:
        model = variant(model, int(mujoco.mjtDisableBit.mjDSBL_CONTACT))
    dt = float(model.opt.timestep)
    qadr, dadr, act = arm.qpos_index, arm.dof_index, _actuators(arm)
    t0 = float(trajectory.times[0])
    nstep = max(1, round((trajectory.duration + hold) / dt))
    times = t0 + dt * np.arange(nstep + 1)

    period = 1.0 / control_rate
    tick = np.floor((times - t0) / period + 1e-9)
    goals = trajectory.at(t0 + tick * period)

    if start is None:
        q_start = _equilibrium(arm, goals[0])
    else:
        q_start = np.asarray(start, dtype=float)
        if q_start.shape != (len(qadr),):
            raise InputError(f"shape {q_start.shape}, expected ({len(qadr)},)", field="start")
    data = scratch(model)
    data.qpos[qadr] = q_start
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state0 = np.empty(mujoco.mj_stateSize(model, spec))
    mujoco.mj_getState(model, data, state0, spec)
    ctrl = np.zeros((nstep, model.nu))
    ctrl[:, act] = goals[:nstep]
    # The rollout runs all steps in C; states[i] is the state after step i.
    states, _ = rollout.rollout(model, data, state0[None], ctrl[None])
    at_q = mujoco.mj_stateSize(model, mujoco.mjtState.mjSTATE_TIME)
    at_v = at_q + model.nq
    qpos = np.vstack([q_start, states[0, :, at_q:at_v][:, qadr]])
    qvel = np.vstack([np.zeros(len(dadr)), states[0, :, at_v:at_v + model.nv][:, dadr]])
    return SimResult(
        times=times,
        goals=goals,
        qpos=qpos,
        qvel=qvel,
        force=actuator_force(arm, goals, qpos, qvel),
        force_limit=np.abs(model.actuator_forcerange[act]).max(axis=1),
        control_rate=float(control_rate),
        timestep=dt,
    )


def actuator_force(arm: Arm, goals: np.ndarray, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
    """Force (n, 9) of the arm's position actuators for goals, positions and velocities (n, 9).

    MuJoCo's affine actuator law for a 1:1 joint transmission: the goal clamped to ctrlrange,
    force = gain·goal + b0 + b1·q + b2·qvel, clamped to forcerange (what mj_step computes).
    """
    model = arm.model
    act = _actuators(arm)
    fixed = model.actuator_gaintype[act] == mujoco.mjtGain.mjGAIN_FIXED
    affine = model.actuator_biastype[act] == mujoco.mjtBias.mjBIAS_AFFINE
    plain = model.actuator_dyntype[act] == mujoco.mjtDyn.mjDYN_NONE
    if not (fixed.all() and affine.all() and plain.all()):
        raise ValueError(f"{arm.path}: actuators must be position-like (fixed gain, affine bias)")
    gear = model.actuator_gear[act, 0]
    ctrl = np.asarray(goals, dtype=float)
    if not model.opt.disableflags & int(mujoco.mjtDisableBit.mjDSBL_CLAMPCTRL):
        lo, hi = model.actuator_ctrlrange[act].T
        limited = model.actuator_ctrllimited[act].astype(bool)
        ctrl = np.where(limited, np.clip(ctrl, lo, hi), ctrl)
    gain = model.actuator_gainprm[act, 0]
    b0, b1, b2 = model.actuator_biasprm[act, :3].T
    force = gain * ctrl + b0 + b1 * gear * qpos + b2 * gear * qvel
    lo, hi = model.actuator_forcerange[act].T
    limited = model.actuator_forcelimited[act].astype(bool)
    return np.where(limited, np.clip(force, lo, hi), force)


def _actuators(arm: Arm) -> np.ndarray:
    """Actuator ids driving JOINTS, in JOINTS order (found through each actuator's joint)."""
    model = arm.model
    by_joint = {int(model.actuator_trnid[a, 0]): a for a in range(model.nu)}
    missing = [j for j in JOINTS if model.joint(j).id not in by_joint]
    if missing:
        raise ValueError(f"{arm.path}: no actuator drives {', '.join(missing)}")
    return np.array([by_joint[model.joint(j).id] for j in JOINTS])


def _equilibrium(arm: Arm, goal: np.ndarray) -> np.ndarray:
    """Pose (9,) where the position servos holding `goal` balance gravity at rest.

    Each servo pushes kp·(goal − q), clamped at its force range; it sags until that equals the
    gravity torque less any joint spring's, q = goal − (g(q) + k·(q − q_spring))/kp (a
    contraction: gravity and spring stiffness are far below kp).
    """
    model = arm.model
    act = _actuators(arm)
    kp = model.actuator_gainprm[act, 0]
    limit = np.abs(model.actuator_forcerange[act]).max(axis=1)
    data = scratch(model)
    qadr, dadr = arm.qpos_index, arm.dof_index
    lo, hi = arm.lower, arm.upper
    stiffness = model.jnt_stiffness[[model.joint(j).id for j in JOINTS]]
    rest = model.qpos_spring[qadr]
    q = np.clip(np.asarray(goal, dtype=float), lo, hi)
    for _ in range(EQUILIBRIUM_ITERATIONS):
        data.qpos[qadr] = q
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        bias = np.empty(model.nv)
        mujoco.mj_rne(model, data, 0, bias)
        load = bias[dadr] + stiffness * (q - rest)
        q = np.clip(goal - np.clip(load, -limit, limit) / kp, lo, hi)
    return q
