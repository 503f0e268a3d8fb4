"""The control loop: a process of its own that owns the backend and sends one goal per tick.

The performer writes goals ahead into a shared ring of slots, each stamped with the tick it is
for; at each tick the loop sends its slot when the stamp matches, else holds the last goal. A
process, not a thread, so that no planning and no HTTP request in the performer's process can
hold the interpreter lock the loop needs at each tick (on two cores that cost 30 ms periods).

The loop reports each tick (its number, the wall time the goal was written, the pose read) and
any fault on a socket. It runs in a session of its own (a terminal's Ctrl-C reaches the
performer, which stops the arm smoothly first, then closes the loop) and, if the performer's
process dies, ends without touching the bus: the servos' watchdog then stops them.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

import numpy as np

from hw.bus import BusError
from hw.stream import wait_until
from styler.errors import InputError
from styler.runtime.backends import Backend, BackendFault

RING = 1024
"""Goal slots in the ring (10 s at 100 Hz): how far ahead the performer may write."""

REALTIME_PRIORITY = 20
"""SCHED_FIFO priority the loop asks for (1-99; ros2_control's default is 50, for a whole
controller manager): above every normal process, below the kernel's own threads."""

START_TIMEOUT = 120.0
"""s the loop's process may take to start and open its backend (a loaded machine, a slow bus)."""

ROOT = Path(__file__).resolve().parents[2]
"""Where the styler and hw packages are (given to the loop's interpreter)."""


@dataclass
class GoalStats:
    """Figures of the goals the loop has sent: the largest per-tick step per joint (rad), goals
    with a joint outside its range (the backends clamp them at the wire; a correct plan has
    none), ticks sent."""

    max_step: np.ndarray
    outside: int = 0
    ticks: int = 0


class _Shared:
    """The memory both processes map: the next tick, counts, the ring's stamps and goals, the
    largest steps."""

    def __init__(self, buffer, joints: int):
        self.buffer = buffer
        self.header = np.frombuffer(buffer, np.int64, 3)  # next tick, outside, ticks
        self.stamps = np.frombuffer(buffer, np.int64, RING, 3 * 8)
        at = (3 + RING) * 8
        self.max_step = np.frombuffer(buffer, np.float64, joints, at)
        self.slots = np.frombuffer(buffer, np.float64, RING * joints,
                                   at + joints * 8).reshape(RING, joints)

    @staticmethod
    def size(joints: int) -> int:
        return (3 + RING + joints + RING * joints) * 8


