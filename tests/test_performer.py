"""The performer in Python (styler.runtime.Performer) on the MuJoCo backend, from a rested arm.

Every wait is on a state (an event, a handle's state), never a duration; figures are read in
control ticks, which do not depend on how loaded the machine is.
"""

from __future__ import annotations

import json
import queue
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from styler.robot.arm import load_arm
from styler.runtime import Performer, SimBackend
from styler.runtime.performance import FINAL
from styler.runtime.performer import STILL, STOP_TIME

WAIT = 60.0  # s: a hang guard only


def next_event(events: queue.SimpleQueue, kind: str, pid: str | None = None) -> dict:
    while True:
        event = events.get(timeout=WAIT)
        if event["event"] == kind and (pid is None or event["id"] == pid):
            return event
        if kind in FINAL and pid is not None and event["id"] == pid and event["event"] in FINAL:
            raise AssertionError(f"{pid} ended {event['event']}, not {kind}: {event}")


def goals(log) -> tuple[np.ndarray, np.ndarray]:
    lines = [json.loads(line) for line in log.read_text().splitlines()]
    rows = [(d["tick"], d["goal"]) for d in lines if "goal" in d]
    return np.array([t for t, _ in rows]), np.array([g for _, g in rows], float)


@pytest.fixture
def performer(tmp_path):
    log = tmp_path / "goals.jsonl"
    with Performer(SimBackend(log=log), prepare_ahead=False) as p:
        p.log = log
        yield p


def test_a_cut_in_changes_speed_smoothly(performer):
    """Cut in on a moving knock: the goals' velocity is continuous (per-tick acceleration
    bounded), no goal leaves the ranges, and the knock is cancelled by the wave."""
    events = performer.subscribe()
    knock = performer.perform("knock", "angry")
    next_event(events, "marker", knock.id)  # in the middle of the knocking, moving fast
    wave = performer.perform("wave", "happy", when="now", blend=0.3)
    next_event(events, "done", wave.id)
    assert knock.state == "cancelled" and "cut in" in knock.reason
    ticks, q = goals(performer.log)
    dt = 1.0 / performer.rate
    steps = np.diff(ticks)
    v = np.diff(q, axis=0) / (steps[:, None] * dt)
    a = np.diff(v, axis=0) / (steps[1:, None] * dt)
    arm = load_arm()
    assert np.all(q >= arm.lower - 1e-9) and np.all(q <= arm.upper + 1e-9)
    speed = np.array([s.no_load_speed for s in arm.servos])
    assert np.all(np.abs(v) <= speed)
    assert np.max(np.abs(a)) < 80.0  # rad/s²: a jump in speed of 0.1 rad/s in one tick is 10


def test_stop_holds_within_half_a_second_and_clears_the_queue(performer):
    events = performer.subscribe()
    wave = performer.perform("wave")
    later = performer.perform("knock")
    next_event(events, "started", wave.id)
    asked = performer._tick
    performer.stop()
    stopped = next_event(events, "stopped")
    assert wave.state == "cancelled" and later.state == "cancelled"
    assert stopped["tick"] - asked <= performer.lead_ticks + round(STOP_TIME * performer.rate) + 2
    assert performer.state()["queue"] == [] and performer.state()["playing"] is None
    ticks, q = goals(performer.log)
    after = q[ticks >= stopped["tick"]]
    assert len(after) and np.ptp(after, axis=0).max() == 0.0  # held: the goal does not move


def test_cancelling_a_committed_gesture_drops_it_or_stops_it_as_it_starts(performer):
    """A queued knock is committed to the plan while the wave before it plays (its entry
    planned ahead). Cancelled then, it never starts if its first goal was more than the lead
    away (else it stops smoothly as it starts); the wave still ends done, and what was queued
    after the knock plays next."""
    events = performer.subscribe()
    wave = performer.perform("wave")
    knock = performer.perform("knock", "angry")
    bow = performer.perform("bow")
    next_event(events, "started", wave.id)
    while knock.entry is None:  # a state: committed, its goals in the plan
        assert not knock.ended and knock.state == "queued"
        time.sleep(0.005)
    with performer._lock:  # the plan cannot change while we look and cancel
        seg = next(s for s in performer._plan if s.performance is knock)
        ahead = seg.start >= performer._tick + performer.lead_ticks
        knock.cancel()
    next_event(events, "done", wave.id)
    seen = []
    while (event := events.get(timeout=WAIT))["event"] != "started" or event["id"] != bow.id:
        seen.append(event)
    next_event(events, "done", bow.id)
    assert knock.state == "cancelled" and knock.reason == "cancelled by the caller"
    if ahead:
        assert not [e for e in seen if e["id"] == knock.id and e["event"] == "started"]


def test_a_cut_in_cancelled_as_soon_as_asked_ends_cancelled_without_a_jump(performer):
    """perform(when="now") commits the cut-in before it returns, its first goal a lead ahead;
    cancelled at once, it is dropped (if that is still ahead) or stopped smoothly as it
    starts: either way it ends cancelled, never done, and no goal steps faster than a servo."""
    events = performer.subscribe()
    wave = performer.perform("wave", "happy", when="now")
    assert wave.entry is not None  # committed
    wave.cancel()
    assert wave.wait(WAIT) == "cancelled" and wave.reason == "cancelled by the caller"
    later = performer.perform("bow", when="now")
    next_event(events, "done", later.id)
    assert wave.state == "cancelled"
    assert within_speed(performer)


