"""The control loop: a process of its own that owns the backend and sends one goal per tick.

The performer sends goals ahead on a socket; the loop keeps them in a ring of slots, each
stamped with the tick it is for, and at each tick sends its slot when the stamp matches, else
holds the last goal. A change of the plan (a cut-in, a stop, a new segment) is applied by the
loop itself between two ticks, and only if it has not yet sent the tick the change starts at;
otherwise the old plan goes on untouched and the performer plans again further ahead. So no
goal of an old plan is ever followed by one of a new plan it does not join (a performer
stalled for longer than its lead, on a loaded machine, used to cause exactly that jump).

A process, not a thread, so that no planning and no HTTP request in the performer's process can
hold the interpreter lock the loop needs at each tick (on two cores that cost 30 ms periods).

The loop reports each tick (its number, the wall time the goal was written, the pose read) and
any fault, after the servo health read in the tick that faulted, on a socket. It runs in a
session of its own (a terminal's Ctrl-C reaches the performer, which stops the arm smoothly
first, then closes the loop) and, if the performer's process dies, ends without touching the
bus: the servos' watchdog then stops them.
"""

from __future__ import annotations

import mmap
import os
import pickle
import signal
import socket
import struct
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
from hw.realtime import ask_realtime
from hw.stream import wait_until
from styler.errors import InputError
from styler.runtime.backends import Backend, BackendFault

RING = 1024
"""Goal slots in the ring (10 s at 100 Hz): how far ahead the performer may write."""

ACK_TIMEOUT = 30.0
"""s the performer waits for the loop to answer a change of the plan before it takes the loop
for stuck (a fault: the loop answers within a tick of reading it)."""

START_TIMEOUT = 120.0
"""s the loop's process may take to start and open its backend (a loaded machine, a slow bus)."""

ROOT = Path(__file__).resolve().parents[2]
"""Where the styler and hw packages are (given to the loop's interpreter)."""


@dataclass
class GoalStats:
    """Figures of the goals the loop has sent. `max_step`: the largest step per joint in rad
    per tick elapsed (an overrun skips ticks and the plan stays on time, so this is the plan's
    own speed); `max_sent_step`: per goal sent (what a servo saw after an overrun). Goals with
    a joint outside its range (the backends clamp them at the wire; a correct plan has none),
    ticks sent, ticks skipped by overruns, and ticks starved (held because their goals came
    after the loop had got there: a performer held up for seconds)."""

    max_step: np.ndarray
    max_sent_step: np.ndarray | None = None
    outside: int = 0
    ticks: int = 0
    skipped: int = 0
    starved: int = 0


NEXT, OUTSIDE, TICKS, SKIPPED, STARVED, ENDED, ACK = range(7)
"""The shared header's fields (int64): the next tick, the counts of GoalStats, whether the
loop has stopped sending (a fault or an estop), and its answer to the last change of the plan
(2 × the change's number + 1 if it was taken: one store, read whole)."""


