"""`styler play ... --hw` and `styler servos scan` as a user runs them: the command in one
process, `styler fake-bus` in another. What reaches the wire, the joint ranges on the wire, each
fault's safe state, exit status and one-line message, Ctrl-C, SIGTERM, SIGKILL (the servos' bus
watchdog stops them), bad input."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from test_cli_play import run
from test_hw_bus import (
    GOAL,
    HARDWARE_ERROR,
    PRESENT,
    REPO,
    STYLER_FAKE_BUS,
    TICKS_PER_RAD,
    TORQUE,
    WATCHDOG,
    dxl,
    env,
    fake_servos,
    favour,
    limit_ticks,
    ticks,
)
from test_hw_stream import (
    IDS,
    assert_on_rate_grid,
    assert_still,
    in_order,
    raise_and_stay,
    run_log,
    sideways_fling,
    small_raise,
)

from hw.bus import Bus, open_port
from hw.config import default_config
from hw.stream import SOFT_START_SPEED, slow_move
from styler.errors import InputError
from styler.library import Library
from styler.library.prepare import prepare
from styler.motion.files import write_trajectory
from styler.physics.check import CheckLimits, check
from styler.robot.arm import load_arm
from styler.robot.servos import SERVOS

SERVO_ID, BAUD_RATE = 7, 8  # control table addresses


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path, STYLER_FAKE_BUS)


@pytest.fixture(scope="module")
def motion_file(tmp_path_factory) -> Path:
    """The 1.2 s checked raise of test_hw_stream, as a gesture file for the command."""
    path = tmp_path_factory.mktemp("motion") / "raise.json"
    write_trajectory(small_raise(), path)
    return path


@pytest.fixture(scope="module")
def raised_file(tmp_path_factory) -> Path:
    """test_hw_stream's checked sideways raise that ends 0.25 rad from rest (1.6 s back at the
    soft start's speed), as a gesture file."""
    path = tmp_path_factory.mktemp("raised") / "raise-and-stay.json"
    write_trajectory(raise_and_stay(0.25, 0.2), path)
    return path


def checked(path: Path, rate: float = 100.0):
    """The trajectory `styler play neutral PATH --hw` streams: prepared as the API does."""
    library = Library()
    playable = prepare(library.gesture(str(path)), library.blend("neutral"),
                       limits=CheckLimits(control_rate=rate)).playable
    assert playable is not None
    return playable


def styler_play(bus_process, log: Path, *args) -> subprocess.Popen:
    """`styler play ARGS --hw --port <the fake's pty> --log LOG`, in another process."""
    command = [sys.executable, "-m", "styler.cli", "play", *map(str, args), "--hw", "--port",
               bus_process.path, "--log", str(log)]
    proc = subprocess.Popen(command, cwd=REPO, env=env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    favour(proc)  # its control loop, as a robot's real-time process
    return proc


def finished(proc: subprocess.Popen) -> tuple[int, str, str]:
    out, err = proc.communicate(timeout=60)
    return proc.returncode, out, err


def assert_goals_in_ranges(bus_process) -> None:
    """Every goal written on the wire, by any instruction, lies within its joint's range."""
    lo, hi = limit_ticks()
    writes = bus_process.goal_writes()
    assert writes
    for write in writes:
        for servo_id, value in write.items():
            assert lo[servo_id - 1] <= value <= hi[servo_id - 1], (servo_id, value)


def wait_for_phase(path: Path, phase: str, proc: subprocess.Popen, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and f'"phase": "{phase}"' in path.read_text():
            return
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode}: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError(f"no {phase} cycle within {timeout} s")


# ---- what reaches the wire ------------------------------------------------------------------


def test_play_hw_streams_the_checked_trajectory_at_the_stated_rate(fake, tmp_path, motion_file):
    bus_process = fake()
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file, "--rate",
                                          50))
    assert code == 0, out + err
    header, reason, figures = out.splitlines()
    assert " at intensity 1: " in header and "checked feasible; streaming at 50 Hz" in header
    assert reason.startswith("completed: ") and "holding the last pose" in reason
    cycles, summary = run_log(log)
    assert figures.startswith(f"{len(cycles)} cycles at ")
    assert summary["exit_status"] == 0 and summary["safe_state"] == "hold"
    # the wire carries the logged goals, once each and nothing else; the play phase's are the
    # checked trajectory (as the API prepares it, checked at 50 Hz) on the 50 Hz grid
    assert [in_order(w) for w in bus_process.goal_writes()] == [c["goal"] for c in cycles]
    library = Library()
    checked = prepare(library.gesture(str(motion_file)), library.blend("neutral"),
                      limits=CheckLimits(control_rate=50)).playable
    assert checked is not None
    assert_on_rate_grid([c for c in cycles if c["phase"] == "play"], checked, 50,
                        summary["skipped"])
    assert_goals_in_ranges(bus_process)
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}