def test_a_cut_in_cancelled_before_it_begins_stops_what_it_cut_short_smoothly(performer):
    """A cut-in committed far ahead (planning has been slow) and cancelled before its first
    goal: the knock it cut short there is moving fast, so the plan does not just end there
    (the arm would stop dead); a smooth stop takes its place, announced "stopped"."""
    events = performer.subscribe()
    knock = performer.perform("knock", "angry")
    next_event(events, "marker", knock.id)  # in the middle of the knocking, moving fast
    performer._planning = 0.5  # s: the cut-in is spliced PLANNING_MARGIN times that ahead
    wave = performer.perform("wave", "happy", when="now")
    with performer._lock:
        seg = next(s for s in performer._plan if s.performance is wave)
        ahead = seg.start >= performer._tick + performer.lead_ticks
        moving = np.abs(performer._splice_state(seg.start - 1)[1]).max()
        wave.cancel()
    stopped = next_event(events, "stopped")
    assert wave.state == "cancelled" and wave.reason == "cancelled by the caller"
    assert knock.state == "cancelled" and "cut in" in knock.reason
    assert ahead and moving > STILL  # what this test is about: the knock cut short moving
    ticks, q = goals(performer.log)
    assert stopped["tick"] >= seg.start + round(STOP_TIME * performer.rate) - 2
    dt = 1.0 / performer.rate
    v = np.diff(q, axis=0) / (np.diff(ticks)[:, None] * dt)
    a = np.diff(v, axis=0) / dt
    assert np.max(np.abs(a)) < 80.0  # rad/s²: stopping dead from 2 rad/s in a tick is 200
    assert np.abs(v[ticks[1:] == stopped["tick"]]).max() < 0.01  # rad/s: at rest by then


def held_up(performer: Performer, times: int = 1, past: int = 20) -> list[int]:
    """Hold up the performer's next `times` changes of the plan until the loop is `past`
    ticks beyond the tick each starts at (a thread preempted for longer than the lead, on a
    loaded machine): the loop must refuse each. Returns their ticks."""
    send, held = performer._control.send_goals, []

    def late(writes, clear=(0, 0), guard=None):
        if guard is not None and len(held) < times:
            held.append(guard)
            while performer._tick <= guard + past:  # a state: the loop has gone past it
                time.sleep(0.001)
        return send(writes, clear, guard)

    performer._control.send_goals = late
    return held


def within_speed(performer: Performer) -> bool:
    """No goal sent stepped faster than a servo can move, and none came late."""
    stats = performer.stats
    return bool(np.all(stats.max_step * performer.rate <= np.array(
        [s.no_load_speed for s in load_arm().servos]))) and stats.starved == 0


@pytest.fixture
def quiet(tmp_path):
    """A performer without the idle motion: every change of the plan is the test's own."""
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as p:
        yield p


def test_a_stop_the_loop_outran_is_made_again_further_ahead(quiet):
    """A stop held up past its splice while knocks move fast is refused by the loop (the
    knocks' goals go on untouched) and made again further ahead: the arm stops, every knock
    has ended (the one committed behind the playing one too), and no goal jumps (accepted
    late, its goals would have)."""
    events = quiet.subscribe()
    knocks = [quiet.perform("knock", "angry") for _ in range(3)]
    next_event(events, "marker", knocks[0].id)  # in the middle of the knocking, moving fast
    held = held_up(quiet, times=2)
    quiet.stop()
    next_event(events, "stopped")
    assert len(held) == 2
    assert [k.state for k in knocks].count("cancelled") >= 2  # the last two at least
    assert all(k.ended for k in knocks) and quiet.state()["queue"] == []
    assert within_speed(quiet)


def test_a_cut_in_the_loop_outran_is_planned_again(quiet):
    """A cut-in held up past its splice is refused and planned again further ahead: it
    plays, what it cut in on is cancelled, and no goal jumps."""
    events = quiet.subscribe()
    wave = quiet.perform("wave", "sad")  # slow: still playing when the cut-in lands
    next_event(events, "started", wave.id)
    held = held_up(quiet)
    replans = quiet.replans
    bow = quiet.perform("bow", when="now")
    assert bow.wait(WAIT) == "done" and wave.state == "cancelled"
    assert len(held) == 1 and quiet.replans > replans
    assert within_speed(quiet)


def test_a_committed_gesture_cancelled_too_late_to_drop_stops_as_it_starts(quiet):
    """A queued bow committed behind a wave, cancelled while its drop from the plan is held
    up past its first tick: the loop refuses the drop, so the bow starts and stops smoothly
    at once; it ends cancelled, the wave done, and no goal jumps."""
    events = quiet.subscribe()
    wave = quiet.perform("wave")
    bow = quiet.perform("bow")
    next_event(events, "started", wave.id)
    while bow.entry is None:  # a state: committed, its goals in the plan
        assert not bow.ended
        time.sleep(0.005)
    with quiet._lock:  # the plan cannot change while we look and cancel
        seg = next(s for s in quiet._plan if s.performance is bow)
        ahead = seg.start >= quiet._tick + quiet.lead_ticks  # else it stops as it starts
        held = held_up(quiet) if ahead else []  # hold up its drop from the plan
        bow.cancel()
    assert bow.wait(WAIT) == "cancelled" and wave.state == "done"
    next_event(events, "stopped")
    assert len(held) == int(ahead)
    assert within_speed(quiet)


def wave_with_a_bow_behind(performer):
    """A playing wave and a bow committed to the plan behind it: (events, wave, bow)."""
    events = performer.subscribe()
    wave = performer.perform("wave")
    bow = performer.perform("bow")
    next_event(events, "started", wave.id)
    while bow.entry is None:  # a state: committed behind the wave
        assert not bow.ended
        time.sleep(0.005)
    return events, wave, bow


def test_cancelling_the_playing_gesture_lets_the_one_committed_behind_it_play(quiet):
    """The bow committed behind a playing wave is not lost when the wave is cancelled (the
    stop cuts it from the plan): it is queued again and plays."""
    _, wave, bow = wave_with_a_bow_behind(quiet)
    wave.cancel()
    assert wave.wait(WAIT) == "cancelled"
    assert bow.wait(WAIT) == "done"
    assert within_speed(quiet)


def test_restyle_now_changes_the_rest_of_a_playing_gesture(performer):
    """A mood-styled wave re-styled sad while it plays stays the same performance, ends later
    than it would have neutral, and never jumps."""
    events = performer.subscribe()
    wave = performer.perform("wave")  # no emotion: the mood (neutral now)
    neutral = wave.duration
    started = next_event(events, "started", wave.id)
    performer.set_mood("sad", restyle="now")
    done = next_event(events, "done", wave.id)
    assert wave.state == "done"
    assert (done["tick"] - started["tick"]) / performer.rate > neutral + (wave.entry or 0)
    assert within_speed(performer)