class _Shared:
    """The memory both processes map: the header, then the largest steps (per tick elapsed,
    per goal sent)."""

    def __init__(self, buffer, joints: int):
        self.buffer = buffer
        self.header = np.frombuffer(buffer, np.int64, ACK + 1)
        self.max_step = np.frombuffer(buffer, np.float64, joints, (ACK + 1) * 8)
        self.max_sent = np.frombuffer(buffer, np.float64, joints, (ACK + 1 + joints) * 8)

    @staticmethod
    def size(joints: int) -> int:
        return (ACK + 1 + 2 * joints) * 8

    @staticmethod
    def joints(size: int) -> int:
        return (size // 8 - (ACK + 1)) // 2


class Ring:
    """The loop's goals ahead: RING slots, each stamped with the tick it is for."""

    def __init__(self, joints: int):
        self.stamps = np.full(RING, -1, np.int64)
        self.slots = np.zeros((RING, joints))

    def take(self, tick: int) -> np.ndarray | None:
        """The goal for `tick`, or None if there is none."""
        slot = tick % RING
        return self.slots[slot].copy() if self.stamps[slot] == tick else None

    def apply(self, tick: int, guard: int | None, clear: tuple[int, int],
              writes: list[tuple[int, np.ndarray]]) -> tuple[bool, int]:
        """Goals from the performer, `tick` being the next to send. A change of the plan from
        tick `guard` on is taken whole or, if `guard` has passed, not at all: first the ticks
        `clear` are forgotten, then each (first tick, goals) is written. Returns whether it
        was taken, and how many of its goals came for ticks already sent (starved ticks)."""
        if guard is not None and guard < tick:
            return False, 0
        starved = 0
        a, b = clear
        if b > a:
            self.stamps[np.arange(max(a, tick), min(b, tick + RING)) % RING] = -1
        for first, goals in writes:
            ticks = first + np.arange(len(goals))
            ahead = (ticks >= tick) & (ticks < tick + RING)  # a late top-up: what is left
            starved += int(np.count_nonzero(ticks < tick))
            self.slots[ticks[ahead] % RING] = goals[ahead]
            self.stamps[ticks[ahead] % RING] = ticks[ahead]
        return True, starved


class Loop:
    """The performer's side of the control loop's process: start it, send goals ahead, read its
    reports, stop it. Every method is safe to call from any thread.

    The process is a fresh interpreter (`loop.main`), not a fork of this
    threaded one, nor multiprocessing's spawn (which would run the caller's script again); it
    inherits a socket for messages and a memory-mapped file for the header (its next tick,
    its figures, its answers to changes of the plan)."""

    def __init__(self, backend: Backend, rate: float, lower: np.ndarray, upper: np.ndarray):
        self._setup = (backend, float(rate), np.asarray(lower, float), np.asarray(upper, float))
        joints = len(lower)
        shm = "/dev/shm" if os.path.isdir("/dev/shm") else None
        self._file = tempfile.TemporaryFile(dir=shm)  # noqa: SIM115 (closed by join)
        self._file.truncate(_Shared.size(joints))
        self._shared = _Shared(mmap.mmap(self._file.fileno(), _Shared.size(joints)), joints)
        self._conn: Connection | None = None
        self._process: subprocess.Popen | None = None
        self._send_lock = threading.Lock()
        self._changes = 0  # changes of the plan sent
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
        return int(self._shared.header[NEXT])

    def send_goals(self, writes: list[tuple[int, np.ndarray]], clear: tuple[int, int] = (0, 0),
                   guard: int | None = None) -> bool:
        """Goals for the ring (see `Ring.apply`): each (first tick, goals), at most RING ticks
        ahead, after forgetting the ticks `clear`. Without a
        `guard`, a top-up, sent without waiting. With one, a change of the plan from that tick:
        this waits for the loop's answer and is True only if the loop took it (False too if
        the loop has gone)."""
        with self._send_lock:
            if not self._frame(("goals", guard, clear, writes)):
                return False
            if guard is not None:
                self._changes += 1  # the loop numbers the changes it answers the same way
            change = self._changes
        if guard is None:
            return True
        header = self._shared.header
        deadline = time.perf_counter() + ACK_TIMEOUT
        while (answer := int(header[ACK])) // 2 < change:
            if self._process.poll() is not None:
                return False
            if time.perf_counter() > deadline:
                raise BackendFault("loop", "the control loop did not answer a change of the "
                                   f"plan within {ACK_TIMEOUT:g} s", "unknown")
            time.sleep(0.0005)
        return bool(answer % 2)

    @property
    def ended(self) -> bool:
        """Whether the loop has stopped sending goals (after a fault or an estop)."""
        return bool(self._shared.header[ENDED])

    def _frame(self, message: Any) -> bool:
        """Send a message in one write, framed as `Connection.send` frames it (which writes a
        long one's length and its bytes apart: the loop, seeing the length, would wait for the
        bytes as long as this thread waits for the interpreter lock). False if the loop has
        gone."""
        payload = pickle.dumps(message, pickle.HIGHEST_PROTOCOL)
        frame = memoryview(struct.pack("!i", len(payload)) + payload)
        try:
            while frame:
                frame = frame[os.write(self._conn.fileno(), frame):]
        except (OSError, AttributeError):
            return False
        return True

    def recv(self) -> tuple | None:
        """The loop's next report (blocking); None once the process has gone."""
        try:
            return self._conn.recv()
        except (EOFError, OSError):
            return None

    def send(self, *command: Any) -> bool:
        """A command to the loop ("estop" or "close"; an "estop" may carry a number, which its
        "estopped" answer repeats); False if it has gone."""
        with self._send_lock:
            return self._frame(command)

    def exit_code(self, timeout: float = 1.0) -> int | None:
        """The process's exit status once it has ended (None if it still runs)."""
        try:
            return self._process.wait(timeout) if self._process else None
        except subprocess.TimeoutExpired:
            return None

    def stats(self) -> GoalStats:
        """The goal stream's figures so far."""
        header = self._shared.header
        return GoalStats(self._shared.max_step.copy(), self._shared.max_sent.copy(),
                         int(header[OUTSIDE]), int(header[TICKS]), int(header[SKIPPED]),
                         int(header[STARVED]))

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
    conn.send(("opened", present, ask_realtime()))
    header, max_step, max_sent = shared.header, shared.max_step, shared.max_sent
    ring = Ring(len(lower))
    last, last_tick = np.clip(present, lower, upper), -1
    dt = 1.0 / rate
    tick, next_time = 0, time.perf_counter()
    health = getattr(backend, "health", None)
    try:
        while True:
            wait_until(next_time)
            late = int((time.perf_counter() - next_time) / dt)
            goal = ring.take(tick)
            if goal is None:
                goal = last
            step = np.abs(goal - last)
            np.maximum(max_sent, step, out=max_sent)
            np.maximum(max_step, step / (tick - last_tick), out=max_step)
            header[OUTSIDE] += int(np.any((goal < lower - 1e-9) | (goal > upper + 1e-9)))
            header[TICKS] += 1
            last, last_tick = goal, tick
            wall = time.time()
            try:
                feedback = backend.send(goal, tick)
            except BackendFault as fault:
                header[ENDED] = 1
                if getattr(backend, "health", None) is not health:  # what caused the fault
                    conn.send(("health", backend.health))
                conn.send(("fault", fault.kind, fault.message, fault.safe_state))
                break
            except Exception as e:  # e.g. the log's disk is full: a fault, in a safe state
                header[ENDED] = 1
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
            header[SKIPPED] += late
            header[NEXT] = tick
            next_time += (1 + late) * dt
            if os.getppid() != parent:
                os._exit(0)  # the performer died: leave the servos to their watchdog
            command = _obey(conn, ring, header, tick)
            if command and command[0] == "estop":
                header[ENDED] = 1
                conn.send(("estopped", backend.safe_stop(), *command[1:]))
                break
            if command and command[0] == "close":
                return
        conn.send(("ended",))
        while True:  # after a fault or an estop: answer until closed (no change is taken)
            command = _obey(conn, None, header, tick, wait=True)
            if command and command[0] == "estop":  # answered with its number, if it has one
                conn.send(("estopped", backend.safe_stop(), *command[1:]))
            elif command and command[0] == "close":
                return
    except (EOFError, OSError):  # the socket: the performer died
        os._exit(0)
    finally:
        backend.close()


def _obey(conn: Connection, ring: Ring | None, header: np.ndarray, tick: int,
          wait: bool = False) -> tuple | None:
    """Apply the goals the performer has sent, answering each change of the plan in the
    header (refused without a ring: the loop has ended); returns an "estop" or "close"
    command if one came (what follows it is read later). `wait`: block for the first message."""
    while wait or conn.poll():
        wait = False
        command = conn.recv()
        if command[0] != "goals":
            return command
        guard, clear, writes = command[1:]
        taken, starved = ring.apply(tick, guard, clear, writes) if ring else (False, 0)
        header[STARVED] += starved
        if guard is not None:
            header[ACK] = (int(header[ACK]) // 2 + 1) * 2 + int(taken)
    return None


def _safe_stop(backend: Backend) -> str:
    """The backend's safe state after an unexpected error, in words."""
    try:
        return backend.safe_stop()
    except Exception as e:
        return f"safe state unknown ({e})"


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
    _run(conn, _Shared(mmap.mmap(fd, size), _Shared.joints(size)))
