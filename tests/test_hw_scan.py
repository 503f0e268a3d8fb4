"""hw.scan and `servos scan` against the fake bus in another process."""

from __future__ import annotations

import pytest

pytest.importorskip("dynamixel_sdk")

from test_hw_bus import TORQUE, config_with, fake_servos

from hw.config import default_config
from hw.fake.control_table import FIRMWARE_VERSION
from hw.scan import ScanEntry, format_scan, scan
from styler import cli
from styler.robot.servos import SERVOS


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path)


def expected_entry(servo_id: int, hardware_error: int = 0) -> ScanEntry:
    model = default_config().by_id(servo_id).model  # what the emulator puts on each ID
    return ScanEntry(servo_id, SERVOS[model].model_number, model, FIRMWARE_VERSION,
                     hardware_error)


def test_broadcast_scan_lists_every_servo_with_its_model(fake):
    bus_process = fake("--ids", "1,3,5-9")
    assert scan(bus_process.path) == [expected_entry(i) for i in (1, 3, 5, 6, 7, 8, 9)]


def test_scan_of_some_ids_pings_only_those(fake):
    bus_process = fake("--ids", "1,3,5-9")
    assert scan(bus_process.path, ids=[2, 3, 4, 5]) == [expected_entry(3), expected_entry(5)]
    pinged = {e["id"] for e in bus_process.wire() if e["inst"] == "ping"}
    assert {2, 3, 4, 5} <= pinged and not pinged & {6, 7, 8, 9}


def test_scan_reports_a_hardware_error_and_writes_nothing(fake):
    bus_process = fake("--ids", "3-5", "--fault", "overload=4@0")
    port, ph = bus_process.sdk()
    assert ph.write1ByteTxRx(port, 4, TORQUE, 1)[0] == 0  # the overload strikes at torque on
    entries = scan(bus_process.path)
    assert entries == [expected_entry(3), expected_entry(4, 0x20), expected_entry(5)]
    assert "overload" in format_scan(entries).splitlines()[2]
    writes = [e for e in bus_process.wire() if "write" in e["inst"]]
    assert writes == [{"t": writes[0]["t"], "inst": "write", "id": 4, "addr": TORQUE, "len": 1,
                       "value": 1}]  # only the test's own


def test_format_scan_against_a_configuration_marks_mismatches_and_silent_joints(tmp_path):
    config = config_with(tmp_path, joints__wrist_dev__servo="XL430-W250")
    entries = [expected_entry(1), expected_entry(9), ScanEntry(42, 9999, None, 1, None)]
    lines = format_scan(entries, config, scanned=[1, 2, 9, 42]).splitlines()
    rows = {int(line.split()[0]): line for line in lines[1:]}
    assert list(rows) == [1, 2, 9, 42]
    assert rows[1].endswith("sternum_flex")
    assert "sternum_twist" in rows[2] and "no reply" in rows[2]
    assert "configured as XL430-W250: mismatch" in rows[9]
    assert "unknown (9999)" in rows[42] and "not in the configuration" in rows[42]
    assert not any("shoulder" in line for line in lines)  # IDs 3..8 were not scanned


def test_servos_scan_command_prints_the_table_and_fails_when_nothing_answers(fake, capsys):
    bus_process = fake("--ids", "1-2")
    assert cli.main(["servos", "scan", "--port", bus_process.path]) == 0
    out = capsys.readouterr().out
    assert "sternum_flex" in out and "sternum_twist" in out
    assert out.count("no reply") == 7  # IDs 3..9 of the arm
    assert cli.main(["servos", "scan", "--port", bus_process.path, "--ids", "5-6"]) == 1
    out = capsys.readouterr().out
    assert "no servo answered" in out and "--baud 57600" in out
    assert cli.main(["servos", "scan", "--port", bus_process.path, "--ids", "7-x"]) == 2
    assert "--ids" in capsys.readouterr().err


def test_a_client_at_another_baud_gets_no_reply_as_from_real_servos(fake, capsys):
    bus_process = fake("--ids", "1-3")  # at 1 Mbps
    assert cli.main(["servos", "scan", "--port", bus_process.path, "--baud", "57600", "--ids",
                     "1-3"]) == 1
    out = capsys.readouterr().out  # not the baud just tried again: the configuration's
    assert "no servo answered" in out and "try the configuration's --baud 1000000" in out
    assert scan(bus_process.path, 57600) == []  # the broadcast ping neither
    assert scan(bus_process.path, 1_000_000, ids=[1, 2, 3]) == [expected_entry(i)
                                                                 for i in (1, 2, 3)]
    wire = bus_process.wire()
    first = next(k for k, e in enumerate(wire) if e["inst"] != "wrong_baud")
    assert first > 0 and {e.get("baud") for e in wire[:first]} == {57600}
    assert all(e["inst"] != "wrong_baud" for e in wire[first:])  # none heard at 57600