def test_restyle_now_keeps_every_marker_still_to_come(performer):
    """Re-styled as it starts, the drink joins its new styling a blend later: the markers
    that fall within that blend still fire, once each, in order, and are in its markers."""
    events = performer.subscribe()
    drink = performer.perform("drink")  # markers grasp, sip, put_down
    names = [m["name"] for m in drink.markers]
    next_event(events, "started", drink.id)
    performer.set_mood("angry", ramp=0, restyle="now")
    fired, restyled = [], False
    while (event := events.get(timeout=WAIT))["event"] != "done" or event["id"] != drink.id:
        if event["id"] == drink.id and event["event"] == "marker":
            fired.append(event["name"])
        restyled |= event["event"] == "mood" and event["id"] == drink.id and event["restyled"]
    assert restyled and names == ["grasp", "sip", "put_down"]
    assert fired == names and [m["name"] for m in drink.markers] == names


def _restyling_thread() -> bool:
    """Whether this is a re-styling's own thread (not the planner's, nor the caller's)."""
    return threading.current_thread().name not in ("performer-plan", "MainThread")


def hold_restyling(performer, monkeypatch, after: bool = False
                   ) -> tuple[threading.Event, threading.Event]:
    """Hold a re-styling's styling (before it styles; `after`: once, after its first) until
    `release` is set; `held` says it is holding. Returns (held, release)."""
    held, release = threading.Event(), threading.Event()
    styled = performer._styled

    def holding(*args):
        if not _restyling_thread() or (after and held.is_set()):
            return styled(*args)
        result = styled(*args) if after else None
        held.set()
        assert release.wait(WAIT)
        return result if after else styled(*args)

    monkeypatch.setattr(performer, "_styled", holding)
    return held, release


def test_a_gesture_that_ends_while_its_restyling_is_planned_is_not_played_again(performer,
                                                                              monkeypatch):
    """Re-styled "now" near its end, a wave can end done before its re-styled rest is ready:
    that rest is then dropped (the arm does not go back and play part of it again), nothing is
    left playing, and an if_idle request is taken."""
    events = performer.subscribe()
    wave = performer.perform("wave")  # mood-styled: neutral now
    next_event(events, "started", wave.id)
    tried, try_commit = threading.Event(), performer._try_commit

    def one_try(*args):
        try:
            return try_commit(*args)
        finally:
            tried.set()

    styling, release = hold_restyling(performer, monkeypatch)
    monkeypatch.setattr(performer, "_try_commit", one_try)
    performer.set_mood("sad", restyle="now")
    assert styling.wait(WAIT)
    assert wave.wait(WAIT) == "done"  # ended while its re-styling was being planned
    release.set()
    assert tried.wait(WAIT)
    with performer._lock:
        assert not any(s.performance is wave for s in performer._plan)
        assert wave not in performer._pending
    assert performer.state()["playing"] is None
    assert performer.perform("knock", when="if_idle").wait(WAIT) == "done"


@pytest.fixture
def restyling(tmp_path, monkeypatch):
    """A playing wave whose re-styling (sad, "now") is held; no idle motion, goals logged:
    (performer, events, wave, release, log)."""
    log = tmp_path / "goals.jsonl"
    with Performer(SimBackend(log=log), idle=False, prepare_ahead=False) as performer:
        events = performer.subscribe()
        wave = performer.perform("wave")
        next_event(events, "started", wave.id)
        held, release = hold_restyling(performer, monkeypatch)
        performer.set_mood("sad", restyle="now")
        assert held.wait(WAIT)
        yield performer, events, wave, release, log
        release.set()


def test_cancelling_a_gesture_while_its_restyling_is_planned_stops_it(restyling):
    """A wave cancelled while its re-styled rest is being planned stops smoothly, as a playing
    gesture does: its motion does not go on, nor the re-styled rest come in, after the stop."""
    performer, events, wave, release, log = restyling
    wave.cancel()
    stopped = next_event(events, "stopped")
    release.set()
    assert wave.state == "cancelled" and wave.reason == "cancelled by the caller"
    bow = performer.perform("bow")  # the performer plays on
    bow_started = next_event(events, "started", bow.id)
    assert bow.wait(WAIT) == "done"
    performer.close()  # the goal log complete
    ticks, q = goals(log)
    held = q[(ticks >= stopped["tick"]) & (ticks < bow_started["tick"])]
    assert len(held) and np.ptp(held, axis=0).max() == 0.0


def test_unknown_names_and_bad_options_queue_nothing(performer):
    from styler.errors import InputError

    for call in (lambda: performer.perform("moonwalk"),
                 lambda: performer.perform("wave", "gleeful"),
                 lambda: performer.perform("wave", when="later"),
                 lambda: performer.perform("wave", intensity=3.0),
                 lambda: performer.perform("wave", intensity=True),  # not 1: no number
                 lambda: performer.perform("wave", blend="0.5"),
                 lambda: performer.set_mood("sad", intensity=True),
                 lambda: performer.perform(None),
                 lambda: performer.perform("knock", 3)):
        with pytest.raises(InputError) as e:
            call()
        assert e.value.message
    assert performer.state()["queue"] == []
    with pytest.raises(InputError, match="knock"):  # the message lists the valid names
        performer.perform("moonwalk")


def test_a_weight_times_intensity_beyond_the_limit_is_refused_when_asked(performer):
    """angry@1.5 at intensity 2 is angry at 3: refused by set_mood and perform at once,
    naming both numbers (not later, when planned, as "intensity 3"), and nothing queued or
    changed; a gesture that takes a mood says it as a spec the library reads."""
    from styler.errors import InputError

    for call in (lambda: performer.set_mood("angry@1.5", intensity=2, ramp=0),
                 lambda: performer.perform("wave", "angry@1.5", intensity=2)):
        with pytest.raises(InputError) as e:
            call()
        assert e.value.field == "intensity" and "1.5" in e.value.message
        assert "= 3" in e.value.message
    assert performer.state()["queue"] == [] and performer.state()["mood"]["emotion"] is None
    performer.set_mood("happy@2", intensity=0.75, ramp=0)  # happy at 1.5
    with pytest.raises(InputError, match="above 2"):  # at intensity 2: happy at 3
        performer.perform("wave", intensity=2)
    assert performer.state()["queue"] == []
    events = performer.subscribe()
    wave = performer.perform("wave")
    started = next_event(events, "started", wave.id)
    assert started["emotion"] == "mood:happy@1.5"
    performer.library.blend(started["emotion"].removeprefix("mood:"))  # a spec it reads


