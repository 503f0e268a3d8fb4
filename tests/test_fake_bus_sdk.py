"""End to end: the unmodified dynamixel-sdk against the fake bus running in another process."""

import itertools
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

dxl = pytest.importorskip("dynamixel_sdk")

from styler.robot.arm import load_arm  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
GOAL, PRESENT, TORQUE, RETURN_DELAY = 116, 132, 64, 9


class FakeBusProcess:
    def __init__(self, *args: str):
        path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
        env = {**os.environ, "PYTHONPATH": path}
        self.proc = subprocess.Popen([sys.executable, "-m", "hw.fake", *args], cwd=REPO, env=env,
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.path = self.proc.stdout.readline().strip()
        assert self.path.startswith("/dev/"), self.proc.stderr.read()
        self.port = dxl.PortHandler(self.path)
        assert self.port.openPort()
        self.ph = dxl.PacketHandler(2.0)

    def stop(self, sig=signal.SIGTERM) -> int:
        self.port.closePort()
        self.proc.send_signal(sig)
        try:
            return self.proc.wait(timeout=10)
        finally:
            self.proc.stdout.close()
            self.proc.stderr.close()


@pytest.fixture(scope="module")
def wire_log(tmp_path_factory):
    return tmp_path_factory.mktemp("fake") / "wire.jsonl"


@pytest.fixture(scope="module")
def bus(wire_log):
    server = FakeBusProcess("--log", str(wire_log))
    yield server
    assert server.stop() == 0


def test_ping_and_model_numbers(bus):
    models = [s.model_number for s in load_arm().servos]
    for servo_id, model in zip(range(1, 10), models, strict=True):
        number, result, error = bus.ph.ping(bus.port, servo_id)
        assert (number, result, error) == (model, dxl.COMM_SUCCESS, 0)
        value, result, _ = bus.ph.read2ByteTxRx(bus.port, servo_id, 0)
        assert (value, result) == (model, dxl.COMM_SUCCESS)
    _, result, _ = bus.ph.ping(bus.port, 42)
    assert result == dxl.COMM_RX_TIMEOUT


def test_write_read_and_error_bits(bus):
    for servo_id in range(1, 10):
        assert bus.ph.write1ByteTxRx(bus.port, servo_id, RETURN_DELAY, 0) == (dxl.COMM_SUCCESS, 0)
        assert bus.ph.read1ByteTxRx(bus.port, servo_id, RETURN_DELAY) == (0, dxl.COMM_SUCCESS, 0)
    result, error = bus.ph.write4ByteTxRx(bus.port, 1, PRESENT, 0)
    assert result == dxl.COMM_SUCCESS and error == 7  # read-only: access error
    assert "not available" in bus.ph.getRxPacketError(error)


def test_sync_write_moves_the_arm_and_both_sync_reads_see_it(bus):
    for servo_id in range(1, 10):
        assert bus.ph.write1ByteTxRx(bus.port, servo_id, TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
    reader = dxl.GroupSyncRead(bus.port, bus.ph, PRESENT, 4)
    for servo_id in range(1, 10):
        reader.addParam(servo_id)
    assert reader.txRxPacket() == dxl.COMM_SUCCESS
    before = [reader.getData(i, PRESENT, 4) for i in range(1, 10)]
    # raise the arm sideways (shoulder_abd, ID 4) and turn the forearm (wrist_pron, ID 7)
    goals = dict(zip(range(1, 10), before, strict=True))
    goals[4] = 2048 + round(0.8 * 4096 / (2 * math.pi))
    goals[7] = 2048 + round(0.6 * 4096 / (2 * math.pi))
    writer = dxl.GroupSyncWrite(bus.port, bus.ph, GOAL, 4)
    for servo_id, goal in goals.items():
        writer.addParam(servo_id, list(goal.to_bytes(4, "little")))
    assert writer.txPacket() == dxl.COMM_SUCCESS
    time.sleep(1.5)
    assert reader.fastSyncRead() == dxl.COMM_SUCCESS
    fast = [reader.getData(i, PRESENT, 4) for i in range(1, 10)]
    assert reader.txRxPacket() == dxl.COMM_SUCCESS
    slow = [reader.getData(i, PRESENT, 4) for i in range(1, 10)]
    for k in (3, 6):
        assert abs(fast[k] - goals[k + 1]) < 0.15 * abs(goals[k + 1] - before[k])
    assert all(abs(a - b) <= 3 for a, b in zip(fast, slow, strict=True))


def test_wire_log(bus, wire_log):
    writer = dxl.GroupSyncWrite(bus.port, bus.ph, GOAL, 4)
    writer.addParam(5, list((2100).to_bytes(4, "little")))
    writer.addParam(6, list((2300).to_bytes(4, "little")))
    writer.txPacket()
    bus.ph.write1ByteTxRx(bus.port, 3, 65, 1)
    reader = dxl.GroupSyncRead(bus.port, bus.ph, PRESENT, 4)
    for servo_id in (1, 2, 3):
        reader.addParam(servo_id)
    reader.fastSyncRead()
    bus.ph.write4ByteTxRx(bus.port, 2, 20, -4)  # negative: two's complement
    deadline = time.monotonic() + 5
    while True:
        lines = [json.loads(line) for line in wire_log.read_text().splitlines()]
        if any(e.get("addr") == 20 for e in lines) or time.monotonic() > deadline:
            break
        time.sleep(0.05)
    assert {"t": lines[0]["t"], "inst": "ping", "id": 1} == lines[0]
    assert all(b["t"] >= a["t"] for a, b in itertools.pairwise(lines))
    sync = [e for e in lines if e["inst"] == "sync_write" and set(e["data"]) == {"5", "6"}]
    assert sync[-1] == {"t": sync[-1]["t"], "inst": "sync_write", "addr": 116, "len": 4,
                        "data": {"5": 2100, "6": 2300}}
    assert {"t": 0, "inst": "write", "id": 3, "addr": 65, "len": 1, "value": 1} in [
        {**e, "t": 0} for e in lines]
    assert {"t": 0, "inst": "fast_sync_read", "addr": 132, "len": 4, "ids": [1, 2, 3]} in [
        {**e, "t": 0} for e in lines]
    assert lines[-1]["value"] == -4


def test_corrupt_fault_breaks_every_read():
    server = FakeBusProcess("--ids", "1", "--fault", "corrupt=1.0")
    try:
        for _ in range(3):
            _, result, _ = server.ph.read4ByteTxRx(server.port, 1, PRESENT)
            assert result in (dxl.COMM_RX_CORRUPT, dxl.COMM_RX_TIMEOUT)
            assert server.ph.ping(server.port, 1)[1] != dxl.COMM_SUCCESS
    finally:
        assert server.stop(signal.SIGINT) == 0


def test_drop_silences_only_that_servo():
    server = FakeBusProcess("--ids", "1-3", "--fault", "drop=2@0.2")
    try:
        assert server.ph.write1ByteTxRx(server.port, 2, TORQUE, 1) == (dxl.COMM_SUCCESS, 0)
        assert server.ph.ping(server.port, 2)[1] == dxl.COMM_SUCCESS
        time.sleep(0.3)
        assert server.ph.ping(server.port, 2)[1] == dxl.COMM_RX_TIMEOUT
        assert server.ph.ping(server.port, 3)[1] == dxl.COMM_SUCCESS
    finally:
        assert server.stop() == 0


@pytest.mark.parametrize("args", [["--ids", "1-x"], ["--config", "/nonexistent.toml"],
                                  ["--bogus"]])
def test_bad_arguments_exit_2_with_one_line(args):
    run = subprocess.run([sys.executable, "-m", "hw.fake", *args], cwd=REPO,
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2
    assert run.stdout == ""
    assert len(run.stderr.strip().splitlines()) == 1