def test_play_hw_from_the_unpowered_arm_resting_on_a_stop_starts_at_the_range_edge(
        fake, tmp_path, motion_file):
    bus_process = fake()
    lo, _ = limit_ticks()
    deadline = time.monotonic() + 20  # unpowered, the chest's spring rests it on its back stop
    while bus_process.read(1, PRESENT, 4) > lo[0]:
        assert time.monotonic() < deadline, "the emulated chest never reached its back stop"
        time.sleep(0.05)
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file))
    assert code == 0, out + err
    cycles, _ = run_log(log)
    assert cycles[0]["phase"] == "soft_start" and cycles[0]["present"][0] <= lo[0]
    assert cycles[0]["goal"][0] == lo[0]  # from the range's edge, not from past it
    assert_goals_in_ranges(bus_process)


def test_what_the_check_passes_the_supervisor_lets_through(fake, tmp_path):
    """The library's briskest pair, repaired until the check passes it, plays to the end: the
    check bounds the simulated servos' raw lag (tracking_limit) inside the supervisor's
    tracking limit, and the emulated servos lag as the simulated ones do."""
    bus_process = fake()
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "youthful", "knock", "--fix"))
    assert code == 0 and "completed: " in out, out + err
    _, summary = run_log(log)
    limit = CheckLimits().tracking_limit
    assert max(summary["max_tracking_error"]) <= limit + 0.02 < 0.35


# ---- faults ---------------------------------------------------------------------------------


@pytest.mark.parametrize("args, kind, words, silent, limp", [
    (("--fault", "drop=3@1.0"), "no_reply",
     ("ID 3 (shoulder_flex) stopped answering", "the other servos holding position",
      "bus watchdog stops it within 200 ms"), {3}, set()),
    (("--fault", "overload=4@1.0"), "hardware_error",
     ("ID 4 (shoulder_abd) reports a hardware error: overload", "the other servos holding "
      "position", "ID 4 (shoulder_abd): torque off by its own shutdown"), set(), {4}),
    (("--fault", "corrupt=0.4", "--seed", "1"), "corrupt",
     ("read cycles in a row failed", "all servos holding position"), set(), set()),
], ids=["drop", "overload", "corrupt"])
def test_fault_ends_in_the_stated_safe_state_with_exit_1_and_one_line(
        fake, tmp_path, motion_file, args, kind, words, silent, limp):
    bus_process = fake(*args)
    bus_process.hold(i for i in IDS if i not in silent | limp)  # their faults: from play's setup
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file))
    cycles, summary = run_log(log)
    assert code == 1 and (summary["fault"], summary["safe_state"]) == (kind, "hold"), err
    reason = summary["reason"]
    assert reason.startswith("stopped: ") and reason in out.splitlines()
    for w in words:
        assert w in reason
    assert cycles[-1]["fault"] == kind and len(cycles) == summary["cycles"]
    # within the period: the next goal write after the faulty cycle is the hold (goal =
    # present), and it is the last
    writes = bus_process.goal_writes()
    assert len(writes) == summary["cycles"] + 1
    answering = [i for i in IDS if i not in silent]
    hold = dict(zip(IDS, summary["final_goal"], strict=True))
    assert writes[-1] == {i: hold[i] for i in answering}
    assert_goals_in_ranges(bus_process)
    torque = bus_process.registers(TORQUE, 1)
    for i in IDS:
        expected_torque = None if i in silent else 0 if i in limp else 1
        assert torque[i] == expected_torque, (i, torque[i])
    assert bus_process.registers(GOAL, 4, answering) == {i: hold[i] for i in answering}
    assert_still(bus_process, [i for i in answering if i not in limp])


