"""The library API, the committed feasibility matrix and `styler matrix` on a small library."""

import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import run_cli

from styler.errors import InputError
from styler.library import Library, catalog, feasibility
from styler.library.prepare import Infeasible
from styler.resources import data_dir, emotions_dir
from styler.runtime import play
from styler.style.transform_file import read_transform


def test_names_and_helpful_errors():
    lib = Library()
    assert {"knock", "drink", "wave", "point", "beckon", "offer", "cheer", "bow", "think",
            "idle"} <= set(lib.gesture_names())
    assert {"neutral", "angry", "sad", "happy", "tired", "proud", "not-confident", "excited",
            "elderly"} <= set(lib.emotion_names())
    with pytest.raises(InputError) as e:
        lib.gesture("knok")
    assert "knock" in str(e.value) and "drink" in str(e.value)
    with pytest.raises(InputError) as e:
        lib.emotion("angy")
    assert "angry" in str(e.value)


def test_style_check_play_by_name():
    lib = Library()
    knock = lib.gesture("knock")
    assert lib.gesture("knock") is knock  # compiled gestures are cached
    sad = lib.style("knock", "sad")
    assert sad.duration > knock.duration  # sad is slower
    blended = lib.style("knock", "sad@0.5+angry@0.5")
    assert np.all(np.isfinite(blended.positions))
    prepared = lib.check("knock", "sad")
    assert prepared.feasible and prepared.playable is prepared.styled
    sim = play(prepared, backend="sim")
    assert sim.qpos.shape[1] == 9
    with pytest.raises(Infeasible):
        play(lib.check("knock", "excited", 2.0), backend="sim")
    import styler

    assert styler.Infeasible is Infeasible and isinstance(prepared, styler.Prepared)
    with pytest.raises(InputError, match="backend"):
        play(prepared, backend="cloud")


def _end_speeds(motion) -> tuple[float, float]:
    """The fastest joint's velocity at the first and at the last frame (one-sided, 2nd order)."""
    q, dt = motion.positions, motion.times[1] - motion.times[0]
    return (float(np.abs(-3 * q[0] + 4 * q[1] - q[2]).max() / (2 * dt)),
            float(np.abs(3 * q[-1] - 4 * q[-2] + q[-3]).max() / (2 * dt)))


def test_what_is_played_starts_and_ends_at_rest():
    """Sharpening the detail leaves a styled offer moving at its ends (0.3 rad/s), where the
    servos hold still before and after it: the prepared motion is eased to rest there."""
    lib = Library()
    assert max(_end_speeds(lib.gesture("offer"))) < 0.01
    assert min(_end_speeds(lib.style("offer", "angry"))) > 0.1  # what this test is about
    prepared = lib.check("offer", "angry")
    assert prepared.feasible and max(_end_speeds(prepared.playable)) < 1e-6
    styled = lib.style("offer", "angry")
    assert np.allclose(prepared.playable.positions[[0, -1]], styled.positions[[0, -1]])


def test_api_arguments_of_the_wrong_kind_are_named_not_tracebacks(tmp_path):
    lib = Library()
    prepared = lib.check("knock", "sad")
    for call, field, words in [
        (lambda: lib.gesture(None), "gesture", "not null"),
        (lambda: lib.gesture(3), "gesture", "not 3"),
        (lambda: lib.emotion(None), "emotion", "not null"),
        (lambda: lib.style("knock", 3), "emotion", "not 3"),
        (lambda: lib.check("knock", fix="no"), "fix", "True or False"),
        (lambda: Library(gesture_dirs=[tmp_path / "none"]), "gesture_dirs", "not a folder"),
        (lambda: play(lib.gesture("knock")), "prepared", "checked before it plays"),
        (lambda: play(prepared, "sim", bogus=1), "bogus", "no option 'bogus'"),
        (lambda: play(prepared, "hw", rate=float("nan")), "rate", "Hz for the servos"),
    ]:
        with pytest.raises(InputError, match=words) as e:
            call()
        assert e.value.field == field


def test_a_folder_given_as_one_path_is_one_folder_and_a_trajectory_its_own_gesture(tmp_path):
    (tmp_path / "swing.json").write_text((data_dir("trajectories") / "gestures" / "wave.json")
                                         .read_text())
    lib = Library(gesture_dirs=str(tmp_path))  # not a folder per character
    assert lib.gesture_dirs == (tmp_path,) and lib.gesture_names()[0] == "swing"
    knock = lib.gesture("knock")
    assert np.array_equal(lib.style(knock, "angry").positions,
                          lib.style("knock", "angry").positions)


def test_user_folders_come_first(tmp_path):
    gestures = tmp_path / "g"
    gestures.mkdir()
    src = data_dir("trajectories") / "gestures" / "wave.json"
    (gestures / "knock.json").write_text(src.read_text())  # a user "knock" that waves
    lib = Library(gesture_dirs=(gestures,))
    assert lib.gesture("knock").metadata["name"] == "wave"


