"""The real Dynamixel bus through dynamixel-sdk: open, verify and set up the arm's servos, then
stream goal positions and read present values in group transfers.

Every goal is clamped to the joint's range in ticks here, at the wire (the servos' own position
limits, written at setup, are the second line). Failures become `BusError` with a `kind` and a
one-line message. The fast sync read is done with the packet handler's own two calls
(`syncReadTx`, `rxPacket`) instead of `GroupSyncRead.fastSyncRead`, which raises IndexError on
short replies and throws away the per-servo error bytes (the hardware alert bit): here the reply
is parsed segment by segment with its running CRCs, so a chain cut short at a silent servo is
told apart from line noise, and the servos before the cut still count.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import math
import os
import select
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import serial
from dynamixel_sdk import (
    COMM_RX_CORRUPT,
    COMM_RX_TIMEOUT,
    COMM_SUCCESS,
    GroupSyncWrite,
    PacketHandler,
    PortHandler,
)
from dynamixel_sdk.protocol2_packet_handler import (
    PKT_ERROR,
    PKT_ID,
    PKT_PARAMETER0,
    Protocol2PacketHandler,
)

from hw import units
from hw.config import ArmConfig
from hw.protocol import HEADER, STUFF_MARK, crc16
from styler.errors import InputError
from styler.robot.servos import SERVO_BY_MODEL_NUMBER, SERVOS

# control table (X-series, Protocol 2.0)
FIRMWARE, RETURN_DELAY, DRIVE_MODE, OPERATING_MODE = 6, 9, 10, 11
VELOCITY_LIMIT, MAX_POSITION, MIN_POSITION = 44, 48, 52
TORQUE_ENABLE, STATUS_RETURN_LEVEL, HARDWARE_ERROR = 64, 68, 70
BUS_WATCHDOG, PROFILE_ACCELERATION, GOAL_POSITION = 98, 108, 116
PRESENT_CURRENT, PRESENT_POSITION, PRESENT_TEMPERATURE = 126, 132, 146
EEPROM_START, EEPROM_LENGTH = RETURN_DELAY, MIN_POSITION + 4 - RETURN_DELAY
HEALTH_START, HEALTH_LENGTH = PRESENT_CURRENT, PRESENT_TEMPERATURE + 1 - PRESENT_CURRENT
POSITION_MODE = 3
REVERSE_BIT = 0x01
ALERT = 0x80

HARDWARE_ERRORS = {0x01: "input voltage", 0x04: "overheating", 0x08: "motor encoder",
                   0x10: "electrical shock", 0x20: "overload"}
"""Hardware Error Status (70) bits."""

KINDS = ("timeout", "corrupt", "hardware_error", "model_mismatch", "no_reply", "refused", "port")
"""BusError kinds: a reply that did not come / came garbled, a servo's hardware error, a servo
of another model than configured, a servo that never answered its ping at setup, a request the
servo answered with an error code, a packet that could not be sent."""

SDK_LATENCY_MS = 16.0
"""dynamixel-sdk's hard-coded LATENCY_TIMER: its packet timeout is wire time + 2·16 + 2 ms."""

PTY_LATENCY_MS = 20.0
"""Latency assumed for a pseudo-terminal (the fake bus): no USB adapter, only the scheduling of
two processes on a loaded machine (a 2-core one with other work: the emulator may wait tens of
ms for a core), so a missing reply costs 42 ms instead of the SDK's 34 ms."""

SYSFS_USB_SERIAL = Path("/sys/bus/usb-serial/devices")
CORRUPT_TRIES = 10
"""Attempts of an idempotent setup transaction whose replies arrive garbled."""
TIMEOUT_TRIES = 2
"""Attempts of a setup transaction that gets no reply (a missing servo costs little)."""
READ_TRIES = 5
"""Attempts of the full reads outside the control loop (soft start pose, safe-state checks)."""
QUIET = 0.001
"""Seconds without a byte after which the line counts as drained."""
READ_WAIT = 0.001
"""Longest wait for a byte in one read call, s (the SDK then checks its packet timeout)."""
READ_SPIN = 0.0003
"""Seconds either side of a reply's expected end (its bytes' wire time after the request)
during which a read polls without sleeping."""


class BusError(Exception):
    """A failure on the bus: `kind` (one of KINDS), a one-line message, the servo IDs involved
    and, for hardware errors, the Hardware Error Status bits by ID."""

    def __init__(self, kind: str, message: str, ids: tuple[int, ...] = (),
                 bits: dict[int, int] | None = None):
        self.kind = kind
        self.message = message
        self.ids = ids
        self.bits = bits or {}
        super().__init__(message)