def test_a_bus_where_no_servo_answers_any_more_ends_in_a_state_stated_unknown(
        fake, tmp_path, motion_file):
    """Every servo falls silent at once: the hold is sent, but nothing confirms it, so the
    state is "unknown" and the line says so (not "the other servos holding position")."""
    # 1 s after play's setup turns their torque on (none held before: the timers wait)
    bus_process = fake(*(a for i in IDS for a in ("--fault", f"drop={i}@1.0")))
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file))
    summary = run_log(log)[1]
    assert code == 1 and (summary["fault"], summary["safe_state"]) == ("no_reply", "unknown"), err
    reason = summary["reason"]
    assert reason in out.splitlines() and reason.startswith("stopped: every servo stopped "
                                                            "answering")
    assert reason.endswith("; holding position sent, but no servo answered to confirm it: "
                           "state unknown; the servos' bus watchdog stops them within 200 ms")


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full to fill the log")
def test_a_log_that_cannot_be_written_stops_the_arm_in_the_stated_safe_state(fake, motion_file):
    """A full disk under --log (/dev/full) is a fault like any other: the servos are put in
    the safe state, the line names the log and says the state, exit 1 (not "port lost")."""
    bus_process = fake()
    bus_process.hold()
    code, out, err = finished(styler_play(bus_process, Path("/dev/full"), "neutral",
                                          motion_file))
    assert code == 1 and "Traceback" not in err, out + err
    stopped = [line for line in out.splitlines() if line.startswith("stopped: ")]
    assert stopped == [stopped[0]] and stopped[0].startswith(
        "stopped: /dev/full: cannot write the log (No space left on device)"), out
    assert stopped[0].endswith("; all servos holding position")
    assert_still(bus_process, IDS)


def test_slow_replies_are_a_timeout_fault_not_garbled_ones(fake, tmp_path, motion_file):
    bus_process = fake("--fault", "delay=50")  # beyond the 42 ms a reply may take on a pty
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file))
    assert code == 1, out + err
    assert "garbled" not in out + err
    said = [line for line in (out + err).splitlines() if "no reply within 42 ms" in line]
    assert len(said) == 1 and said[0].endswith(
        "no reply within 42 ms: return delay time, latency timer or baud?)"
        if said[0].startswith("styler: bus: ") else "holding position sent, but no servo "
        "answered to confirm it: state unknown; the servos' bus watchdog stops them within "
        "200 ms"), out + err
    if not said[0].startswith("styler: bus: "):  # it got as far as streaming
        assert said[0].startswith("stopped: 3 read cycles in a row failed (no reply within 42 "
                                  "ms: return delay time, latency timer or baud?)")
        assert run_log(log)[1]["fault"] == "timeout"


def test_a_configuration_with_the_watchdog_off_is_warned_of_before_streaming(fake, tmp_path,
                                                                              motion_file):
    toml = tmp_path / "arm.toml"
    text = (REPO / "hw" / "arm9.toml").read_text()
    assert "watchdog = 10 " in text
    toml.write_text(text.replace("watchdog = 10 ", "watchdog = 0 "))
    bus_process = fake()
    bus_process.hold()
    code, out, err = finished(styler_play(bus_process, tmp_path / "run.jsonl", "neutral",
                                          motion_file, "--config", toml))
    assert code == 0, out + err
    assert err.splitlines() == ["styler: warning: safety.watchdog is 0 (off) in the arm "
                                "configuration: if styler stops mid-motion, the servos keep "
                                "their last goal"]
    code, out, err = finished(styler_play(bus_process, tmp_path / "again.jsonl", "neutral",
                                          motion_file))
    assert code == 0 and "watchdog" not in err, out + err


def test_tracking_error_beyond_the_limit_turns_torque_off_when_configured(fake, tmp_path,
                                                                          motion_file):
    toml = tmp_path / "arm.toml"
    text = (REPO / "hw" / "arm9.toml").read_text()
    toml.write_text(text.replace('safe_state = "hold"', 'safe_state = "torque_off"')
                    .replace("tracking_error_limit = 0.35", "tracking_error_limit = 0.03"))
    bus_process = fake()
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file,
                                          "--config", toml))
    cycles, summary = run_log(log)
    assert code == 1 and (summary["fault"], summary["safe_state"]) == ("tracking",
                                                                       "torque_off"), err
    reason = summary["reason"]
    assert reason in out.splitlines()
    assert "exceeds 0.030 rad" in reason and "torque off on all servos" in reason
    errors = [[e for e in c["error"] if e is not None] for c in cycles]
    assert max(errors[-1]) > 0.03 and all(max(e) <= 0.03 for e in errors[:-1])
    assert set(bus_process.registers(TORQUE, 1).values()) == {0}
    # torque off came right after the faulty cycle's goals: no goal after it
    wire = bus_process.wire()
    last_goal = max(i for i, e in enumerate(wire) if e.get("addr") == GOAL)
    off = [i for i, e in enumerate(wire) if e.get("addr") == TORQUE and e["inst"] == "sync_write"]
    assert off and off[0] > last_goal
    assert_goals_in_ranges(bus_process)


