"""hw.bus against the fake bus in another process: setup, verification errors, reads, clamping.

Also the fake-bus process helper the other hardware test files import.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import select
import signal
import subprocess
import sys
import threading
import time
import tomllib
import tty
from pathlib import Path

import numpy as np
import pytest

dxl = pytest.importorskip("dynamixel_sdk")

from hw import protocol as p  # noqa: E402
from hw.bus import (  # noqa: E402
    FIRMWARE,
    Bus,
    BusError,
    _Port,
    adapter_latency,
    decode_hardware_error,
    latency_warning,
)
from hw.config import default_config, parse_config  # noqa: E402
from hw.fake.bus import FakeBus  # noqa: E402
from hw.fake.control_table import FIRMWARE_VERSION  # noqa: E402
from styler.robot.arm import JOINTS, load_arm  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
TORQUE, WATCHDOG, GOAL, PRESENT, HARDWARE_ERROR = 64, 98, 116, 132, 70
TICKS_PER_RAD = 4096 / (2 * math.pi)
HW_FAKE = ("-m", "hw.fake")
STYLER_FAKE_BUS = ("-m", "styler.cli", "fake-bus")  # the same emulator, as users start it
HARNESS_LATENCY_MS = 50.0
"""Latency the tests' own SDK port allows the fake bus (a reply waits 102 ms)."""


def env() -> dict[str, str]:
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    return {**os.environ, "PYTHONPATH": path}


def ticks(q) -> np.ndarray:
    """Position register values of joint angles for the default map (direction +1, offset 0),
    computed here rather than by hw.units."""
    return 2048 + np.round(np.asarray(q) * TICKS_PER_RAD).astype(int)


def limit_ticks() -> tuple[np.ndarray, np.ndarray]:
    arm = load_arm()
    return ticks(arm.lower), ticks(arm.upper)


def favour(proc: subprocess.Popen) -> None:
    """Run the emulated servos and the control loop ahead of the machine's other work where
    allowed (as a robot's real-time processes would be, and as real servos, with a processor of
    their own, always are): on a loaded machine a fake bus left unscheduled for 30 ms misses
    three replies in a row, and a loop left for 200 ms trips the servos' bus watchdog; faults
    of the test machine, not of the code under test."""
    with contextlib.suppress(OSError):
        os.setpriority(os.PRIO_PROCESS, proc.pid, -10)