def decode_hardware_error(bits: int) -> tuple[str, ...]:
    """Names of the Hardware Error Status bits that are set."""
    names = [name for bit, name in HARDWARE_ERRORS.items() if bits & bit]
    names += [f"bit 0x{b:02X}" for b in (0x02, 0x40, 0x80) if bits & b]
    return tuple(names)


def adapter_latency(port: str, sysfs: Path = SYSFS_USB_SERIAL) -> float | None:
    """The USB-serial adapter's latency timer in ms (FTDI sysfs), None when there is none."""
    name = os.path.basename(os.path.realpath(port))
    try:
        return float((sysfs / name / "latency_timer").read_text().strip())
    except (OSError, ValueError):
        return None


def is_pty(port: str) -> bool:
    """Whether a port path is a pseudo-terminal (the fake bus)."""
    return os.path.realpath(port).startswith(("/dev/pts/", "/dev/ttys"))


def latency_warning(port: str, latency: float | None) -> str | None:
    """The one-line warning for an adapter whose latency timer slows every reply."""
    if latency is None or latency <= 1.0:
        return None
    name = os.path.basename(os.path.realpath(port))
    return (f"{port}: USB adapter latency timer is {latency:g} ms (each reply waits that long; "
            f"set it to 1: echo 1 | sudo tee {SYSFS_USB_SERIAL / name / 'latency_timer'})")


class _Port(PortHandler):
    """dynamixel-sdk's port with three changes: it is locked for this process alone (see
    `setupPort`); the packet timeout comes from the adapter's real latency (the SDK hard-codes
    16 ms), so a silent servo is noticed within a control period or two; and a read with
    nothing to read waits in select() instead of spinning, so waiting for a reply does not take
    the CPU from whatever produces it (the fake bus, the USB driver), except within READ_SPIN
    of the reply's wire time after the request, when it polls again at once: the reply then
    counts from its arrival, not from when the scheduler wakes us."""

    def __init__(self, path: str, latency_ms: float, exclusive: bool = True):
        super().__init__(path)
        self.latency_ms = latency_ms
        self.exclusive = exclusive
        self._spin = (0.0, 0.0)  # perf_counter() span in which an empty read polls again

    def setupPort(self, cflag_baud):  # the SDK's name
        """The SDK's serial.Serial, opened with an exclusive lock (flock, taken before anything
        is configured or sent): two processes on one bus would answer each other's requests
        and interleave their packets. InputError when another process holds the port."""
        if self.is_open:
            self.closePort()
        try:
            self.ser = serial.Serial(port=self.port_name, baudrate=self.baudrate,
                                     bytesize=serial.EIGHTBITS, timeout=0,
                                     exclusive=True if self.exclusive else None)
        except serial.SerialException as e:
            if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
                raise InputError("in use by another process", source=self.port_name) from None
            raise
        try:
            self.ser.reset_input_buffer()
        except BaseException:  # not left open, and locked, behind an error
            self.ser.close()
            raise
        self.is_open = True
        self.tx_time_per_byte = (1000.0 / self.baudrate) * 10.0
        return True

    def setPacketTimeout(self, packet_length):  # the SDK's name
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + 2.0 * self.latency_ms + 2.0
        due = time.perf_counter() + self.tx_time_per_byte * packet_length / 1000.0
        self._spin = (due - READ_SPIN, due + READ_SPIN)

    def readPort(self, length):  # the SDK's name
        data = self.ser.read(length)
        if not data:
            now = time.perf_counter()
            start, end = self._spin
            if now < start:
                select.select([self.ser.fileno()], [], [], start - now)
            elif now < end:
                return data  # the SDK's loop calls again at once
            else:
                select.select([self.ser.fileno()], [], [], READ_WAIT)
            data = self.ser.read(length)
        return data


class _PacketHandler(Protocol2PacketHandler):
    """dynamixel-sdk's Protocol 2.0 packet handler, faster where it costs the host most per
    cycle at 4 Mbps, with the same results: its CRC rebuilds a 256-entry table and walks the
    bytes one at a time in Python on every call, and its byte stuffing copies every packet
    into a fresh 1000-entry list even when there is nothing to stuff."""

    def updateCRC(self, crc_accum, data_blk_ptr, data_blk_size):  # the SDK's name
        return crc16(bytes(data_blk_ptr[:data_blk_size]), crc_accum)

    def addStuffing(self, packet):  # the SDK's name
        # the SDK looks for FF FF FD ending anywhere from the instruction to the last parameter
        length = packet[5] | packet[6] << 8
        if STUFF_MARK not in bytes(packet[5:5 + length]):
            return packet  # what the SDK's copy would be, unchanged
        return super().addStuffing(packet)

    def readRx(self, port, dxl_id, length):  # the SDK's name
        """One servo's status to a read of `length` bytes, skipping a status of another length:
        a late reply to an earlier request (a 21-byte health read, say), which the SDK would
        take for this one and slice into positions."""
        while True:
            packet, result = self.rxPacket(port, False)
            if result != COMM_SUCCESS:
                return [], result, 0
            if packet[PKT_ID] == dxl_id and (packet[5] | packet[6] << 8) == length + 4:
                return list(packet[PKT_PARAMETER0 + 1:PKT_PARAMETER0 + 1 + length]), \
                    result, packet[PKT_ERROR]