# ---- the end of a play ----------------------------------------------------------------------


def test_end_rest_moves_the_arm_to_the_rest_pose_with_a_checked_slow_move(fake, tmp_path,
                                                                          raised_file):
    bus_process = fake()
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", raised_file,
                                          "--end", "rest"))
    assert code == 0, out + err
    assert "holding the rest pose" in out.splitlines()[1]
    cycles, summary = run_log(log)
    phases = [c["phase"] for c in cycles]
    assert phases == sorted(phases, key=["soft_start", "play", "rest"].index)
    rest_cycles = [c for c in cycles if c["phase"] == "rest"]
    assert rest_cycles and rest_cycles[-1] is cycles[-1]
    # the move streamed is the slow move from the last pose played to rest, which passes the
    # check stream() gives it (test_hw_stream: an infeasible one is refused)
    motion = checked(raised_file)
    rest = load_arm().rest_pose()
    move = slow_move(motion.at(motion.times[-1:])[0], rest, 100.0)
    assert check(move, limits=CheckLimits(margin=0.0, control_rate=100.0)).feasible
    t = np.array([c["t"] for c in rest_cycles])
    goals = np.array([c["goal"] for c in rest_cycles])
    assert round(t[0] * 100) <= summary["skipped"] and t[-1] == pytest.approx(move.duration)
    assert np.abs(goals - ticks(move.at(move.times[0] + t))).max() <= 1
    assert np.abs(ticks(move.positions[0]) - ticks(motion.positions[-1])).max() <= 1
    steps = np.abs(np.diff(goals, axis=0)).max(axis=1) / np.maximum(np.diff(t) * 100, 1)
    assert steps.max() <= SOFT_START_SPEED / 100 * TICKS_PER_RAD + 1  # slow, per slot
    # the final goals are the rest pose, within a tick, and the servos hold it
    final = np.array(summary["final_goal"])
    assert np.abs(final - ticks(rest)).max() <= 1 and final.tolist() == cycles[-1]["goal"]
    assert bus_process.registers(GOAL, 4) == dict(zip(IDS, final.tolist(), strict=True))
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert_goals_in_ranges(bus_process)


def test_torque_off_at_end_turns_every_servo_off_after_the_last_goal(fake, tmp_path,
                                                                     motion_file):
    bus_process = fake()
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    code, out, err = finished(styler_play(bus_process, log, "neutral", motion_file,
                                          "--torque-off-at-end"))
    assert code == 0, out + err
    reason = out.splitlines()[1]
    assert reason.startswith("completed: ") and "then torque off on all servos" in reason
    _, summary = run_log(log)
    assert summary["safe_state"] == "torque_off"
    assert bus_process.registers(TORQUE, 1) == dict.fromkeys(IDS, 0)
    wire = bus_process.wire()
    last_goal = max(i for i, e in enumerate(wire) if e.get("addr") == GOAL)
    off = [i for i, e in enumerate(wire) if e["inst"] == "sync_write" and e["addr"] == TORQUE
           and set(e["data"].values()) == {0}]
    assert off and off[0] > last_goal


# ---- servos not as configured, IDs and baud -------------------------------------------------


def wrist_dev_is_xl430(tmp_path: Path) -> Path:
    """The built-in configuration with an XL430-W250 on ID 9, for the fake bus to emulate."""
    toml = tmp_path / "xl430.toml"
    text = (REPO / "hw" / "arm9.toml").read_text()
    toml.write_text(text.replace("[joints.wrist_dev]\n",
                                 '[joints.wrist_dev]\nservo = "XL430-W250"\n'))
    return toml