class Loop:
    """The performer's side of the control loop's process: start it, write goals ahead, read its
    reports, stop it. Every method is safe to call from any thread.

    The process is a fresh interpreter (`loop.main`), not a fork of this
    threaded one, nor multiprocessing's spawn (which would run the caller's script again); it
    inherits a socket for messages and a memory-mapped file for the ring."""

    def __init__(self, backend: Backend, rate: float, lower: np.ndarray, upper: np.ndarray):
        self._setup = (backend, float(rate), np.asarray(lower, float), np.asarray(upper, float))
        joints = len(lower)
        shm = "/dev/shm" if os.path.isdir("/dev/shm") else None
        self._file = tempfile.TemporaryFile(dir=shm)  # noqa: SIM115 (closed by join)
        self._file.truncate(_Shared.size(joints))
        self._shared = _Shared(mmap.mmap(self._file.fileno(), _Shared.size(joints)), joints)
        self._shared.stamps[:] = -1
        self.stamps, self.slots = self._shared.stamps, self._shared.slots
        self._conn: Connection | None = None
        self._process: subprocess.Popen | None = None
        self._send_lock = threading.Lock()
        self.priority = ""  # the loop's scheduling, in words (set by start)

    def start(self) -> np.ndarray:
        """Start the process and open the backend there; returns the arm's present pose.
        The backend's own errors (BusError, InputError) are raised here."""
        ours, theirs = socket.socketpair()
        env = {**os.environ,
               "PYTHONPATH": os.pathsep.join(filter(None, (str(ROOT),
                                                           os.environ.get("PYTHONPATH"))))}
        mem = self._file.fileno()
        self._process = subprocess.Popen(
            [sys.executable, "-c", "import sys; from styler.runtime.loop import main; "
             "main(sys.argv[1:])", str(theirs.fileno()), str(mem)],
            pass_fds=(theirs.fileno(), mem), env=env, start_new_session=True)
        theirs.close()
        self._conn = Connection(ours.detach())
        self._conn.send_bytes(pickle.dumps(self._setup))
        if not self._conn.poll(START_TIMEOUT):
            self.join(0.0)
            raise BackendFault("loop", "the control loop did not start", "unknown")
        reply = self.recv()
        if reply is None or reply[0] == "error":
            self.join(5.0)
            if reply is None:
                raise BackendFault("loop", "the control loop ended as it started (exit "
                                   f"status {self._process.returncode})", "unknown")
            raise _rebuilt(reply[1:])
        self.priority = reply[2]
        return reply[1]

    @property
    def next_tick(self) -> int:
        """The next tick the loop sends."""
        return int(self._shared.header[0])

    def write(self, first: int, goals: np.ndarray) -> None:
        """Goals for ticks `first`, `first` + 1, ... (at most RING of them). A slot is
        stamped after its goal is written, so a slot of an older tick is never taken for its
        new one; a slot rewritten for the same tick (a cut) is taken old or new, which agree
        where the loop can be (a cut's bridge starts from the old plan's state)."""
        ticks = first + np.arange(len(goals))
        index = ticks % RING
        self.slots[index] = goals
        self.stamps[index] = ticks

    def clear(self, first: int, end: int) -> None:
        """Forget the goals written for ticks `first` to `end` (the loop holds there)."""
        if end > first:
            self.stamps[np.arange(first, min(end, first + RING)) % RING] = -1

    def recv(self) -> tuple | None:
        """The loop's next report (blocking); None once the process has gone."""
        try:
            return self._conn.recv()
        except (EOFError, OSError):
            return None

    def send(self, *command: Any) -> bool:
        """A command to the loop ("estop" or "close"); False if it has gone."""
        try:
            with self._send_lock:
                self._conn.send(command)
            return True
        except (OSError, AttributeError):
            return False

    def exit_code(self, timeout: float = 1.0) -> int | None:
        """The process's exit status once it has ended (None if it still runs)."""
        try:
            return self._process.wait(timeout) if self._process else None
        except subprocess.TimeoutExpired:
            return None

    def stats(self) -> GoalStats:
        """The goal stream's figures so far."""
        header = self._shared.header
        return GoalStats(self._shared.max_step.copy(), int(header[1]), int(header[2]))

    def join(self, timeout: float) -> None:
        """Wait for the process to end (it is killed after `timeout`)."""
        if self._process is not None:
            try:
                self._process.wait(timeout)
            except subprocess.TimeoutExpired:
                self._process.kill()
                self._process.wait(5.0)
        if self._conn is not None:
            self._conn.close()
        self._file.close()


