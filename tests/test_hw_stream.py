"""hw.stream against the fake bus in another process: what reaches the wire, the joint ranges,
Ctrl-C, refusals. The `styler play --hw` command itself, with every fault and signal, is in
test_cli_hw.py; both share the helpers here."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")

from test_hw_bus import (
    GOAL,
    TICKS_PER_RAD,
    TORQUE,
    config_with,
    fake_servos,
    limit_ticks,
    ticks,
)

from hw.bus import Bus
from hw.config import default_config
from hw.stream import Refused, checked_trajectory, play_hw, stream
from styler.cli import main
from styler.library.prepare import Infeasible, prepare
from styler.motion.files import write_trajectory
from styler.motion.trajectory import Trajectory
from styler.physics.check import check
from styler.robot.arm import JOINTS, load_arm
from styler.runtime import play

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


def small_raise() -> Trajectory:
    """A small sideways raise with a forearm turn, 1.2 s, that passes the physics check."""
    traj = there_and_back({ABD: 0.3, PRON: 0.4})
    assert check(traj).feasible
    return traj


@pytest.fixture(scope="module")
def motion() -> Trajectory:
    return small_raise()


def raise_and_stay(abd: float = 0.5, pron: float = 0.4) -> Trajectory:
    """The arm `abd` rad out sideways with the forearm turned by `pron`, a 1.2 s min-jerk move
    from rest that ends there, away from the rest pose (it passes the physics check)."""
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, 1.2, 121)
    u = t / 1.2
    delta = np.zeros(len(JOINTS))
    delta[ABD], delta[PRON] = abd, pron
    traj = Trajectory(t, rest + (u**3 * (10 - 15 * u + 6 * u**2))[:, None] * delta,
                      metadata={"name": "raise and stay"})
    assert check(traj).feasible
    return traj


def sideways_fling() -> Trajectory:
    """A 0.3 s fling of the arm sideways by 1.5 rad: far beyond the servos, never feasible."""
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, 0.3, 31)
    return Trajectory(t, rest + np.outer(np.sin(np.pi * t / 0.6) ** 2, np.eye(9)[ABD]) * 1.5)


def run_log(path: Path) -> tuple[list[dict], dict]:
    lines = [json.loads(line) for line in path.read_text().splitlines()]
    assert "summary" in lines[-1]
    return lines[:-1], lines[-1]["summary"]


def in_order(write: dict[int, int]) -> list[int]:
    return [write[i] for i in IDS]


def assert_still(bus_process, ids) -> None:
    first, second = bus_process.settled_positions(ids)
    for i in ids:
        assert abs(first[i] - second[i]) <= 2, (i, first[i], second[i])


def assert_on_rate_grid(play: list[dict], trajectory: Trajectory, rate: float,
                        skipped: int) -> None:
    """The play phase's logged goals are the trajectory at k/rate, from 0 to its end (the last
    one at the very end; slots skipped after an overrun aside, the first one included),
    converted to ticks within one tick."""
    t = np.array([c["t"] for c in play])
    k = t[:-1] * rate
    np.testing.assert_allclose(k, np.round(k), atol=1e-6)
    slots = math.ceil(trajectory.duration * rate - 1e-9) + 1  # k = 0 .. slots-1, the last clipped
    grid = np.append(np.round(k), slots - 1)
    assert grid[0] >= 0 and np.all(np.diff(grid) >= 1)
    assert slots - len(play) <= skipped  # every slot not played was a skip, counted as one
    assert t[-1] == pytest.approx(trajectory.duration)
    goals = np.array([c["goal"] for c in play])
    assert np.abs(goals - ticks(trajectory.at(trajectory.times[0] + t))).max() <= 1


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
    assert_on_rate_grid(play, motion, RATE, result.skipped)

    # the soft start began where the arm was and crept to the first pose
    soft = np.array([c["goal"] for c in cycles if c["phase"] == "soft_start"])
    assert np.abs(soft[0] - cycles[0]["present"]).max() <= 5
    assert np.abs(soft[-1] - ticks(motion.positions[0])).max() <= 1
    slots = np.diff([round(c["t"] * RATE) for c in cycles if c["phase"] == "soft_start"])
    step = np.abs(np.diff(soft, axis=0)).max(axis=1)  # per logged cycle; skips span slots
    assert np.all(step <= slots * 0.3 / RATE * TICKS_PER_RAD + 1)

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


def test_an_infeasible_move_to_rest_is_refused_before_anything_moves(fake):
    # at 50 rad/s the move back to rest is far beyond the servos: its check must refuse it
    bus_process = fake()
    config = default_config()
    with Bus(config, bus_process.path) as bus, pytest.raises(Refused) as e:
        stream(raise_and_stay(), bus, config, end="rest", soft_start_speed=50.0)
    message = e.value.message
    assert message.startswith("the move to rest is not feasible: ") and "nothing moved" in message
    assert not e.value.report.feasible
    assert len(bus_process.goal_writes()) <= 1  # the hold (goal = present), no streamed goal


# ---- Ctrl-C -----------------------------------------------------------------------------------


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


# ---- refusals -------------------------------------------------------------------------------


def test_motions_that_are_not_checked_feasible_are_refused_before_the_bus():
    fling = sideways_fling()
    with pytest.raises(Refused, match="physics check"):
        play_hw(fling, "/dev/no-such-port")
    prepared = prepare(fling, None)
    assert prepared.playable is None
    with pytest.raises(Refused, match="failed the physics check"):  # an infeasible report
        play_hw(fling, "/dev/no-such-port", report=prepared.report)  # is no pass: checked again
    with pytest.raises(Infeasible):
        play(prepared, "hw", port="/dev/no-such-port")


def test_a_report_made_without_the_simulation_is_no_pass_for_the_servos():
    """`--no-sim` skips the tracking check: its feasible report is checked again, with the
    simulation, before a bus is opened (angry knock at 5 Hz passes without it, not with it)."""
    from styler.library import Library
    from styler.physics.check import CheckLimits

    knock = Library().style("knock", "angry")
    fast = check(knock, limits=CheckLimits(control_rate=5.0, simulate=False))
    assert fast.feasible and fast.control_rate is None
    with pytest.raises(Refused, match=r"failed the physics check.*tracking"):
        play_hw(knock, "/dev/no-such-port", report=fast, rate=5.0)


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
    fling = sideways_fling()
    write_trajectory(fling, tmp_path / "fling.json")
    write_trajectory(motion, tmp_path / "fine.json")
    master, slave = os.openpty()  # a port that exists, with nothing behind it
    try:
        port = os.ttyname(slave)
        assert main(["play", "neutral", str(tmp_path / "fling.json"), "--hw", "--port",
                     port]) == 1
    finally:
        os.close(master)
        os.close(slave)
    out = capsys.readouterr().out
    assert "refused:" in out and "nothing was sent" in out
    port = str(tmp_path / "no-such-port")
    assert main(["play", "neutral", str(tmp_path / "fine.json"), "--hw", "--port", port]) == 2
    err = capsys.readouterr().err
    assert "no-such-port" in err and "cannot open the serial port" in err


def test_a_trajectory_that_ends_moving_is_eased_to_rest_before_it_is_checked():
    """Given straight to the hardware layer (not through prepare), a motion whose elbow still
    moves at 1 rad/s at its end: what is checked and streamed comes to rest (the servos would
    otherwise be stopped dead by the hold after it)."""
    rest = load_arm().rest_pose()
    t = np.linspace(0.0, 1.0, 101)
    moving = rest + np.outer(0.5 * t**2, np.eye(len(JOINTS))[JOINTS.index("elbow_flex")])
    motion = Trajectory(t, moving)
    streamed = checked_trajectory(motion, RATE)
    q, dt = streamed.positions, 1.0 / RATE
    assert np.abs(3 * q[-1] - 4 * q[-2] + q[-3]).max() / (2 * dt) < 1e-6  # at rest
    assert np.allclose(q[[0, -1]], moving[[0, -1]])
    still = small_raise()  # at rest at both ends: streamed as given, with its own report
    assert checked_trajectory(still, RATE, check(still)) is still
