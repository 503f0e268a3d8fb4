"""`styler check` and `styler play --sim` end to end, as a new user runs them."""

import json
import os
import subprocess
import sys

import imageio.v3 as iio
import numpy as np
import pytest
from conftest import keyed_motion

from styler.cli import main
from styler.motion.files import write_trajectory
from styler.robot.arm import JOINTS, load_arm

KEYS = {"feasible", "joints", "violations"}
JOINT_KEYS = {"name", "peak_torque", "peak_torque_time", "worst_torque", "worst_torque_limit",
              "worst_torque_time", "rms_torque", "peak_velocity", "velocity_limit",
              "min_limit_margin", "tracking_rmse"}


def run(argv, capsys):
    try:
        code = main([str(a) for a in argv])
    except SystemExit as e:
        code = e.code
    out = capsys.readouterr()
    return code, out.out, out.err


def test_check_json_for_a_shipped_pair(capsys):
    """angry knock at intensity 1 is feasible as is (docs/library.md)."""
    code, out, _ = run(["check", "angry", "knock", "--json"], capsys)
    doc = json.loads(out)
    assert set(doc) >= KEYS
    assert code == 0 and doc["feasible"] is True and doc["violations"] == []
    assert [j["name"] for j in doc["joints"]] == list(JOINTS)
    for j in doc["joints"]:
        assert set(j) >= JOINT_KEYS
        assert j["peak_velocity"] <= j["velocity_limit"]
        assert j["worst_torque"] <= j["worst_torque_limit"]
        assert j["peak_torque"] >= j["worst_torque"]


def test_check_exit_code_is_the_verdict_known_by_construction(tmp_path, capsys):
    """A gesture file turning the wrist 0.5 rad in 1 s exits 0; the same move taken 0.1 rad past
    wrist_pron's upper limit exits 1, with that limit as its only kind of violation."""
    upper = load_arm().upper[JOINTS.index("wrist_pron")]
    for name, peak, expected in [("inside", 0.5, 0), ("beyond", upper + 0.1, 1)]:
        path = write_trajectory(keyed_motion([{}, {"wrist_pron": peak}, {}], [0.0, 1.0, 2.0]),
                                tmp_path / f"{name}.json")
        code, out, _ = run(["check", "neutral", path, "--json"], capsys)
        doc = json.loads(out)
        assert code == expected, (name, doc["violations"])
        if expected == 0:
            assert doc["feasible"] is True and doc["violations"] == []
        else:
            assert doc["feasible"] is False
            assert {(v["kind"], v["joint"]) for v in doc["violations"]} == {("limit", "wrist_pron")}
            assert max(v["value"] for v in doc["violations"]) == pytest.approx(upper + 0.1,
                                                                               abs=1e-6)


def test_infeasible_is_exit_1_and_fix_repairs_it(capsys):
    code, out, _ = run(["check", "angry", "wave", "--intensity", "1.5", "--json"], capsys)
    doc = json.loads(out)
    assert code == 1 and not doc["feasible"] and doc["violations"]
    assert {"kind", "joint", "time", "value", "limit"} <= set(doc["violations"][0])
    code, out, _ = run(["check", "angry", "wave", "--intensity", "1.5", "--json", "--fix"],
                       capsys)
    doc = json.loads(out)
    assert code == 0 and doc["feasible"] and doc["repair"]["slowdown"] > 1.0


def test_play_refuses_an_infeasible_motion(capsys):
    code, out, _ = run(["play", "angry", "wave", "--sim", "--intensity", "1.5"], capsys)
    assert code == 1 and "refused" in out and "played in simulation" not in out


def test_play_sim_records_a_video(tmp_path, capsys):
    out_file = tmp_path / "knock.gif"
    code, out, _ = run(["play", "sad", "knock", "--sim", "--record", out_file, "--ghost",
                        "--fps", "10"], capsys)
    assert code == 0 and "played in simulation" in out
    frames = iio.imread(out_file, index=None)
    assert len(frames) >= 40  # 10 fps over a sad knock of more than 4 s
    assert np.std(frames[len(frames) // 2].astype(float)) > 10  # not blank


def test_bad_input_for_check_and_play(capsys):
    for argv, needle in [(["check", "angry", "nope"], "unknown gesture"),
                         (["check", "furious", "knock"], "unknown emotion"),
                         (["check", "angry", "knock", "--derate", "3"], "derate"),
                         (["play", "angry", "knock"], "--sim"),
                         (["play", "angry", "knock", "--sim", "--record", "x.avi"], "x.avi")]:
        code, _, err = run(argv, capsys)
        assert code == 2 and needle in err and len(err.strip().splitlines()) == 1, (argv, err)


@pytest.mark.skipif(sys.platform != "linux", reason="uses the installed console script")
def test_main_job_from_the_command_line():
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    p = subprocess.run([sys.executable, "-m", "styler.cli", "play", "angry", "knock", "--sim"],
                       capture_output=True, text=True, env=env)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "feasible" in p.stdout and "played in simulation" in p.stdout
