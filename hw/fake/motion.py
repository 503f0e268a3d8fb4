"""The emulated servos' motion: the MuJoCo arm (styler.robot.arm) run in real time under
servo control.

Each joint's position actuator (the MJCF's kp, ±stall-torque forcerange and back-EMF damping
reproduce the servo's position law and torque-speed line) tracks a reference that follows the
servo's goal through its velocity-based profile (Profile Velocity/Acceleration; 0 = none, the
goal is taken at once). Position P Gain scales the actuator's stiffness. Velocity mode tracks an
integrated goal velocity; current and PWM modes apply a torque directly. A servo with torque off
is limp: its actuator gives no force, only the joint's damping and friction (the gear train)
remain, so gravity pulls the link down. Joints with no emulated servo hold the rest pose.
Present current is the actuator torque over the torque constant `hw.units.torque_constant`.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from hw import units
from hw.config import ArmConfig
from hw.fake.servo import (
    CURRENT_CONTROL,
    CURRENT_POSITION,
    PWM_CONTROL,
    VELOCITY_CONTROL,
    Drive,
    Feedback,
)
from styler.robot.arm import JOINTS, Arm, load_arm
from styler.robot.servos import PWM_LIMIT

ACCELERATION_UNIT = 214.577 * 2.0 * math.pi / 3600.0
"""Profile Acceleration unit (214.577 rev/min²) in rad/s²."""

MAX_CATCH_UP = 0.25
"""Longest stretch of simulated time run in one call, s; beyond it the model skips time."""


class ArmMotion:
    """The arm's joints in real time; servos drive it through `set_drive` and read `feedback`."""

    def __init__(self, config: ArmConfig, arm: Arm | None = None, start: float = 0.0):
        self.arm = arm or load_arm()
        self.config = config
        model = self.arm.model
        if tuple(model.actuator(k).name for k in range(model.nu)) != JOINTS:
            raise ValueError("expected one actuator per joint, in joint order")
        self.model = model
        self.data = mujoco.MjData(model)
        self._q = self.arm.qpos_index
        self._v = self.arm.dof_index
        rest = self.arm.rest_pose()
        self.data.qpos[self._q] = rest
        self.data.ctrl[:] = rest
        mujoco.mj_forward(model, self.data)
        self.time = start
        self.dt = float(model.opt.timestep)
        n = len(JOINTS)
        self.lower, self.upper = self.arm.lower, self.arm.upper
        self.kp = model.actuator_gainprm[:, 0].copy()
        self.servos = tuple(j.servo for j in config.joints)
        self.stall = np.array([s.stall_torque for s in self.servos])
        self.no_load = np.array([s.no_load_speed for s in self.servos])
        # Present Current units per N·m (torque / Kt / unit), or Present Load units (0.1 %)
        self._current_scale = np.array([
            1.0 / (units.torque_constant(x) * x.current_unit) if x.current_unit > 0
            else 1.0 / (x.stall_torque * units.LOAD_UNIT) for x in self.servos])
        self.direction = config.directions
        self.offset = config.offsets
        self.torque = np.ones(n, bool)
        self.mode = np.full(n, 3)
        self.target = rest.copy()
        self.ref = rest.copy()
        self.ref_vel = np.zeros(n)
        self.vmax = np.full(n, np.inf)
        self.amax = np.full(n, np.inf)
        self.gain = np.ones(n)
        self.tau_limit = np.full(n, np.inf)
        self.goal_vel = np.zeros(n)
        self.tau_cmd = np.zeros(n)
        self._plain = True
        self._changed = False
        self._drives: list[Drive | None] = [None] * n
        self._feedback: list[Feedback] | None = None
        self._frame = [(int(s), int(o), float(lo), float(hi)) for s, o, lo, hi in zip(
            self.direction, self.offset, self.lower, self.upper, strict=True)]

    def set_drive(self, k: int, drive: Drive) -> None:
        """Take joint k's servo command (register units) into the model."""
        last, self._drives[k] = self._drives[k], drive
        self._set_target(k, drive.position)
        if last is not None and last[:2] == drive[:2] and last[3:] == drive[3:]:
            return  # only the goal moved (the streaming case): nothing else to recompute
        s, servo = int(self.direction[k]), self.servos[k]
        if drive.torque and not self.torque[k]:
            self.ref[k], self.ref_vel[k] = self.data.qpos[self._q[k]], 0.0
            self._feedback = None
        self.torque[k] = drive.torque
        self.mode[k] = drive.mode
        pv, pa = drive.profile_velocity, drive.profile_acceleration
        free = drive.stopped
        self.vmax[k] = pv * units.RAD_S_PER_VELOCITY_UNIT if pv > 0 and not free else math.inf
        self.amax[k] = pa * ACCELERATION_UNIT if pa > 0 and not free else math.inf
        default_gain = servo.position_p_gain
        self.gain[k] = drive.position_p_gain / default_gain if default_gain else 1.0
        self.goal_vel[k] = s * drive.velocity * units.RAD_S_PER_VELOCITY_UNIT
        torque_per_unit = (units.torque_constant(servo) * servo.current_unit
                           if servo.current_unit > 0 else 0.0)
        limit = self.stall[k]
        self.tau_limit[k] = (abs(drive.current) * torque_per_unit
                             if drive.mode == CURRENT_POSITION and torque_per_unit else math.inf)
        if drive.mode == CURRENT_CONTROL:
            tau = s * drive.current * torque_per_unit
        elif drive.mode == PWM_CONTROL:
            tau = s * drive.pwm / PWM_LIMIT * limit
        else:
            tau = 0.0
        self.tau_cmd[k] = min(max(tau, -limit), limit)
        self._changed = True

    def _set_target(self, k: int, position: int) -> None:
        s, o, lower, upper = self._frame[k]
        angle = s * (position - units.CENTRE - o) / units.TICKS_PER_RAD
        self.target[k] = min(max(angle, lower), upper)

    def _update_plain(self) -> None:
        self._plain = not (np.any(self.mode == VELOCITY_CONTROL) or np.any(self._torque_mode())
                           or np.isfinite(self.vmax).any() or np.isfinite(self.amax).any()
                           or np.any(self.gain != 1.0) or np.isfinite(self.tau_limit).any())
        self._changed = False

    def _torque_mode(self) -> np.ndarray:
        return (self.mode == CURRENT_CONTROL) | (self.mode == PWM_CONTROL)

    def advance(self, now: float) -> None:
        """Run the model up to time `now` (seconds, same clock as `start`)."""
        steps = int((now - self.time) / self.dt)
        if steps <= 0:
            return
        if steps * self.dt > MAX_CATCH_UP:
            steps = int(MAX_CATCH_UP / self.dt)
            self.time = now - steps * self.dt
        for _ in range(steps):
            self._step()
        self.time += steps * self.dt
        self._feedback = None

    def _step(self) -> None:
        q = self.data.qpos[self._q]
        if self._changed:
            self._update_plain()
        if self._plain:  # position goals taken at once: the actuators track the targets
            self.ref[:] = self.target
            self.data.ctrl[:] = np.where(self.torque, self.target, q)
            self.data.qfrc_applied[:] = 0.0
            mujoco.mj_step(self.model, self.data)
            return
        dt = self.dt
        velocity = self.mode == VELOCITY_CONTROL
        torque_mode = self._torque_mode()

        # velocity-based profile toward the target (position modes)
        d = self.target - self.ref
        with np.errstate(invalid="ignore"):
            brake = np.where(d == 0, 0.0, np.sqrt(2.0 * self.amax * np.abs(d)))
        v_des = np.where(velocity, self.goal_vel, np.sign(d) * np.minimum(self.vmax, brake))
        dv = np.clip(v_des - self.ref_vel, -self.amax * dt, self.amax * dt)
        free = np.isinf(self.vmax) & np.isinf(self.amax) & ~velocity
        self.ref_vel = np.where(free, 0.0, self.ref_vel + dv)
        step = self.ref_vel * dt
        arrive = ~velocity & (free | (np.abs(step) >= np.abs(d)))
        self.ref = np.where(arrive, self.target, self.ref + step)
        self.ref_vel = np.where(arrive, 0.0, self.ref_vel)
        self.ref = np.clip(self.ref, self.lower, self.upper)
        self.target = np.where(velocity, self.ref, self.target)

        push = np.clip(self.gain * (self.ref - q), -self.tau_limit / self.kp,
                       self.tau_limit / self.kp)
        active = self.torque & ~torque_mode
        self.data.ctrl[:] = np.where(active, q + push, q)
        applied = np.zeros(self.model.nv)
        applied[self._v] = np.where(self.torque & torque_mode, self.tau_cmd, 0.0)
        self.data.qfrc_applied[:] = applied
        mujoco.mj_step(self.model, self.data)

    def positions(self) -> np.ndarray:
        """Joint angles now, rad (9,)."""
        return self.data.qpos[self._q].copy()

    def motor_torque(self) -> np.ndarray:
        """Torque each servo applies to its joint now, N·m (9,)."""
        return self.data.actuator_force + self.data.qfrc_applied[self._v]

    def feedback(self) -> list[Feedback]:
        """Every joint's present values in its servo's register units (encoder frame); the same
        list until the model next steps (do not modify it)."""
        if self._feedback is None:
            self._feedback = self._compute_feedback()
        return self._feedback

    def _compute_feedback(self) -> list[Feedback]:
        s, o = self.direction, self.offset
        q = self.data.qpos[self._q]
        w = self.data.qvel[self._v]
        tau = self.motor_torque()
        current = s * units.round_half_away(tau * self._current_scale)
        duty = np.clip(tau / self.stall + w / self.no_load, -1.0, 1.0)
        columns = zip(
            units.rad_to_ticks(q, s, o).tolist(),
            units.rad_s_to_velocity_units(w, s).tolist(),
            current.tolist(),
            (s * units.round_half_away(PWM_LIMIT * duty)).tolist(),
            units.rad_to_ticks(self.ref, s, o).tolist(),
            units.rad_s_to_velocity_units(self.ref_vel, s).tolist(),
            strict=True,
        )
        return [Feedback(*row) for row in columns]
