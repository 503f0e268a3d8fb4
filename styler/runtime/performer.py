"""The performer: styler as the live motion runtime of a social robot.

One control loop (styler.runtime.loop, a process of its own) owns the backend and sends one goal
per tick from the *plan*: goal samples already styled, bridged and physics-checked, sent
ahead into the loop's ring. Every other call is thread-safe, plans in the caller's thread or the
planner's, and only commits finished, checked samples to the plan, `lead` seconds ahead of the
loop, so the loop never waits for a check. A commit the loop gets to first (this process held
up for longer than the lead) is refused by the loop whole and made again further ahead.

    perform(gesture, emotion, intensity, when="queue" | "now" | "if_idle", blend=0.3)
    set_mood(emotion | None, intensity, ramp, restyle="next" | "now")
    stop()  (smooth, ~0.5 s, clears the queue) · estop()  (the backend's safe state at once)

Every segment enters from the plan's own state at its splice tick (pose, velocity and
acceleration) through a quintic bridge (styler.motion.transition), so a cut-in, a queue or a
stop never jumps in position or speed. When nothing plays, breaths (styler.runtime.idle) styled
by the mood fill the plan. Events ("queued", "started", "marker", "done", "cancelled", "failed",
"refused", "mood", "stopped", "fault") go to every subscriber's queue, never blocking the loop.
"""

from __future__ import annotations

import contextlib
import math
import os
import queue
import threading
import time
from collections import deque
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np

from styler.errors import InputError
from styler.library import Library
from styler.library.catalog import NEUTRAL
from styler.library.prepare import Prepared, prepare
from styler.motion.numbers import finite_number, kind
from styler.motion.trajectory import Trajectory
from styler.motion.transition import (
    at_rest,
    braked_bridge,
    bridge,
    bridge_duration,
    smooth_stop,
    state_at,
    stopping_point,
)
from styler.physics import heat
from styler.physics.check import CheckLimits, Report, Violation, check, required_torque
from styler.robot.arm import JOINTS, Arm, load_arm
from styler.runtime.backends import Backend, BackendFault, Feedback
from styler.runtime.idle import breath
from styler.runtime.loop import GoalStats, Loop
from styler.runtime.performance import FINAL, WHEN, Performance
from styler.style.transform import MAX_INTENSITY, Blend, check_intensity

LEAD = 0.06
"""s between a request and the tick where its first new goal is committed: the planning budget
(style, bridge, check) of a cut-in. A plan that misses it is re-spliced further ahead."""

HORIZON = 0.6
"""s before the plan runs out at which the planner commits what comes next."""

STOP_TIME = 0.5
"""s of a smooth stop's deceleration."""

SPEED_WINDOW = 0.05
"""s over which `state()`'s measured velocity is taken (see `Speedometer`)."""

STOP_WAIT = 2.0
"""s `settle` waits for the smooth stop to be reported before it applies the safe state."""

STOP_WITHIN = 2.0
"""s ahead a stop may start at most, when the loop keeps getting to its splice first (a
machine so loaded that the performer's thread waits longer than the lead, again and again)."""

STILL = 1e-3
"""rad/s: the fastest joint speed at which the plan counts as at rest (a gesture ends at
rest to within a few µrad/s; one cut short mid-motion moves far faster)."""

ENTRY_SPEED = 1.0
"""rad/s: the fastest joint of an entry bridge (calm; well below every servo's limit)."""

OVERSHOOT = 1.1
"""Factor on a joint's speed at a bridge's ends that the bridge may reach (see `_entry`)."""

RANGE_SLACK = 0.01
"""rad outside its range a rested joint may read (on its hard stop) and still be entered from
the range's edge."""

PLANNING_MARGIN = 1.3
"""A cut-in splices this many times the recent planning time ahead (at least LEAD)."""

BRAKE_TIME = 0.3
"""s of the smooth stop that begins an entry from a motion no single bridge can leave."""

ENTRY_TRIES, ENTRY_GROWTH = 4, 1.8
"""An entry whose check fails within the bridge is tried again this many times in all, each
bridge this many times longer (a bridge's speed limit does not bound its torques)."""

LEAVE_WITHIN = 1.0
"""s ahead within which a cut-in looks for a tick it can leave the present motion from (at
the speed limit and still accelerating, no bridge can keep to it: a few ticks later, one can)."""

RESTYLE_BLEND = 1.0
"""s, the shortest blend from a gesture into its own re-styled rest (their poses differ)."""

JOIN = 1.0
"""s of a gesture after its entry that the segment check simulates (see `_checked`)."""

PLANNER_WAKE = 0.02
"""s between the planner's looks at the plan when nothing asks it."""

WINDOW = 500
"""Ticks of the plan sent ahead to the loop's ring (topped up when half is left: a follower
held up for 2.5 s would starve the loop); with the lead, within the ring's RING."""

MOOD_CACHE = 64
"""Motions styled by a mood (gestures and breaths) kept for the next request."""

ESTOP_WAIT = 5.0
"""s an estop waits for the loop to confirm the safe state."""

AHEAD_NICE = 19
"""Scheduling niceness of the thread that prepares the library ahead (the lowest priority)."""

MIN_RATE = 10.0
"""Hz, the slowest goal rate the performer accepts: below it a bridge or a stop is a handful of
steps (and the 60 ms lead one). The fastest is the backend's `max_rate` (MuJoCo's 2 ms step;
for the servos hw.stream.MAX_STREAM_RATE, as play --hw)."""


@dataclass(eq=False)
class Segment:
    """Committed goal samples from tick `start`; `events` are (tick offset, event dict)."""

    kind: str  # "gesture" | "idle" | "stop"
    start: int
    goals: np.ndarray  # (n, 9) rad, one per tick
    performance: Performance | None = None
    events: list[tuple[int, dict[str, Any]]] = field(default_factory=list)

    @property
    def end(self) -> int:
        """First tick after the segment."""
        return self.start + len(self.goals)


