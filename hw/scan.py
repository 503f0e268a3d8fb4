"""`styler servos scan`: which Dynamixel servos answer on a port, and what they are.

Without a list of IDs, one broadcast ping finds every servo (dynamixel-sdk waits about 0.8 s for
the replies); with one, each ID is pinged in turn. Each servo found reports its model number,
firmware and Hardware Error Status. Nothing is written to any servo.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS

from hw.bus import (
    FIRMWARE,
    HARDWARE_ERROR,
    Connection,
    decode_hardware_error,
    open_port,
    settle_line,
)
from hw.config import ArmConfig, load_config
from styler.robot.servos import SERVO_BY_MODEL_NUMBER

TRIES = 3
"""Attempts per request before a servo's detail is given up (the ping itself included)."""


@dataclass(frozen=True)
class ScanEntry:
    """One servo that answered: its model (name when the registry knows the number), firmware
    version and Hardware Error Status bits (None where the read failed)."""

    id: int
    model_number: int
    model_name: str | None
    firmware: int | None
    hardware_error: int | None


def scan(port: str, baud: int | None = None, ids: Iterable[int] | None = None, *,
         config: ArmConfig | None = None) -> list[ScanEntry]:
    """The servos answering on `port` at `baud` (default: the configuration's), by ID."""
    config = config or load_config()
    conn = open_port(port, baud or config.bus.baud)
    try:
        found = _broadcast(conn) if ids is None else _unicast(conn, ids)
        entries = []
        for servo_id, (model, firmware) in sorted(found.items()):
            if firmware is None:
                firmware = _read_byte(conn, servo_id, FIRMWARE)
            seen = SERVO_BY_MODEL_NUMBER.get(model)
            entries.append(ScanEntry(servo_id, model, seen.name if seen else None, firmware,
                                     _read_byte(conn, servo_id, HARDWARE_ERROR)))
        return entries
    finally:
        conn.port.closePort()


def _broadcast(conn: Connection) -> dict[int, tuple[int, int | None]]:
    for _ in range(TRIES):
        conn.port.is_using = False
        data, result = conn.ph.broadcastPing(conn.port)
        if result in (COMM_SUCCESS, COMM_RX_TIMEOUT) or data:
            return {i: (model, firmware) for i, (model, firmware) in data.items()}
    return {}


def _unicast(conn: Connection, ids: Iterable[int]) -> dict[int, tuple[int, int | None]]:
    found: dict[int, tuple[int, int | None]] = {}
    for servo_id in ids:
        for _ in range(TRIES):
            conn.port.is_using = False
            model, result, _ = conn.ph.ping(conn.port, servo_id)
            if result == COMM_SUCCESS:
                found[servo_id] = (model, None)
                break
            if result == COMM_RX_TIMEOUT:
                break
    return found


def _read_byte(conn: Connection, servo_id: int, address: int) -> int | None:
    for _ in range(TRIES):
        conn.port.is_using = False
        data, result, _ = conn.ph.readTxRx(conn.port, servo_id, address, 1)
        if result == COMM_SUCCESS and len(data) == 1:
            return data[0]
        if result == COMM_RX_TIMEOUT:
            settle_line(conn)  # its late reply must not answer the next read (same length)
            return None
    return None


def format_scan(entries: list[ScanEntry], config: ArmConfig | None = None,
                scanned: Iterable[int] | None = None) -> str:
    """A table of the servos found, by ID; with a configuration, the joint each ID drives, model
    mismatches, and configured servos that did not answer (among the `scanned` IDs; all when
    None)."""
    by_id = {j.id: j for j in config.joints} if config else {}
    pinged = None if scanned is None else set(scanned)
    rows: list[tuple[int, str]] = []
    for e in entries:
        model = f"{e.model_name or 'unknown'} ({e.model_number})"
        firmware = "?" if e.firmware is None else str(e.firmware)
        if e.hardware_error is None:
            error = "?"
        elif e.hardware_error:
            error = ", ".join(decode_hardware_error(e.hardware_error))
        else:
            error = "none"
        line = f"{e.id:>3}  {model:<18}{firmware:>9}  {error:<20}"
        joint = by_id.get(e.id)
        if config:
            if joint is None:
                line += "(not in the configuration)"
            elif joint.model != e.model_name:
                line += f"{joint.joint} (configured as {joint.model}: mismatch)"
            else:
                line += joint.joint
        rows.append((e.id, line.rstrip()))
    found = {e.id for e in entries}
    for j in config.joints if config else ():
        if j.id not in found and (pinged is None or j.id in pinged):
            rows.append((j.id, f"{j.id:>3}  {'-':<18}{'-':>9}  {'-':<20}{j.joint} "
                               f"({j.model}: no reply)"))
    header = f"{'ID':>3}  {'model':<18}{'firmware':>9}  {'hardware error':<20}" + (
        "joint" if config else "")
    lines = [header.rstrip()] + [line for _, line in sorted(rows)]
    if not entries:
        lines.append("no servo answered")
    return "\n".join(lines)
