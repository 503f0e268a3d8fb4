"""The command line: end to end on files, and one clear line (exit 2) for every bad input."""

import argparse
import json
import subprocess
import sys

import numpy as np
import pytest
from conftest import keyed_motion, run_cli, swing

from styler.cli import main
from styler.motion.files import read_trajectory, write_trajectory
from styler.style.transform_file import read_transform

KEYS = [0.0, 0.8, 1.3, 1.8, 2.3, 3.2]


@pytest.fixture()
def takes(tmp_path):
    neutral = write_trajectory(swing(KEYS), tmp_path / "neutral.csv")
    slow = write_trajectory(swing([1.4 * k for k in KEYS]), tmp_path / "slow.json")
    gesture = write_trajectory(
        keyed_motion([{}, {"shoulder_flex": 1.0, "elbow_flex": 1.0}, {}], [0.0, 1.0, 2.0]),
        tmp_path / "gesture.csv")
    return tmp_path, neutral, slow, gesture


run = run_cli


def test_learn_then_apply(takes, capsys):
    tmp, neutral, slow, gesture = takes
    code, out, _ = run(["learn", neutral, slow, "-o", tmp / "slow_t.json", "--name", "slow",
                        "--attribution", "synthetic", "--license", "CC0"], capsys)
    assert code == 0 and "duration ratio 1.40" in out
    t = read_transform(tmp / "slow_t.json")
    assert t.provenance.attribution == "synthetic" and t.provenance.license == "CC0"
    assert [s.role for s in t.provenance.sources] == ["neutral", "emotional"]
    assert len(t.provenance.sources[0].sha256) == 64
    code, out, _ = run(["apply", tmp / "slow_t.json", gesture, "-o", tmp / "styled.csv",
                        "--rate", "50", "--method", "paper"], capsys)
    assert code == 0
    styled = read_trajectory(tmp / "styled.csv")
    assert styled.duration == pytest.approx(1.4 * 2.0, rel=0.02)
    assert styled.rate == pytest.approx(50, rel=0.02)
    code, _, _ = run(["apply", tmp / "slow_t.json", gesture, "-o", tmp / "half.json",
                      "--intensity", "0.5", "--parts", "speed", "--speed-mode", "replace",
                      "--method", "paper"],
                     capsys)
    assert code == 0
    half = read_trajectory(tmp / "half.json")
    assert half.duration == pytest.approx(np.sqrt(1.4) * 2.0, rel=0.02)