def test_a_signal_to_the_server_refuses_new_motion_while_the_arm_stops(quiet):
    """SIGINT or SIGTERM to `styler serve`: from that moment no new gesture or mood is taken
    (a request in flight gets a 503 with the reason), while stop still works, so the
    shutdown's smooth stop is the last motion."""
    import signal

    import uvicorn

    from styler.errors import InputError
    from styler.runtime.server import _Server, create_app

    server = _Server(uvicorn.Config(create_app(quiet)))
    server.performer = quiet
    server.handle_exit(signal.SIGTERM, None)
    for call in (lambda: quiet.perform("wave"), lambda: quiet.set_mood("sad")):
        with pytest.raises(InputError, match="shutting down") as e:
            call()
        assert e.value.field == "performer"
    assert quiet.state()["queue"] == [] and quiet.state()["mood"]["emotion"] is None
    quiet.stop()  # still obeyed


def test_a_session_that_used_up_the_heat_budget_is_refused():
    """Heat carries over the session: servos whose estimate is past their rating (after a long
    strenuous session) refuse the next gesture, while the same gesture from a cool arm plays,
    and so it does once the arm has held still long enough to cool; and a gesture lighter
    than the rating cools servos that were at it."""
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as performer:
        cool = performer.perform("wave", "angry")
        assert cool.wait(WAIT) == "done"
        performer._heat = np.full(len(performer._heat), 1.05)  # after a strenuous session
        hot = performer.perform("wave", "angry")
        assert hot.wait(WAIT) == "refused"
        assert hot.refusal == "infeasible" and "heat" in {v["kind"] for v in hot.violations}
        # the same estimate five minutes of holding still ago: the servos have cooled since
        performer._heat_tick = performer._tick - round(300 * performer.rate)
        rested = performer.perform("wave", "angry")
        assert rested.wait(WAIT) == "done"
        performer._heat = np.full(len(performer._heat), 0.99)
        light = performer.perform("bow", "proud")  # every joint below 0.7 of its rating
        assert light.wait(WAIT) == "done"
        assert np.all(performer._heat < 0.99)


def test_pairs_prepared_ahead_are_not_styled_again_when_asked(tmp_path):
    """With prepare_ahead, every gesture × emotion pair of the library is styled and checked
    in the background: once it says so, a first request of a pair finds it ready (no new
    styling), and one the library does not hold (a blend) is still styled on request."""
    from styler.library import Library
    from styler.runtime.performer import Performer as P

    library = Library()
    with P(SimBackend(), idle=False, library=library) as performer:
        assert performer.prepared_ahead.wait(600.0)  # a hang guard only
        done, total = performer.state()["prepared_ahead"]
        assert done == total == len(library.gesture_names()) * len(library.emotion_names())
        misses = P._prepared.cache_info().misses
        wave = performer.perform("wave", "sad")
        assert P._prepared.cache_info().misses == misses and wave.duration
        performer.perform("knock", "angry@0.6+tired@0.4")
        assert P._prepared.cache_info().misses == misses + 1


def test_a_lost_control_loop_is_a_fault_and_nothing_more_is_accepted(performer):
    """The loop runs in a process of its own: if it dies, the performer says so with a fault
    event, fails what was playing, and refuses new requests with the reason."""
    import os
    import signal

    from styler.errors import InputError

    events = performer.subscribe()
    wave = performer.perform("wave")
    next_event(events, "started", wave.id)
    os.kill(performer._control._process.pid, signal.SIGKILL)
    fault = next_event(events, "fault")
    assert fault["kind"] == "loop" and "exit status -9" in fault["message"]
    assert wave.wait(WAIT) == "failed"
    with pytest.raises(InputError, match="control loop"):
        performer.perform("knock")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full to fill the log")
def test_a_log_that_cannot_be_written_is_a_fault_in_a_stated_safe_state():
    """The goal log on a full disk (/dev/full): the motion ends in the safe state, with a
    fault event naming the log and saying the state; the performer accepts nothing more."""
    from styler.errors import InputError

    with Performer(SimBackend(log="/dev/full"), prepare_ahead=False) as performer:
        deadline = time.monotonic() + WAIT  # a hang guard: the first goal (idle) fills it
        while performer.state()["running"] and time.monotonic() < deadline:
            time.sleep(0.01)
        state = performer.state()
        assert (state["stopped_by"], state["safe_state"]) == ("fault", "hold")
        assert state["fault"] == ("/dev/full: cannot write the log (No space left on device); "
                                  "all servos holding position")
        with pytest.raises(InputError, match="cannot write the log"):
            performer.perform("knock")


def test_motions_styled_by_a_ramping_mood_are_kept_within_a_bound():
    """A ramping mood names a new blend every few hundredths of a second; what is kept of the
    gestures and breaths it styles stays bounded (the newest kept) over a day's session."""
    from styler.runtime.performer import MOOD_CACHE

    performer = Performer(SimBackend(), prepare_ahead=False)  # not started: no loop needed
    for k in range(3 * MOOD_CACHE):
        kind = "breath" if k % 2 else "wave"
        performer._remember((kind, f"sad@{k / (3 * MOOD_CACHE):.3g}", 1.0), object())
    keys = list(performer._mood_cache)
    assert len(keys) == MOOD_CACHE
    assert keys[-1] == ("breath", f"sad@{(3 * MOOD_CACHE - 1) / (3 * MOOD_CACHE):.3g}", 1.0)


# ---- what the events say of the timing, the e-stop, planning errors (QA items) ----------

ONE_TICK = 2  # ticks a late event may lag its own (an overrun sends the next tick at once)


def test_started_says_the_entry_so_a_marker_lands_at_started_plus_entry_plus_its_time(
        performer):
    """From the idle motion a queued knock enters through a bridge: `started` (the arm leaves
    for the gesture) carries the bridge's length, and the marker passes at started + entry +
    its time, the recipe the README gives a sound."""
    events = performer.subscribe()
    knock = performer.perform("knock", "angry")
    started = next_event(events, "started", knock.id)
    marker = next_event(events, "marker", knock.id)
    assert started["entry"] > 0 and started["entry"] == knock.entry
    contact = started["markers"][0]
    assert contact == knock.markers[0] and marker["at"] == contact["t"]
    expected = round((started["entry"] + contact["t"]) * performer.rate)
    assert 0 <= marker["tick"] - started["tick"] - expected <= ONE_TICK
    wave = performer.perform("wave", "happy", when="now")  # a cut-in: known in the answer
    assert wave.entry is not None and wave.entry > 0