@dataclass(frozen=True)
class Connection:
    """An open port with its packet handler, and what was noticed while opening it."""

    port: PortHandler
    ph: PacketHandler
    path: str
    baud: int
    latency_ms: float
    warnings: tuple[str, ...]


def open_port(path: str, baud: int, latency_ms: float | None = None) -> Connection:
    """Open a serial port for Protocol 2.0 at `baud`, locked for this process alone;
    InputError when it cannot be opened or another process has it."""
    pty = is_pty(path)
    port = _Port(path, SDK_LATENCY_MS)
    try:
        opened = port.setBaudRate(baud)
    except InputError:
        raise
    except (OSError, ValueError) as e:  # serial.SerialException is an OSError
        raise InputError(f"cannot open the serial port: {e}", source=path) from None
    if not opened:
        raise InputError(f"dynamixel-sdk refuses baud rate {baud}", source=path)
    warnings = []
    # ASYNC_LOW_LATENCY makes the ftdi_sio driver set its latency timer to 1 ms; a pty (or a
    # driver without the flag) refuses it, and there is nothing to lower then
    with contextlib.suppress(ValueError, OSError, AttributeError, NotImplementedError):
        port.ser.set_low_latency_mode(True)
    measured = None if pty else adapter_latency(path)
    warning = latency_warning(path, measured)
    if warning:
        warnings.append(warning)
    if latency_ms is None:
        latency_ms = PTY_LATENCY_MS if pty else (measured if measured is not None
                                                 else SDK_LATENCY_MS)
    port.latency_ms = latency_ms
    return Connection(port, _PacketHandler(), path, baud, latency_ms, tuple(warnings))


def check_free(path: str) -> None:
    """InputError when another process holds the port's lock (as `_Port` takes it), so that a
    command can refuse before its work rather than at the open; the open still decides."""
    try:
        fd = os.open(path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    except OSError:
        return  # the open says why
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError as e:
        if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK):
            raise InputError("in use by another process", source=path) from None
    finally:
        os.close(fd)


def packet_timeout(conn: Connection) -> float:
    """Seconds a request waits for its reply beyond the wire time (as `_Port` sets it)."""
    return (2.0 * conn.latency_ms + 2.0) / 1000.0


def drain(conn: Connection, quiet: float = QUIET) -> None:
    """Discard late replies until the line is quiet for `quiet` s (bounded by one packet
    timeout more), so a reply that missed its deadline is not taken for the answer to the
    next request."""
    ser = conn.port.ser
    now = time.perf_counter()
    end = now + packet_timeout(conn) + quiet
    quiet_since = now
    while now < end:
        waiting = ser.in_waiting
        if waiting:
            ser.read(waiting)
            quiet_since = now
        elif now - quiet_since > quiet:
            return
        time.sleep(0.0001)
        now = time.perf_counter()


def settle_line(conn: Connection) -> None:
    """After a request that timed out (then was answered, or given up): swallow a late reply,
    which would otherwise answer the next request to that servo (its firmware version taken
    for its Hardware Error Status). The line must stay quiet for twice a packet timeout: a late
    reply to the retry comes about one timeout after the late reply to the first try."""
    drain(conn, 2.0 * packet_timeout(conn))


def _timed_out(conn: Connection) -> bool:
    """Whether the last receive ended at its packet timeout (the SDK zeroes the timeout then)
    rather than on a whole packet: its bytes, if any, were cut off by the deadline."""
    return conn.port.packet_timeout == 0


def _begins_header(packet: bytes) -> bool:
    """Whether `packet` starts as a Protocol 2.0 status packet does (FF FF FD 00), as far as
    it goes."""
    return len(packet) > 0 and packet[:4] == HEADER[:len(packet)]


def _field(eeprom: bytes, address: int, size: int) -> int:
    """An unsigned item from the EEPROM block read at setup (it starts at EEPROM_START)."""
    at = address - EEPROM_START
    return int.from_bytes(eeprom[at:at + size], "little")