class FakeServos:
    """`python -m hw.fake` in another process, with a wire log; plus an SDK port to inspect the
    emulated servos once the code under test has let go of the bus."""

    def __init__(self, tmp: Path, *args: str, command: tuple[str, ...] = HW_FAKE):
        self.wire_log = tmp / f"wire{time.monotonic_ns()}.jsonl"
        self.proc = subprocess.Popen(
            [sys.executable, *command, "--log", str(self.wire_log), *args], cwd=REPO,
            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        favour(self.proc)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()
        self.baud = int(args[args.index("--baud") + 1]) if "--baud" in args else 1_000_000
        self.port = None

    def sdk(self):
        """An SDK port on the fake's pty whose replies may be late by up to 100 ms (a loaded
        machine), so that a late reply is not taken for a silent servo. It takes no lock: the
        tests inspect the servos beside the command under test, which takes it."""
        if self.port is None:
            self.port = _Port(self.path, HARNESS_LATENCY_MS, exclusive=False)
            assert self.port.setBaudRate(self.baud)  # the fake answers at its own baud only
            self.ph = dxl.PacketHandler(2.0)
        return self.port, self.ph

    def read(self, servo_id: int, address: int, size: int, tries: int = 20) -> int | None:
        """A register through the SDK (retried: some tests corrupt replies); None if silent."""
        port, ph = self.sdk()
        timeouts = 0
        for _ in range(tries):
            data, result, _ = ph.readTxRx(port, servo_id, address, size)
            if result == dxl.COMM_SUCCESS and len(data) == size:
                value = int.from_bytes(bytes(data), "little")
                return value - (1 << 8 * size) if size == 4 and value >= 1 << 31 else value
            timeouts += result == dxl.COMM_RX_TIMEOUT
            if timeouts == 3:
                return None
        raise AssertionError(f"no clean reply from ID {servo_id}")

    def hold(self, ids=range(1, 10)) -> None:
        """Torque on for these servos, holding where they are, so that the limp emulated arm
        does not slump onto the table while a command starts up. A servo left out keeps the
        timing of its faults: they count from its torque first on, by the command."""
        port, ph = self.sdk()
        for servo_id in ids:
            ph.write1ByteTxRx(port, servo_id, TORQUE, 1)  # lands even if the reply is garbled

    def registers(self, address: int, size: int, ids=range(1, 10)) -> dict[int, int | None]:
        return {i: self.read(i, address, size) for i in ids}

    def settled_positions(self, ids=range(1, 10)) -> tuple[dict, dict]:
        """Present positions twice, 0.3 s apart, once the arm had 0.5 s to settle."""
        time.sleep(0.5)
        first = self.registers(PRESENT, 4, ids)
        time.sleep(0.3)
        return first, self.registers(PRESENT, 4, ids)

    def barrier(self) -> None:
        """Wait until every packet sent so far is in the wire log: the fake logs each packet
        before answering it, so any reply to a later ping proves it."""
        port, ph = self.sdk()
        for servo_id in range(1, 10):
            _, result, _ = ph.ping(port, servo_id)
            if result != dxl.COMM_RX_TIMEOUT:
                return

    def wire(self) -> list[dict]:
        """The wire log of everything sent so far."""
        self.barrier()
        return [json.loads(line) for line in self.wire_log.read_text().splitlines()]

    def goal_writes(self) -> list[dict[int, int]]:
        """Every goal-position write on the wire, in order, as {id: ticks}."""
        out = []
        for e in self.wire():
            if e["inst"] == "sync_write" and e["addr"] == GOAL:
                out.append({int(i): v for i, v in e["data"].items()})
            elif e["inst"] == "write" and e["addr"] == GOAL:
                out.append({e["id"]: e["value"]})
        return out

    def stop(self) -> None:
        if self.port is not None:
            self.port.closePort()
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self.proc.stdout.close()
        self.proc.stderr.close()


def fake_servos(tmp_path: Path, command: tuple[str, ...] = HW_FAKE):
    """Fixture body: a starter of fresh fake buses (`fake("--fault", "drop=3@1")`), all stopped
    at teardown. Each test file wraps it in its own `fake` fixture."""
    started: list[FakeServos] = []

    def start(*args: str) -> FakeServos:
        server = FakeServos(tmp_path, *args, command=command)
        started.append(server)
        return server

    yield start
    for server in started:
        server.stop()


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path)


def config_with(tmp_path: Path, **changes) -> object:
    """The built-in configuration with some `section.key` or `joints.name.key` values changed."""
    doc = tomllib.loads((REPO / "hw" / "arm9.toml").read_text())
    for dotted, value in changes.items():
        *path, key = dotted.split("__")
        table = doc
        for part in path:
            table = table.setdefault(part, {})
        table[key] = value
    return parse_config(doc, str(tmp_path / "arm.toml"))


# ---- setup --------------------------------------------------------------------------------


def test_setup_writes_the_joint_limits_and_modes_and_holds_with_torque_on(fake):
    bus_process = fake()
    with Bus(default_config(), bus_process.path) as bus:
        assert bus.ready
    lo, hi = limit_ticks()
    no_load_rpm = [s.no_load_speed_rpm for s in load_arm().servos]
    for k, servo_id in enumerate(range(1, 10)):
        assert bus_process.read(servo_id, 52, 4) == lo[k]  # min position limit
        assert bus_process.read(servo_id, 48, 4) == hi[k]  # max position limit
        assert bus_process.read(servo_id, 44, 4) == round(no_load_rpm[k] / 0.229)
        assert bus_process.read(servo_id, 9, 1) == 0  # return delay
        assert bus_process.read(servo_id, 11, 1) == 3  # position mode
        assert bus_process.read(servo_id, 112, 4) == 0  # no profile: goals taken as sent
        assert bus_process.read(servo_id, WATCHDOG, 1) == 0  # armed only when streaming
        assert bus_process.read(servo_id, TORQUE, 1) == 1
    # torque on holds where the arm was: goal = present (no goal was sent)
    assert bus_process.goal_writes() == []