@pytest.mark.parametrize("setting, words", [
    ("missing", ("no reply from ID 5 (shoulder_rot) at 1000000 bps",)),
    ("model", ("ID 9 (wrist_dev) is model 1060 (XL430-W250)",
               "the configuration says XC330-T288 (model 1220)")),
    ("hardware_error", ("ID 4 (shoulder_abd) reports a hardware error: overload",)),
], ids=["missing-id", "other-model", "hardware-error"])
def test_play_hw_exits_1_and_writes_nothing_when_the_servos_are_not_as_configured(
        fake, tmp_path, motion_file, setting, words):
    if setting == "missing":
        bus_process = fake("--ids", "1-4,6-9")
    elif setting == "model":
        bus_process = fake("--config", str(wrist_dev_is_xl430(tmp_path)))
    else:
        bus_process = fake("--fault", "overload=4@0")
        port, ph = bus_process.sdk()
        ph.write1ByteTxRx(port, 4, TORQUE, 1)  # the overload strikes at torque on
        deadline = time.monotonic() + 10
        while bus_process.read(4, HARDWARE_ERROR, 1) != 0x20:
            assert time.monotonic() < deadline, "the emulated overload never struck"
            time.sleep(0.01)
    start = len(bus_process.wire())
    code, out, err = finished(styler_play(bus_process, tmp_path / "run.jsonl", "neutral",
                                          motion_file))
    assert code == 1, out + err
    assert err.startswith("styler: bus: ") and err.count("\n") == 1 and "Traceback" not in err
    for w in words:
        assert w in err
    assert "streaming" not in out and not (tmp_path / "run.jsonl").exists()
    writes = [e for e in bus_process.wire()[start:] if "write" in e["inst"]]
    assert writes == []  # verified before any setup: nothing written, no torque enabled


def writes_at(entry: dict, addresses: range) -> bool:
    """Whether a wire-log instruction writes (or resets) any of these control table bytes."""
    if entry["inst"] == "factory_reset":
        return True
    spans = []
    if entry["inst"] in ("write", "reg_write", "sync_write"):
        spans.append((entry["addr"], entry["len"]))
    elif entry["inst"] == "bulk_write":
        spans += [(w["addr"], w["len"]) for w in entry["writes"]]
    return any(a < addresses.stop and addresses.start < a + n for a, n in spans)


def test_play_and_scan_never_change_a_servos_id_or_baud(fake, tmp_path, motion_file, capsys):
    bus_process = fake("--baud", "4000000")  # not the configuration's 1 Mbps
    before = {a: bus_process.registers(a, 1) for a in (SERVO_ID, BAUD_RATE)}
    assert before == {SERVO_ID: {i: i for i in IDS}, BAUD_RATE: dict.fromkeys(IDS, 6)}
    bus_process.hold()
    code, out, err = finished(styler_play(bus_process, tmp_path / "run.jsonl", "neutral",
                                          motion_file, "--baud", 4000000))
    assert code == 0, out + err
    for ids in ([], ["--ids", "1-12"]):  # broadcast ping, then one by one
        code, out, _ = run(["servos", "scan", "--port", bus_process.path, "--baud", 4000000,
                            *ids], capsys)
        assert code == 0 and "4000000 bps" in out
    assert {a: bus_process.registers(a, 1) for a in (SERVO_ID, BAUD_RATE)} == before
    wire = bus_process.wire()
    assert not [e for e in wire if writes_at(e, range(SERVO_ID, BAUD_RATE + 1))]
    assert any(e["inst"] == "sync_write" and e["addr"] == GOAL for e in wire)  # it did play


# ---- signals to the command -----------------------------------------------------------------


def playing(bus_process, tmp_path: Path, motion_file: Path) -> tuple[subprocess.Popen, Path]:
    """The command, once it streams the gesture itself (past the soft start)."""
    bus_process.hold()
    log = tmp_path / "run.jsonl"
    proc = styler_play(bus_process, log, "neutral", motion_file)
    wait_for_phase(log, "play", proc)
    return proc, log


@pytest.mark.parametrize("sig, status, words", [
    (signal.SIGINT, 130, "stopped: interrupted (Ctrl-C)"),
    (signal.SIGTERM, 143, "stopped: terminated (SIGTERM)"),
], ids=["sigint", "sigterm"])
def test_signal_to_the_command_holds_position_then_exits(fake, tmp_path, motion_file, sig,
                                                         status, words):
    bus_process = fake()
    proc, log = playing(bus_process, tmp_path, motion_file)
    proc.send_signal(sig)
    code, out, err = finished(proc)
    assert code == status, err
    assert words in out and "all servos holding position" in out
    assert "Traceback" not in err
    _, summary = run_log(log)
    assert summary["exit_status"] == status and summary["safe_state"] == "hold"
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert bus_process.registers(GOAL, 4) == dict(zip(IDS, summary["final_goal"], strict=True))
    assert_goals_in_ranges(bus_process)


