"""Streaming a checked trajectory to the servos at a fixed rate, under a safety supervisor.

`stream` waits until the arm, just set up, holds still (torque on, it settles under gravity for
a moment), then moves it slowly from where it is (a joint resting on a hard stop just past its
range: from the range's edge) to the trajectory's first pose (a checked min-jerk move), plays
the trajectory on absolute deadlines (goal k = trajectory at k/rate, read back every cycle),
then holds the last pose or makes a second checked move to rest. The
supervisor ends every fault in the configured safe state (hold position or torque off) within
the control period in which it is seen, with a one-line reason: a servo that stops answering,
replies that come too late, or garbled replies (3 failed reads in a row), a hardware error
(alert bit, Hardware Error Status), tracking error beyond the limit, Ctrl-C or SIGTERM. The
servos' bus watchdog, armed before the first goal and fed by the regular traffic, stops them
if the host itself dies.

`play_hw` is the entry point for playback: it accepts only a checked, feasible motion.
"""

from __future__ import annotations

import contextlib
import json
import math
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import IO

import numpy as np

from hw import units
from hw.bus import Bus, BusError, confirmed, decode_hardware_error
from hw.config import ArmConfig, load_config
from styler.errors import InputError
from styler.motion.numbers import finite_number
from styler.motion.trajectory import Trajectory
from styler.motion.transition import at_rest, bridge, eased_to_rest
from styler.physics import heat
from styler.physics.check import CheckLimits, Report, check
from styler.robot.arm import JOINTS, load_arm

SOFT_START_SPEED = 0.3
"""Peak joint speed of the soft start and the move to rest, rad/s (well below every servo's)."""

MIN_MOVE = 0.3
"""Shortest soft start / move to rest, s."""

RANGE_SLACK = 0.01
"""How far outside a joint's range (rad, about 6 ticks) the present pose may be for the soft
start to begin at the range's edge rather than be refused: an unpowered arm rests on its hard
stops, which the encoders read a tick or two past the range (the goal at the wire is clamped
to the edge anyway)."""

MIN_JERK_PEAK = 15.0 / 8.0
"""Peak over mean speed of a min-jerk move: its duration is 15/8 · distance / peak speed."""

FAILED_READS = 3
"""Consecutive failed read cycles that make a communication fault."""

HEALTH_EVERY = 10
"""Every this many cycles, also read current, temperature and Hardware Error Status."""

STILL_TICKS = 1
"""Largest change of any joint (ticks) over STILL_SPAN for the arm to count as still."""

STILL_SPAN = 0.1
"""Seconds between the two readings that must agree for the arm to count as still."""

STILL_TIMEOUT = 2.0
"""Longest wait for the arm to hold still before the soft start, s (then: a warning)."""

SPIN = 0.0005
"""Last stretch before a deadline that is busy-waited rather than slept, s."""

EXIT_OK, EXIT_FAULT, EXIT_INTERRUPTED, EXIT_TERMINATED = 0, 1, 130, 143


MAX_STREAM_RATE = 200.0
"""Highest goal rate streamed, Hz. Each cycle is a sync write of the goals and a sync read of the
state of nine servos, 2-4 ms on a 1 Mbps bus with a 1 ms USB latency timer: faster, cycles
overrun and slots are skipped (the fake bus on a busy 2-core machine: 162 Hz achieved of 200,
234 of 250), so the servos would get fewer goals than the check simulated."""


def check_stream_rate(rate: float) -> float:
    """`rate` (Hz) if in (0, MAX_STREAM_RATE], else InputError naming "rate"."""
    if not (finite_number(rate) and 0 < rate <= MAX_STREAM_RATE):
        raise InputError(f"must be in (0, {MAX_STREAM_RATE:g}] Hz for the servos, got "
                         f"{rate!r}", field="rate")
    return rate


class Refused(Exception):
    """A motion that may not be streamed (not checked, infeasible, or no feasible way to reach
    it from the present pose). Nothing moved because of it."""

    def __init__(self, message: str, report: Report | None = None):
        self.message = message
        self.report = report
        super().__init__(message)


@dataclass(frozen=True)
class Progress:
    """One control cycle, for a live progress line."""

    phase: str  # "soft_start" | "play" | "rest"
    t: float  # s into the phase
    duration: float  # s, the phase's length
    tracking_error: float  # rad, the largest over the joints this cycle (nan: none read)
    worst_joint: str
    cycle: int


