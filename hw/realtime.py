"""Real-time scheduling for the processes that must keep time: the control loop, and the fake
bus standing in for servos (real servos never wait for a busy host)."""

from __future__ import annotations

import os

PRIORITY = 20
"""SCHED_FIFO priority asked for (1-99; ros2_control's default is 50, for a whole controller
manager): above every normal process, below the kernel's own threads."""


def ask_realtime(priority: int = PRIORITY) -> str:
    """Ask for real-time scheduling (the process then waits for no normal process); says what
    it got. Without the permission (root, CAP_SYS_NICE or an rtprio limit) it runs as any
    process does, and may run late when the machine is busy."""
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as e:  # not Linux, or not permitted
        why = "not permitted" if isinstance(e, PermissionError) else "not available here"
        return f"normal priority (real-time scheduling {why}: see the README)"
    return f"real-time priority (SCHED_FIFO {priority})"