def _run(conn: Connection, shared: _Shared) -> None:
    """The loop's process: open the backend, send a goal per tick until a fault, an estop or
    a close, then wait for the close."""
    backend, rate, lower, upper = pickle.loads(conn.recv_bytes())
    parent = os.getppid()
    try:
        present = backend.open()
    except BaseException as e:  # reported to the performer, which raises it
        conn.send(("error", *_flat(e)))
        return
    conn.send(("opened", present, _realtime()))
    header, stamps, slots, max_step = shared.header, shared.stamps, shared.slots, \
        shared.max_step
    last = np.clip(present, lower, upper)
    dt = 1.0 / rate
    tick, next_time = 0, time.perf_counter()
    health = getattr(backend, "health", None)
    try:
        while True:
            wait_until(next_time)
            late = int((time.perf_counter() - next_time) / dt)
            slot = tick % RING
            goal = last
            if stamps[slot] == tick:
                fresh = slots[slot].copy()
                if stamps[slot] == tick:
                    goal = fresh
            np.maximum(max_step, np.abs(goal - last), out=max_step)
            header[1] += int(np.any((goal < lower - 1e-9) | (goal > upper + 1e-9)))
            header[2] += 1
            last = goal
            wall = time.time()
            try:
                feedback = backend.send(goal, tick)
            except BackendFault as fault:
                conn.send(("fault", fault.kind, fault.message, fault.safe_state))
                break
            except Exception as e:  # e.g. the log's disk is full: a fault, in a safe state
                conn.send(("fault", "loop", f"the control loop failed ({e}); "
                           f"{_safe_stop(backend)}", "unknown"))
                break
            report = ["tick", tick, wall, feedback.pose]
            now_health = getattr(backend, "health", None)
            if now_health is not health:
                health = now_health
                report.append(health)
            conn.send(tuple(report))
            tick += 1 + late  # an overrun skips ticks: the plan stays on time
            header[0] = tick
            next_time += (1 + late) * dt
            if os.getppid() != parent:
                os._exit(0)  # the performer died: leave the servos to their watchdog
            if conn.poll():
                command = conn.recv()
                if command[0] == "estop":
                    conn.send(("estopped", backend.safe_stop()))
                    break
                if command[0] == "close":
                    return
        conn.send(("ended",))
        while True:  # after a fault or an estop: answer until closed
            command = conn.recv()
            if command[0] == "estop":
                conn.send(("estopped", backend.safe_stop()))
            elif command[0] == "close":
                return
    except (EOFError, OSError):  # the socket: the performer died
        os._exit(0)
    finally:
        backend.close()


def _safe_stop(backend: Backend) -> str:
    """The backend's safe state after an unexpected error, in words."""
    try:
        return backend.safe_stop()
    except Exception as e:
        return f"safe state unknown ({e})"


def _realtime() -> str:
    """Ask for real-time scheduling (the loop then waits for no normal process); says what it
    got. Without the permission (root, CAP_SYS_NICE or an rtprio limit) it runs as any
    process does, and ticks may come late when the machine is busy."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(REALTIME_PRIORITY))
    except (AttributeError, OSError) as e:  # not Linux, or not permitted
        why = "not permitted" if isinstance(e, PermissionError) else "not available here"
        return f"normal priority (real-time scheduling {why}: see the README)"
    return f"real-time priority (SCHED_FIFO {REALTIME_PRIORITY})"


def _flat(e: BaseException) -> tuple:
    """An exception as plain values (custom exceptions do not all survive pickling)."""
    if isinstance(e, BusError):
        return ("bus", e.kind, e.message, tuple(e.ids))
    if isinstance(e, InputError):
        return ("input", e.problem, e.source, e.field)
    if isinstance(e, OSError):  # e.g. a log file that cannot be written
        return ("os", e.errno, e.strerror, e.filename)
    return ("other", f"{type(e).__name__}: {e}")


def _rebuilt(flat: tuple) -> Exception:
    kind, *args = flat
    if kind == "bus":
        return BusError(args[0], args[1], args[2])
    if kind == "input":
        return InputError(args[0], source=args[1], field=args[2])
    if kind == "os":
        return OSError(*args)
    return BackendFault("loop", f"the backend did not open: {args[0]}", "unknown")


def main(argv: list[str]) -> None:
    """The loop's process, given its socket's and its memory's file descriptors (started by
    `Loop.start`)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the performer stops the arm first
    conn, fd = Connection(int(argv[0])), int(argv[1])
    size = os.fstat(fd).st_size
    joints = (size // 8 - 3 - RING) // (RING + 1)
    _run(conn, _Shared(mmap.mmap(fd, size), joints))