@dataclass(frozen=True)
class StreamResult:
    """How a stream ended. `safe_state` is what the servos were left in: "hold" (torque on,
    holding position), "torque_off", or "unknown" (the port was lost: the bus watchdog stops
    them). Jitter is |actual − scheduled| period, s; tracking errors in rad per joint (nan for
    a joint never read)."""

    completed: bool
    reason: str
    safe_state: str
    cycles: int
    duration: float
    rate: float
    jitter_p50: float
    jitter_p99: float
    max_tracking_error: tuple[float, ...]
    exit_status: int
    skipped: int = 0  # control slots skipped after overruns (the motion stays on time)
    clamped: int = 0  # goal values clamped to the joint ranges at the wire
    final_goal: tuple[int, ...] | None = None  # goals left in force (hold: present positions)
    fault: str | None = None  # kind: no_reply, timeout, corrupt, hardware_error, ...
    warnings: tuple[str, ...] = ()

    def to_dict(self) -> dict:
        """JSON-ready values (nan as None)."""
        doc = asdict(self)
        doc["max_tracking_error"] = [None if math.isnan(e) else e
                                     for e in self.max_tracking_error]
        return doc


@dataclass(frozen=True)
class _Fault:
    kind: str
    what: str
    dead: tuple[int, ...] = ()  # servos that no longer answer
    alerted: tuple[int, ...] = ()  # servos with a hardware alert, decoded after the stop
    exit_status: int = EXIT_FAULT


class _Stop(Exception):
    """Raised inside the loop to end it with a fault."""

    def __init__(self, fault: _Fault):
        self.fault = fault


def slow_move(start: np.ndarray, end: np.ndarray, rate: float,
              speed: float = SOFT_START_SPEED) -> Trajectory:
    """A min-jerk move between two poses whose fastest joint peaks at `speed` rad/s, sampled at
    `rate` Hz (at least MIN_MOVE long): the performer's entry bridge (styler.motion.transition)
    from and to a still pose."""
    start, end = np.asarray(start, float), np.asarray(end, float)
    distance = float(np.max(np.abs(end - start)))
    duration = max(MIN_MOVE, MIN_JERK_PEAK * distance / speed)
    return bridge(at_rest(start), at_rest(end), duration, rate, name="slow move")


def _into_range(q: np.ndarray, slack: float = RANGE_SLACK) -> np.ndarray:
    """The pose with each joint that is at most `slack` outside its range put on the range's
    edge; joints further out are left as they are, for the soft start's check to refuse."""
    arm = load_arm()
    near = (q >= arm.lower - slack) & (q <= arm.upper + slack)
    return np.where(near, np.clip(q, arm.lower, arm.upper), q)


def _check_move(move: Trajectory, rate: float, what: str, before: str = heat.HOLD) -> None:
    """Refused unless the move passes the check; `before`: what the servos' heat starts from
    (styler.physics.heat: "cold" after the arm rested unpowered, "hold" after holding)."""
    report = check(move, limits=CheckLimits(margin=0.0, control_rate=rate, heat_before=before))
    if not report.feasible:
        v = report.violations[0]
        raise Refused(f"{what} is not feasible: {v.kind} on {v.joint} ({v.value:.3f} vs "
                      f"{v.limit:.3f}) at {v.time:.2f} s", report)


def _schedule(trajectory: Trajectory, rate: float) -> np.ndarray:
    """Phase times k/rate, k = 0..⌈duration·rate⌉ (the last one clipped onto the end)."""
    n = math.ceil(trajectory.duration * rate - 1e-9) + 1
    return np.minimum(np.arange(n) / rate, trajectory.duration)


def _still_positions(bus: Bus) -> np.ndarray:
    """Present positions once the arm holds still (two readings STILL_SPAN apart agree within
    STILL_TICKS), so it does not move between the soft start's planning and its first goal;
    after STILL_TIMEOUT, the last reading, with a warning."""
    before = bus.read_positions()
    give_up = time.perf_counter() + STILL_TIMEOUT
    while True:
        time.sleep(STILL_SPAN)
        now = bus.read_positions()
        moved = np.abs(now - before)
        if moved.max() <= STILL_TICKS:
            return now
        if time.perf_counter() > give_up:
            k = int(np.argmax(moved))
            bus.warnings.append(f"{bus.name(bus.ids[k])} still moving ({int(moved[k])} ticks in "
                                f"{STILL_SPAN:g} s) {STILL_TIMEOUT:g} s after torque on; the "
                                "soft start begins from its last reading")
            return now
        before = now