def test_the_watchdog_is_armed_on_every_servo_at_once(fake):
    # one by one, a servo armed first would hear nothing while a slow line arms the others,
    # and trip before the first goal
    bus_process = fake()
    with Bus(default_config(), bus_process.path) as bus:
        start = len(bus_process.wire())
        bus.arm_watchdog()  # it reads the 10 back from every servo, or raises
    after = bus_process.wire()[start:]
    writes = [e for e in after if "write" in e["inst"]]
    assert [(e["inst"], e["addr"], e["data"]) for e in writes] == [
        ("sync_write", WATCHDOG, dict.fromkeys(map(str, range(1, 10)), v)) for v in (0, 10)]
    assert after[2]["inst"] == "fast_sync_read" and after[2]["addr"] == WATCHDOG


def test_model_mismatch_names_the_servo_and_both_models_and_enables_nothing(fake, tmp_path):
    bus_process = fake()
    config = config_with(tmp_path, joints__wrist_dev__servo="XL430-W250")
    with pytest.raises(BusError) as e:
        Bus(config, bus_process.path).__enter__()
    assert e.value.kind == "model_mismatch"
    message = str(e.value)
    assert "\n" not in message
    for part in ("ID 9 (wrist_dev)", "1220", "XC330-T288", "XL430-W250", "1060"):
        assert part in message
    assert set(bus_process.registers(TORQUE, 1).values()) == {0}


def test_missing_servo_is_named_and_nothing_is_enabled(fake):
    bus_process = fake("--ids", "1-4,6-9")
    with pytest.raises(BusError) as e:
        Bus(default_config(), bus_process.path).__enter__()
    assert e.value.kind == "no_reply"
    assert e.value.ids == (5,)
    assert "ID 5 (shoulder_rot)" in str(e.value)
    torque = bus_process.registers(TORQUE, 1)
    assert torque[5] is None and {v for i, v in torque.items() if i != 5} == {0}


def test_servo_in_hardware_error_is_refused_at_the_next_setup(fake):
    bus_process = fake("--fault", "overload=4@0")
    with Bus(default_config(), bus_process.path):
        time.sleep(0.05)  # the overload strikes once torque is on
    with pytest.raises(BusError) as e:
        Bus(default_config(), bus_process.path).__enter__()
    assert e.value.kind == "hardware_error"
    assert e.value.bits == {4: 0x20}
    assert "ID 4 (shoulder_abd)" in str(e.value) and "overload" in str(e.value)


def test_all_replies_corrupt_is_a_corrupt_error_before_any_torque(fake):
    bus_process = fake("--fault", "corrupt=1.0", "--seed", "3")
    with pytest.raises(BusError) as e:
        Bus(default_config(), bus_process.path).__enter__()
    assert e.value.kind == "corrupt"
    writes = [w for w in bus_process.wire() if w["inst"] == "write" and w["addr"] == TORQUE]
    assert all(w["value"] == 0 for w in writes)


# ---- the loop's transfers -------------------------------------------------------------------


def test_goals_are_clamped_to_the_joint_ranges_at_the_wire(fake):
    bus_process = fake()
    lo, hi = limit_ticks()
    elbow, pron = JOINTS.index("elbow_flex"), JOINTS.index("wrist_pron")
    with Bus(default_config(), bus_process.path) as bus:
        present = bus.read_positions()
        wanted = present.copy()
        wanted[elbow] = lo[elbow] - 50  # straighter than straight
        wanted[pron] = hi[pron] + 80
        sent = bus.write_goals(wanted)
    expected = present.copy()
    expected[elbow], expected[pron] = lo[elbow], hi[pron]
    np.testing.assert_array_equal(sent, expected)
    (on_wire,) = bus_process.goal_writes()
    assert [on_wire[i] for i in range(1, 10)] == expected.tolist()


