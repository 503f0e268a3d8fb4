"""The hardware commands' terminal side: `styler play ... --hw` (`run_play`) and
`styler servos scan` (`run_scan`): headers, the live progress line, warnings, the final state.

Exit status: 0 done, 1 refused / a fault / servos not as configured, 2 bad input, 130 after
Ctrl-C (the servos were put in the safe state first), 143 after SIGTERM.
"""

from __future__ import annotations

import os
import stat
import sys
import time
from typing import TextIO

import numpy as np

from hw.bus import BusError, check_free
from hw.config import MAX_ID, check_baud, load_config, watchdog_warning
from hw.stream import Progress, Refused, StreamResult
from styler.errors import InputError
from styler.library.prepare import Prepared
from styler.library.repair import format_repair
from styler.motion.files import check_log
from styler.physics.check import format_report
from styler.robot.arm import JOINTS
from styler.runtime import play

PROGRESS_INTERVAL = 0.1
"""Seconds between redraws of the live progress line."""

PHASES = {"soft_start": "soft start", "play": "play", "rest": "to rest"}


def parse_ids(text: str) -> list[int]:
    """Servo IDs from ranges and lists: "1-9", "1,3,5", "1-3,7"."""
    ids: list[int] = []
    for part in (p.strip() for p in text.split(",")):
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise InputError(f"{part!r} is not an ID or a range like 1-9", source="--ids") from None
        if not 0 <= first <= last <= MAX_ID:
            raise InputError(f"{part!r}: IDs must be 0..{MAX_ID}, low to high", source="--ids")
        ids.extend(range(first, last + 1))
    return ids


def format_progress(p: Progress) -> str:
    """The live line: phase, time / duration, tracking error and its joint."""
    error = "—" if np.isnan(p.tracking_error) else f"{p.tracking_error:.3f} rad ({p.worst_joint})"
    return f"{PHASES.get(p.phase, p.phase):>10} {p.t:6.2f}/{p.duration:.2f} s  tracking {error}"


def format_result(result: StreamResult) -> str:
    """Two lines: the final state, then the figures of the run."""
    errors = np.array(result.max_tracking_error, dtype=float)
    if np.isfinite(errors).any():
        k = int(np.nanargmax(errors))
        tracking = f"max tracking error {errors[k]:.3f} rad ({JOINTS[k]})"
    else:
        tracking = "no position read back"
    return (f"{result.reason}\n"
            f"{result.cycles} cycles at {result.rate:.1f} Hz (period jitter p50 "
            f"{result.jitter_p50 * 1e3:.2f} ms, p99 {result.jitter_p99 * 1e3:.2f} ms, "
            f"{result.skipped} slots skipped); {tracking}")


class _ProgressLine:
    """Prints `header` at the first cycle (the bus is open and set up by then), then progress
    with a carriage return on a terminal, throttled; nothing more elsewhere."""

    def __init__(self, out: TextIO, header: str = ""):
        self.out = out
        self.header = header
        self.tty = out.isatty()
        self.last = 0.0
        self.width = 0

    def __call__(self, p: Progress) -> None:
        if self.header:
            print(self.header, file=self.out, flush=True)
            self.header = ""
        now = time.monotonic()
        if not self.tty or now - self.last < PROGRESS_INTERVAL:
            return
        self.last = now
        line = format_progress(p)
        self.width = max(self.width, len(line))
        self.out.write("\r" + line.ljust(self.width))
        self.out.flush()

    def clear(self) -> None:
        if self.tty and self.width:
            self.out.write("\r" + " " * self.width + "\r")
            self.out.flush()