def wait_until(deadline: float) -> None:
    """Sleep until `deadline` (perf_counter s), busy-waiting its last SPIN s."""
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        if left > SPIN:
            time.sleep(left - SPIN)


class _Supervisor:
    """Turns each cycle's reading into a fault, or None; keeps the last known positions and
    the largest tracking errors."""

    def __init__(self, bus: Bus, config: ArmConfig, limit: float):
        self.bus = bus
        self.config = config
        self.limit = limit
        self.failures: list[tuple[str, int | None]] = []
        self.last = np.zeros(len(config.ids), np.int64)
        self.max_error = np.full(len(config.ids), np.nan)

    def feed(self, reading, goal: np.ndarray) -> tuple[np.ndarray, _Fault | None]:
        error = np.where(reading.ok, np.abs(reading.ticks - goal) / units.TICKS_PER_RAD, np.nan)
        self.last = np.where(reading.ok, reading.ticks, self.last)
        with np.errstate(invalid="ignore"):
            self.max_error = np.fmax(self.max_error, error)
        if reading.failure:
            self.failures.append((reading.failure, reading.failed_id))
        else:
            self.failures.clear()
        return error, self._fault(reading, error)

    def _fault(self, reading, error: np.ndarray) -> _Fault | None:
        bus = self.bus
        if len(self.failures) >= FAILED_READS:
            kinds = {f for f, _ in self.failures}
            ids = {i for _, i in self.failures}
            if kinds == {"silent"} and len(ids) == 1:
                (servo_id,) = ids
                return _Fault("no_reply", f"{bus.name(servo_id)} stopped answering",
                              dead=(servo_id,))
            if "corrupt" not in kinds:  # replies missing or late, from more than one servo
                return _Fault("timeout", f"{len(self.failures)} read cycles in a row failed "
                              f"(no reply within {bus.reply_timeout_ms():.0f} ms: return delay "
                              "time, latency timer or baud?)")
            return _Fault("corrupt", f"{len(self.failures)} read cycles in a row failed "
                          "(garbled replies: wiring, termination or noise?)")
        hardware = reading.hardware_error
        flagged = [i for k, i in enumerate(self.config.ids)
                   if reading.alert[k] or (hardware is not None and hardware[k] > 0)]
        if flagged:
            return _Fault("hardware_error", f"hardware alert from {_names(bus, flagged)}",
                          alerted=tuple(flagged))
        if np.nanmax(error, initial=0.0) > self.limit:
            k = int(np.nanargmax(error))
            return _Fault("tracking", f"tracking error {error[k]:.3f} rad on {JOINTS[k]} "
                          f"(ID {self.config.ids[k]}) exceeds {self.limit:.3f} rad")
        return None