@dataclass(frozen=True, eq=False)
class Reading:
    """One group read of the arm's servos, arrays in joint order.

    `ticks` holds present positions where `ok`; `alert` marks servos whose status carried the
    hardware alert bit. `failure` is None when every servo was read, "silent" when the replies
    stopped cleanly at `failed_id` (no reply from it, in the fast and the plain read alike),
    "timeout" (replies that did not come within the packet timeout, or came after it, in answer
    to an earlier request, but none garbled), or "corrupt" (garbled replies). Health reads add
    raw Present Current (or Load on XL430), Present Temperature (°C) and Hardware Error Status
    (-1 where unknown).
    """

    ticks: np.ndarray
    ok: np.ndarray
    alert: np.ndarray
    failure: str | None = None
    failed_id: int | None = None
    retried: bool = False
    current: np.ndarray | None = None
    temperature: np.ndarray | None = None
    hardware_error: np.ndarray | None = None

    @property
    def comm(self) -> str:
        """Short status for logs: ok, retried, silent:ID, timeout or corrupt."""
        if self.failure == "silent":
            return f"silent:{self.failed_id}"
        if self.failure:
            return self.failure
        return "retried" if self.retried else "ok"


@dataclass
class _Group:
    data: dict[int, bytes]
    errors: dict[int, int]
    failure: str | None = None  # None, "silent" or "corrupt"
    failed_id: int | None = None


