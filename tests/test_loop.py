"""The control loop (styler.runtime.loop): its ring takes a change of the plan whole or not at
all, and its figures count ticks, not wall time."""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from styler.runtime.loop import RING, Loop, Ring

J = 3  # joints


def ramp(n: int, start: float = 0.0, step: float = 0.01) -> np.ndarray:
    return np.repeat((start + step * np.arange(n))[:, None], J, axis=1)


def test_a_change_whose_first_tick_has_passed_is_refused_whole():
    ring = Ring(J)
    ring.apply(0, None, (0, 0), [(10, ramp(20))])
    before = ring.stamps.copy(), ring.slots.copy()
    taken, starved = ring.apply(15, 14, (14, 30), [(14, ramp(10, 5.0))])
    assert not taken and starved == 0
    assert np.array_equal(ring.stamps, before[0]) and np.array_equal(ring.slots, before[1])
    assert np.allclose(ring.take(15), 0.05)  # the old plan goes on


def test_a_change_ahead_forgets_the_cut_goals_then_writes_its_own():
    ring = Ring(J)
    ring.apply(0, None, (0, 0), [(10, ramp(40))])  # ticks 10..49
    taken, _ = ring.apply(12, 20, (20, 50), [(20, ramp(5, 7.0))])  # ticks 20..24, then none
    assert taken
    assert np.allclose(ring.take(19), 0.09)  # before the change: the old plan
    assert np.allclose(ring.take(20), 7.0) and np.allclose(ring.take(24), 7.04)
    assert all(ring.take(t) is None for t in range(25, 50))  # cut, nothing in their place


def test_a_late_top_up_counts_the_ticks_it_missed_and_writes_the_rest():
    ring = Ring(J)
    taken, starved = ring.apply(30, None, (0, 0), [(25, ramp(10))])  # ticks 25..34
    assert taken and starved == 5
    assert ring.take(29) is None and np.allclose(ring.take(30), 0.05)


def test_nothing_is_written_a_whole_ring_ahead():
    """A slot a ring ahead is the slot of a tick still to send: it is not overwritten."""
    ring = Ring(J)
    ring.apply(0, None, (0, 0), [(5, ramp(1, 1.0))])
    ring.apply(0, None, (0, 0), [(5 + RING, ramp(1, 2.0))])
    assert np.allclose(ring.take(5), 1.0) and ring.take(5 + RING) is None


@pytest.fixture
def stalling_loop(monkeypatch):
    """A loop whose backend stalls 0.3 s at its first goal of 0.5 rad or more (the backend
    lives in tests/)."""
    from stalling import StallingBackend

    tests = str(Path(__file__).parent)
    monkeypatch.setenv("PYTHONPATH", tests)
    loop = Loop(StallingBackend(J, stall_at=0.5, seconds=0.3), 100.0, np.full(J, -3.0),
                np.full(J, 3.0))
    loop.start()
    # its reports are read, as the performer reads them (else it blocks on its socket)
    threading.Thread(target=lambda: [None for _ in iter(loop.recv, None)], daemon=True).start()
    yield loop
    loop.send("close")
    loop.join(5.0)


def test_an_overrun_skips_ticks_and_the_step_is_per_tick(stalling_loop):
    """The loop stays on time after a stall (ticks skipped), and its largest step is per tick
    elapsed: a ramp of 0.01 rad per tick reads 0.01, not the distance covered in the stall."""
    loop = stalling_loop
    start = loop.next_tick + 100  # a second ahead: on time however loaded the machine
    assert loop.send_goals([(start, ramp(200))])  # 0.5 rad, the stall, at its 50th tick
    while loop.next_tick < start + 150:  # a state: past the stall
        time.sleep(0.005)
    stats = loop.stats()
    assert stats.skipped >= 20 and stats.ticks + stats.skipped >= start + 150
    assert stats.starved == 0 and stats.outside == 0
    assert np.allclose(stats.max_step, 0.01)


def test_the_loop_answers_each_change_of_the_plan(stalling_loop):
    loop = stalling_loop
    while loop.next_tick < 5:
        time.sleep(0.005)
    assert not loop.send_goals([(2, ramp(10, 1.0))], guard=2)  # already sent: refused
    tick = loop.next_tick
    assert loop.send_goals([(tick + 900, ramp(10, 1.0))], guard=tick + 900)  # far ahead