class _Streamer:
    def __init__(self, bus: Bus, config: ArmConfig, rate: float, log: IO[str] | None,
                 progress: Callable[[Progress], None] | None, limit: float):
        self.bus = bus
        self.config = config
        self.rate = rate
        self.dt = 1.0 / rate
        self.log = log
        self.progress = progress
        self.supervisor = _Supervisor(bus, config, limit)
        self.stop_request: _Fault | None = None
        self.t0 = 0.0
        self.slot = 0  # control slots since t0
        self.cycles = 0
        self.skipped = 0
        self.clamped = 0
        self.starts: list[float] = []
        self.scheduled: list[float] = []
        self.goal: np.ndarray | None = None
        self.phase = "soft_start"  # phase and phase time of the last cycle
        self.t = 0.0

    def request_stop(self, fault: _Fault) -> None:
        if self.stop_request is None:
            self.stop_request = fault

    def run(self, phase: str, trajectory: Trajectory) -> None:
        """Stream one phase; raises _Stop on a fault."""
        times = _schedule(trajectory, self.rate)
        goals = self.config.to_ticks(trajectory.at(trajectory.times[0] + times))
        n = len(times)
        k = 0
        while k < n:
            deadline = self.t0 + (self.slot + k) * self.dt
            wait_until(deadline)
            start = time.perf_counter()
            late = int((start - deadline) / self.dt)
            if late > 0 and k < n - 1:  # overrun: skip slots so the motion stays on time
                late = min(late, n - 1 - k)
                k += late
                self.skipped += late
                deadline += late * self.dt
            if self.stop_request is not None:
                raise _Stop(self.stop_request)
            self._cycle(phase, float(times[k]), trajectory.duration, goals[k], start, deadline)
            k += 1
        self.slot += n

    def _cycle(self, phase: str, t: float, duration: float, goal: np.ndarray, start: float,
               deadline: float) -> None:
        bus = self.bus
        self.phase, self.t = phase, t
        sent = bus.write_goals(goal)
        self.goal = sent
        self.clamped += int(np.count_nonzero(sent != goal))
        reading = bus.read(health=self.cycles % HEALTH_EVERY == 0)
        error, fault = self.supervisor.feed(reading, sent)
        self.starts.append(start)
        self.scheduled.append(deadline)
        self.cycles += 1
        if self.log is not None:
            line = {"cycle": self.cycles - 1, "phase": phase, "t": round(t, 6),
                    "wall": round(start - self.t0, 6), "goal": sent.tolist(),
                    "present": [int(v) if ok else None
                                for v, ok in zip(reading.ticks, reading.ok, strict=True)],
                    "error": [None if math.isnan(e) else round(float(e), 5) for e in error],
                    "comm": reading.comm}
            if reading.alert.any():
                line["alert"] = [i for i, a in zip(bus.ids, reading.alert, strict=True) if a]
            if reading.hardware_error is not None:
                line["current"] = reading.current.tolist()
                line["temperature"] = reading.temperature.tolist()
                line["hardware_error"] = reading.hardware_error.tolist()
            if fault is not None:
                line["fault"] = fault.kind
            try:
                self.log.write(json.dumps(line) + "\n")
                self.log.flush()
            except OSError as e:  # a full disk: the motion stops, as on any fault
                name, self.log = getattr(self.log, "name", "the log"), None
                raise _Stop(fault or _Fault("log", unwritable_log(name, e))) from None
        if fault is not None:
            raise _Stop(fault)
        if self.progress is not None:
            finite = np.nan_to_num(error, nan=-1.0)
            worst = int(np.argmax(finite))
            largest = float(finite[worst]) if finite[worst] >= 0 else math.nan
            self.progress(Progress(phase, t, duration, largest, JOINTS[worst], self.cycles))

    def timing(self) -> tuple[float, float, float, float]:
        """(wall duration, achieved rate, jitter p50, jitter p99)."""
        starts = np.array(self.starts)
        if len(starts) < 2:
            return 0.0, 0.0, 0.0, 0.0
        span = float(starts[-1] - starts[0])
        jitter = np.abs(np.diff(starts) - np.diff(np.array(self.scheduled)))
        return (span, (len(starts) - 1) / span if span > 0 else 0.0,
                float(np.percentile(jitter, 50)), float(np.percentile(jitter, 99)))


def unwritable_log(name: str, error: OSError) -> str:
    """What a log that could not be written (a full disk) says, naming it: one wording for
    `play --hw` and both of the performer's backends."""
    return f"{name}: cannot write the log ({error.strerror or error})"


def _names(bus: Bus, ids) -> str:
    return ", ".join(bus.name(i) for i in ids)


def _state_message(bus: Bus, config: ArmConfig, state: str, dead: tuple[int, ...],
                   unconfirmed: tuple[int, ...], limp: tuple[int, ...]) -> str:
    watchdog = config.safety.watchdog
    others = "the other servos" if dead or limp else "all servos"
    stops = (f"the servos' bus watchdog stops them within {watchdog * 20} ms" if watchdog else
             "the servos keep their last goal (watchdog off)")
    if state == "hold":
        text = f"{others} holding position"
    elif state == "torque_off":
        text = f"torque off on {others}"
    elif unconfirmed:  # asked, and none answered
        sent = ("holding position" if config.safety.safe_state == "hold" else "torque off")
        return f"{sent} sent, but no servo answered to confirm it: state unknown; {stops}"
    else:
        return f"the port is lost; {stops}"
    if unconfirmed:
        why = ": no reply" if state == "hold" else ""
        text += f" (not confirmed for {_names(bus, unconfirmed)}{why})"
    if limp:
        text += f"; {_names(bus, limp)}: torque off by its own shutdown"
    if dead:
        text += (f"; {_names(bus, dead)} cannot be commanded: "
                 + (f"its bus watchdog stops it within {watchdog * 20} ms" if watchdog else
                    "it keeps its last goal (watchdog off)"))
    return text