def test_a_gesture_that_takes_the_mood_says_what_it_plays_when_it_starts(performer):
    """Queued behind a wave, a bow without its own emotion is answered as the mood is now
    (neutral); the mood changes before it starts: its `started` event, and its handle, say
    the emotion and duration it plays, and it ends that long after its entry."""
    events = performer.subscribe()
    performer.perform("wave", "happy")
    bow = performer.perform("bow")
    answered = bow.duration
    performer.set_mood("sad", intensity=0.7, ramp=0)
    started = next_event(events, "started", bow.id)
    done = next_event(events, "done", bow.id)
    assert started["emotion"].startswith("mood:sad") and bow.emotion == started["emotion"]
    assert started["duration"] == bow.duration and abs(bow.duration - answered) > 0.1
    played = round((started["entry"] + started["duration"]) * performer.rate)
    assert 0 <= done["tick"] - started["tick"] - played <= ONE_TICK


def test_a_restyled_gesture_says_its_new_duration(performer):
    events = performer.subscribe()
    wave = performer.perform("wave")
    started = next_event(events, "started", wave.id)
    performer.set_mood("sad", restyle="now")
    restyled = next_event(events, "mood", wave.id)
    done = next_event(events, "done", wave.id)
    assert restyled["restyled"] is True and restyled["emotion"].startswith("mood:sad")
    assert restyled["duration"] == wave.duration > started["duration"]
    played = round((started["entry"] + restyled["duration"]) * performer.rate)
    assert abs(done["tick"] - started["tick"] - played) <= ONE_TICK


def test_after_an_estop_every_command_is_refused_with_the_same_reason(performer):
    from styler.errors import InputError

    wave = performer.perform("wave")
    safe = performer.estop()
    assert wave.state == "cancelled"
    state = performer.state()
    assert not state["running"] and state["stopped_by"] == "estop"
    assert state["safe_state"] == safe and "emergency stop" in state["ended"]
    for command in (lambda: performer.perform("knock"), performer.stop,
                    lambda: performer.set_mood("sad"), lambda: performer.cancel(wave)):
        with pytest.raises(InputError) as e:
            command()
        assert e.value.field == "performer" and e.value.problem == state["ended"]
    assert performer.estop()  # always obeyed: the safe state again


def test_a_planning_error_fails_that_gesture_only(performer, monkeypatch):
    """A bug planning one gesture ends it failed (a `failed` event with the error); the
    performer runs on and plays the next."""
    events = performer.subscribe()
    find_entry = performer._find_entry

    def broken_once(*args):
        monkeypatch.setattr(performer, "_find_entry", find_entry)
        raise MemoryError("planning")

    monkeypatch.setattr(performer, "_find_entry", broken_once)
    bad = performer.perform("wave")
    failed = next_event(events, "failed", bad.id)
    assert bad.state == "failed" and "MemoryError" in failed["reason"]
    assert performer.state()["running"]
    assert performer.perform("knock").wait(WAIT) == "done"


def test_a_request_whose_styling_raises_is_answered_failed(performer, monkeypatch):
    """The caller's own thread styles a request: an error there is that request's (failed,
    with the error), not the caller's exception or the runtime's."""
    events = performer.subscribe()
    styled = performer._styled
    monkeypatch.setattr(performer, "_styled", lambda *a: (_ for _ in ()).throw(MemoryError()))
    bad = performer.perform("wave")
    assert bad.state == "failed" and "MemoryError" in bad.reason
    assert next_event(events, "failed", bad.id)["reason"] == bad.reason
    monkeypatch.setattr(performer, "_styled", styled)
    assert performer.perform("knock").wait(WAIT) == "done"


def test_a_late_planning_error_leaves_a_committed_gesture_playing(performer):
    """Two threads may plan the same request (a cut-in's and the planner's): an error from the
    one that lost, after the other committed it, does not fail what plays."""
    events = performer.subscribe()
    handle = performer.perform("wave")
    next_event(events, "started", handle.id)
    with performer._lock:
        performer._fail(handle, MemoryError("the other thread's try"))
    assert handle.state == "playing"
    assert handle.wait(WAIT) == "done"


def test_a_request_that_cannot_be_styled_fails_with_its_one_line_reason(performer, monkeypatch):
    """Bad input found while styling (e.g. a tempo off by orders of magnitude) is the request's
    error in its own words, marked invalid (HTTP 400), not a planning bug (500)."""
    from styler.errors import InputError

    def too_long(*args):
        raise InputError("the styled motion would last 3e+06 s", source="emotion 'slow'")

    monkeypatch.setattr(performer, "_styled", too_long)
    bad = performer.perform("wave")
    assert (bad.state, bad.refusal) == ("failed", "invalid")
    assert bad.reason == "emotion 'slow': the styled motion would last 3e+06 s"
    assert performer.state()["running"]


def test_an_idle_motion_that_cannot_be_planned_is_one_fault_not_a_loop(performer, monkeypatch):
    events = performer.subscribe()

    def broken():
        raise MemoryError("breath")

    monkeypatch.setattr(performer, "_commit_idle", broken)
    next_event(events, "fault")
    knock = performer.perform("knock")
    faults = 0
    while (event := events.get(timeout=WAIT))["event"] != "done":
        faults += event["event"] == "fault"
    assert faults <= 1 and knock.state == "done" and performer.state()["running"]


@pytest.mark.parametrize("lead", [float("nan"), "x", -1.0, 0.0, 5.0])
def test_a_lead_out_of_range_is_refused_at_once(lead):
    from styler.errors import InputError

    with pytest.raises(InputError, match="at most 1 s") as e:
        Performer(SimBackend(), lead=lead)
    assert e.value.field == "lead"