def test_every_emotion_file_validates_and_names_its_data():
    for path in sorted(emotions_dir().glob("*.json")):
        if path.stem == "recipes":
            continue
        t = read_transform(path)
        assert t.name == path.stem
        assert "Bandai Namco" in t.provenance.attribution and "NC" in t.provenance.license
        sources = t.provenance.sources  # every pair of its style: neutral, emotional, ...
        assert len(sources) >= 2 and len(sources) % 2 == 0
        assert [s.role for s in sources] == ["neutral", "emotional"] * (len(sources) // 2)
        assert all(len(s.sha256) == 64 for s in sources)


@pytest.fixture(scope="module")
def cells():
    return feasibility.matrix()


def test_the_committed_matrix_is_in_sync(cells):
    committed = (data_dir("models").parent / "docs" / "library.md").read_text()
    assert committed.strip() == feasibility.markdown(cells).strip()


def test_nothing_is_infeasible_even_after_repair(cells):
    assert [c for c in cells if c.verdict == "no"] == []


# ---- `styler matrix` on a small library --------------------------------------------------------


def elbow_swing(folder, name: str, half: float) -> None:
    """A gesture: rest, the elbow 1.2 rad up in `half` s, back to rest in `half` s."""
    keyframes = [{"t": 0.0, "pose": "rest"}, {"t": half, "pose": {"elbow_flex": 1.2}},
                 {"t": 2 * half, "pose": "rest"}]
    (folder / f"{name}.json").write_text(json.dumps({
        "format": "styler.gesture", "version": 1, "name": name, "rate": 100,
        "description": f"the elbow up and back in {2 * half:g} s", "interpolation": "minjerk",
        "keyframes": keyframes}))


@pytest.fixture
def small_library(tmp_path, monkeypatch):
    """The built-in library replaced by one emotion (angry) and elbow swings of three speeds:
    calm (feasible as is), brisk (about 1.3× too fast at intensity 1) and rush (about 2.2×)."""
    gestures, emotions = tmp_path / "gestures", tmp_path / "emotions"
    gestures.mkdir()
    emotions.mkdir()
    (emotions / "angry.json").write_text((emotions_dir() / "angry.json").read_text())
    for name, half in (("calm", 1.0), ("brisk", 0.22), ("rush", 0.12)):
        elbow_swing(gestures, name, half)
    monkeypatch.setattr(catalog, "gestures_dir", lambda: gestures)  # the matrix's only inputs
    monkeypatch.setattr(catalog, "emotions_dir", lambda: emotions)
    return gestures


def matrix_table(text: str, intensity: float) -> dict[str, str]:
    """gesture → the angry cell's label in the table of one intensity."""
    section = text.split(f"## Intensity {intensity:g}\n")[1].split("\n## ")[0]
    rows = [line.split("|") for line in section.splitlines() if line.startswith("| ")][1:]
    return {row[1].strip(): row[2].strip() for row in rows}


def slowdown(label: str) -> float:
    match = re.fullmatch(r"fix: (\d+\.\d+)× slower", label)
    assert match, label
    return float(match.group(1))


def test_matrix_command_exits_1_only_for_a_pair_beyond_a_1_5x_slow_down(small_library, tmp_path,
                                                                        capsys):
    (small_library / "rush.json").rename(tmp_path / "rush.json")
    code, out, _ = run_cli(["matrix", "--workers", "1"], capsys)
    assert code == 0, out
    at_one = matrix_table(out, 1.0)
    assert list(at_one) == ["brisk", "calm"] and at_one["calm"] == "ok"
    assert 1.0 < slowdown(at_one["brisk"]) <= feasibility.MAX_SLOWDOWN_AT_ONE  # fixed, allowed
    assert "at intensity 1.0, 0 pairs need more than a 1.5× slow-down" in out

    (tmp_path / "rush.json").rename(small_library / "rush.json")
    output = tmp_path / "library.md"
    code, out, _ = run_cli(["matrix", "--workers", "1", "-o", output], capsys)
    assert code == 1 and out.strip() == f"{output}: written"
    text = output.read_text()
    at_one = matrix_table(text, 1.0)
    assert list(at_one) == ["brisk", "calm", "rush"]
    assert slowdown(at_one["rush"]) > feasibility.MAX_SLOWDOWN_AT_ONE
    assert "at intensity 1.0, 1 pairs need more than a 1.5× slow-down" in text
    assert slowdown(matrix_table(text, 1.5)["brisk"]) <= feasibility.MAX_SLOWDOWN_AT_ONE


def test_only_intensity_1_counts_and_only_a_slow_down_of_at_most_1_5x():
    def at(intensity, verdict, slowdown=1.0, after=None):
        return feasibility.Cell("g", "e", intensity, verdict, slowdown,
                                intensity if after is None and verdict == "fixed" else after)

    assert feasibility.acceptable(at(1.0, "ok"))
    assert feasibility.acceptable(at(1.0, "fixed", 1.5))
    assert not feasibility.acceptable(at(1.0, "fixed", 1.51))
    assert not feasibility.acceptable(at(1.0, "fixed", 1.0, after=0.9))  # a lower intensity
    assert not feasibility.acceptable(at(1.0, "no"))
    assert feasibility.acceptable(at(1.5, "no")) and feasibility.acceptable(at(0.5, "no"))


def test_a_matrix_interrupted_kills_its_workers_at_once(tmp_path, monkeypatch):
    """Ctrl-C (here: the progress callback's KeyboardInterrupt at the first cell) ends the
    matrix without computing the cells still to come: the workers are killed, not waited on."""
    import multiprocessing
    import time

    log = tmp_path / "cells"

    def slow_cell(gesture, emotion, intensity, library):  # in the workers (forked)
        with log.open("a") as f:
            f.write(f"{gesture} {emotion} {intensity}\n")
        time.sleep(0.05)
        return feasibility.Cell(gesture, emotion, intensity, "ok")

    def interrupt(done, total):
        raise KeyboardInterrupt

    monkeypatch.setattr(feasibility, "cell", slow_cell)
    with pytest.raises(KeyboardInterrupt):
        feasibility.matrix(progress=interrupt)
    assert multiprocessing.active_children() == []
    started = len(log.read_text().splitlines())
    assert started < 20  # of 360: a few per worker, not the rest of the matrix


def test_the_matrix_workers_leave_ctrl_c_to_the_parent(tmp_path, monkeypatch):
    """A terminal's Ctrl-C reaches every process of the group: the workers ignore it (the
    parent ends the pool), so it prints one line, not a traceback per worker."""
    import signal

    log = tmp_path / "sigint"

    def cell(gesture, emotion, intensity, library):  # in the workers (forked)
        with log.open("a") as f:
            f.write(f"{signal.getsignal(signal.SIGINT) is signal.SIG_IGN}\n")
        return feasibility.Cell(gesture, emotion, intensity, "ok")

    monkeypatch.setattr(feasibility, "cell", cell)
    # as in a terminal (a background job, as CI may run this, starts with SIGINT ignored)
    before = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        cells = feasibility.matrix(intensities=(1.0,))
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # the parent's
    finally:
        signal.signal(signal.SIGINT, before)
    assert set(log.read_text().split()) == {"True"} and len(log.read_text().split()) == len(cells)


def test_sigterm_to_a_running_matrix_ends_it_in_one_line(tmp_path):
    """SIGTERM to the `styler matrix` process alone (not its group): it ends its pool and
    says so; its workers used to outlive it and each print a traceback (a broken pipe)."""
    import signal
    import subprocess
    import sys
    import time

    proc = subprocess.Popen([sys.executable, "-m", "styler.cli", "matrix", "--workers", "2",
                             "-o", str(tmp_path / "m.md")], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
    children = Path(f"/proc/{proc.pid}/task/{proc.pid}/children")
    deadline = time.monotonic() + 120
    while len(children.read_text().split()) < 2:  # its workers exist: cells are being made
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    workers = [int(p) for p in children.read_text().split()]
    proc.send_signal(signal.SIGTERM)
    err = proc.communicate(timeout=120)[1]
    assert proc.returncode == 143 and err == "styler: terminated (SIGTERM)\n", err
    assert not (tmp_path / "m.md").exists()
    for pid in workers:  # gone (or a zombie nobody waits for), not computing on
        stat = Path(f"/proc/{pid}/stat")
        assert not stat.exists() or stat.read_text().split(")")[1].split()[0] == "Z"


def test_only_regular_files_are_read_as_gestures_or_emotions(tmp_path):
    """A device or a FIFO given as a file (e.g. over the HTTP API) is refused at once: a FIFO
    would block the reader, /dev/zero would never end."""
    import os

    fifo = tmp_path / "fifo.json"
    os.mkfifo(fifo)
    library = Library()
    for path in (os.devnull, str(fifo)):
        with pytest.raises(InputError, match="not a regular file"):
            library.gesture(path)
    with pytest.raises(InputError, match="not a regular file"):
        library.emotion(os.devnull)


def test_a_names_only_library_reads_no_file(tmp_path):
    """What `styler serve` uses beyond this machine: names are found, file paths refused
    before anything is opened (a parse error would quote the file), in a blend too."""
    secret = tmp_path / "s.csv"
    secret.write_text("time,secret\n0,hunter2\n")
    library = Library(files=False)
    assert library.gesture("knock").duration > 0 and library.emotion("angry") is not None
    for call in (lambda: library.gesture(str(secret)),
                 lambda: library.blend(f"angry@0.5+{tmp_path / 'x.json'}@0.5")):
        with pytest.raises(InputError) as e:
            call()
        assert "file path is not taken" in e.value.message and "hunter2" not in e.value.message
        assert "knock" in e.value.message or "angry" in e.value.message  # the names to use
    with pytest.raises(InputError, match="hunter2"):  # what a path would have told
        Library().gesture(str(secret))