def test_command_killed_mid_stream_leaves_the_servos_stopped_by_their_watchdog(
        fake, tmp_path, motion_file):
    bus_process = fake()
    proc, _ = playing(bus_process, tmp_path, motion_file)
    proc.kill()
    proc.communicate(timeout=10)
    time.sleep(0.6)  # 3 × the 200 ms watchdog, without a packet that would feed it
    assert set(bus_process.registers(WATCHDOG, 1).values()) == {0xFF}  # tripped
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert_still(bus_process, IDS)
    # and goals are refused until the watchdog is cleared: the arm cannot be moved on
    port, ph = bus_process.sdk()
    assert ph.write4ByteTxRx(port, 1, GOAL, 2048) == (dxl.COMM_SUCCESS, 0x04)  # data range


# ---- scan and bad input ---------------------------------------------------------------------


def test_servos_scan_lists_the_nine_ids_and_their_models(fake, capsys):
    bus_process = fake()
    code, out, _ = run(["servos", "scan", "--port", bus_process.path], capsys)
    assert code == 0
    rows = {int(line.split()[0]): line for line in out.splitlines()[2:]}
    assert sorted(rows) == IDS
    for servo_id, row in rows.items():
        joint = default_config().by_id(servo_id)
        assert f"{joint.model} ({SERVOS[joint.model].model_number})" in row
        assert "none" in row and row.endswith(joint.joint)
    code, _, err = run(["servos", "scan", "--port", bus_process.path, "--ids", "7-x"], capsys)
    assert code == 2 and err.count("\n") == 1 and "--ids" in err


def test_a_port_another_process_has_is_refused_in_one_line_before_anything_is_sent(
        fake, motion_file, capsys):
    bus_process = fake()
    before = len(bus_process.wire())
    holder = open_port(bus_process.path, 1_000_000)  # as `serve --hw` or `play --hw` holds it
    try:
        for argv in (["servos", "scan", "--port", bus_process.path, "--ids", "1-9"],
                     ["play", "neutral", motion_file, "--hw", "--no-sim", "--port",
                      bus_process.path]):
            code, _, err = run(argv, capsys)
            assert (code, err) == (2, f"styler: error: {bus_process.path}: in use by another "
                                      "process\n"), argv
        with pytest.raises(InputError, match="in use by another process"):  # the open decides
            Bus(default_config(), bus_process.path).__enter__()
        assert holder.port.ser.is_open  # the holder keeps its port
    finally:
        holder.port.closePort()
    # nothing but the wire log's own barrier ping reached the bus
    assert [e["inst"] for e in bus_process.wire()[before:]] == ["ping"]
    code, out, _ = run(["servos", "scan", "--port", bus_process.path, "--ids", "1-9"], capsys)
    assert code == 0 and len(out.splitlines()) == 2 + len(IDS)  # the lock went with its holder


def test_play_hw_bad_input_is_one_line_and_exit_2_refusal_exit_1(tmp_path, motion_file, capsys):
    port = tmp_path / "no-such-port"
    fast = ["--hw", "--no-sim", "--port", port]
    code, out, err = run(["play", "neutral", motion_file, *fast], capsys)
    assert code == 2 and err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("styler: error: ") and "no-such-port" in err
    assert "cannot open the serial port" in err
    with pytest.raises(InputError, match="cannot open the serial port"):
        run(["--debug", "play", "neutral", motion_file, *fast], capsys)
    code, _, err = run(["play", "neutral", motion_file, *fast, "--config",
                        tmp_path / "none.toml"], capsys)
    assert code == 2 and err.count("\n") == 1 and "none.toml" in err
    fling = tmp_path / "fling.json"
    write_trajectory(sideways_fling(), fling)
    master, slave = os.openpty()  # options are checked first: a port that exists, silent
    try:
        code, out, _ = run(["play", "neutral", fling, "--hw", "--port", os.ttyname(slave)],
                           capsys)
    finally:
        os.close(master)
        os.close(slave)
    assert code == 1 and "refused:" in out and "nothing was sent" in out