@pytest.mark.parametrize("rate", [1e9, 600.0, 5.0, float("nan"), 0.0, "100", True])
def test_a_goal_rate_no_backend_can_follow_is_refused_at_once(rate):
    from styler.errors import InputError
    from styler.runtime.performer import MIN_RATE

    with pytest.raises(InputError, match=f"{MIN_RATE:g} to 500 Hz for the sim backend") as e:
        Performer(SimBackend(), rate=rate)
    assert e.value.field == "rate"


def test_the_servos_are_driven_no_faster_than_play_streams_them():
    """300 Hz is within MuJoCo's step but beyond a bus cycle of nine servos: refused for the
    servos (before the port is touched: it does not exist), as play --hw refuses it."""
    from hw.stream import MAX_STREAM_RATE
    from styler.errors import InputError
    from styler.runtime.backends import HwBackend

    assert MAX_STREAM_RATE < 300 <= SimBackend.max_rate
    with pytest.raises(InputError, match=f"to {MAX_STREAM_RATE:g} Hz for the hw backend"):
        Performer(HwBackend("/dev/nonexistent-port"), rate=300)


def test_a_second_estop_reports_its_own_safe_state_not_a_late_answer_to_the_first(
        tmp_path, monkeypatch):
    """An e-stop whose safe stop is held past the wait says the state is unknown; the answer
    that comes late is the first one's, and a second e-stop reports the second safe stop."""
    from pathlib import Path

    from stalling import HeldStopBackend

    import styler.runtime.performer as performer_module

    monkeypatch.setenv("PYTHONPATH", str(Path(__file__).parent))  # the loop's process too
    release = tmp_path / "release"
    with Performer(HeldStopBackend(str(release)), idle=False, prepare_ahead=False) as performer:
        wait = performer_module.ESTOP_WAIT
        monkeypatch.setattr(performer_module, "ESTOP_WAIT", 0.2)  # the held stop: no answer
        assert performer.estop() == "safe state unknown: the control loop did not answer"
        monkeypatch.setattr(performer_module, "ESTOP_WAIT", wait)
        release.touch()
        assert performer.estop() == "safe stop 2"
        assert performer.state()["safe_state"] == "safe stop 2"


def test_restyling_near_the_end_queues_again_the_gesture_committed_behind(quiet):
    """A bow committed behind a wave (in the wave's last moments) is cut out of the plan by a
    re-styling of the wave: it is queued again and plays, not cancelled."""
    _, _, bow = wave_with_a_bow_behind(quiet)
    quiet.set_mood("sad", restyle="now")
    assert bow.wait(WAIT) == "done", (bow.state, bow.reason)


def test_the_planner_leaves_a_restyling_to_its_thread(restyling):
    """While a wave's re-styling is held, the planner does not take the wave for the next
    queued gesture and append its re-styled rest after the wave's end: once done, the arm
    stays where the wave left it, and nothing plays."""
    performer, events, wave, release, log = restyling
    done = next_event(events, "done", wave.id)
    with performer._lock:
        after = [s for s in performer._plan if s.performance is wave and s.start > done["tick"]]
    assert not after and performer.state()["playing"] is None
    release.set()
    while True:  # a state: the plan has run out
        with performer._lock:
            if not performer._plan:
                break
        time.sleep(0.01)
    performer.close()  # the goal log complete
    ticks, q = goals(log)
    assert np.ptp(q[ticks >= done["tick"]], axis=0).max() == 0.0


def test_a_second_restyle_while_the_first_is_planned_takes_the_newest_mood(monkeypatch):
    """The mood changes again (restyle "now") while the first re-styling is being planned:
    the wave plays on in the newest mood, and it is playing, not queued, meanwhile."""
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as performer:
        events = performer.subscribe()
        wave = performer.perform("wave")
        next_event(events, "started", wave.id)
        # held once styled, in the mood as it was when planning began
        styled_once, release = hold_restyling(performer, monkeypatch, after=True)
        performer._planning = 1.0  # a splice far enough ahead that the held try is not late
        performer.set_mood("sad", ramp=0.0, restyle="now")
        assert styled_once.wait(WAIT)
        during = performer.state()
        performer.set_mood("happy", ramp=0.0, restyle="now")
        release.set()
        next_event(events, "done", wave.id)
        assert during["playing"] == wave.id and wave.id not in during["queue"]
        assert "happy" in wave.emotion, wave.emotion


def test_two_estops_at_once_both_get_the_safe_state(monkeypatch):
    """Two callers e-stop at once (two clients of serve): both are told the safe state, none
    waits out an answer the other took."""
    import styler.runtime.performer as performer_module

    for _ in range(3):  # the two may meet in the loop in either order
        with Performer(SimBackend(), idle=False, prepare_ahead=False) as performer:
            go, out = threading.Barrier(2), []

            def stop(performer=performer, go=go, out=out):
                go.wait()
                out.append(performer.estop())

            threads = [threading.Thread(target=stop) for _ in range(2)]
            for t in threads:
                t.start()
            for t in threads:
                t.join(WAIT + performer_module.ESTOP_WAIT)
            assert out == ["all servos holding position"] * 2, out
            assert performer.state()["safe_state"] == "all servos holding position"


def test_a_restyle_cancelled_at_once_does_not_cut_in_the_next_queued_gesture():
    """Re-styled and cancelled before its re-styling thread looked: that thread does not take
    the next queued bow for its own and cut it in; the wave stops, then the bow plays."""
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as performer:
        events = performer.subscribe()
        wave = performer.perform("wave")
        bow = performer.perform("bow", "happy")  # queued, not committed (the wave is long)
        tries, try_commit = [], performer._try_commit

        def logged(handle, cut_in, lead):
            tries.append((handle.id, cut_in))
            return try_commit(handle, cut_in, lead)

        performer._try_commit = logged
        next_event(events, "started", wave.id)
        assert bow.entry is None
        with performer._lock:  # both before the re-styling thread can look
            performer.set_mood("sad", restyle="now")
            wave.cancel()
        while (e := events.get(timeout=WAIT))["event"] not in ("stopped", "started"):
            pass
        assert (bow.id, True) not in tries, tries
        assert e["event"] == "stopped", f"{e['id']} started before the stop ended: {e}"
        assert bow.wait(WAIT) == "done"


