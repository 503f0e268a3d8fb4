"""The fake bus server's reply timing, argument parsing and wire-log lines (no real waiting)."""

import os

import pytest

from hw import protocol as p
from hw.config import default_config
from hw.fake import server as server_module
from hw.fake.bus import FakeBus, describe
from hw.fake.faults import parse_faults
from styler.errors import InputError


@pytest.fixture
def timeline(monkeypatch):
    """Deadlines the server waits for, and what it writes, instead of sleeping and writing."""
    events = []
    monkeypatch.setattr(server_module, "_wait_until", lambda t: events.append(("wait", t)))
    monkeypatch.setattr(server_module.os, "write", lambda fd, data: events.append(("write", data)))
    return events


def make_server(baud=1_000_000, faults=()):
    bus = FakeBus(default_config(), [1, 2], baud=baud, faults=parse_faults(list(faults)))
    return server_module.Server(bus, None, t0=0.0)


def test_reply_waits_for_both_packets_wire_time_and_return_delay(timeline):
    server = make_server()
    try:
        ping = p.encode_instruction(1, p.PING)
        server._process(p.PacketReader().feed(ping), arrival=2.0)
        (wait, deadline), (write, data) = timeline
        assert (wait, write) == ("wait", "write")
        byte = 10 / 1_000_000
        assert deadline == pytest.approx(2.0 + 10 * byte + 500e-6 + 14 * byte)
        assert p.decode_status(data).id == 1
        # a packet that arrives while the bus is still busy starts when it is free
        timeline.clear()
        server._process(p.PacketReader().feed(ping), arrival=2.0)
        assert timeline[0][1] == pytest.approx(deadline + 10 * byte + 500e-6 + 14 * byte)
    finally:
        server.close()


def test_sync_read_replies_follow_each_other_and_delay_fault_applies_once(timeline):
    server = make_server(baud=4_000_000, faults=["delay=5"])
    try:
        request = p.encode_instruction(p.BROADCAST_ID, p.SYNC_READ, bytes([132, 0, 4, 0, 2, 1]))
        server._process(p.PacketReader().feed(request), arrival=1.0)
        waits = [t for kind, t in timeline if kind == "wait"]
        writes = [p.decode_status(d).id for kind, d in timeline if kind == "write"]
        byte = 10 / 4_000_000
        first = 1.0 + len(request) * byte + 0.005 + 500e-6 + 15 * byte
        assert writes == [2, 1]
        assert waits == [pytest.approx(first), pytest.approx(first + 500e-6 + 15 * byte)]
    finally:
        server.close()


def test_parse_ids():
    assert server_module.parse_ids("1-3,7") == [1, 2, 3, 7]
    assert server_module.parse_ids("5") == [5]
    for bad in ("3-1", "x", "1-300", "", "1,1", "1-3,2"):
        with pytest.raises(InputError):
            server_module.parse_ids(bad)


def test_main_rejects_bad_arguments(capsys):
    assert server_module.main(["--ids", "12"]) == 2
    assert server_module.main(["--fault", "drop=1"]) == 2
    assert server_module.main(["--nope"]) == 2
    assert server_module.main(["--baud", "0"]) == 2  # not the configuration's, silently
    assert server_module.main(["--baud", "4500000"]) == 2  # a servo rate the SDK refuses
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 5 and all(line.startswith("styler: ") for line in err)  # as every command
    assert err[-2].startswith("styler: error: --baud: 0 is not one of ")
    assert err[-1] == ("styler: error: --baud: 4500000 is not one of 9600, 57600, 115200, "
                       "1000000, 2000000, 3000000, 4000000")


def test_client_baud_is_the_speed_the_client_set_on_the_pty():
    serial = pytest.importorskip("serial")
    master, slave = os.openpty()
    try:
        client = serial.Serial(os.ttyname(slave), 57600, timeout=0)
        try:
            assert server_module.client_baud(master) == 57600
            client.baudrate = 4_000_000
            assert server_module.client_baud(master) == 4_000_000
            client.baudrate = 4_500_000  # not a rate the emulated servos are at
            assert server_module.client_baud(master) == 0
        finally:
            client.close()
    finally:
        os.close(master)
        os.close(slave)


def packet(servo_id, inst, params=b""):
    (got,) = p.PacketReader().feed(p.encode_instruction(servo_id, inst, bytes(params)))
    return got


def test_wire_log_lines():
    assert describe(packet(3, p.WRITE, bytes([64, 0, 1])), 0.5) == {
        "t": 0.5, "inst": "write", "id": 3, "addr": 64, "len": 1, "value": 1}
    assert describe(packet(3, p.WRITE, bytes([20, 0]) + (-5).to_bytes(4, "little", signed=True)),
                    1) == {"t": 1, "inst": "write", "id": 3, "addr": 20, "len": 4, "value": -5}
    params = bytes([116, 0, 4, 0, 1]) + (2048).to_bytes(4, "little") + bytes([2]) + (
        2100).to_bytes(4, "little")
    assert describe(packet(p.BROADCAST_ID, p.SYNC_WRITE, params), 1.234) == {
        "t": 1.234, "inst": "sync_write", "addr": 116, "len": 4,
        "data": {"1": 2048, "2": 2100}}
    assert describe(packet(p.BROADCAST_ID, p.FAST_SYNC_READ, bytes([132, 0, 4, 0, 1, 2, 3])),
                    0.6) == {"t": 0.6, "inst": "fast_sync_read", "addr": 132, "len": 4,
                             "ids": [1, 2, 3]}
    # profile acceleration + velocity in one write: one value per item
    span = (10).to_bytes(4, "little") + (-1 & 0xFFFFFFFF).to_bytes(4, "little")
    assert describe(packet(4, p.WRITE, bytes([108, 0]) + span), 0)["value"] == [10, -1]
    assert describe(packet(4, p.WRITE, bytes([117, 0, 1, 2])), 0)["value"] == "0102"
    assert describe(packet(4, 0x77), 0) == {"t": 0, "inst": "unknown", "code": 0x77, "id": 4}
    assert describe(p.CorruptPacket(id=4, size=10), 2) == {"t": 2, "inst": "crc_error", "id": 4}
    bulk = bytes([1, 132, 0, 4, 0, 2, 70, 0, 1, 0])
    assert describe(packet(p.BROADCAST_ID, p.BULK_READ, bulk), 0)["reads"] == [
        {"id": 1, "addr": 132, "len": 4}, {"id": 2, "addr": 70, "len": 1}]