def test_reads_match_the_servos_and_a_dropped_servo_is_silent_after_its_predecessors(fake):
    bus_process = fake("--fault", "drop=5@0.3")
    with Bus(default_config(), bus_process.path) as bus:
        before = bus.read(health=True)
        assert before.failure is None and before.ok.all() and not before.alert.any()
        np.testing.assert_array_equal(before.hardware_error, np.zeros(9))
        assert set(before.temperature.tolist()) == {30}  # the emulator's constant
        time.sleep(0.4)
        after = bus.read()
        # the fast reply stops at ID 5; the plain retry confirms it and cannot go past it
        assert after.failure == "silent" and after.failed_id == 5
        assert after.ok[:4].all() and not after.ok[4]
    # the servos before the silent one were read correctly
    for k in range(4):
        assert abs(bus_process.read(k + 1, PRESENT, 4) - after.ticks[k]) <= 3


# ---- adapter latency ------------------------------------------------------------------------


def test_latency_timer_above_1_ms_gives_one_line_warning(tmp_path):
    sysfs = tmp_path / "usb-serial"
    (sysfs / "ttyUSB7").mkdir(parents=True)
    (sysfs / "ttyUSB7" / "latency_timer").write_text("16\n")
    latency = adapter_latency("/dev/ttyUSB7", sysfs)
    assert latency == 16
    warning = latency_warning("/dev/ttyUSB7", latency)
    assert "16 ms" in warning and "ttyUSB7/latency_timer" in warning and "\n" not in warning
    (sysfs / "ttyUSB7" / "latency_timer").write_text("1\n")
    assert latency_warning("/dev/ttyUSB7", adapter_latency("/dev/ttyUSB7", sysfs)) is None
    assert adapter_latency("/dev/ttyUSB8", sysfs) is None


def test_hardware_error_bits_are_named_as_in_the_control_table():
    assert decode_hardware_error(0x20) == ("overload",)
    assert set(decode_hardware_error(0x01 | 0x04 | 0x08 | 0x10)) == {
        "input voltage", "overheating", "motor encoder", "electrical shock"}
    assert decode_hardware_error(0) == ()


def test_packet_handler_matches_the_sdk():
    """The faster CRC and stuffing of hw.bus's packet handler give the SDK's own results."""
    from hw.bus import _PacketHandler

    ours, sdk = _PacketHandler(), dxl.PacketHandler(2.0)
    rng = np.random.default_rng(0)
    for n in (0, 1, 2, 7, 8, 9, 59, 80, 143):
        data = rng.integers(0, 256, n).tolist()
        for start in (0, 0x1234):
            assert ours.updateCRC(start, data, n) == sdk.updateCRC(start, data, n)
        assert ours.updateCRC(0, [*data, 1, 2], n) == sdk.updateCRC(0, data, n)
    for params in ([0x74, 0, 4, 0, 1, 0, 8, 0, 0], [0xFF, 0xFF, 0xFD, 0, 1, 0xFF, 0xFF, 0xFD, 0]):
        length = len(params) + 3
        packet = [0xFF, 0xFF, 0xFD, 0, 0xFE, length & 0xFF, length >> 8, 0x83, *params, 0, 0]
        a, b = list(packet), list(packet)
        assert ours.addStuffing(a) == sdk.addStuffing(b)
        assert a == b


# ---- late replies ---------------------------------------------------------------------------


