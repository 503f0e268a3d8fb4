"""Real-time scheduling (hw.realtime): what it says it got is what the process runs at, and the
fake bus runs at the control loop's priority whenever the loop can have it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from test_hw_bus import REPO, fake_servos


def asked_in_a_child() -> tuple[str, int]:
    """What `ask_realtime` says in a fresh process, and the policy that process then has."""
    code = ("import os; from hw.realtime import ask_realtime; print(ask_realtime()); "
            "print(os.sched_getscheduler(0))")
    said, policy = subprocess.run([sys.executable, "-c", code], cwd=REPO, check=True,
                                  capture_output=True, text=True).stdout.splitlines()
    return said, int(policy)


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path)


def test_what_it_says_is_what_it_got():
    said, policy = asked_in_a_child()
    assert said.startswith("real-time priority") == (policy == os.SCHED_FIFO)
    assert said.startswith(("real-time priority (SCHED_FIFO 20)", "normal priority ("))


def test_the_fake_bus_keeps_time_as_the_control_loop_does(fake):
    """Emulated servos are not starved by a busy host any more than the loop is."""
    said, _ = asked_in_a_child()
    bus = fake()
    assert (os.sched_getscheduler(bus.proc.pid) == os.SCHED_FIFO) == \
        said.startswith("real-time priority")
