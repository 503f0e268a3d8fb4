"""`styler play ... --hw` and `styler servos scan` as a user runs them: the command in one
process, `styler fake-bus` in another. What reaches the wire, the joint ranges on the wire, each
fault's safe state, exit status and one-line message, Ctrl-C, SIGTERM, SIGKILL (the servos' bus
watchdog stops them), bad input."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("dynamixel_sdk")

from test_cli_play import run
from test_hw_bus import (
    GOAL,
    PRESENT,
    REPO,
    STYLER_FAKE_BUS,
    TORQUE,
    WATCHDOG,
    dxl,
    env,
    fake_servos,
    limit_ticks,
)
from test_hw_stream import (
    IDS,
    assert_on_rate_grid,
    assert_still,
    in_order,
    run_log,
    sideways_fling,
    small_raise,
)

from hw.config import default_config
from styler.errors import InputError
from styler.library import Library
from styler.library.prepare import prepare
from styler.motion.files import write_trajectory
from styler.physics.check import CheckLimits
from styler.robot.servos import SERVOS


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path, STYLER_FAKE_BUS)


@pytest.fixture(scope="module")
def motion_file(tmp_path_factory) -> Path:
    """The 1.2 s checked raise of test_hw_stream, as a gesture file for the command."""
    path = tmp_path_factory.mktemp("motion") / "raise.json"
    write_trajectory(small_raise(), path)
    return path


def styler_play(bus_process, log: Path, *args) -> subprocess.Popen:
    """`styler play ARGS --hw --port <the fake's pty> --log LOG`, in another process."""
    command = [sys.executable, "-m", "styler.cli", "play", *map(str, args), "--hw", "--port",
               bus_process.path, "--log", str(log)]
    return subprocess.Popen(command, cwd=REPO, env=env(), stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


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
    assert "checked feasible; streaming at 50 Hz" in header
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
    code, out, _ = run(["play", "neutral", fling, *fast], capsys)
    assert code == 1 and "refused:" in out and "nothing was sent" in out