class LateReply(threading.Thread):
    """The emulator on a pty in this process, where the first read of `address` from
    `servo_id` misses its packet timeout: its reply goes out only when the read is retried,
    followed shortly by the retry's own reply (what a loaded host or a slow adapter gives)."""

    def __init__(self, servo_id: int, address: int):
        super().__init__(daemon=True)
        self.bus = FakeBus(default_config(), range(1, 10))
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.path = os.ttyname(self.slave)
        self.late = (servo_id, address)
        self.held: list | None = None
        self.done = False
        self.stopped = threading.Event()

    def run(self) -> None:
        reader = p.PacketReader()
        t0 = time.perf_counter()
        while not self.stopped.is_set():
            if not select.select([self.master], [], [], 0.01)[0]:
                continue
            for packet in reader.feed(os.read(self.master, 4096)):
                replies = [r.packet for r in self.bus.handle(packet, time.perf_counter() - t0)]
                late = (isinstance(packet, p.Instruction) and packet.instruction == p.READ
                        and (packet.id, packet.params[0]) == self.late and not self.done)
                if late and self.held is None:
                    self.held = replies  # the first try: no reply in time
                    continue
                if late:
                    self.done = True
                    os.write(self.master, b"".join(self.held))
                    time.sleep(0.002)
                for reply in replies:
                    os.write(self.master, reply)

    def close(self) -> None:
        self.stopped.set()
        self.join()
        os.close(self.master)
        os.close(self.slave)


def test_a_late_reply_to_a_retried_read_does_not_answer_the_next_one():
    # the firmware read of ID 1 is retried; its first reply (firmware 48 = 0x30) comes late,
    # right before the Hardware Error Status read: taken for it, the servo would be refused
    # for an "electrical shock, overload"
    server = LateReply(1, FIRMWARE)
    server.start()
    try:
        bus = Bus(default_config(), server.path, latency_ms=50)  # timeouts far beyond jitter
        bus.open()
        try:
            bus.verify()
        finally:
            bus.close()
        assert server.done and bus.firmware == dict.fromkeys(range(1, 10), FIRMWARE_VERSION)
    finally:
        server.close()


class _Reply:
    """A packet handler whose fast sync read gets `packet` with `result`, the port's packet
    timeout spent (0, as the SDK leaves it) when `timed_out`."""

    def __init__(self, packet: bytes, result: int, timed_out: bool):
        self.packet, self.result, self.timed_out = packet, result, timed_out

    def syncReadTx(self, port, *args):
        return dxl.COMM_SUCCESS

    def rxPacket(self, port, fast):
        port.packet_timeout = 0 if self.timed_out else 5.0
        return list(self.packet), self.result


def _fast_read_failure(packet: bytes, result: int, timed_out: bool) -> str | None:
    from types import SimpleNamespace

    from hw.bus import Connection

    bus = Bus(default_config(), "/dev/null")
    port = SimpleNamespace(is_using=False, packet_timeout=5.0)
    bus.conn = Connection(port, _Reply(packet, result, timed_out), "/dev/null", 1_000_000,
                          1.0, ())
    return bus._fast_read(132, 4, [1, 2]).failure


def test_noise_before_the_deadline_is_garbled_a_cut_or_late_reply_is_a_timeout():
    """What a fast read that got no reply of its own heard: bytes that never formed a header
    (line noise, read until the deadline) are garbled; a reply that began with a header and
    was cut off by the deadline, or a whole reply to another request, is a timeout."""
    header = bytes([0xFF, 0xFF, 0xFD, 0x00])
    noise = bytes([0x13, 0xFF, 0x7A, 0xFD, 0x02, 0x55])
    assert _fast_read_failure(noise, dxl.COMM_RX_CORRUPT, timed_out=True) == "corrupt"
    cut = header + bytes([0xFE, 0x13])  # the reply's header, the rest after the deadline
    assert _fast_read_failure(cut, dxl.COMM_RX_CORRUPT, timed_out=True) == "timeout"
    other = header + bytes([0x01, 0x08, 0x00, 0x55, 0x00, 0x30, 0x00, 0x00, 0x00, 0x00])
    assert _fast_read_failure(other, dxl.COMM_SUCCESS, timed_out=False) == "timeout"
