"""Where the performer's goals go, one per control tick: MuJoCo in real time (`SimBackend`) or
the servos through the bus and its safety supervisor (`HwBackend`).

A backend is opened once, told each tick's goal (rad) and answers with what it measured; a fault
raises `BackendFault` after the backend has put the arm in its safe state; `safe_stop` does that
at once (estop). Both start from a rested arm: the simulation lets the unpowered arm settle on
its stops before the first goal, as a real arm rests between sessions. With `log`, each writes
one JSON line per tick: the goal sent and the position read.
"""

from __future__ import annotations

import contextlib
import copy
import json
import termios
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import IO, Protocol

import mujoco
import numpy as np

from hw.bus import Bus, BusError
from hw.config import ArmConfig, load_config
from hw.stream import (
    HEALTH_EVERY,
    MAX_STREAM_RATE,
    _Fault,
    _state_message,
    _Supervisor,
    stop_after_fault,
    unwritable_log,
)
from styler.robot.arm import Arm, load_arm

PORT_ERRORS = (OSError, termios.error)
"""What a lost port raises (pyserial's errors, or termios' from a flush of a dead pty)."""

REST_SETTLE = 3.0
"""s of simulated time the unpowered simulated arm settles before the performer starts."""


class BackendFault(Exception):
    """A fault that ended the backend's motion; the arm is in `safe_state` (see `message`)."""

    def __init__(self, kind: str, message: str, safe_state: str):
        self.kind, self.message, self.safe_state = kind, message, safe_state
        super().__init__(message)


@dataclass(frozen=True)
class Feedback:
    """What one tick measured: joint positions (rad, nan where unread), per-servo health."""

    pose: np.ndarray
    temperature: np.ndarray | None = None  # °C, when read this tick
    voltage: np.ndarray | None = None  # V
    hardware_error: np.ndarray | None = None  # Hardware Error Status bits


class Backend(Protocol):
    """What the performer's control loop drives."""

    name: str
    max_rate: float  # Hz, the fastest goal rate it can follow

    def open(self) -> np.ndarray:
        """Connect and set up; returns the arm's present pose (rad)."""

    def send(self, goal: np.ndarray, tick: int | None = None) -> Feedback:
        """Command this tick's goal (rad) and read back; raises BackendFault on a fault.
        `tick`, the caller's control tick (ticks skipped after an overrun show), is logged."""

    def safe_stop(self) -> str:
        """Put the arm in its safe state at once; returns a sentence saying which."""

    def close(self) -> None:
        """Release the backend (the arm keeps its last state)."""


class SimBackend:
    """The arm model in MuJoCo, advanced in real time to each tick: position actuators track
    the goals (the MJCF's kp, torque limits and back-EMF damping are the servo model)."""

    name = "sim"
    max_rate = 500.0  # MuJoCo steps the arm every 2 ms (models/arm9.xml)

    def __init__(self, arm: Arm | None = None, rested: bool = True, *,
                 log: str | Path | None = None):
        self.arm = arm  # None: the built-in arm, loaded at open (a light copy to pass around)
        self.rested = rested
        self.log_path = log
        self._log: IO[str] | None = None
        self.ticks = 0
        self.model: mujoco.MjModel | None = None
        self.data: mujoco.MjData | None = None
        self._clock: float | None = None
        self._goal: np.ndarray | None = None

    def open(self) -> np.ndarray:
        self.arm = self.arm or load_arm()
        self.model = copy.copy(self.arm.model)
        self.data = mujoco.MjData(self.model)
        self._q = self.arm.qpos_index
        rest = self.arm.rest_pose()
        self.data.qpos[self._q] = rest
        mujoco.mj_forward(self.model, self.data)
        if self.rested:  # torque off: only damping and friction hold the arm, gravity wins
            gain = self.model.actuator_gainprm[:, 0].copy()
            bias = self.model.actuator_biasprm[:, 1].copy()
            self.model.actuator_gainprm[:, 0] = 0.0
            self.model.actuator_biasprm[:, 1] = 0.0
            for _ in range(round(REST_SETTLE / self.model.opt.timestep)):
                mujoco.mj_step(self.model, self.data)
            self.model.actuator_gainprm[:, 0], self.model.actuator_biasprm[:, 1] = gain, bias
            self.data.qvel[:] = 0.0
        pose = self.data.qpos[self._q].copy()
        self.data.ctrl[:] = pose
        self._log = _open_log(self.log_path)
        self._clock = time.perf_counter()
        return pose

    def send(self, goal: np.ndarray, tick: int | None = None) -> Feedback:
        now = time.perf_counter()
        dt = float(self.model.opt.timestep)
        steps = min(int((now - self._clock) / dt), round(0.25 / dt))  # catch up, not forever
        for _ in range(steps):
            mujoco.mj_step(self.model, self.data)
        self._clock += steps * dt if steps < round(0.25 / dt) else now - self._clock
        wall = time.time()
        self.data.ctrl[:] = np.clip(goal, self.arm.lower, self.arm.upper)
        self._goal = self.data.ctrl.copy()
        pose = self.data.qpos[self._q].copy()
        if self._log is not None:
            try:
                _write_log(self._log, wall, self.ticks, tick, self._goal, pose)
            except OSError as e:
                raise BackendFault("log", f"{unwritable_log(_unwritable(self), e)}; "
                                   f"{self.safe_stop()}", "hold") from None
        self.ticks += 1
        return Feedback(pose)

    def safe_stop(self) -> str:
        self.data.ctrl[:] = self.data.qpos[self._q]
        return "all servos holding position"

    def close(self) -> None:
        _close_log(self)