def test_a_restyle_spliced_far_ahead_does_not_go_back(monkeypatch):
    """When planning has been slow, a re-styling splices further ahead than the usual lead:
    it rejoins the gesture where it will have got to by then, so no stretch of the knock is
    played twice (each marker passes once, in order)."""
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as performer:
        events = performer.subscribe()
        knock = performer.perform("knock")
        next_event(events, "started", knock.id)
        first = knock.markers[0]["t"]
        while performer._tick < knock._body_start + round((first - 1.2) * performer.rate):
            time.sleep(0.001)  # a state: the tick 1.2 s before the first contact
        performer._planning = 1.5  # recent planning was slow: a lead of about 2 s
        performer.set_mood("sad", ramp=0.0, restyle="now")
        passed = []
        while (e := events.get(timeout=WAIT))["event"] != "done" or e["id"] != knock.id:
            if e["event"] == "marker" and e["id"] == knock.id:
                passed.append(e["at"])
        assert passed == sorted(set(passed)) and len(passed) <= 3
        assert passed == [m["t"] for m in knock.markers]


@pytest.mark.parametrize("cancelled", [False, True])
def test_a_cut_in_on_its_way_in_makes_if_idle_busy_and_waits_unless_cancelled(quiet,
                                                                                 cancelled):
    """Between a cut-in's commit and its start the arm moves for it: an if_idle request is
    refused as busy, and the state lists the cut-in as waiting, unless it was cancelled
    meanwhile (it then stops as it starts)."""
    events = quiet.subscribe()
    wave = quiet.perform("wave")
    next_event(events, "started", wave.id)
    with quiet._lock:  # the cut-in cannot start while we look
        point = quiet.perform("point", when="now")
        assert point.entry is not None and point.state == "queued"  # committed, not begun
        if cancelled:
            quiet.cancel(point)
            assert point._stop_on_start  # on its way in: it stops as it starts
        state = quiet.state()
        bow = quiet.perform("bow", when="if_idle")
    assert state["queue"] == ([] if cancelled else [point.id]) and wave.state == "cancelled"
    assert bow.state == "refused" and bow.refusal == "busy"
    assert point.wait(WAIT) == ("cancelled" if cancelled else "done")


def _mood_event(events: queue.SimpleQueue, pid: str) -> dict:
    """The next `mood` event of performance `pid` (it must not end first)."""
    while True:
        event = events.get(timeout=WAIT)
        if event["event"] == "mood" and event["id"] == pid:
            return event
        assert not (event["id"] == pid and event["event"] in FINAL), event


def test_a_restyle_just_after_a_restyle_is_not_dropped_as_too_late(quiet):
    """Re-styled sad, then happy while the sad rest is committed but not begun (the plan holds
    the wave's first styling cut short and its sad rest): the happy re-styling is not dropped
    as if the wave ended first, since it has seconds to go."""
    events = quiet.subscribe()
    wave = quiet.perform("wave")
    next_event(events, "started", wave.id)
    quiet._planning = 1.0  # the first re-styling splices about 1.3 s ahead
    quiet.set_mood("sad", ramp=0.0, restyle="now")
    while True:  # a state: the sad rest committed, not begun
        with quiet._lock:
            if wave.reason != "restyled":
                first = next(s for s in quiet._plan if s.performance is wave)
                assert first.end > quiet._tick, "the sad rest began: the window was missed"
                # planning slow enough that the next splice comes after the first one's cut
                quiet._planning = (first.end - quiet._tick + 20) / quiet.rate / 1.3 / 0.8
                quiet.set_mood("happy", ramp=0.0, restyle="now")
                break
        time.sleep(0.001)
    assert _mood_event(events, wave.id)["restyled"] is True  # the sad one
    assert "ends first" not in _mood_event(events, wave.id).get("reason", "")
    assert wave.wait(WAIT) == "done"


def test_a_mood_changed_while_the_entry_is_found_is_not_lost(quiet, monkeypatch):
    """The mood changes again while the sad re-styling's entry is being checked: the wave ends
    in the newest mood."""
    events = quiet.subscribe()
    wave = quiet.perform("wave")
    next_event(events, "started", wave.id)
    held, release = threading.Event(), threading.Event()
    find = quiet._find_entry

    def holding(*args):
        if _restyling_thread() and not held.is_set():
            held.set()
            assert release.wait(WAIT)
        return find(*args)

    monkeypatch.setattr(quiet, "_find_entry", holding)
    quiet._planning = 1.0  # a splice far enough ahead that the held try is not late
    quiet.set_mood("sad", ramp=0.0, restyle="now")
    assert held.wait(WAIT)
    quiet.set_mood("happy", ramp=0.0, restyle="now")
    release.set()
    assert wave.wait(WAIT) == "done"
    assert "happy" in wave.emotion, wave.emotion


def test_a_restyle_with_no_entry_goes_on_as_styled(quiet, monkeypatch):
    """No bridge into the re-styled rest: the wave, which plays on, goes on as it was styled
    (a mood event says why); it is not refused while its motion plays on."""
    events = quiet.subscribe()
    wave = quiet.perform("wave")
    next_event(events, "started", wave.id)
    find = quiet._find_entry

    def none(*args):
        if _restyling_thread():
            return None, None, "every bridge from here leaves the joint ranges"
        return find(*args)

    monkeypatch.setattr(quiet, "_find_entry", none)
    quiet.set_mood("sad", ramp=0.0, restyle="now")
    kept = _mood_event(events, wave.id)
    assert kept["restyled"] is False and "no entry" in kept["reason"]
    assert quiet.state()["playing"] == wave.id
    assert wave.wait(WAIT) == "done"