def test_plot_writes_a_png(takes, capsys):
    tmp, neutral, slow, gesture = takes
    run(["learn", neutral, slow, "-o", tmp / "slow_t.json"], capsys)
    code, _, _ = run(["plot", tmp / "slow_t.json", gesture, "-o", tmp / "fig.png",
                      "--reference", slow], capsys)
    assert code == 0
    assert (tmp / "fig.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_neutral_emotion_is_the_identity(takes, capsys):
    tmp, _, _, gesture = takes
    assert run(["apply", "neutral", gesture, "-o", tmp / "same.csv"], capsys)[0] == 0
    assert np.allclose(read_trajectory(tmp / "same.csv").positions,
                       read_trajectory(gesture).positions, atol=1e-8)


def bad_cases(tmp, neutral, slow, gesture):
    (tmp / "broken.json").write_text("{")
    (tmp / "deg.csv").write_text("time,sternum_flex,sternum_twist,shoulder_flex,shoulder_abd,"
                                 "shoulder_rot,elbow_flex,wrist_pron,wrist_flex,wrist_dev\n"
                                 "0,0,0,0,0,0,90,0,0,0\n1,0,0,0,0,0,95,0,0,0\n")
    t = tmp / "t.json"
    return [
        (["learn", tmp / "missing.bvh", slow, "-o", t], "missing.bvh"),
        (["learn", tmp / "broken.json", slow, "-o", t], "broken.json"),
        (["learn", tmp / "deg.csv", slow, "-o", t], "elbow_flex"),
        (["learn", neutral, slow, "-o", tmp / "t.txt"], "t.txt"),
        (["apply", "no-such-emotion", gesture, "-o", tmp / "o.csv"], "unknown emotion"),
        (["apply", "neutral", "no-such-gesture", "-o", tmp / "o.csv"], "unknown gesture"),
        (["apply", "neutral", gesture, "-o", tmp / "o.csv", "--intensity", "5"], "intensity"),
        (["apply", "neutral", gesture, "-o", tmp / "o.csv", "--parts", "color"], "part"),
        (["apply", "neutral", gesture, "-o", tmp / "o.csv", "--parts", ","], "at least one part"),
        (["apply", "neutral", gesture, "-o", tmp / "o.xlsx"], "o.xlsx"),
        (["apply", tmp / "broken.json", gesture, "-o", tmp / "o.csv"], "broken.json"),
        (["import-bvh", tmp / "missing.bvh", "-o", tmp / "o.csv"], "missing.bvh"),
        (["plot", "neutral", gesture, "-o", tmp / "p.png", "--joints", "knee"], "knee"),
        (["plot", "neutral", gesture, "-o", tmp / "p.jpg"], "p.jpg"),
        (["apply", "neutral", gesture], "required"),
        (["frobnicate"], "invalid choice"),
    ]


def test_every_bad_input_is_one_line_exit_2(takes, capsys):
    tmp = takes[0]
    for argv, needle in bad_cases(*takes):
        code, _, err = run(argv, capsys)
        assert code == 2, argv
        assert needle in err, (argv, err)
        assert len(err.strip().splitlines()) == 1, err
        assert "Traceback" not in err
    assert not (tmp / "o.csv").exists() and not (tmp / "t.json").exists()


def test_console_script_exit_status_and_no_traceback(takes):
    tmp, _, _, gesture = takes
    cmd = [sys.executable, "-m", "styler.cli", "apply", "neutral", gesture, "-o",
           str(tmp / "o.csv"), "--intensity", "nan"]
    p = subprocess.run(cmd, capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr and "intensity" in p.stderr
    p = subprocess.run([*cmd, "--debug"], capture_output=True, text=True)
    assert p.returncode != 0 and "Traceback" in p.stderr


def test_every_command_has_help_with_an_example(capsys):
    from styler.cli.main import build_parser

    parser = build_parser()
    commands = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    assert "fake-bus" in commands.choices and "servos" in commands.choices
    for command in [*commands.choices, "servos scan"]:
        with pytest.raises(SystemExit) as e:
            main([*command.split(), "--help"])
        assert e.value.code == 0
        assert "example: styler" in capsys.readouterr().out, command


def test_version(capsys):
    with pytest.raises(SystemExit):
        main(["--version"])
    assert capsys.readouterr().out.startswith("styler 0.")


def test_list_json_is_machine_readable(capsys):
    code, out, _ = run(["list", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and "neutral" in doc["emotions"]


def test_learn_warns_about_a_suspicious_pair_and_still_writes_it(takes, capsys):
    tmp, neutral, slow, _ = takes
    sad = write_trajectory(read_trajectory(slow), tmp / "wave_sad.csv")  # swapped: the slow
    normal = write_trajectory(read_trajectory(neutral), tmp / "wave_normal.csv")  # one is sad
    code, out, err = run(["learn", sad, normal, "-o", tmp / "sad.json"], capsys)
    assert code == 0 and (tmp / "sad.json").exists() and "duration ratio 0.71" in out
    lines = err.splitlines()
    assert len(lines) == 2 and all(w.startswith("styler: warning: ") for w in lines), err
    assert "file name says neutral (wave_normal.csv)" in lines[0]
    assert "the 'emotional' take is 1.4× faster than the 'neutral' one" in lines[1]
    code, _, err = run(["learn", normal, sad, "-o", tmp / "sad.json"], capsys)
    assert code == 0 and err == ""


def test_learn_from_a_left_hand_capture_says_use_side_left(tmp_path, capsys):
    from conftest import mocap_dir

    data = mocap_dir()
    pair = [next(data.rglob(f"dataset-2_raise-up-left-hand_{s}_001.bvh"))
            for s in ("normal", "elderly")]
    code, _, err = run(["learn", *pair, "-o", tmp_path / "elderly.json"], capsys)
    assert code == 0 and err.startswith("styler: warning: the right arm barely moves")
    assert err.endswith("use --side left\n") and err.count("\n") == 1
    code, _, err = run(["learn", *pair, "-o", tmp_path / "elderly.json", "--side", "left"],
                       capsys)
    assert code == 0 and err == ""