class Bus:
    """The arm's servos on one port: `with Bus(config) as bus:` opens the port, pings and checks
    every configured servo, sets it up and enables torque (holding the present pose)."""

    def __init__(self, config: ArmConfig, port: str | None = None, baud: int | None = None, *,
                 latency_ms: float | None = None):
        self.config = config
        self.path = port or config.bus.port
        self.baud = baud or config.bus.baud
        self.ids = config.ids
        self.lo, self.hi = config.limit_ticks()
        self._latency = latency_ms
        self._index = {servo_id: k for k, servo_id in enumerate(self.ids)}
        self.conn: Connection | None = None
        self.warnings: list[str] = []
        self.firmware: dict[int, int] = {}
        self.ready = False
        self.was_powered = False  # every servo had torque on before setup (else: it rested)

    # ---- lifecycle ----------------------------------------------------------------------

    def __enter__(self) -> Bus:
        self.open()
        try:
            self.verify()
            self.setup()
        except BaseException:
            self.close()
            raise
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        try:
            if exc_type is not None and self.ready:
                with contextlib.suppress(Exception):  # best effort: the error itself matters
                    self.safe_stop()
        finally:
            self.close()

    def open(self) -> None:
        """Open the port (InputError if it cannot be opened); warnings go to `self.warnings`."""
        self.conn = open_port(self.path, self.baud, self._latency)
        self.warnings.extend(self.conn.warnings)

    def close(self) -> None:
        """Close the port; the servos stay as they are (holding, or torque off)."""
        if self.conn is not None:
            with contextlib.suppress(OSError):
                self.conn.port.closePort()
            self.conn = None
        self.ready = False

    def name(self, servo_id: int) -> str:
        """'ID 3 (shoulder_flex)'."""
        try:
            return f"ID {servo_id} ({self.config.by_id(servo_id).joint})"
        except KeyError:
            return f"ID {servo_id}"

    # ---- setup --------------------------------------------------------------------------

    def verify(self) -> None:
        """Ping every configured servo and compare its model number with the configuration;
        then refuse servos that report a hardware error. One BusError names every culprit."""
        missing, wrong = [], []
        for joint in self.config.joints:
            model = self._ping(joint.id)
            if model is None:
                missing.append(joint.id)
                continue
            expected = SERVOS[joint.model].model_number
            if model != expected:
                seen = SERVO_BY_MODEL_NUMBER.get(model)
                wrong.append(f"{self.name(joint.id)} is model {model}"
                             f"{f' ({seen.name})' if seen else ''}, the configuration says "
                             f"{joint.model} (model {expected})")
        if missing:
            names = ", ".join(self.name(i) for i in missing)
            raise BusError("no_reply", f"no reply from {names} at {self.baud} bps on "
                           f"{self.path} (power, wiring, ID and baud rate?)", tuple(missing))
        if wrong:
            raise BusError("model_mismatch", "; ".join(wrong) + f" ({self.config.source})",
                           tuple(self.ids))
        faulty = {}
        for servo_id in self.ids:
            self._ensure_status_return(servo_id)
            self.firmware[servo_id] = self._read(servo_id, FIRMWARE, 1)[0]
            bits = self._read(servo_id, HARDWARE_ERROR, 1)[0]
            if bits:
                faulty[servo_id] = bits
        if faulty:
            raise BusError("hardware_error", "; ".join(
                f"{self.name(i)} reports a hardware error: {', '.join(decode_hardware_error(b))}"
                f" (0x{b:02X})" for i, b in faulty.items())
                + " (power-cycle or reboot the servo to clear it)", tuple(faulty), faulty)

    def setup(self) -> None:
        """Servo by servo: torque off; Return Delay 0, position mode, no reversal, position
        limits from the joint ranges, velocity limit from the no-load speed (EEPROM, written
        only when it differs); no profile, bus watchdog cleared; then torque on straight away,
        holding the present pose (so the arm is limp one servo at a time, briefly)."""
        lo, hi = self.lo, self.hi
        self.was_powered = all(self.torque_enabled(self.ids).values())
        for k, joint in enumerate(self.config.joints):
            servo_id = joint.id
            self._write(servo_id, TORQUE_ENABLE, 1, 0)
            eeprom = bytes(self._read(servo_id, EEPROM_START, EEPROM_LENGTH))
            drive = _field(eeprom, DRIVE_MODE, 1)
            if drive & REVERSE_BIT:
                self.warnings.append(f"{self.name(servo_id)}: Drive Mode had reverse direction "
                                     "set; cleared (the direction lives in the configuration)")
            velocity = int(units.rad_s_to_velocity_units(joint.servo.no_load_speed))
            wanted = ((RETURN_DELAY, 1, 0), (DRIVE_MODE, 1, drive & ~REVERSE_BIT),
                      (OPERATING_MODE, 1, POSITION_MODE), (VELOCITY_LIMIT, 4, velocity),
                      (MAX_POSITION, 4, int(hi[k])), (MIN_POSITION, 4, int(lo[k])))
            for address, size, value in wanted:
                if _field(eeprom, address, size) != value:
                    self._write(servo_id, address, size, value)
            self._write(servo_id, PROFILE_ACCELERATION, 8, 0)  # acceleration and velocity: none
            self._write(servo_id, BUS_WATCHDOG, 1, 0)
            self._write(servo_id, TORQUE_ENABLE, 1, 1)
        self.ready = True

    def arm_watchdog(self) -> None:
        """Set the servos' Bus Watchdog from the configuration (20 ms units; 0 leaves it off),
        all at once (a sync write of 0 clears an earlier trip, a second one arms it; a read
        confirms it): from now on a host that stops talking leaves the servos stopped, not
        moving. Armed one by one, a servo armed first could trip while a slow line arms the
        others, since only packets addressed to it (or broadcast) feed its watchdog."""
        value = self.config.safety.watchdog
        ids = list(self.ids)
        pending = ids
        for _ in range(READ_TRIES):
            self._sync_write(BUS_WATCHDOG, 1, dict.fromkeys(ids, 0))
            if value:
                self._sync_write(BUS_WATCHDOG, 1, dict.fromkeys(ids, value))
            group = self._fast_read(BUS_WATCHDOG, 1, ids)
            missing = [i for i in ids if i not in group.data]
            if missing:
                self._drain()
                group.data.update(self._plain_read(BUS_WATCHDOG, 1, missing).data)
            pending = [i for i in ids if group.data.get(i, b"\xfe")[0] != value]
            if not pending:
                return
        names = ", ".join(map(self.name, pending))
        raise BusError("timeout", f"cannot arm the bus watchdog of {names} ({READ_TRIES} tries)",
                       tuple(pending))

    # ---- the control loop's transfers ----------------------------------------------------

    def clamp(self, ticks) -> np.ndarray:
        """Goal ticks (9,) clamped to the joints' ranges."""
        return np.clip(np.rint(np.asarray(ticks, dtype=float)), self.lo, self.hi).astype(np.int64)

    def write_goals(self, ticks, ids: tuple[int, ...] | None = None) -> np.ndarray:
        """Sync write Goal Position (9 values in joint order, clamped to the joint ranges) to
        `ids` (default all); returns the clamped goals."""
        goal = self.clamp(ticks)
        ids = self.ids if ids is None else ids
        self._sync_write(GOAL_POSITION, 4, {i: int(goal[self._index[i]]) for i in ids})
        return goal

    def read(self, health: bool = False, exclude: tuple[int, ...] = ()) -> Reading:
        """Present positions of every servo not excluded (fast sync read, then a plain sync read
        of the ones it missed); with `health` also current, temperature and error status."""
        ids = [i for i in self.ids if i not in exclude]
        n = len(self.ids)
        ticks = np.zeros(n, np.int64)
        ok = np.zeros(n, bool)
        alert = np.zeros(n, bool)
        address, length = (HEALTH_START, HEALTH_LENGTH) if health else (PRESENT_POSITION, 4)
        group = self._fast_read(address, length, ids)
        retried = False
        failure, failed_id = None, None
        missing = [i for i in ids if i not in group.data]
        if missing:
            retried = True
            self._drain()
            plain = self._plain_read(address, length, missing)
            if plain.failure is not None:
                self._drain()
            group.data.update(plain.data)
            group.errors.update(plain.errors)
            if plain.failure is not None:
                failed_id = plain.failed_id
                silent = (group.failure == "silent" and plain.failure == "silent"
                          and group.failed_id == plain.failed_id)
                garbled = "corrupt" in (group.failure, plain.failure)
                failure = "silent" if silent else "corrupt" if garbled else "timeout"
        current = temperature = hardware = None
        if health:
            current = np.zeros(n, np.int64)
            temperature = np.zeros(n, np.int64)
        for servo_id, data in group.data.items():
            k = self._index[servo_id]
            at = PRESENT_POSITION - address
            ticks[k] = int.from_bytes(data[at:at + 4], "little", signed=True)
            ok[k] = True
            alert[k] = bool(group.errors.get(servo_id, 0) & ALERT)
            if health:
                current[k] = int.from_bytes(data[0:2], "little", signed=True)
                temperature[k] = data[PRESENT_TEMPERATURE - address]
        if health:
            hardware = np.full(n, -1, np.int64)
            errors = self._fast_read(HARDWARE_ERROR, 1, [i for i in ids if i in group.data])
            for servo_id, data in errors.data.items():
                hardware[self._index[servo_id]] = data[0]
        return Reading(ticks, ok, alert, failure, failed_id, retried, current, temperature,
                       hardware)

    def read_positions(self, tries: int = READ_TRIES) -> np.ndarray:
        """Present positions of all servos (9,), retried; BusError when a servo stays silent."""
        reading = None
        for _ in range(tries):
            reading = self.read()
            if reading.ok.all():
                return reading.ticks
        kind = "corrupt" if reading.failure == "corrupt" else "timeout"
        why = {"silent": "no reply", "corrupt": "garbled replies"}.get(
            reading.failure, f"no reply within {self.reply_timeout_ms():.0f} ms: return delay "
            "time, latency timer or baud?")
        raise BusError(kind, f"cannot read the present position of "
                       f"{self.name(reading.failed_id)} ({tries} tries: {why})",
                       (reading.failed_id,))

    def reply_timeout_ms(self) -> float:
        """How long a request waits for its reply beyond the wire time, ms."""
        return 1000.0 * packet_timeout(self.conn) if self.conn is not None else math.nan

    def hardware_errors(self, ids) -> dict[int, int | None]:
        """Hardware Error Status bits of some servos (None for a servo that does not answer)."""
        out: dict[int, int | None] = {}
        for servo_id in ids:
            try:
                out[servo_id] = self._read(servo_id, HARDWARE_ERROR, 1, tries=3)[0]
            except BusError:
                out[servo_id] = None
        return out

    def torque_enabled(self, ids) -> dict[int, bool | None]:
        """Torque Enable of some servos (None for a servo that does not answer)."""
        out: dict[int, bool | None] = {}
        for servo_id in ids:
            try:
                out[servo_id] = self._read(servo_id, TORQUE_ENABLE, 1, tries=3)[0] == 1
            except BusError:
                out[servo_id] = None
        return out

    # ---- safe states --------------------------------------------------------------------

    def hold(self, exclude: tuple[int, ...] = (), last: np.ndarray | None = None
             ) -> tuple[np.ndarray, tuple[int, ...]]:
        """Goal = present position for every servo not excluded (fresh read; `last` known
        positions for servos that do not answer it); returns the present positions used (9,)
        and the servos not excluded that did not answer (their hold is not confirmed).

        A servo found outside its joint range gets no goal (it keeps the one it has): clamping
        its present position into the range would move it, which holding must not do."""
        reading = self.read(exclude=exclude)
        ticks = reading.ticks.copy()
        known = reading.ok.copy()
        silent = tuple(i for k, i in enumerate(self.ids) if not known[k] and i not in exclude)
        if last is not None:
            ticks[~known] = np.asarray(last)[~known]
            known[:] = True
        inside = (ticks >= self.lo) & (ticks <= self.hi)
        ids = tuple(i for k, i in enumerate(self.ids)
                    if known[k] and inside[k] and i not in exclude)
        self.write_goals(ticks, ids)
        return ticks, silent

    def torque_off(self, exclude: tuple[int, ...] = (), tries: int = 3) -> tuple[int, ...]:
        """Torque off on every servo not excluded; returns the IDs where it is not confirmed."""
        ids = [i for i in self.ids if i not in exclude]
        pending = list(ids)
        for _ in range(tries):
            self._sync_write(TORQUE_ENABLE, 1, dict.fromkeys(pending, 0))
            group = self._fast_read(TORQUE_ENABLE, 1, pending)
            if group.failure is not None:
                group.data.update(self._plain_read(TORQUE_ENABLE, 1, [
                    i for i in pending if i not in group.data]).data)
            pending = [i for i in pending if group.data.get(i, b"\x01")[0] != 0]
            if not pending:
                break
        return tuple(pending)

    def safe_stop(self, exclude: tuple[int, ...] = (), last: np.ndarray | None = None
                  ) -> tuple[str, tuple[int, ...]]:
        """Put the servos in the configured safe state; returns "hold" or "torque_off" and
        the servos where it is not confirmed (no reply), or "unknown" when none confirms it."""
        if self.config.safety.safe_state == "torque_off":
            state, unconfirmed = "torque_off", self.torque_off(exclude)
        else:
            state, unconfirmed = "hold", self.hold(exclude, last)[1]
        return confirmed(state, unconfirmed, [i for i in self.ids if i not in exclude])

    # ---- transactions -------------------------------------------------------------------

    def _conn(self) -> Connection:
        if self.conn is None:
            raise RuntimeError("the bus is not open")
        self.conn.port.is_using = False  # an interrupted transaction must not block the next
        return self.conn

    def _ping(self, servo_id: int) -> int | None:
        """Model number of a servo, None if it does not answer the ping."""
        corrupt = timeouts = 0
        while True:
            c = self._conn()
            model, result, _ = c.ph.ping(c.port, servo_id)
            if result == COMM_SUCCESS:
                if timeouts:  # a late reply to a try may still come
                    self._settle_line()
                return model
            if result == COMM_RX_TIMEOUT:
                timeouts += 1
                if timeouts >= TIMEOUT_TRIES:
                    return None
            else:
                corrupt += 1
                if corrupt >= CORRUPT_TRIES:
                    raise BusError("corrupt", f"garbled replies from {self.name(servo_id)} to "
                                   f"{corrupt} pings: wiring, termination or baud rate?",
                                   (servo_id,))

    def _settle_line(self) -> None:
        settle_line(self._conn())

    def _ensure_status_return(self, servo_id: int) -> None:
        """Status Return Level 2 (every instruction answered), which setup relies on."""
        try:
            level = self._read(servo_id, STATUS_RETURN_LEVEL, 1)[0]
        except BusError as e:
            if e.kind != "timeout":
                raise
            level = 0  # answers pings only
        if level == 2:
            return
        c = self._conn()
        c.ph.write1ByteTxOnly(c.port, servo_id, STATUS_RETURN_LEVEL, 2)
        level = self._read(servo_id, STATUS_RETURN_LEVEL, 1)[0]
        if level != 2:
            raise BusError("refused", f"{self.name(servo_id)} keeps Status Return Level "
                           f"{level} after writing 2", (servo_id,))

    def _transact(self, servo_id: int, what: str, call, tries: int | None = None):
        """Run one unicast request with retries; raise BusError for silence, garbage or an
        error code in the status. Returns the call's data (if any)."""
        corrupt = timeouts = 0
        while True:
            data, result, error = call(self._conn())
            if result == COMM_SUCCESS:
                if timeouts:  # a late reply to a try may still come
                    self._settle_line()
                code = error & ~ALERT
                if code:
                    raise BusError("refused", f"{self.name(servo_id)} refused {what}: "
                                   f"{self._conn().ph.getRxPacketError(code)}", (servo_id,))
                return data
            if result == COMM_RX_TIMEOUT:
                timeouts += 1
                if timeouts >= (tries or TIMEOUT_TRIES):
                    raise BusError("timeout", f"no reply from {self.name(servo_id)} to {what}",
                                   (servo_id,))
            elif result == COMM_RX_CORRUPT:
                corrupt += 1
                if corrupt >= (tries or CORRUPT_TRIES):
                    raise BusError("corrupt", f"garbled replies from {self.name(servo_id)} to "
                                   f"{what} ({corrupt} tries)", (servo_id,))
            else:
                raise BusError("port", f"{what} to {self.name(servo_id)} could not be sent: "
                               f"{self._conn().ph.getTxRxResult(result)}", (servo_id,))

    def _read(self, servo_id: int, address: int, length: int, tries: int | None = None) -> list:
        def call(c: Connection):
            data, result, error = c.ph.readTxRx(c.port, servo_id, address, length)
            if result == COMM_SUCCESS and len(data) != length and not error & ~ALERT:
                result = COMM_RX_CORRUPT
            return data, result, error

        return self._transact(servo_id, f"a read of {length} byte(s) at {address}", call, tries)

    def _write(self, servo_id: int, address: int, size: int, value: int) -> None:
        data = list((int(value) & ((1 << 8 * size) - 1)).to_bytes(size, "little"))

        def call(c: Connection):
            result, error = c.ph.writeTxRx(c.port, servo_id, address, size, data)
            return None, result, error

        self._transact(servo_id, f"writing {value} at address {address}", call)

    def _sync_write(self, address: int, size: int, values: dict[int, int]) -> None:
        if not values:
            return
        c = self._conn()
        writer = GroupSyncWrite(c.port, c.ph, address, size)
        mask = (1 << 8 * size) - 1
        for servo_id, value in values.items():
            writer.addParam(servo_id, list((int(value) & mask).to_bytes(size, "little")))
        writer.txPacket()

    def _fast_read(self, address: int, length: int, ids: list[int]) -> _Group:
        """Fast sync read, parsed segment by segment: [ERR, ID, data, CRC] each, CRC running
        from the packet's first byte. A reply cut at a segment boundary after valid segments
        (or no reply at all) is a silent servo; anything else that does not parse is corrupt."""
        group = _Group({}, {})
        if not ids:
            return group
        c = self._conn()
        if c.ph.syncReadTx(c.port, address, length, ids, len(ids), True) != COMM_SUCCESS:
            c.port.is_using = False
            group.failure, group.failed_id = "corrupt", ids[0]
            return group
        packet, result = c.ph.rxPacket(c.port, True)
        packet = bytes(packet)
        if result == COMM_RX_TIMEOUT and not packet:
            group.failure, group.failed_id = "silent", ids[0]
            return group
        step = length + 4
        header = (len(packet) >= 8 and packet[4] == 0xFE and packet[7] == 0x55
                  and packet[5] | packet[6] << 8 == 1 + step * len(ids))
        if not header:
            # a whole, valid status packet that is not this reply (one to an earlier request,
            # late), or a reply cut off by the deadline after its header began: a timeout;
            # bytes that never began a header until the deadline are noise
            late = result == COMM_SUCCESS or (_timed_out(c) and _begins_header(packet))
            group.failure, group.failed_id = "timeout" if late else "corrupt", ids[0]
            return group
        cut = len(packet) < 7 + (packet[5] | packet[6] << 8) and _timed_out(c)
        crc, done = 0, 0  # the running CRC covers packet[:done]
        at = 8
        for servo_id in ids:
            if at == len(packet) and result != COMM_SUCCESS:
                group.failure, group.failed_id = "silent", servo_id
                return group
            segment = packet[at:at + step]
            if len(segment) < step and cut and (len(segment) < 2 or segment[1] == servo_id):
                group.failure, group.failed_id = "timeout", servo_id
                return group
            if len(segment) < step or segment[1] != servo_id:
                break
            crc, done = crc16(packet[done:at + step - 2], crc), at + step - 2
            if crc != segment[-2] | segment[-1] << 8:
                break
            group.errors[servo_id] = segment[0]
            group.data[servo_id] = segment[2:2 + length]
            at += step
        else:
            return group
        group.failure = "corrupt"
        group.failed_id = next(i for i in ids if i not in group.data)
        return group

    def _drain(self, quiet: float = QUIET) -> None:
        drain(self._conn(), quiet)

    def _plain_read(self, address: int, length: int, ids: list[int]) -> _Group:
        """Plain sync read (one status per servo, in order); stops at the first failure."""
        group = _Group({}, {})
        if not ids:
            return group
        c = self._conn()
        if c.ph.syncReadTx(c.port, address, length, ids, len(ids), False) != COMM_SUCCESS:
            c.port.is_using = False
            group.failure, group.failed_id = "corrupt", ids[0]
            return group
        for servo_id in ids:
            try:
                data, result, error = c.ph.readRx(c.port, servo_id, length)
            except IndexError:
                data, result, error = [], COMM_RX_CORRUPT, 0
            if result != COMM_SUCCESS or len(data) != length:
                group.failure = ("silent" if result == COMM_RX_TIMEOUT else
                                 "timeout" if _timed_out(c) else "corrupt")
                group.failed_id = servo_id
                break
            group.data[servo_id] = bytes(data)
            group.errors[servo_id] = error
        c.port.is_using = False
        return group


def confirmed(state: str, unconfirmed: tuple[int, ...], asked: Sequence[int]
              ) -> tuple[str, tuple[int, ...]]:
    """A safe state as it can be stated: "unknown" when no servo asked confirmed it (the
    whole bus is silent: nothing is known of any of them)."""
    if asked and set(asked) <= set(unconfirmed):
        return "unknown", tuple(unconfirmed)
    return state, tuple(unconfirmed)