@dataclass(frozen=True)
class Mood:
    """The standing emotion: gestures without their own and the idle motion take it."""

    spec: str | None = None
    intensity: float = 1.0
    ramp: float = 1.0
    since: float = 0.0  # performer time it was set
    previous: tuple[str | None, float] = (None, 0.0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {"emotion": self.spec, "intensity": self.intensity, "ramp": self.ramp}


class Performer:
    """A resident runtime on one backend; see the module docstring. Use as a context manager
    or call `start()` and `close()`."""

    def __init__(self, backend: Backend, *, library: Library | None = None,
                 rate: float = 100.0, idle: bool = True, lead: float = LEAD,
                 arm: Arm | None = None, limits: CheckLimits | None = None,
                 prepare_ahead: bool = True):
        fastest = backend.max_rate
        if not (finite_number(rate) and MIN_RATE <= rate <= fastest):
            raise InputError(f"must be {MIN_RATE:g} to {fastest:g} Hz for the {backend.name} "
                             f"backend, got {rate!r}", field="rate")
        if not (finite_number(lead) and 0 < lead <= 1):
            raise InputError(f"must be more than 0 and at most 1 s, got {lead!r}", field="lead")
        self.backend = backend
        self.library = library or Library()
        self.rate = float(rate)
        self.arm = arm or load_arm()
        self.limits = limits or CheckLimits(control_rate=self.rate)
        self.lead_ticks = max(1, math.ceil(lead * self.rate))
        self.idle_enabled = idle
        self.prepare_ahead = prepare_ahead
        self.ahead = (0, 0)  # pairs prepared ahead so far, of how many
        self.prepared_ahead = threading.Event()  # set when every pair has been
        self._requests = 0  # requests being planned (preparing ahead waits for them)
        self.replans = 0  # commits made again further ahead (planning outlasted the lead)
        self.outrun = 0  # changes of the plan the loop refused (it had got to them first)
        self._servo_speed = self.limits.velocity_fraction * np.array(
            [s.no_load_speed for s in self.arm.servos])
        self._speed_limit = np.minimum(ENTRY_SPEED, self._servo_speed)
        self._continuous = np.array([s.continuous_torque for s in self.arm.servos])
        self._lock = threading.RLock()
        self._plan: deque[Segment] = deque()
        self._pending: deque[Performance] = deque()
        self._performances: dict[str, Performance] = {}
        self._control: Loop | None = None
        self._written = 0  # the plan is in the loop's ring up to this tick
        self._stale = 0  # the ring holds cut goals up to this tick (see `_cut`)
        self._estops = 0  # e-stops asked so far (each is numbered)
        self._answered = (0, "")  # the latest e-stop the loop answered, and its safe state
        self._answer = threading.Condition()
        self._reports: queue.SimpleQueue = queue.SimpleQueue()  # the loop's, as read
        self.health: Feedback | None = None  # the backend's last servo health reading
        self._hold: np.ndarray | None = None  # goal held when the plan runs out
        self._playing: Performance | None = None
        self._mood = Mood()
        self._idle_paused = False
        self._subscribers: list[queue.SimpleQueue] = []
        self._events: queue.SimpleQueue = queue.SimpleQueue()
        self._emitted = self._dispatched = 0  # events made, and handed to the subscribers
        self._emit_lock = threading.Lock()
        self._wake = threading.Event()
        self._running = False
        self._closed = False  # the event dispatcher runs until close()
        self._refusing = ""  # why new motion is refused while the rest stops (refuse_new)
        self._fault: BackendFault | None = None
        self._estopped_in: str | None = None  # after an estop or close: the safe state left
        self._stopped_by = "estop"  # which of the two
        self._final = ""  # close's sentence, said again by a second close
        self._pose = np.full(len(JOINTS), np.nan)
        self._velocity = np.zeros(len(JOINTS))
        self._speedometer = Speedometer(self.rate)
        # per-joint heat (styler.physics.heat) the next check starts from: the arm has rested
        # unpowered, so cold; then the end of each committed segment (an interim estimate)
        self._heat = np.zeros(len(JOINTS))
        self._heat_tick = 0  # the plan tick self._heat is for
        self._t0 = 0.0
        self._threads: list[threading.Thread] = []
        self._planning = LEAD  # s, recent planning time of a commit (moving average)
        self._mood_cache: dict[tuple, Prepared] = {}
        self._torques: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        self._cache_lock = threading.Lock()  # the caches are filled outside self._lock
        self.stopped = threading.Event()  # set when the loop has ended

    # ---- lifecycle ----------------------------------------------------------------------

    def start(self) -> Performer:
        """Start the loop's process, which opens the backend (from a rested arm: its present
        pose); the backend's errors are raised here. A performer starts once (InputError
        after that: make a new one)."""
        if self._control is not None or self._closed or self._estopped_in is not None:
            ended = self._closed or self._estopped_in is not None
            raise InputError("this performer has " + ("ended; make a new one to move again"
                             if ended else "already started (a performer starts once)"),
                             field="performer")
        self._control = Loop(self.backend, self.rate, self.arm.lower, self.arm.upper)
        present = self._control.start()
        self._hold = np.clip(present, self.arm.lower, self.arm.upper)
        self._pose = present
        self._running = True
        self._t0 = time.perf_counter()
        jobs = [(self._read, "performer-read"), (self._follow, "performer-follow"),
                (self._planner, "performer-plan"),
                (self._dispatch, "performer-events")]
        if self.prepare_ahead:
            pairs = [(g, e) for e in self.library.emotion_names()
                     for g in self.library.gesture_names()]
            self.ahead = (0, len(pairs))
            jobs.append((lambda: self._prepare_ahead(pairs), "performer-ahead"))
        else:
            self.prepared_ahead.set()
        for target, name in jobs:
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def __enter__(self) -> Performer:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def settle(self, reason: str = "the performer closed") -> str:
        """End the performer safely: decelerate smoothly to a hold (about STOP_TIME s, waited
        for up to STOP_WAIT s), then the backend's safe state; what was queued or played
        ends cancelled with `reason`. Returns one sentence: how it stopped and the state the
        arm was left in (after an estop or a fault, the state that left)."""
        state = self.state()
        if not state["running"] and self._estops and self._fault is None:
            with self._answer:  # an estop under way: its answer, not "not started"
                self._answer.wait_for(lambda: self._estopped_in is not None, ESTOP_WAIT)
            state = self.state()
        if not state["running"]:
            if state["stopped_by"] == "estop":
                return f"the performer had ended: emergency stop; {state['safe_state']}"
            return f"the performer had ended: {state['fault'] or 'not started'}"
        self.refuse_new(reason)
        stopped = threading.Event()
        q = self.subscribe()
        waiter = threading.Thread(target=_wait_for, args=(q, "stopped", stopped), daemon=True)
        waiter.start()
        with contextlib.suppress(InputError):  # a fault may end it meanwhile
            self._stop(reason)
        stopped.wait(STOP_WAIT)
        self.unsubscribe(q)
        q.put(None)
        smooth = "stopped smoothly" if stopped.is_set() else "stop not confirmed"
        return f"{smooth}; {self._safe_state('close', reason)}"

    def close(self) -> str:
        """`settle` (a smooth stop, then the safe state), end the loop and release the
        backend; every handle has ended (`wait` returns). Returns `settle`'s sentence."""
        if self._closed:
            return self._final
        self._final = (self.settle() if self._control is not None
                       else "not started: no servo was driven")
        with self._lock:
            for handle in self._unfinished():
                self._end(handle, "cancelled", "the performer closed")
        self._running = False
        self._closed = True
        self._wake.set()
        if self._control is not None:
            self._control.send("close")
        for thread in self._threads:
            if thread is not threading.current_thread():
                thread.join(timeout=5.0)
        if self._control is not None:
            self._control.join(5.0)
        return self._final

    @property
    def loop_priority(self) -> str:
        """How the control loop is scheduled, in words (real-time or normal priority)."""
        return self._control.priority if self._control else "not started"

    @property
    def stats(self) -> GoalStats:
        """Figures of the goals the loop has sent (largest step, goals outside the ranges)."""
        return self._control.stats() if self._control else GoalStats(np.zeros(len(JOINTS)))

    @property
    def _tick(self) -> int:
        """The next tick the loop sends."""
        return self._control.next_tick if self._control else 0

    @property
    def now(self) -> float:
        """Seconds since the loop started."""
        return time.perf_counter() - self._t0

    # ---- the public API -----------------------------------------------------------------

    def perform(self, gesture: str, emotion: str | None = None, intensity: float | None = None,
                when: str = "queue", blend: float = 0.3) -> Performance:
        """Style, check and schedule a gesture; returns its handle at once (queued, or refused
        with the reason). Unknown names, a bad blend or option raise InputError and queue
        nothing. `emotion` None takes the mood when the gesture starts."""
        if not isinstance(gesture, str):
            raise InputError(f"must be a gesture name or a file path, not {kind(gesture)}",
                             field="gesture")
        if when not in WHEN:
            raise InputError(f"unknown policy {when!r}; use {', '.join(WHEN)}", field="when")
        if not (finite_number(blend) and 0 <= blend <= 5):
            raise InputError(f"must be 0 to 5 s, got {blend!r}", field="blend")
        if intensity is not None and not (finite_number(intensity)
                                          and 0 <= intensity <= MAX_INTENSITY):
            raise InputError(f"must be 0 to {MAX_INTENSITY:g}, got {intensity!r}",
                             field="intensity")
        try:  # unknown names raise here, listing the valid ones; a file's, naming it
            self.library.gesture(gesture)
        except InputError as e:
            raise e.at(field="gesture") from None
        mood = self._mood
        spec, scale = (emotion, 1.0) if emotion is not None else (mood.spec, mood.intensity)
        if spec is not None:  # a mood-styled one: as the mood is now
            try:
                styling = self.library.blend(spec)
            except InputError as e:
                raise e.at(field="emotion") from None
            check_intensity(styling.scaled(scale), 1.0 if intensity is None else intensity)
        self._ensure_accepting()
        handle = Performance(gesture, emotion or "", 1.0 if intensity is None else intensity,
                             when, float(blend))
        handle._cancel = self.cancel
        with self._lock:
            self._requests += 1
        try:
            return self._schedule(handle)
        finally:
            with self._lock:
                self._requests -= 1

    def _schedule(self, handle: Performance) -> Performance:
        """Style and check a validated request, then queue it or cut in (see `perform`)."""
        # style and check now (the caller waits): duration and markers are known at once, an
        # infeasible gesture is refused at once; a mood-styled one is styled again when it
        # starts if the mood has changed by then
        when = handle.when
        try:
            prepared, _ = self._styled(handle, self.now)
        except Exception as e:  # a planning bug fails this request only
            with self._lock:
                self._performances[handle.id] = handle
                self._fail(handle, e)
            return handle
        with self._lock:
            if self._refusing:  # a shutdown began while it was styled: nothing new moves
                self._performances[handle.id] = handle
                self._end(handle, "cancelled", self._refusing)
                return handle
            if not self._accept(handle, prepared):
                return handle
            if when == "if_idle" and (self._playing is not None or self._pending
                                      or self._on_its_way()):  # the arm moves for it
                self._refuse(handle, "busy", "something is playing (when=if_idle)")
                return handle
            self._performances[handle.id] = handle
            if when == "now":
                self._pending.appendleft(handle)
            else:
                self._pending.append(handle)
            self._emit("queued", handle)
        if when == "now":
            self._commit_next(cut_in=True)
        self._wake.set()
        return handle

    def cancel(self, handle: Performance | str) -> None:
        """Drop a queued performance (its handle or id), or stop the playing one smoothly.
        One committed to the plan but not begun is taken out of it (what was committed after
        it is queued again, in order); one whose entry is already on its way to the loop
        stops smoothly as it starts."""
        self._ensure_running()
        if not isinstance(handle, Performance):
            if not isinstance(handle, str):
                raise InputError(f"must be a performance or its id, not {kind(handle)}",
                                 field="id")
            handle = self.performance(handle)
        with self._lock:
            if handle in self._pending and handle.reason == "restyled":
                self._drop_restyling(handle)  # playing, its rest being re-styled: drop that
            elif handle in self._pending:
                self._pending.remove(handle)
                self._end(handle, "cancelled", "cancelled by the caller")
                return
            seg = next((s for s in self._plan if s.performance is handle), None)
            if seg is not None and self._playing is not handle and not handle.ended:
                if seg.start < self._tick + self.lead_ticks:
                    handle._stop_on_start = True
                    return
                later = [s.performance for s in self._plan if s.start > seg.start
                         and s.performance is not None and not s.performance.ended]
                # what it cut in on was cut short where it begins: stop that smoothly there
                moving = np.max(np.abs(self._splice_state(seg.start - 1)[1])) > STILL
                if not self._splice(seg.start, self._stop_at(seg.start) if moving else None):
                    handle._stop_on_start = True
                    return
                self._queue_again(later)
                self._end(handle, "cancelled", "cancelled by the caller")
                return
            playing = self._playing is handle
        if playing:
            self._stop_motion("cancelled by the caller", requeue=True)

    def set_mood(self, emotion: str | None, intensity: float = 1.0, ramp: float = 1.0,
                 restyle: str = "next") -> Mood:
        """Set the standing emotion (None: neutral). It ramps in over `ramp` s: the idle
        motion follows it, and a gesture without its own emotion takes it as it stands when
        the gesture starts; `restyle="now"` also re-styles the rest of a playing mood-styled
        gesture, with the mood as it stands then."""
        self._ensure_accepting()
        if not (finite_number(intensity) and 0 <= intensity <= MAX_INTENSITY):
            raise InputError(f"must be 0 to {MAX_INTENSITY:g}, got {intensity!r}",
                             field="intensity")
        if emotion is not None:  # a mood every gesture can take (at intensity 1)
            check_intensity(self.library.blend(emotion), intensity)
        if not (finite_number(ramp) and 0 <= ramp <= 60):
            raise InputError(f"must be 0 to 60 s, got {ramp!r}", field="ramp")
        if restyle not in ("next", "now"):
            raise InputError(f"unknown {restyle!r}; use next or now", field="restyle")
        with self._lock:
            old = self._mood
            self._mood = Mood(emotion, float(intensity), float(ramp), self.now,
                              (old.spec, old.intensity))
            self._emit("mood", None, **self._mood.to_dict())
            playing = self._playing
            if restyle == "now" and playing is not None and playing.emotion.startswith("mood:") \
                    and playing.reason != "restyled":  # one in flight takes the newest mood
                self._restyle(playing)
        self._wake.set()
        return self._mood

    def stop(self) -> None:
        """Decelerate smoothly to a hold (about STOP_TIME s) and clear the queue; idle
        resumes with the next gesture."""
        self._stop("stopped")

    def _stop(self, reason: str) -> None:
        self._ensure_running()
        with self._lock:
            while self._pending:
                self._end(self._pending.popleft(), "cancelled", reason)
            self._idle_paused = True
        self._stop_motion(reason)

    def estop(self) -> str:
        """The backend's safe state at once (hold or torque off); the performer ends and
        refuses every later command with the reason (`state()` says "stopped_by": "estop" and
        the "safe_state"). Always obeyed: once ended, the safe state is applied again."""
        return self._safe_state("estop", "emergency stop")

    def _safe_state(self, by: str, reason: str) -> str:
        """The backend's safe state at once; the performer ends, stopped by `by` ("estop" or
        "close"), what was unfinished cancelled with `reason`."""
        with self._lock:
            self._running = False
            self._estops += 1
            number = self._estops
        state = "safe state unknown: the control loop has gone"
        if self._control is None:
            state = "not started: no servo was driven"
        elif self._control.send("estop", number):
            state = self._estop_answer(number)
        with self._lock:
            for handle in self._unfinished():
                self._end(handle, "cancelled", reason)
            self._plan.clear()
            self._pending.clear()
            self._estopped_in = state
            self._stopped_by = by
            self._emit("stopped", None, state=state, emergency=by == "estop")
        with self._answer:
            self._answer.notify_all()
        return state

    def _estop_answer(self, number: int) -> str:
        """The safe state the loop left the backend in by e-stop `number` or a later one (as
        safe: e-stops asked at once share the answer); not an earlier one's, which came late,
        nor a fault's."""
        with self._answer:
            if self._answer.wait_for(lambda: self._answered[0] >= number, ESTOP_WAIT):
                return self._answered[1]
        return "safe state unknown: the control loop did not answer"

    def subscribe(self, q: Any = None) -> queue.SimpleQueue:
        """A queue that receives every event from now on (dicts): a new one, or `q` (anything
        with `put`)."""
        q = queue.SimpleQueue() if q is None else q
        with self._lock:
            self._subscribers.append(q)
        return q

    def unsubscribe(self, q: queue.SimpleQueue) -> None:
        """Stop delivering events to `q`."""
        with self._lock:
            if q in self._subscribers:
                self._subscribers.remove(q)

    def performance(self, performance_id: str) -> Performance:
        """A handle by id (InputError if unknown)."""
        try:
            return self._performances[performance_id]
        except KeyError:
            raise InputError(f"no performance {performance_id!r}", field="id") from None

    def state(self) -> dict[str, Any]:
        """What the arm does now: pose and velocity (measured), mood, what plays and waits."""
        with self._lock:
            return {
                "pose": [None if math.isnan(v) else float(v) for v in self._pose],
                "velocity": [float(v) for v in self._velocity],
                "mood": self._mood.to_dict(),
                "playing": self._playing.id if self._playing else None,
                "queue": [p.id for p in self._waiting()],
                "backend": self.backend.name,
                "running": self._running,
                "fault": self._fault.message if self._fault else None,
                **self._ended_state(),
                "prepared_ahead": list(self.ahead),
                "replans": self.replans,
                "outrun": self.outrun,
                "t": self.now,
            }

    def _on_its_way(self) -> list[Performance]:
        """Committed to the plan but not started, in order (lock held): a cut-in on its way
        in, or one cancelled on its way (it stops as it starts)."""
        return list(dict.fromkeys(s.performance for s in self._plan if s.performance is not None
                                  and s.performance.state == "queued"
                                  and s.performance is not self._playing))

    def _waiting(self) -> list[Performance]:
        """What waits to play, in order (lock held): on its way in (not cancelled), then
        queued; a gesture being re-styled plays."""
        committed = self._on_its_way()
        return [*(p for p in committed if not p._stop_on_start),
                *(p for p in self._pending if p.reason != "restyled" and p not in committed)]

    def _ended_state(self) -> dict[str, Any]:
        """What ended the performer ("stopped_by": "estop", "fault" or None), the state it left
        the arm in ("safe_state") and, if it has ended, why nothing is accepted ("ended")."""
        if self._fault is not None:
            by, safe = "fault", self._fault.safe_state
        elif self._estopped_in is not None:
            by, safe = self._stopped_by, self._estopped_in
        else:
            by = safe = None
        return {"stopped_by": by, "safe_state": safe,
                "ended": None if self._running or by is None else self._ended_because()}

    # ---- planning -----------------------------------------------------------------------

    def refuse_new(self, reason: str) -> None:
        """From now on refuse new gestures and moods with `reason` (InputError, field
        "performer"), while stop, cancel and estop still work: a shutdown has begun."""
        self._refusing = reason

    def _ensure_running(self) -> None:
        """InputError (field "performer": the server's 503) with why nothing is accepted."""
        if not self._running:
            raise InputError(self._ended_because(), field="performer")

    def _ensure_accepting(self) -> None:
        """As `_ensure_running`, and not after `refuse_new`."""
        self._ensure_running()
        if self._refusing:
            raise InputError(self._refusing, field="performer")

    def _ended_because(self) -> str:
        """Why the performer does not run, and how to go on: one line."""
        if self._fault is not None:
            return self._fault.message
        if self._estopped_in is not None and self._stopped_by == "close":
            return (f"the performer was closed ({self._estopped_in}); make a new one to move "
                    "again")
        if self._estopped_in is not None:
            return (f"stopped by an emergency stop ({self._estopped_in}); start the performer "
                    "again (restart styler serve) to resume")
        return "the performer is not running"

    @lru_cache(maxsize=512)  # noqa: B019 (one performer per process, the cache is its own)
    def _prepared(self, gesture: str, emotion: str, intensity: float) -> Prepared:
        return prepare(self.library.gesture(gesture), self.library.blend(emotion), intensity,
                       fix=True, limits=self.limits, arm=self.arm)

    def _styled(self, handle: Performance, at: float) -> tuple[Prepared, str]:
        """The handle's gesture styled, checked and repaired (cached): by its own emotion, or
        by the mood at performer time `at` (then also the mood's name)."""
        if handle.emotion and not handle.emotion.startswith("mood:"):
            return self._prepared(handle.gesture, handle.emotion, handle.intensity), ""
        blend, name = self._mood_blend(at)
        if not blend.terms:  # neutral: as prepared ahead
            return self._prepared(handle.gesture, NEUTRAL, handle.intensity), name
        key = (handle.gesture, blend.name, handle.intensity)
        cached = self._mood_cache.get(key)
        if cached is None:
            cached = prepare(self.library.gesture(handle.gesture), blend, handle.intensity,
                             fix=True, limits=self.limits, arm=self.arm)
            self._remember(key, cached)
        return cached, name

    def _remember(self, key: tuple, prepared: Prepared) -> None:
        """Keep a mood-styled motion (a ramping mood names a new blend every few hundredths
        of a second: the oldest go beyond MOOD_CACHE)."""
        with self._cache_lock:
            self._mood_cache[key] = prepared
            while len(self._mood_cache) > MOOD_CACHE:
                self._mood_cache.pop(next(iter(self._mood_cache)))

    def _accept(self, handle: Performance, prepared: Prepared) -> bool:
        """Fill in duration and markers, or refuse an infeasible gesture."""
        if prepared.playable is None:
            report = prepared.report
            self._refuse(handle, "infeasible",
                         f"{prepared.emotion} {handle.gesture} at intensity "
                         f"{prepared.intensity:g} is not feasible even after repair",
                         report)
            return False
        handle.duration = prepared.playable.duration
        handle.markers = [{"name": n, "t": t} for n, t in markers(prepared.playable)]
        return True

    def _refuse(self, handle: Performance, kind: str, reason: str,
                report: Report | None = None) -> None:
        handle.refusal = kind
        if report is not None:
            handle.violations = [{"kind": v.kind, "joint": v.joint, "time": v.time,
                                  "value": v.value, "limit": v.limit}
                                 for v in report.violations]
        self._performances[handle.id] = handle
        self._end(handle, "refused", reason)

    def _mood_blend(self, at: float) -> tuple[Blend, str]:
        """The mood as a blend at performer time `at` (ramping from the previous one)."""
        mood = self._mood
        u = 1.0 if mood.ramp <= 0 else min(1.0, max(0.0, (at - mood.since) / mood.ramp))
        terms: list = []
        names = []
        for spec, weight in ((mood.previous[0], mood.previous[1] * (1 - u)),
                             (mood.spec, mood.intensity * u)):
            if spec and weight > 0:
                scaled = self.library.blend(spec).scaled(weight).terms
                terms += scaled
                names += [f"{t.name}@{w:.3g}" for t, w in scaled]
        return Blend(tuple(terms)), "+".join(names) or "neutral"

    def _splice_state(self, tick: int) -> np.ndarray:
        """(pose, velocity, acceleration) the plan commands at `tick`; drops what comes after."""
        for seg in self._plan:
            if seg.start <= tick < seg.end:
                return state_at(seg.goals, tick - seg.start, self.rate)
        last = self._plan[-1].goals[-1] if self._plan else self._hold
        return at_rest(last)

    def _cut(self, tick: int) -> None:
        """Drop every committed sample from `tick` on (lock held); the loop's ring forgets
        them with the next `_publish`. Segments are replaced, not changed, so that the plan
        before the cut can be restored."""
        self._stale = max(self._stale, self._written)
        self._written = min(self._written, tick)
        kept: deque[Segment] = deque()
        for seg in self._plan:
            if seg.end <= tick:
                kept.append(seg)
            elif seg.start < tick:
                kept.append(replace(seg, goals=seg.goals[: tick - seg.start], events=[
                    (k, e) for k, e in seg.events if k < tick - seg.start]))
        self._plan = kept

    def _splice(self, tick: int, segment: Segment | None) -> bool:
        """Replace the plan from `tick` on by `segment` (None: by nothing), lock held. The
        loop takes the change only if it has not sent `tick` yet; if it has (this thread was
        held up for longer than the lead), the plan stays as it was and this is False."""
        before = self._plan, self._written, self._stale
        self._cut(tick)
        if segment is not None:
            self._plan.append(segment)
        fault = None
        try:
            if self._publish(guard=tick):
                return True
        except BackendFault as e:  # the loop did not answer: stuck, so a fault
            fault = e
        self._plan, self._written, self._stale = before
        if fault is not None:
            self._control.send("estop")
            self._on_fault(fault)
        elif not self._control.ended:
            self.outrun += 1
        return False

    def _find_entry(self, state: np.ndarray, body: np.ndarray, blend: float, warm: np.ndarray
                    ) -> tuple[Trajectory | None, Report | None, str]:
        """A checked entry from `state` into the body: the first feasible of ENTRY_TRIES
        rounds, each ENTRY_GROWTH longer (a bridge's speed limit does not bound its torques).
        A round tries one quintic matching the present acceleration, one releasing it, and one
        that stops first (a quintic carries the present speed along the whole bridge: from a
        fast instant the long ones leave the ranges, or cannot keep to the speed limits).
        The last checked if none is feasible, or None and why there is none."""
        entry = report = None
        why = ""
        for _ in range(ENTRY_TRIES):
            longest = blend
            for make in ("match", "release", "brake"):
                try:
                    candidate = self._entry(state, body, blend, make)
                except ValueError as e:
                    why = str(e)
                    continue
                longest = max(longest, candidate.duration)
                q = candidate.positions
                if np.any(q < self.arm.lower - RANGE_SLACK) or np.any(
                        q > self.arm.upper + RANGE_SLACK):
                    why = "every bridge from here leaves the joint ranges"
                    continue
                entry, report = candidate, self._checked(candidate, body, warm)
                if report.feasible or not any(v.time <= entry.duration
                                              for v in report.violations):
                    return entry, report, ""
            blend = ENTRY_GROWTH * longest
        return entry, report, why

    def _entry(self, state: np.ndarray, body: np.ndarray, blend: float,
               make: str = "match") -> Trajectory:
        """The bridge from `state` to the state the body's goals start in, at least `blend`
        long and within the entry speed (two samples when already there). `make`: one quintic
        matching the present acceleration ("match") or from no acceleration ("release": the
        goal's speed stays continuous), or a smooth stop first ("brake")."""
        start = state.copy()
        if make == "release":
            start[2] = 0.0
        inside = np.clip(start[0], self.arm.lower, self.arm.upper)
        start[0] = np.where(np.abs(start[0] - inside) <= RANGE_SLACK, inside, start[0])
        end = state_at(body, 0, self.rate)
        if np.max(np.abs(start - end)) < 1e-6:
            return Trajectory(np.array([0.0, 1.0 / self.rate]), np.stack([end[0], end[0]]))
        # calm, or a joint's own speed at either end if faster, with OVERSHOOT headroom: one
        # accelerating at the splice speeds up a little more before it can slow down
        ends = np.maximum(np.abs(start[1]), np.abs(end[1]))
        calm = np.minimum(np.maximum(self._speed_limit, OVERSHOOT * ends), self._servo_speed)
        shortest = max(blend, 2.0 / self.rate)
        if make == "brake":
            return braked_bridge(start, end, calm, shortest, BRAKE_TIME, self.arm.lower,
                                 self.arm.upper, self.rate)
        try:
            duration = bridge_duration(start, end, calm, shortest)
        except ValueError:  # still accelerating hard at the splice: the servos' own limit
            duration = bridge_duration(start, end, self._servo_speed, shortest)
        return bridge(start, end, duration, self.rate)

    def _samples(self, motion: Trajectory) -> np.ndarray:
        """Goals at every tick of a motion starting at its first sample."""
        n = math.ceil(motion.duration * self.rate - 1e-9) + 1
        t = np.minimum(np.arange(n) / self.rate, motion.duration)
        return motion.at(motion.times[0] + t)

    def _checked(self, entry: Trajectory, body: np.ndarray, warm: np.ndarray) -> Report:
        """The physics check of a segment as it will be streamed: the entry and the first JOIN
        s of the body checked in full (simulated servos included); the rest of the body was
        checked when it was prepared, as streamed, so only its heat is new: that goes on from
        the join's end over the body's own torques (a heat violation if it would exceed the
        rating), and the report's heat and heat_end are the whole segment's. `warm`: the heat
        at its start (`_heat_at`)."""
        lead_in = self._samples(entry)[:-1]
        goals = np.vstack([lead_in, body])
        times = np.arange(len(goals)) / self.rate
        limits = replace(self.limits, margin=0.0)
        n = min(len(goals), len(lead_in) + 1 + round(JOIN * self.rate))
        join = check(Trajectory(times[:n], goals[:n]), self.arm,
                     limits=replace(limits, heat_after="none"), heat_start=warm)
        if not join.feasible or n == len(goals):
            return join
        t, tau = self._torque(body)
        after = t >= (n - 1 - len(lead_in)) / self.rate - 1e-9  # from the join's last sample
        t = t[after] + len(lead_in) / self.rate
        continuous = self._continuous
        hot = heat.heat(t, tau[after], continuous, [j.heat_end for j in join.joints])
        peak = np.maximum(hot.max(axis=0), [j.heat for j in join.joints])
        report = replace(join, duration=float(times[-1]), joints=tuple(
            replace(j, heat=float(h), heat_end=float(e))
            for j, h, e in zip(join.joints, peak, hot[-1], strict=True)))
        over = [Violation("heat", name, float(t[np.argmax(hot[:, k])]),
                          float(continuous[k] * np.sqrt(peak[k])), float(continuous[k]),
                          0.0, 1, float(t[np.argmax(hot[:, k])]))
                for k, name in enumerate(JOINTS) if peak[k] > 1.0]
        return replace(report, feasible=False, violations=tuple(over)) if over else report

    def _heat_at(self, tick: int, pose: np.ndarray) -> np.ndarray:
        """The heat estimate at plan tick `tick` (lock held): the last committed segment's at
        its end, then, over the hold after it (the plan ran out, or stopped), relaxing toward
        holding `pose` (servos cool while the arm rests: a hot arm is not refused for ever)."""
        held = (tick - self._heat_tick) / self.rate
        if held <= 0:
            return self._heat
        still = Trajectory(np.array([0.0, 1.0]), np.vstack([pose, pose]))
        torque = required_torque(still, self.arm, self.limits)[1][0]
        return heat.heat(np.array([0.0, held]), np.vstack([torque, torque]), self._continuous,
                         self._heat)[-1]

    def _heated(self, report: Report, end: int) -> None:
        """A committed segment's heat at its end tick becomes the estimate (lock held)."""
        self._heat = np.array([j.heat_end for j in report.joints])
        self._heat_tick = end

    def _torque(self, body: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Check times (s from the body's start) and required torques of a body's goals, as
        the check computes them (kept for the bodies seen lately: a gesture's are the same
        whatever its entry)."""
        key = hash(body.tobytes())
        hit = self._torques.get(key)
        if hit is None:
            times = np.arange(len(body)) / self.rate
            hit = required_torque(Trajectory(times, body), self.arm, self.limits)
            with self._cache_lock:
                self._torques[key] = hit
                if len(self._torques) > 256:
                    self._torques.pop(next(iter(self._torques)))
        return hit

    def _commit_next(self, cut_in: bool = False, only: Performance | None = None) -> None:
        """Commit the next pending performance (or `only`, a re-styling): at once (cut-in) or
        when the plan ends. A plan that missed its splice tick (planning outlasted the lead)
        or found the plan changed is made again at once, further ahead (by what the missed try
        took, with the margin), keeping its policy. A re-styling is its own thread's alone."""
        lead = max(self.lead_ticks, math.ceil(PLANNING_MARGIN * self._planning * self.rate))
        while self._running:
            began = time.perf_counter()
            with self._lock:
                if only is not None:
                    handle = only if only in self._pending else None
                else:
                    handle = self._pending[0] if self._pending else None
                    if handle is not None and handle.reason == "restyled":
                        return
            if handle is None:
                return
            try:
                late = self._try_commit(handle, cut_in, lead)
            except Exception as e:  # a planning bug fails this gesture, and only it
                with self._lock:
                    self._fail(handle, e)
                return
            self._planning = 0.8 * self._planning + 0.2 * (time.perf_counter() - began)
            if not late:
                return
            self.replans += 1
            lead = max(lead + 1, math.ceil(PLANNING_MARGIN * late) + 1)

    def _fail(self, handle: Performance, error: Exception) -> None:
        """Planning `handle` raised (lock held): it ends failed (a `failed` event with the
        error), or a re-styling goes on as it was styled; the performer runs on. Unless another
        thread committed it meanwhile: then it plays on, checked, and the error is moot."""
        if handle not in self._pending and any(s.performance is handle for s in self._plan):
            return
        if handle.reason == "restyled" and handle in self._pending:
            self._pending.remove(handle)
            handle.reason = ""
            self._playing = handle
            self._emit("mood", handle, restyled=False, reason=f"the re-styling of {handle.id} "
                       f"failed ({error!r}); it goes on as it was")
            return
        with contextlib.suppress(ValueError):
            self._pending.remove(handle)
        if isinstance(error, InputError):  # the request's gesture or emotion, not a bug
            handle.refusal = "invalid"
            self._end(handle, "failed", error.message)
            return
        self._end(handle, "failed", f"planning failed: {error!r}")

    def _try_commit(self, handle: Performance, cut_in: bool, lead: int) -> int | None:
        """One try of `_commit_next` for `handle` (the first pending) splicing `lead` ticks
        ahead; the ticks planning took if it must be tried again, else None."""
        with self._lock:
            restyled = handle.reason == "restyled"
            first = bool(self._pending) and self._pending[0] is handle
            if handle not in self._pending or not (restyled or first):
                return
            planned_at, mood = self._tick, self._mood
            splice = self._tick + lead
            if not cut_in:
                gesture_end = max((s.end for s in self._plan if s.kind != "idle"),
                                  default=0)
                splice = max(splice, gesture_end)
            if restyled and self._rest_too_late(handle, splice):
                return
            progress = self._progress_at(handle, splice) if restyled else 0.0
            state = self._splice_state(splice)
            warm = self._heat_at(splice, state[0])
        prepared, mood_name = self._styled(handle, self.now + HORIZON)
        with self._lock:
            if handle not in self._pending:
                return  # cancelled meanwhile
            if restyled and self._mood is not mood:  # changed again: styled anew
                return max(1, self._tick - planned_at)
            if prepared.playable is None and restyled:
                self._keep_styling(handle, _why(prepared.report))
                return
            if prepared.playable is None:
                self._pending.remove(handle)
                self._accept(handle, prepared)  # refuses it
                return
        body = self._samples(prepared.playable)
        # a queued gesture blends too: it may cut the idle motion mid-breath, and the
        # shortest bridge within the speed limits can need any acceleration (torque)
        blend_time = handle.blend
        skip = passed = 0
        if restyled:  # join the new styling a blend after where it had got
            blend_time = max(blend_time, RESTYLE_BLEND)
            passed = min(len(body) - 2, round(progress * len(body)))
            skip = min(len(body) - 2, round(progress * len(body) + blend_time * self.rate))
            body = body[skip:]
        entry, report, why = self._find_entry(state, body, blend_time, warm)
        if (entry is None or not report.feasible) and cut_in and not restyled \
                and lead < LEAVE_WITHIN * self.rate:
            return lead  # no way out of the present motion here: a few ticks later
        if entry is None:
            with self._lock:
                if handle in self._pending and restyled:  # it plays on as it was styled
                    self._keep_styling(handle, f"no entry from the present motion: {why}")
                elif handle in self._pending:
                    self._pending.remove(handle)
                    self._refuse(handle, "infeasible", f"no entry from the present motion: {why}")
            return
        entry_goals = self._samples(entry)[:-1]
        goals = np.vstack([entry_goals, body])
        with self._lock:
            if handle not in self._pending:
                return
            if not report.feasible and restyled:
                self._keep_styling(handle, _why(report))
                return
            if not report.feasible:
                self._pending.remove(handle)
                self._refuse(handle, "infeasible", "its entry from the present motion is not "
                             "feasible", report)
                return
            if restyled and self._rest_too_late(handle, splice):
                return
            late = max(1, self._tick - planned_at)
            if restyled and self._mood is not mood:  # changed while the entry was found
                return late
            if splice < self._tick + 1 or np.max(np.abs(self._splice_state(splice) - state)) \
                    > 1e-9:  # planning took longer than the lead, or the plan changed under us
                return late
            offset = len(entry_goals)
            played, marks = self._as_played(handle, prepared, mood_name, splice, offset,
                                           skip, passed)
            # re-styled: it plays on (no "started"); "t" of a marker event: when it passed
            events = [] if restyled else [(0, {"event": "started", "entry": offset / self.rate,
                                               **played})]
            events += [(offset + k, {"event": "marker", "name": name, "at": at})
                       for k, name, at in marks]
            events.append((offset + len(body) - 1, {"event": "done"}))
            replaced = [seg.performance for seg in self._plan if cut_in and seg.end > splice
                        and seg.performance not in (None, handle) and not seg.performance.ended]
            if not self._splice(splice, Segment("gesture", splice, goals, handle, events)):
                if self._control.ended:  # a fault or an estop: it ends the performances
                    return None
                return max(1, self._tick - planned_at)  # the loop got to the splice first
            self._pending.remove(handle)
            # a re-styling cuts out what was committed behind it: queued again, in order
            again = [o for o in replaced if restyled and not o._stop_on_start]
            for other in replaced:
                if other not in again:
                    self._end(other, "cancelled", f"cut in by {handle.id}")
            self._queue_again(again)
            handle.emotion, handle.duration = played["emotion"], played["duration"]
            handle.markers = [dict(m) for m in played["markers"]]
            if restyled:
                self._playing = handle
                self._emit("mood", handle, restyled=True, **played)
            else:
                handle.entry = offset / self.rate
                handle._body_start = splice + offset
            handle.reason = ""
            self._heated(report, splice + len(goals))
            self._idle_paused = False

    def _as_played(self, handle: Performance, prepared: Prepared, mood_name: str, splice: int,
                   offset: int, skip: int, passed: int = 0
                   ) -> tuple[dict[str, Any], list[tuple[int, str, float]]]:
        """What a commit at tick `splice` plays of `handle`: an entry of `offset` goals, then
        the styled gesture from its goal `skip` on. Returns {"emotion", "duration", "markers"}
        as played, times in s from the gesture's first frame (for a re-styled rest, the first
        styling's, whose markers before the splice are kept), and the markers to come as
        (goal of the segment after the entry, name, s from the gesture's first frame). A
        re-styled rest blends from its goal `passed` (where the splice is in the new styling)
        to `skip`: the markers between fire during the entry, at their share of it."""
        at = splice + offset
        start = handle._body_start if handle.reason == "restyled" else at
        shift = (at - skip - start) / self.rate  # s of the gesture before the styled one's 0
        ahead = []
        for name, t in markers(prepared.playable):
            k = round(t * self.rate)
            if k >= skip:
                ahead.append((k - skip, name, t + shift))
            elif k >= passed:  # within the blend: at its share of the entry
                j = round(offset * (k - passed) / max(skip - passed, 1)) - offset
                ahead.append((j, name, (at + j - start) / self.rate))
        kept = [m for m in handle.markers if m["t"] < (splice - start) / self.rate] \
            if handle.reason == "restyled" else []
        played = {"emotion": f"mood:{mood_name}" if mood_name else handle.emotion,
                  "duration": prepared.playable.duration + shift,
                  "markers": kept + [{"name": name, "t": t} for _, name, t in ahead]}
        return played, ahead

    def _restyle(self, handle: Performance) -> None:
        """Re-style the rest of a playing mood-styled gesture under the new mood: it is
        re-entered from the present motion (a cut-in of itself) where it had got to."""
        seg = next((s for s in self._plan if s.performance is handle), None)
        if seg is None:
            return
        handle.reason = "restyled"  # it plays on meanwhile; pending, for its thread alone
        self._pending.appendleft(handle)
        threading.Thread(target=self._commit_next, kwargs={"cut_in": True, "only": handle},
                         daemon=True).start()

    def _queue_again(self, handles: list[Performance]) -> None:
        """Put gestures cut out of the plan back at the head of the queue, in order (lock
        held): no longer committed, they have no entry until committed again."""
        for handle in handles:
            handle.entry = None
        self._pending.extendleft(reversed(handles))
        self._wake.set()

    def _progress_at(self, handle: Performance, splice: int) -> float:
        """The share of a playing gesture played by tick `splice` (lock held)."""
        played = (splice - handle._body_start) / self.rate
        return min(max(played / max(handle.duration or 0.0, 1.0 / self.rate), 0.0), 1.0)

    def _rest_too_late(self, handle: Performance, splice: int) -> bool:
        """Whether a re-styled rest of `handle` spliced at `splice` would come after the
        gesture has ended (lock held); then the re-styling is dropped, and it ends as styled."""
        end = max((s.end for s in self._plan if s.performance is handle), default=None)
        if end is not None and splice < end:  # (a rest re-styled before: its last segment)
            return False
        self._keep_styling(handle, "it ends first")
        return True

    def _drop_restyling(self, handle: Performance) -> None:
        """Forget a pending re-styling of the playing `handle` (lock held): it plays on."""
        self._pending.remove(handle)
        handle.reason = ""
        self._playing = handle

    def _keep_styling(self, handle: Performance, why: str) -> None:
        """A re-styling that cannot be joined (`why`): the gesture goes on as it was styled
        (lock held); a `mood` event says so."""
        self._drop_restyling(handle)
        self._emit("mood", handle, restyled=False, reason=f"the re-styled rest of {handle.id} "
                   f"could not be joined ({why}); it goes on as it was")

    def _stop_motion(self, reason: str, requeue: bool = False) -> None:
        """Commit a smooth deceleration to a hold from a lead ahead (twice as far ahead each
        time the loop got to the splice first, up to STOP_WITHIN). The playing performance
        ends cancelled with `reason`; those committed behind it are queued again (`requeue`,
        in order) or end cancelled too."""
        with self._lock:
            lead = self.lead_ticks
            while self._running and not self._control.ended and lead <= STOP_WITHIN * self.rate:
                splice = self._tick + lead
                behind = [s.performance for s in self._plan if s.end > splice and s.performance
                          is not None and s.performance is not self._playing
                          and not s.performance.ended]
                if self._splice(splice, self._stop_at(splice)):
                    self._end_stopped(behind, reason, requeue)
                    return
                lead *= 2
            if self._running and not self._control.ended:
                self._emit("fault", None, kind="planner", message="no stop could be committed "
                           f"ahead of the control loop within {STOP_WITHIN:g} s; the motion "
                           "goes on as planned")

    def _stop_at(self, splice: int) -> Segment:
        """A smooth deceleration to a hold from what the plan commands at tick `splice`
        (lock held), its last goal announcing "stopped"."""
        state = self._splice_state(splice)
        try:  # shorter where a joint heads for its edge, which it would run past
            stop = smooth_stop(state, STOP_TIME, self.arm.lower, self.arm.upper, self.rate,
                               "stop")
        except ValueError:  # even the shortest would: goals are clamped at the wire
            end = stopping_point(state, STOP_TIME, self.arm.lower, self.arm.upper)
            stop = bridge(state, end, STOP_TIME, self.rate, "stop")
        goals = self._samples(stop)
        return Segment("stop", splice, goals, None, [(len(goals) - 1, {"event": "stopped"})])

    def _end_stopped(self, behind: list[Performance], reason: str, requeue: bool) -> None:
        """After a stop was committed (lock held): the playing performance ends cancelled,
        those that were committed behind it are queued again or end cancelled too."""
        for seg in self._plan:  # one cut on its way in: motion, no events now
            if any(seg.performance is h for h in behind):
                seg.performance, seg.events = None, []
        if self._playing is not None:
            self._end(self._playing, "cancelled", reason)
        if requeue:
            self._queue_again(behind)
        else:
            for handle in behind:
                self._end(handle, "cancelled", reason)

    def _prepare_ahead(self, pairs: list[tuple[str, str]]) -> None:
        """Style, check and repair every gesture of the library with every emotion at
        intensity 1 before anyone asks, so that the first request of a pair starts as soon as
        a later one. At the lowest scheduling priority, and pausing while a request is
        planned; a file that fails is left for its request to report."""
        with contextlib.suppress(AttributeError, OSError):  # not on every system
            os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), AHEAD_NICE)
        for k, (gesture, emotion) in enumerate(pairs):
            while self._running and self._requests:
                time.sleep(PLANNER_WAKE)
            if not self._running:
                return
            try:
                prepared = self._prepared(gesture, emotion, 1.0)
                if prepared.playable is not None:
                    self._torque(self._samples(prepared.playable))
            except Exception:
                continue
            finally:
                self.ahead = (k + 1, len(pairs))
        self.prepared_ahead.set()

    def _planner(self) -> None:
        """Commit what comes next as the plan runs out: a queued gesture, else a breath."""
        while self._running:
            self._wake.wait(PLANNER_WAKE)
            self._wake.clear()
            if not self._running:
                break
            try:
                with self._lock:
                    remaining = (max((s.end for s in self._plan), default=0) - self._tick) \
                        / self.rate
                    busy = (max((s.end for s in self._plan if s.kind != "idle"), default=0)
                            - self._tick) / self.rate  # a queued gesture cuts the idle motion
                    pending = bool(self._pending)
                    idle = self.idle_enabled and not self._idle_paused
                if pending and busy < HORIZON:
                    self._commit_next()
                elif idle and remaining < HORIZON:
                    self._commit_idle()
            except Exception as e:  # a bug of the idle motion: said once, not every wake
                with self._lock:
                    self._idle_paused = True
                self._emit("fault", None, kind="planner", message=f"planner: {e!r}; no idle "
                           "motion until the next gesture")

    def _commit_idle(self) -> None:
        blend, _ = self._mood_blend(self.now + HORIZON)
        key = ("breath", blend.name, 1.0)
        prepared = self._mood_cache.get(key)
        if prepared is None:
            prepared = prepare(breath(self.arm, self.rate), blend, 1.0, fix=True,
                               limits=self.limits, arm=self.arm)
            self._remember(key, prepared)
        if prepared.playable is None:
            return
        body = self._samples(prepared.playable)
        with self._lock:
            if self._pending:
                return
            splice = max(self._tick + self.lead_ticks,
                         max((s.end for s in self._plan), default=0))
            state = self._splice_state(splice)
            warm = self._heat_at(splice, state[0])
        entry = self._entry(state, body, 0.5)
        report = self._checked(entry, body, warm)
        if not report.feasible:
            return
        goals = np.vstack([self._samples(entry)[:-1], body])
        with self._lock:
            if self._pending or splice < self._tick + 1:
                return
            if max((s.end for s in self._plan), default=0) > splice:
                return
            if self._splice(splice, Segment("idle", splice, goals)):
                self._heated(report, splice + len(goals))

    # ---- following the loop ---------------------------------------------------------------

    def _read(self) -> None:
        """Read the loop's reports as they come, without the lock (a loop whose reports are
        not read blocks on its socket and stops ticking); None once it has gone."""
        while (report := self._control.recv()) is not None:
            self._reports.put(report)
        self._reports.put(None)

    def _follow(self) -> None:
        """Follow the loop's reports: each sent tick brings the measured pose, the events due
        and the plan's finished segments, and tops up the goals written ahead; then a fault,
        an estop's answer or the loop's end."""
        last: tuple[int, np.ndarray] | None = None
        while (report := self._reports.get()) is not None:
            try:
                last = self._on_report(report, last)
            except Exception as e:  # a bug must not stop the ring's top-ups silently
                self._emit("fault", None, kind="planner", message=f"follow: {e!r}")
        if not self._closed and self._fault is None:
            code = self._control.exit_code()
            self._on_fault(BackendFault(
                "loop", f"the control loop's process ended (exit status {code}); on the "
                "arm, the servos' bus watchdog stops them", "unknown"))
        self.stopped.set()

    def _on_report(self, report: tuple, last: tuple[int, np.ndarray] | None
                   ) -> tuple[int, np.ndarray] | None:
        """One report of the loop (see `_follow`); returns the last tick and pose read."""
        kind = report[0]
        if kind == "tick":
            tick, pose = report[1], report[3]
            if len(report) > 4:
                self.health = report[4]
            with self._lock:
                self._velocity = self._speedometer.read(tick, pose)
                for handle, event in self._due(tick):
                    self._on_event(handle, event)
                if self._written < tick + WINDOW // 2:
                    self._publish()
                self._pose = pose
            return tick, pose
        if kind == "health":  # read in the tick that faulted
            self.health = report[1]
        elif kind == "fault":
            self._on_fault(BackendFault(*report[1:]))
        elif kind == "estopped" and len(report) > 2:  # (state, number); a fault's has none
            with self._answer:
                self._answered = max(self._answered, (report[2], report[1]))
                self._answer.notify_all()
        elif kind == "ended":
            self.stopped.set()
        return last

    def _publish(self, guard: int | None = None) -> bool:
        """Send the plan to the loop's ring, up to WINDOW ticks ahead of it (lock held). With
        `guard`, a change of the plan from that tick on, which the loop takes only if it has
        not sent that tick yet; False if it did not take it (nothing changed)."""
        now = self._tick
        first = max(self._written, now)
        end = min(now + WINDOW, max((s.end for s in self._plan), default=first))
        writes = [(a, seg.goals[a - seg.start: b - seg.start]) for seg in self._plan
                  if (a := max(seg.start, first)) < (b := min(seg.end, end))]
        clear = (self._written, self._stale)
        if guard is None and not writes and self._stale <= self._written:
            return True
        if not self._control.send_goals(writes, clear, guard):
            return False
        self._written = max(self._written, end)
        self._stale = 0
        return True

    def _due(self, tick: int) -> list:
        """The events due now that `tick` was sent (lock held): drops finished segments."""
        events = []
        # each event goes out once, at its tick or, when an overrun skipped that tick, at the
        # first tick after it; emitted events leave the segment
        while self._plan and self._plan[0].end <= tick:
            done = self._plan.popleft()
            events += [(done.performance, {**e, "tick": tick}) for _, e in done.events]
            done.events = []
            self._hold = done.goals[-1]
        if not self._plan or self._plan[0].start > tick:
            return events
        seg = self._plan[0]
        k = tick - seg.start
        if any(j <= k for j, _ in seg.events):
            events += [(seg.performance, {**e, "tick": tick}) for j, e in seg.events if j <= k]
            seg.events = [(j, e) for j, e in seg.events if j > k]
        return events

    def _on_event(self, handle: Performance | None, event: dict[str, Any]) -> None:
        kind = event["event"]
        if kind == "started" and handle is not None:
            if handle.ended:
                return
            handle.state = "playing"
            self._playing = handle
        if kind == "done" and handle is not None:
            if self._playing is handle:
                self._playing = None
            self._end(handle, "done", tick=event.get("tick"))
            return
        if handle is not None and handle.ended:
            return
        extra = {k: v for k, v in event.items() if k != "event"}
        self._emit(kind, handle, **extra)
        if kind == "started" and handle is not None and handle._stop_on_start:
            self._stop_motion("cancelled by the caller", requeue=True)  # on its way in

    def _end(self, handle: Performance, state: str, reason: str = "", **extra: Any) -> None:
        """`handle` ends `state` (lock held): it leaves the queue (a re-styling of it still
        being planned is dropped) and the playing slot, and its final event is sent."""
        if handle.finish(state, reason):
            with contextlib.suppress(ValueError):
                self._pending.remove(handle)
            if self._playing is handle:
                self._playing = None
            if reason:
                extra["reason"] = reason
            if handle.refusal:
                extra["refusal"] = handle.refusal
            self._emit(state, handle, **extra)

    def _unfinished(self) -> list[Performance]:
        """Every performance not ended: waiting, committed to the plan, playing (lock held)."""
        committed = [s.performance for s in self._plan if s.performance is not None]
        return [*self._pending, *committed, *([self._playing] if self._playing else [])]

    def _on_fault(self, fault: BackendFault) -> None:
        with self._lock:
            self._running = False
            self._fault = fault
            for handle in self._unfinished():
                self._end(handle, "failed", fault.message)
            self._pending.clear()
            self._plan.clear()
            self._emit("fault", None, kind=fault.kind, message=fault.message,
                       safe_state=fault.safe_state)
        self._wake.set()

    # ---- events -------------------------------------------------------------------------

    def _emit(self, kind: str, handle: Performance | None, /, **extra: Any) -> None:
        # positional-only: a fault event carries a "kind" of its own
        event = {"event": kind, "id": handle.id if handle else None, "t": round(self.now, 4),
                 **extra}
        with self._emit_lock:
            self._emitted += 1
        self._events.put(event)

    def delivered(self) -> bool:
        """Whether every event so far is in every subscriber's queue (the dispatcher hands
        them over on a thread of its own)."""
        return self._dispatched >= self._emitted

    def _dispatch(self) -> None:
        """Hands events to the subscribers off the loop's thread."""
        while not self._closed or not self._events.empty():
            try:
                event = self._events.get(timeout=0.1)
            except queue.Empty:
                continue
            with self._lock:
                subscribers = list(self._subscribers)
            for q in subscribers:
                q.put(event)
            self._dispatched += 1


class Speedometer:
    """The measured velocity of the arm from the positions read each tick: the change over
    the last SPEED_WINDOW s (a one-tick difference of servo readings quantised to 0.088° is
    noise of ±0.15 rad/s at 100 Hz; over 50 ms, ±0.03 rad/s, 25 ms late)."""

    def __init__(self, rate: float, window: float = SPEED_WINDOW):
        self.rate = rate
        self._readings: deque[tuple[int, np.ndarray]] = deque(
            maxlen=max(2, round(window * rate) + 1))

    def read(self, tick: int, pose: np.ndarray) -> np.ndarray:
        """The velocity (rad/s) with the pose read at `tick` (0 until two readings)."""
        if not np.all(np.isfinite(pose)):
            self._readings.clear()
            return np.zeros_like(pose)
        self._readings.append((tick, pose))
        first, then = self._readings[0]
        if tick <= first:
            return np.zeros_like(pose)
        return (pose - then) * self.rate / (tick - first)


def markers(motion: Trajectory) -> list[tuple[str, float]]:
    """A styled gesture's named instants (s from its start), from its metadata."""
    t0 = float(motion.times[0])
    return [(str(name), float(t) - t0) for name, t in motion.metadata.get("markers", ())]


def _why(report: Report) -> str:
    """What made a check fail, in a few words."""
    v = report.violations[0] if report.violations else None
    return f"{v.kind} on {v.joint}" if v else "not feasible"


__all__ = ["FINAL", "Mood", "Performance", "Performer", "Segment", "markers"]


def _wait_for(q: queue.SimpleQueue, kind: str, done: threading.Event) -> None:
    """Set `done` when an event of `kind` arrives on `q` (None ends the wait)."""
    while (event := q.get()) is not None:
        if event["event"] == kind:
            done.set()
            return
