"""hw.stream end to end against the fake bus in another process: what reaches the wire, the
joint ranges, every fault's safe state, Ctrl-C, SIGINT/SIGKILL of the command, refusals."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from test_hw_bus import (
    GOAL,
    REPO,
    TICKS_PER_RAD,
    TORQUE,
    WATCHDOG,
    config_with,
    env,
    fake_servos,
    limit_ticks,
    ticks,
)

from hw import cli
from hw.bus import Bus
from hw.config import default_config
from hw.stream import Refused, play_hw, stream
from styler.arm import JOINTS, load_arm
from styler.check import check
from styler.formats import write_trajectory
from styler.playback import prepare
from styler.trajectory import Trajectory

RATE = 100.0
IDS = list(range(1, 10))
ABD, PRON, ELBOW = (JOINTS.index(j) for j in ("shoulder_abd", "wrist_pron", "elbow_flex"))


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path)


def there_and_back(changes: dict[int, float], duration: float = 1.2) -> Trajectory:
    """From the rest pose to rest + changes and back, sin² in time (zero speed at both ends)."""
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, duration, round(duration * 100) + 1)
    delta = np.zeros(len(JOINTS))
    for k, v in changes.items():
        delta[k] = v
    return Trajectory(t, rest + np.sin(np.pi * t / duration)[:, None] ** 2 * delta,
                      metadata={"name": "there and back"})


@pytest.fixture(scope="module")
def motion() -> Trajectory:
    """A small sideways raise with a forearm turn, 1.2 s, that passes the physics check."""
    traj = there_and_back({ABD: 0.3, PRON: 0.4})
    assert check(traj).feasible
    return traj


def run_log(path: Path) -> tuple[list[dict], dict]:
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert "summary" in lines[-1]
    return lines[:-1], lines[-1]["summary"]


def in_order(write: dict[int, int]) -> list[int]:
    return [write[i] for i in IDS]


def wait_for_phase(path: Path, phase: str, proc: subprocess.Popen, timeout: float = 30) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if path.exists() and f'"phase": "{phase}"' in path.read_text():
            return
        if proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode}: {proc.communicate()}")
        time.sleep(0.02)
    raise AssertionError(f"no {phase} cycle within {timeout} s")


def assert_still(bus_process, ids) -> None:
    first, second = bus_process.settled_positions(ids)
    for i in ids:
        assert abs(first[i] - second[i]) <= 2, (i, first[i], second[i])


def hold_now(bus_process) -> None:
    """Torque on, holding, so the emulated arm does not sag while a command starts up."""
    with Bus(default_config(), bus_process.path):
        pass


# ---- what reaches the wire ------------------------------------------------------------------


def test_streamed_goals_are_the_checked_trajectory_on_the_rate_grid(fake, tmp_path, motion):
    bus_process = fake()
    log = tmp_path / "run.jsonl"
    result = play_hw(motion, bus_process.path, rate=RATE, log=log)
    assert result.completed and result.exit_status == 0 and result.safe_state == "hold"
    cycles, summary = run_log(log)
    assert summary["exit_status"] == 0 and summary["cycles"] == len(cycles)

    # every cycle's goals went out once, in order, and no other goal was written
    wire = bus_process.goal_writes()
    assert [in_order(w) for w in wire] == [c["goal"] for c in cycles]

    # the motion itself: goal k = trajectory at k/rate, from 0 to the end, within a tick
    play = [c for c in cycles if c["phase"] == "play"]
    t = np.array([c["t"] for c in play])
    k = t * RATE
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    assert np.all(np.diff(np.round(k)) >= 1)
    assert len(play) + result.skipped >= round(motion.duration * RATE) + 1
    assert t[0] == 0.0 and t[-1] == pytest.approx(motion.duration)
    goals = np.array([c["goal"] for c in play])
    assert np.abs(goals - ticks(motion.at(t))).max() <= 1

    # the soft start began where the arm was and crept to the first pose
    soft = np.array([c["goal"] for c in cycles if c["phase"] == "soft_start"])
    assert np.abs(soft[0] - cycles[0]["present"]).max() <= 5
    assert np.abs(soft[-1] - ticks(motion.positions[0])).max() <= 1
    assert np.abs(np.diff(soft, axis=0)).max() <= 0.3 / RATE * TICKS_PER_RAD + 1

    # afterwards every servo holds the last pose, torque on
    assert list(result.final_goal) == cycles[-1]["goal"]
    assert bus_process.registers(GOAL, 4) == dict(zip(IDS, result.final_goal, strict=True))
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}


def test_no_goal_ever_leaves_the_joint_ranges_even_for_a_motion_beyond_them(fake, tmp_path):
    beyond = there_and_back({ELBOW: -0.5})  # elbow from 0.35 rad to -0.15: past straight
    with pytest.raises(Refused, match="physics check"):
        play_hw(beyond, "/dev/no-such-port")  # refused before the port is touched
    bus_process = fake()
    config = default_config()
    with Bus(config, bus_process.path) as bus:
        result = stream(beyond, bus, config, end="rest", torque_off_at_end=True)
    assert result.completed and result.clamped > 0
    lo, hi = limit_ticks()
    goals = np.array([in_order(w) for w in bus_process.goal_writes()])
    assert len(goals) == result.cycles
    assert (goals >= lo).all() and (goals <= hi).all()
    assert goals[:, ELBOW].min() == lo[ELBOW]  # it went as far as the range allows, no further
    # then the move to rest, and torque off as asked
    assert np.abs(goals[-1] - ticks(load_arm().rest_pose())).max() <= 1
    assert result.safe_state == "torque_off" and "torque off" in result.reason
    assert set(bus_process.registers(TORQUE, 1).values()) == {0}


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
def test_fault_ends_in_the_stated_safe_state_within_the_period(fake, tmp_path, motion, args,
                                                                 kind, words, silent, limp):
    bus_process = fake(*args)
    log = tmp_path / "run.jsonl"
    result = play_hw(motion, bus_process.path, log=log)
    assert (result.completed, result.exit_status, result.fault) == (False, 1, kind)
    assert result.safe_state == "hold"
    assert result.reason.startswith("stopped: ") and "\n" not in result.reason
    for w in words:
        assert w in result.reason
    cycles, summary = run_log(log)
    assert cycles[-1]["fault"] == kind and summary["reason"] == result.reason
    # the next goal write after the faulty cycle is the hold (goal = present), and the last
    writes = bus_process.goal_writes()
    assert len(writes) == result.cycles + 1
    answering = [i for i in IDS if i not in silent]
    hold = dict(zip(IDS, result.final_goal, strict=True))
    assert writes[-1] == {i: hold[i] for i in answering}
    torque = bus_process.registers(TORQUE, 1)
    goal = bus_process.registers(GOAL, 4, answering)
    for i in IDS:
        expected_torque = None if i in silent else 0 if i in limp else 1
        assert torque[i] == expected_torque, (i, torque[i])
    assert goal == {i: hold[i] for i in answering}
    assert_still(bus_process, [i for i in answering if i not in limp])


def test_tracking_error_beyond_the_limit_turns_torque_off_when_configured(fake, tmp_path,
                                                                          motion):
    toml = tmp_path / "arm.toml"
    text = (REPO / "hw" / "arm9.toml").read_text()
    toml.write_text(text.replace('safe_state = "hold"', 'safe_state = "torque_off"')
                    .replace("tracking_error_limit = 0.35", "tracking_error_limit = 0.03"))
    bus_process = fake()
    log = tmp_path / "run.jsonl"
    result = play_hw(motion, bus_process.path, config_path=toml, log=log)
    assert (result.exit_status, result.fault, result.safe_state) == (1, "tracking", "torque_off")
    assert "exceeds 0.030 rad" in result.reason and "torque off on all servos" in result.reason
    cycles, _ = run_log(log)
    errors = [[e for e in c["error"] if e is not None] for c in cycles]
    assert max(errors[-1]) > 0.03 and all(max(e) <= 0.03 for e in errors[:-1])
    assert set(bus_process.registers(TORQUE, 1).values()) == {0}
    # torque off came right after the faulty cycle's goals: no goal after it
    wire = bus_process.wire()
    last_goal = max(i for i, e in enumerate(wire) if e.get("addr") == GOAL)
    off = [i for i, e in enumerate(wire) if e.get("addr") == TORQUE and e["inst"] == "sync_write"]
    assert off and off[0] > last_goal


def test_ctrl_c_holds_position_then_reports_130(fake, motion):
    bus_process = fake()

    def progress(p):
        if p.phase == "play" and p.t >= 0.3:
            raise KeyboardInterrupt

    result = play_hw(motion, bus_process.path, progress=progress)
    assert (result.exit_status, result.fault, result.safe_state) == (130, "interrupted", "hold")
    assert "interrupted (Ctrl-C) at t=0.30 s" in result.reason
    assert "all servos holding position" in result.reason
    assert bus_process.registers(GOAL, 4) == dict(zip(IDS, result.final_goal, strict=True))
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert_still(bus_process, IDS)


# ---- the command in another process ---------------------------------------------------------


def start_command(bus_process, tmp_path: Path, motion: Trajectory):
    path = tmp_path / "motion.json"
    write_trajectory(motion, path)
    log = tmp_path / "run.jsonl"
    hold_now(bus_process)
    proc = subprocess.Popen([sys.executable, "-m", "hw.cli", "play", "neutral", str(path),
                             "--port", bus_process.path, "--log", str(log)], cwd=REPO,
                            env=env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
    wait_for_phase(log, "play", proc)
    return proc, log


@pytest.mark.parametrize("sig, status, words", [
    (signal.SIGINT, 130, "stopped: interrupted (Ctrl-C)"),
    (signal.SIGTERM, 143, "stopped: terminated (SIGTERM)"),
], ids=["sigint", "sigterm"])
def test_signal_to_the_command_holds_position_then_exits(fake, tmp_path, motion, sig, status,
                                                         words):
    bus_process = fake()
    proc, log = start_command(bus_process, tmp_path, motion)
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == status, err
    assert words in out and "all servos holding position" in out
    _, summary = run_log(log)
    assert summary["exit_status"] == status and summary["safe_state"] == "hold"
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert bus_process.registers(GOAL, 4) == dict(zip(IDS, summary["final_goal"], strict=True))


def test_host_killed_mid_stream_leaves_the_servos_stopped_by_their_watchdog(fake, tmp_path,
                                                                           motion):
    bus_process = fake()
    proc, _ = start_command(bus_process, tmp_path, motion)
    proc.kill()
    proc.communicate(timeout=10)
    time.sleep(0.6)  # 3 × the 200 ms watchdog, without a packet that would feed it
    assert set(bus_process.registers(WATCHDOG, 1).values()) == {0xFF}
    assert set(bus_process.registers(TORQUE, 1).values()) == {1}
    assert_still(bus_process, IDS)


# ---- refusals -------------------------------------------------------------------------------


def test_motions_that_are_not_checked_feasible_are_refused_before_the_bus():
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, 0.3, 31)
    fling = Trajectory(t, rest + np.outer(np.sin(np.pi * t / 0.6) ** 2, np.eye(9)[ABD]) * 1.5)
    with pytest.raises(Refused, match="physics check"):
        play_hw(fling, "/dev/no-such-port")
    prepared = prepare(fling, None)
    assert prepared.playable is None
    with pytest.raises(Refused, match="failed the physics check"):
        play_hw(prepared, "/dev/no-such-port")


def test_soft_start_from_outside_the_joint_ranges_is_refused_and_nothing_moves(fake, tmp_path,
                                                                             motion):
    # this map reads the sternum 400 ticks (0.61 rad) lower than it is: below its range
    config = config_with(tmp_path, joints__sternum_flex__offset=400)
    bus_process = fake()
    with Bus(config, bus_process.path) as bus, pytest.raises(Refused) as e:
        stream(motion, bus, config)
    message = e.value.message
    assert "soft start" in message and "sternum_flex" in message and "nothing moved" in message
    present = bus_process.registers(132, 4)
    for write in bus_process.goal_writes():  # at most the hold: goal = present, sternum left be
        assert 1 not in write
        assert all(abs(v - present[i]) <= 3 for i, v in write.items())


def test_play_command_refuses_an_infeasible_motion_and_names_a_bad_port(tmp_path, motion,
                                                                         capsys):
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, 0.3, 31)
    fling = Trajectory(t, rest + np.outer(np.sin(np.pi * t / 0.6) ** 2, np.eye(9)[ABD]) * 1.5)
    write_trajectory(fling, tmp_path / "fling.json")
    write_trajectory(motion, tmp_path / "fine.json")
    port = str(tmp_path / "no-such-port")
    assert cli.main(["play", "neutral", str(tmp_path / "fling.json"), "--port", port]) == 1
    out = capsys.readouterr().out
    assert "refused:" in out and "nothing was sent" in out
    assert cli.main(["play", "neutral", str(tmp_path / "fine.json"), "--port", port]) == 2
    err = capsys.readouterr().err
    assert "no-such-port" in err and "cannot open the serial port" in err