def _when(phase: str, t: float, durations: dict[str, float]) -> str:
    if phase == "play":
        return f"at t={t:.2f} s of {durations['play']:.2f} s"
    what = "the soft start" if phase == "soft_start" else "the move to rest"
    return f"during {what} (t={t:.2f} s of {durations[phase]:.2f} s)"


def stream(trajectory: Trajectory, bus: Bus, config: ArmConfig, *, rate: float = 100.0,
           log: str | Path | IO[str] | None = None,
           progress: Callable[[Progress], None] | None = None,
           soft_start_speed: float = SOFT_START_SPEED, end: str | None = None,
           torque_off_at_end: bool = False,
           tracking_error_limit: float | None = None) -> StreamResult:
    """Stream a trajectory to a set-up bus (see the module docstring); `end` and the tracking
    limit default to the configuration's. The trajectory itself is not checked here: use
    `play_hw`, which streams only checked motions. Raises Refused when the soft start or the
    move to rest is infeasible (nothing moved; the servos hold the present pose)."""
    if not bus.ready:
        raise RuntimeError("the bus is not set up (use `with Bus(config, port) as bus:`)")
    check_stream_rate(rate)
    end = end or config.playback.end
    if end not in ("hold", "rest"):
        raise InputError(f"must be hold or rest, got {end!r}", field="end")
    limit = tracking_error_limit or config.safety.tracking_error_limit
    if not limit > 0:
        raise InputError(f"must be a positive number of radians, got {limit:g}",
                         field="tracking_error_limit")
    safe_state = config.safety.safe_state

    first = trajectory.at(trajectory.times[:1])[0]
    last = trajectory.at(trajectory.times[-1:])[0]
    moves = {}
    try:
        if end == "rest":
            moves["rest"] = slow_move(last, load_arm().rest_pose(), rate, soft_start_speed)
            _check_move(moves["rest"], rate, "the move to rest")
        present = _into_range(config.to_radians(_still_positions(bus)))
        moves["soft_start"] = slow_move(present, first, rate, soft_start_speed)
        _check_move(moves["soft_start"], rate, "the soft start from the present pose",
                    heat.HOLD if bus.was_powered else heat.COLD)
    except Refused as e:
        state, unconfirmed = bus.safe_stop()
        raise Refused(f"{e.message}; nothing moved; "
                      f"{_state_message(bus, config, state, (), unconfirmed, ())}",
                      e.report) from None

    durations = {"play": trajectory.duration, **{k: m.duration for k, m in moves.items()}}
    own_log = isinstance(log, str | Path)
    out = open(log, "w", encoding="utf-8") if own_log else log  # noqa: SIM115
    try:
        streamer = _Streamer(bus, config, rate, out, progress, limit)
        fault, state, final_goal, unconfirmed, limp = _play(
            streamer, moves, trajectory, end, torque_off_at_end, safe_state)
        duration, achieved, p50, p99 = streamer.timing()
        state_text = _state_message(bus, config, state, fault.dead if fault else (),
                                    unconfirmed, limp)
        if fault is None:
            ending = {"hold": "holding the last pose", "rest": "holding the rest pose"}[end]
            if torque_off_at_end:
                ending = ("back at the rest pose, then " if end == "rest" else "then ") + state_text
            reason = f"completed: {trajectory.duration:.2f} s played; {ending}"
        else:
            when = _when(streamer.phase, streamer.t, durations)
            reason = f"stopped: {fault.what} {when}; {state_text}"
        errors = tuple(float(e) for e in streamer.supervisor.max_error)
        result = StreamResult(
            completed=fault is None, reason=reason, safe_state=state, cycles=streamer.cycles,
            duration=duration, rate=achieved, jitter_p50=p50, jitter_p99=p99,
            max_tracking_error=errors,
            exit_status=EXIT_OK if fault is None else fault.exit_status,
            skipped=streamer.skipped, clamped=streamer.clamped,
            final_goal=None if final_goal is None else tuple(int(v) for v in final_goal),
            fault=None if fault is None else fault.kind, warnings=tuple(bus.warnings))
        if streamer.log is not None:  # unless it could not be written
            with contextlib.suppress(OSError):
                out.write(json.dumps({"summary": result.to_dict()}) + "\n")
                out.flush()
        return result
    finally:
        if own_log:
            with contextlib.suppress(OSError):  # what a full disk lost is lost
                out.close()