class HwBackend:
    """The servos on a Dynamixel bus (or `styler fake-bus`): set up and verified at open, the
    bus watchdog armed, each tick a clamped goal write and a read, fed to the same supervisor
    as `play --hw` (communication, hardware errors, tracking); every fault ends in the
    configured safe state before BackendFault is raised."""

    name = "hw"
    max_rate = MAX_STREAM_RATE  # what a bus cycle of nine servos allows, as play --hw

    def __init__(self, port: str | None = None, *, config: str | Path | None = None,
                 baud: int | None = None, log: str | Path | None = None):
        self.config: ArmConfig = load_config(config)
        self.port, self.baud = port, baud
        self.log_path = log
        self._log: IO[str] | None = None
        self.bus: Bus | None = None
        self.supervisor: _Supervisor | None = None
        self.ticks = 0
        self.health: Feedback | None = None

    def open(self) -> np.ndarray:
        self._log = _open_log(self.log_path)  # a bad path fails before the bus is touched
        self.bus = Bus(self.config, self.port, self.baud)
        self.bus.__enter__()
        self.supervisor = _Supervisor(self.bus, self.config,
                                      self.config.safety.tracking_error_limit)
        present = self.config.to_radians(self.bus.read_positions())
        self.bus.arm_watchdog()
        return present

    def send(self, goal: np.ndarray, tick: int | None = None) -> Feedback:
        bus, sup = self.bus, self.supervisor
        wall = time.time()
        try:
            sent = bus.write_goals(self.config.to_ticks(goal))
            reading = bus.read(health=self.ticks % HEALTH_EVERY == 0)
        except BusError as e:
            self._fail(_Fault(e.kind, e.message))
        except PORT_ERRORS as e:  # the adapter is gone
            then = _state_message(bus, self.config, "unknown", (), (), ())
            raise BackendFault("port", f"serial port lost ({e}); "
                               f"{then.removeprefix('the port is lost; ')}", "unknown") from None
        if self._log is not None:
            try:
                _write_log(self._log, wall, self.ticks, tick, sent, reading.ticks, reading.ok,
                           reading.comm)
            except OSError as e:  # a full disk: a fault like any other, in the safe state
                self._fail(_Fault("log", unwritable_log(_unwritable(self), e)))
        self.ticks += 1
        _, fault = sup.feed(reading, sent)
        pose = np.where(reading.ok, self.config.to_radians(reading.ticks), np.nan)
        if reading.hardware_error is not None:  # before a fault: the health that caused it
            self.health = Feedback(pose, reading.temperature.astype(float), None,
                                   reading.hardware_error)
        if fault is not None:
            self._fail(fault)
        return Feedback(pose)

    def _fail(self, fault: _Fault):
        """The safe state, as `play --hw` ends a fault (`stop_after_fault`), then BackendFault;
        the Hardware Error Status read after the stop goes into `health`."""
        bus = self.bus
        try:
            stopped = stop_after_fault(bus, self.config, fault, self.supervisor.last)
        except PORT_ERRORS as e:
            then = _state_message(bus, self.config, "unknown", fault.dead, (), ())
            raise BackendFault(fault.kind, f"{fault.what}; the serial port was lost while "
                               f"stopping ({e}); {then.removeprefix('the port is lost; ')}",
                               "unknown") from None
        self._store_errors(stopped.bits)
        raise BackendFault(stopped.fault.kind, stopped.message(bus, self.config),
                           stopped.state) from None

    def _store_errors(self, bits: dict[int, int | None]) -> None:
        """Hardware Error Status read after a stop, into the last health reading (a fault seen
        by the alert bit comes between health reads)."""
        known = {i: b for i, b in bits.items() if b is not None}
        if not known or self.health is None or self.health.hardware_error is None:
            return
        errors = self.health.hardware_error.copy()
        for servo_id, b in known.items():
            errors[self.config.ids.index(servo_id)] = b
        self.health = replace(self.health, hardware_error=errors)

    def safe_stop(self) -> str:
        try:
            state, unconfirmed = self.bus.safe_stop(last=self.supervisor.last)
        except (BusError, *PORT_ERRORS):
            state, unconfirmed = "unknown", ()
        return _state_message(self.bus, self.config, state, (), unconfirmed, ())

    def close(self) -> None:
        if self.bus is not None:
            with contextlib.suppress(BusError, *PORT_ERRORS):
                self.bus.__exit__(None, None, None)
            self.bus = None
        _close_log(self)


def _unwritable(backend: SimBackend | HwBackend) -> str:
    """The name of a backend's log that could not be written (it writes no more to it)."""
    name = getattr(backend._log, "name", "the log")
    _close_log(backend)
    return str(name)


def _close_log(backend: SimBackend | HwBackend) -> None:
    if backend._log is not None:
        with contextlib.suppress(OSError):  # what a full disk lost is lost
            backend._log.close()
        backend._log = None


def _open_log(path: str | Path | None) -> IO[str] | None:
    """The per-tick log (line-buffered: a reader sees each tick as it is written)."""
    return None if path is None else open(path, "w", encoding="utf-8", buffering=1)


def _write_log(log: IO[str], wall: float, cycle: int, tick: int | None, goal: np.ndarray,
               present: np.ndarray, ok: np.ndarray | None = None,
               comm: str | None = None) -> None:
    """One JSON line: the cycle (sends so far), the caller's control tick, the wall time the
    goal was written, the goal sent and the position read (None: unread); position register
    ticks on the bus, radians in the simulation."""
    cast = int if goal.dtype.kind in "iu" else float
    line = {"cycle": cycle, "tick": tick, "wall": round(wall, 6),
            "goal": [cast(v) for v in goal],
            "present": [cast(v) if ok is None or ok[k] else None
                        for k, v in enumerate(present)]}
    if comm is not None:
        line["comm"] = comm
    log.write(json.dumps(line) + "\n")