def check_hw_options(port: str | None, baud: int | None = None, config: str | None = None,
                     log: str | None = None) -> str:
    """Check the options of `play --hw` before any work: the configuration loads and is valid,
    the port exists, may be opened and no other process has it, the baud rate and the log's
    folder; returns the port."""
    arm = load_config(config)
    check_baud(baud)
    path = port or arm.bus.port
    where = path if port else f"{path} (the [bus] port of {config or 'hw/arm9.toml'})"
    try:
        mode = os.stat(path).st_mode
    except OSError as e:
        why = (e.strerror or str(e)).lower()
        raise InputError(f"cannot open the serial port: {why} (is the adapter plugged in? "
                         "`styler fake-bus` makes a port to rehearse on)", source=where) from None
    if not stat.S_ISCHR(mode):
        raise InputError("cannot open the serial port: not a serial device", source=where)
    if not os.access(path, os.R_OK | os.W_OK):
        raise InputError("cannot open the serial port: permission denied (on Linux, add "
                         "yourself to the dialout group)", source=where)
    check_free(path)
    if log is not None:
        check_log(log, "--log")
    return path


def run_play(prepared: Prepared, *, port: str | None, baud: int | None = None, rate: float = 100.0,
             config: str | None = None, log: str | None = None, end: str | None = None,
             torque_off_at_end: bool = False, out: TextIO | None = None,
             err: TextIO | None = None) -> int:
    """Stream a prepared motion to the servos, printing a header, the live
    progress (on a terminal), warnings and the final state; returns the exit status.
    InputError (bad configuration or port) propagates for the caller to print (exit 2)."""
    out = out or sys.stdout
    err = err or sys.stderr
    if prepared.repair is not None:  # --fix: say what it changed, or why nothing works
        print(format_repair(prepared.repair), file=out)
    if prepared.playable is None:
        print(format_report(prepared.report), file=out)
        print(f"refused: {prepared.emotion} at intensity {prepared.intensity:g} failed the "
              "physics check; nothing was sent (try --fix, a lower --intensity, or see the "
              "violations above)", file=out)
        return 1
    motion = prepared.playable
    name = motion.metadata.get("name") or "gesture"
    arm_config = load_config(config)
    if (unguarded := watchdog_warning(arm_config)) is not None:
        print(f"styler: warning: {unguarded}", file=err)
    checked = ("checked feasible" if prepared.report.control_rate is not None else
               "checked without the simulation (--no-sim), so checked again with it first")
    header = (f"{prepared.emotion} {name} at intensity {prepared.intensity:g}: "
              f"{motion.duration:.2f} s, {checked}; "
              f"streaming at {rate:g} Hz to {port or arm_config.bus.port}")
    line = _ProgressLine(out, header)
    try:
        result = play(prepared, "hw", port=port, baud=baud, rate=rate, config_path=config, log=log,
                         end=end, torque_off_at_end=torque_off_at_end, progress=line)
    except Refused as e:
        line.clear()
        print(f"refused: {e.message}", file=out)
        return 1
    except BusError as e:
        line.clear()
        print(f"styler: bus: {e.message}", file=err)
        return 1
    line.clear()
    for warning in result.warnings:
        print(f"styler: warning: {warning}", file=err)
    print(format_result(result), file=out, flush=True)
    return result.exit_status


FACTORY_BAUD = 57600
"""bit/s of a new X-series servo."""


def run_scan(port: str, baud: int | None = None, config: str | None = None,
             ids: str | None = None, out: TextIO | None = None) -> int:
    """List the servos answering on a port (against the configuration); 1 if none answered."""
    from hw.scan import format_scan, scan

    out = out or sys.stdout
    arm = load_config(config)
    check_baud(baud)
    baud = arm.bus.baud if baud is None else baud
    wanted = parse_ids(ids) if ids else None
    entries = scan(port, baud, wanted, config=arm)
    print(f"{port} at {baud} bps:", file=out)
    print(format_scan(entries, arm, wanted), file=out)
    if not entries:
        hint = (f"try --baud {FACTORY_BAUD}" if baud != FACTORY_BAUD else
                f"try the configuration's --baud {arm.bus.baud}" if arm.bus.baud != baud else
                "check power, wiring and the port")
        print(f"(new X-series servos ship at {FACTORY_BAUD} bps and ID 1: {hint})", file=out)
    return 0 if entries else 1