def _play(streamer: _Streamer, moves: dict[str, Trajectory], trajectory: Trajectory, end: str,
          torque_off_at_end: bool, safe_state: str):
    """Arm the watchdog and run the phases; on a fault, the safe state first, then what is
    worth knowing for the message. Returns (fault, state, final goal, unconfirmed, limp)."""
    bus = streamer.bus
    fault: _Fault | None = None
    state = safe_state
    final_goal = None
    unconfirmed: tuple[int, ...] = ()
    limp: tuple[int, ...] = ()
    phases = [("soft_start", moves["soft_start"]), ("play", trajectory)]
    if end == "rest":
        phases.append(("rest", moves["rest"]))
    previous = _install_signals(streamer)
    try:
        try:
            bus.arm_watchdog()
            streamer.t0 = time.perf_counter()
            for phase, motion in phases:
                streamer.phase, streamer.t = phase, 0.0
                streamer.run(phase, motion)
        except _Stop as stop:
            fault = stop.fault
        except KeyboardInterrupt:
            fault = _Fault("interrupted", "interrupted (Ctrl-C)", exit_status=EXIT_INTERRUPTED)
        except BusError as e:
            fault = _Fault(e.kind, e.message)
        if fault is not None:
            stopped = stop_after_fault(bus, streamer.config, fault, streamer.supervisor.last)
            fault, state, final_goal = stopped.fault, stopped.state, stopped.final_goal
            unconfirmed, limp = stopped.unconfirmed, stopped.limp
        elif torque_off_at_end:
            unconfirmed = bus.torque_off()
            state = "torque_off"
        else:
            state = "hold"
            final_goal = streamer.goal
    except OSError as e:  # serial.SerialException: the adapter is gone
        fault = _Fault("port", f"serial port lost ({e})")
        state = "unknown"
    finally:
        _restore_signals(previous)
    return fault, state, final_goal, unconfirmed, limp


@dataclass(frozen=True)
class SafeStop:
    """The safe state a fault ended in, and what is worth saying about it: `fault` with the
    alerted servos' Hardware Error Status decoded (`bits`, None where unreadable), the goals
    left in force (hold), servos where torque off is not confirmed, servos whose own shutdown
    turned their torque off."""

    fault: _Fault
    state: str  # "hold", "torque_off" or "unknown"
    final_goal: np.ndarray | None = None
    unconfirmed: tuple[int, ...] = ()
    limp: tuple[int, ...] = ()
    bits: dict[int, int | None] = field(default_factory=dict)

    def message(self, bus: Bus, config: ArmConfig) -> str:
        """'<what happened>; <the state the servos are in>'."""
        state = _state_message(bus, config, self.state, self.fault.dead, self.unconfirmed,
                               self.limp)
        return f"{self.fault.what}; {state}"


def stop_after_fault(bus: Bus, config: ArmConfig, fault: _Fault,
                     last: np.ndarray | None) -> SafeStop:
    """Put the servos in the configured safe state after `fault` (servos that no longer answer
    left out; `last`: their last known positions), then find out what the message must say:
    which servos went limp by their own shutdown, what the alerted servos report. Shared by
    `play --hw` and `serve --hw`. A lost port (OSError) propagates."""
    state = config.safety.safe_state
    final_goal, unconfirmed, limp = None, (), ()
    try:
        if state == "torque_off":
            unconfirmed = bus.torque_off(exclude=fault.dead)
        else:
            final_goal, unconfirmed = bus.hold(exclude=fault.dead, last=last)
            if fault.kind in ("hardware_error", "tracking"):
                limp = _limp(bus, fault.dead)
        state, unconfirmed = confirmed(state, unconfirmed,
                                       [i for i in config.ids if i not in fault.dead])
        if state == "unknown" and fault.kind == "no_reply":  # not just the first one
            fault = replace(fault, what="every servo stopped answering")
    except (KeyboardInterrupt, BusError):
        state = "unknown"
    bits: dict[int, int | None] = {}
    if fault.alerted:
        bits = bus.hardware_errors(fault.alerted)
        fault = replace(fault, what=_hardware_errors(bus, fault.alerted, bits))
    return SafeStop(fault, state, final_goal, unconfirmed, limp, bits)