def test_leaving_the_with_block_mid_gesture_stops_smoothly_and_ends_every_handle(tmp_path):
    """An exception (or the block's end) while a knock moves fast: close() decelerates to a
    hold before the safe state (the goals would otherwise freeze at full speed), and every
    handle ends, so a `wait()` returns."""
    log = tmp_path / "goals.jsonl"
    with pytest.raises(KeyboardInterrupt), Performer(SimBackend(log=log),
                                                     prepare_ahead=False) as p:
        events = p.subscribe()
        knock = p.perform("knock", "angry")
        queued = p.perform("wave")
        next_event(events, "marker", knock.id)  # in the middle of the knocking, moving fast
        raise KeyboardInterrupt
    assert knock.state == queued.state == "cancelled"
    assert queued.wait(timeout=0) == "cancelled" and queued.reason == "the performer closed"
    state = p.state()
    assert not state["running"] and state["stopped_by"] == "close"
    assert state["safe_state"] and "closed" in state["ended"]
    ticks, q = goals(log)
    dt = 1.0 / p.rate
    v = np.diff(q, axis=0) / (np.diff(ticks)[:, None] * dt)
    a = np.diff(v, axis=0) / dt
    assert np.abs(v[-1]).max() < 0.01  # rad/s: at rest before the loop ended
    assert np.abs(a[-round(2 * STOP_TIME * p.rate):]).max() < 80.0  # rad/s², no dead stop
    assert p.close().startswith("stopped smoothly")  # said again, nothing done twice


def test_a_performer_starts_once():
    from styler.errors import InputError

    with Performer(SimBackend(), idle=False, prepare_ahead=False) as p:
        with pytest.raises(InputError, match="already started"):
            p.start()
        assert p.state()["running"]  # the first start's loop goes on untouched
    with pytest.raises(InputError, match="ended"):
        p.start()
    never = Performer(SimBackend(), prepare_ahead=False)
    assert never.estop() == "not started: no servo was driven"
    with pytest.raises(InputError, match="ended"):  # an estop before the start holds
        never.start()
    assert not never.state()["running"]


def test_cancel_takes_a_handle_or_its_id(quiet):
    from styler.errors import InputError

    wave = quiet.perform("wave")
    bow = quiet.perform("bow")
    quiet.cancel(bow.id)
    assert bow.wait(WAIT) == "cancelled"
    for bad in (3, None):
        with pytest.raises(InputError, match="performance or its id"):
            quiet.cancel(bad)
    with pytest.raises(InputError, match="no performance 'p99'"):
        quiet.cancel("p99")
    assert wave.state in ("queued", "playing")


def test_a_file_that_ends_moving_comes_to_rest_without_a_jump(tmp_path):
    """A user's motion whose elbow still moves at 1.8 rad/s in its last frame: the goals do
    not stop dead after it (a step to 0 in one tick is 180 rad/s²); it is eased to rest."""
    from styler.motion.files import write_trajectory
    from styler.motion.trajectory import Trajectory

    t = np.linspace(0.0, 1.0, 101)
    q = np.zeros((101, 9))
    q[:, 5] = 0.3 + 0.9 * t**2
    write_trajectory(Trajectory(t, q), tmp_path / "ends_moving.csv")
    log = tmp_path / "goals.jsonl"
    with Performer(SimBackend(log=log), idle=False, prepare_ahead=False) as p:
        swing = p.perform(str(tmp_path / "ends_moving.csv"))
        assert swing.wait(WAIT) == "done"
    ticks, goal = goals(log)
    dt = 1.0 / p.rate
    v = np.diff(goal, axis=0) / (np.diff(ticks)[:, None] * dt)
    assert np.abs(v).max() > 1.5  # it did move fast
    assert np.abs(np.diff(v, axis=0) / dt).max() < 80.0  # rad/s²


def test_the_measured_velocity_sees_through_the_servos_quantisation():
    """Readings of a joint turning at 0.5 rad/s, quantised to the servos' 4096 ticks a turn
    and 1 tick of noise: a one-tick difference would be off by up to 0.46 rad/s."""
    from styler.runtime.performer import SPEED_WINDOW, Speedometer

    rate, step = 100.0, 2 * np.pi / 4096
    rng = np.random.default_rng(7)
    speedometer = Speedometer(rate)
    errors = []
    for tick in range(300):
        true = 0.5 * tick / rate
        read = np.full(9, (np.round(true / step) + rng.integers(-1, 2)) * step)
        v = speedometer.read(tick, read)
        if tick > SPEED_WINDOW * rate:
            errors.append(np.abs(v - 0.5).max())
    assert max(errors) < 0.1  # rad/s
    assert np.all(speedometer.read(300, np.full(9, np.nan)) == 0.0)  # a reading lost: no speed


def test_a_request_still_being_styled_when_the_performer_closes_is_cancelled(tmp_path):
    """perform() past its checks, still styling, as close() begins: it must not cut in over
    the final stop (the arm was left moving at 0.6 rad/s when the safe state came)."""
    log = tmp_path / "goals.jsonl"
    p = Performer(SimBackend(log=log), idle=False, prepare_ahead=False).start()
    events = p.subscribe()
    wave = p.perform("wave", "angry")
    next_event(events, "started", wave.id)
    inside, release, styled = threading.Event(), threading.Event(), p._styled

    def held(handle, at):  # the request waits inside its styling
        inside.set()
        release.wait(WAIT)
        return styled(handle, at)

    p._styled = held
    done: dict = {}
    asking = threading.Thread(target=lambda: done.update(
        cheer=p.perform("cheer", "excited", when="now")))
    asking.start()
    assert inside.wait(WAIT)
    closing = threading.Thread(target=lambda: done.update(said=p.close()))
    closing.start()
    deadline = time.monotonic() + WAIT
    while not p._refusing:  # close has begun: the shutdown refuses new motion
        assert time.monotonic() < deadline, "close did not begin"
        time.sleep(0.01)
    release.set()
    asking.join(WAIT)
    closing.join(WAIT)
    assert done["cheer"].state == "cancelled" and done["said"].startswith("stopped smoothly")
    ticks, q = goals(log)
    v = np.diff(q, axis=0) * p.rate / np.diff(ticks)[:, None]
    assert np.abs(v[-1]).max() < 0.01  # at rest when the safe state came


def test_close_racing_an_estop_says_the_estops_state():
    with Performer(SimBackend(), idle=False, prepare_ahead=False) as p:
        p.perform("wave")
        estop = threading.Thread(target=p.estop)
        deadline = time.monotonic() + WAIT
        with p._answer:  # the estop is under way, its answer not yet in
            estop.start()
            while not p._estops:
                assert time.monotonic() < deadline, "the estop did not begin"
                p._answer.wait(0.01)
        said = p.close()
        estop.join(WAIT)
    assert said.startswith("the performer had ended: emergency stop"), said