def _hardware_errors(bus: Bus, ids: tuple[int, ...], bits: dict[int, int | None]) -> str:
    """What the alerted servos report in Hardware Error Status (`bits`, read after the stop),
    decoded."""
    parts = []
    for servo_id in ids:
        b = bits[servo_id]
        if b:
            parts.append(f"{bus.name(servo_id)} reports a hardware error: "
                         f"{', '.join(decode_hardware_error(b))} (0x{b:02X})")
        else:
            parts.append(f"{bus.name(servo_id)} raised its hardware alert (status unreadable)")
    return "; ".join(parts)


def _limp(bus: Bus, dead: tuple[int, ...]) -> tuple[int, ...]:
    """Servos whose torque is off although we did not turn it off (their own shutdown)."""
    states = bus.torque_enabled([i for i in bus.ids if i not in dead])
    return tuple(i for i, on in states.items() if on is False)


def _install_signals(streamer: _Streamer):
    """SIGINT/SIGTERM ask the loop to stop at the next cycle (a second SIGINT raises)."""
    if threading.current_thread() is not threading.main_thread():
        return None

    def on_signal(signum, frame):
        if signum == signal.SIGTERM:
            streamer.request_stop(_Fault("terminated", "terminated (SIGTERM)",
                                         exit_status=EXIT_TERMINATED))
        else:
            streamer.request_stop(_Fault("interrupted", "interrupted (Ctrl-C)",
                                         exit_status=EXIT_INTERRUPTED))
            signal.signal(signal.SIGINT, signal.default_int_handler)

    return {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}


def _restore_signals(previous) -> None:
    if previous:
        for s, handler in previous.items():
            signal.signal(s, handler)


def checked_trajectory(trajectory: Trajectory, rate: float, report: Report | None = None
                       ) -> Trajectory:
    """The trajectory to stream, or Refused. With `report` (the trajectory's own feasible check,
    e.g. `Prepared.report`) no second check runs unless it was made at another goal rate or
    without the simulation (no tracking check: `--no-sim`); without one the trajectory is
    checked here, at this control rate. A trajectory that moves at an end is eased to rest
    first (`eased_to_rest`, as `prepare` does), and that is what is checked and streamed."""
    if not isinstance(trajectory, Trajectory):
        raise TypeError(f"expected a Trajectory, got {type(trajectory).__name__}")
    eased = eased_to_rest(trajectory)  # the servos hold still before and after it
    if eased is not trajectory:  # it moved at an end: what is streamed is checked anew
        trajectory, report = eased, None
    if report is not None and report.feasible and report.control_rate is not None \
            and abs(report.control_rate - rate) < 1e-9:
        return trajectory
    report = check(trajectory, limits=CheckLimits(control_rate=rate))
    if not report.feasible:
        v = report.violations[0]
        raise Refused(f"the motion failed the physics check ({len(report.violations)} "
                      f"violation(s), first: {v.kind} on {v.joint} at {v.time:.2f} s); nothing "
                      "was sent", report)
    return trajectory


def play_hw(trajectory: Trajectory, port: str | None = None, *, report: Report | None = None,
            baud: int | None = None, rate: float = 100.0, config_path: str | Path | None = None,
            log: str | Path | None = None, end: str | None = None,
            torque_off_at_end: bool = False,
            progress: Callable[[Progress], None] | None = None) -> StreamResult:
    """Check (or take the feasible `report` of) a trajectory, open and set up the bus, stream it.
    Raises Refused before touching the bus when the motion is not feasible, BusError when the
    servos are not as configured, InputError for a bad configuration or port."""
    check_stream_rate(rate)  # before the check, which would name its own control_rate
    config = load_config(config_path)
    trajectory = checked_trajectory(trajectory, rate, report)
    with Bus(config, port, baud) as bus:
        return stream(trajectory, bus, config, rate=rate, log=log, progress=progress, end=end,
                      torque_off_at_end=torque_off_at_end)
