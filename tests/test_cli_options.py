"""Options are checked before any work; what `build-emotions` writes where; the progress bars;
the renderer's missing libraries named in one line."""

from __future__ import annotations

import ctypes.util
import importlib
import os
import select
import subprocess
import sys
from pathlib import Path

import mujoco
import pytest
from conftest import keyed_motion, run_cli

import styler.library.emotions as emotions
from styler.cli import hardware
from styler.errors import InputError
from styler.library import feasibility
from styler.motion.files import write_trajectory

REPO = Path(__file__).resolve().parents[1]


run = run_cli


@pytest.fixture()
def no_work(monkeypatch):
    """Styling, checking, simulating, reading takes and running the matrix or the evaluation
    all fail the test: a bad option must be refused before any of them."""
    def work(*args, **kwargs):
        raise AssertionError("work started before the options were checked")

    import styler.library.evaluate
    import styler.library.prepare
    import styler.motion.files
    import styler.physics.sim

    monkeypatch.setattr(styler.library.prepare, "prepare", work)
    monkeypatch.setattr(styler.physics.sim, "simulate", work)
    monkeypatch.setattr(styler.motion.files, "read_trajectory", work)
    monkeypatch.setattr(feasibility, "matrix", work)
    monkeypatch.setattr(styler.library.evaluate, "run", work)


@pytest.fixture()
def serial_port():
    """A path that exists and opens like a serial port: a pseudo-terminal."""
    master, slave = os.openpty()
    yield os.ttyname(slave)
    os.close(master)
    os.close(slave)


def bad_options(tmp: Path, port: str):
    return [
        (["play", "angry", "knock", "--sim", "--record", tmp / "x.avi"], "--record", "x.avi"),
        (["play", "angry", "knock", "--sim", "--record", tmp / "no" / "x.gif"], "--record",
         "does not exist"),
        (["play", "angry", "knock", "--sim", "--record", tmp / "x.gif", "--fps", "0"], "--fps",
         "positive"),
        (["play", "angry", "knock", "--sim", "--record", tmp / "x.gif", "--fps", "80"], "--fps",
         "GIF"),
        (["play", "angry", "knock", "--sim", "--fps", "10"], "--fps", "only with --record"),
        (["play", "angry", "knock", "--sim", "--ghost"], "--ghost", "only with"),
        (["play", "angry", "knock", "--sim", "--control-rate", "-5"], "--control-rate",
         "positive"),
        (["play", "angry", "knock", "--sim", "--control-rate", "1e9"], "--control-rate",
         "1000] Hz"),
        (["play", "angry", "knock", "--hw", "--port", port, "--rate", "300"], "--rate",
         "200] Hz for the servos"),
        (["play", "angry", "knock", "--sim", "--port", port], "--port", "only with --hw"),
        (["play", "angry", "knock", "--hw", "--port", port, "--record", tmp / "x.gif"],
         "--record", "only with --sim"),
        (["play", "angry", "knock", "--hw", "--port", port, "--view"], "--view",
         "only with --sim"),
        (["play", "angry", "knock", "--hw", "--port", tmp / "ttyNONE"], "ttyNONE",
         "cannot open the serial port"),
        (["play", "angry", "knock", "--hw", "--port", tmp], str(tmp), "not a serial device"),
        (["play", "angry", "knock", "--hw", "--port", port, "--config", tmp / "none.toml"],
         "none.toml", "cannot read"),
        (["play", "angry", "knock", "--hw", "--port", port, "--baud", "12345"], "--baud",
         "12345"),
        (["play", "angry", "knock", "--hw", "--port", port, "--log", tmp / "no" / "run.jsonl"],
         "--log", "does not exist"),
        (["check", "angry", "knock", "--derate", "0"], "--derate", "positive"),
        (["check", "angry", "knock", "--velocity-limit", "-1"], "--velocity-limit", "positive"),
        (["learn", "n.csv", "e.csv", "-o", tmp / "t.txt"], "-o", "t.txt"),
        (["apply", "angry", "knock", "-o", tmp / "no" / "o.csv"], "-o", "does not exist"),
        (["apply", "angry", "knock", "-o", tmp / "o.csv", "--rate", "0"], "--rate",
         "positive"),
        (["apply", "angry", "knock", "-o", tmp / "o.csv", "--rate", "1e9"], "--rate",
         "1000] Hz"),
        (["plot", "angry", "knock", "-o", tmp / "p.png", "--joints", "knee"], "--joints",
         "knee"),
        (["plot", "angry", "knock", "-o", tmp / "p.png", "--joints", ","], "--joints",
         "at least one joint"),
        (["matrix", "-o", tmp / "no" / "library.md"], "-o", "does not exist"),
        (["servos", "scan", "--port", port, "--baud", "0"], "--baud", "0 is not one"),
        (["play", "angry", "knock", "--hw", "--port", port, "--rate", "100",
          "--control-rate", "50"], "--rate", "--control-rate by another name"),
        (["play", "angry", "knock", "--hw", "--port", port, "--rat", "100",
          "--control-r=50"], "--rate", "--control-rate by another name"),  # abbreviated too
        (["matrix", "--workers", "0"], "--workers", "must be 1 to"),
        (["matrix", "--workers", "100000"], "--workers", "(4 per core), got 100000"),
        (["matrix", "-o", tmp / "library.txt"], "-o", "cannot write .txt; use .md"),
        (["evaluate", "--data", tmp, "-o", tmp / "validation.png"], "-o", ".md"),
        (["build-emotions", "--data", tmp / "none"], "--data", "does not exist"),
        (["build-emotions", "--data", tmp, "-o", tmp / "none"], "-o", "does not exist"),
        (["matrix", "-o", tmp], "-o", "is a folder, not a file"),
        (["apply", "angry", "knock", "-o", ""], "-o", "is empty: name a file"),
    ]


def test_every_bad_option_is_refused_before_any_work(tmp_path, serial_port, no_work, capsys,
                                                     monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    cases = [*bad_options(tmp_path, serial_port),
             (["play", "angry", "knock", "--sim", "--view"], "--view", "no display")]
    for argv, option, problem in cases:
        code, out, err = run(argv, capsys)
        assert code == 2, (argv, out, err)
        assert err.startswith("styler: error: ") and err.count("\n") == 1, (argv, err)
        assert option in err and problem in err, (argv, err)
        assert "Traceback" not in err and out == "", (argv, out)
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nothing written


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
def test_an_output_that_cannot_be_written_is_refused_before_any_work(tmp_path, serial_port,
                                                                     no_work, capsys):
    """The error names the option and the path given (not a temporary file), and comes before
    the work: /proc takes no new file, even from root, whom permission bits do not stop."""
    out = tmp_path / "out"
    out.mkdir()
    (tmp_path / "keep.csv").write_text("old")
    (tmp_path / "d.csv").mkdir()
    cases = [
        (["apply", "angry", "knock", "-o", "/proc/x.csv"], "-o: /proc/x.csv: cannot write in"),
        (["matrix", "-o", "/proc/x.md"], "-o: /proc/x.md: cannot write in /proc"),
        (["tune", "angry.json", "-o", "/proc/a.json"], "-o: /proc/a.json: cannot write in"),
        (["apply", "angry", "knock", "-o", tmp_path / "keep.csv" / "x.csv"],
         "keep.csv is not a folder"),
        (["apply", "angry", "knock", "-o", tmp_path / "d.csv"], "d.csv: is a folder, not a file"),
        (["play", "angry", "knock", "--hw", "--port", serial_port, "--log", out],
         f"--log: {out}: is a folder, not a file"),
        (["play", "angry", "knock", "--sim", "--record", "/proc/r.gif"],
         "--record: /proc/r.gif: cannot write in"),
    ]
    for argv, words in cases:
        code, stdout, err = run(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and words in err, (argv, err)
        assert ".tmp" not in err and stdout == "", (argv, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["d.csv", "keep.csv", "out"]
    assert list(out.iterdir()) == [] and (tmp_path / "keep.csv").read_text() == "old"


def test_usage_errors_begin_as_every_error_and_point_to_the_commands_help(capsys):
    cases = [(["learn"], "styler learn"), (["apply", "angry"], "styler apply"),
             (["servos", "scan", "--baud", "x"], "styler servos scan")]
    for argv, command in cases:
        code, stdout, err = run(argv, capsys)
        assert code == 2 and stdout == "" and err.count("\n") == 1, (argv, err)
        assert err.startswith("styler: error: ") and err.endswith(f"(see {command} --help)\n")


def test_an_output_that_is_an_input_is_refused_and_left_as_it_was(tmp_path, no_work, capsys):
    """`apply -o` onto the emotion or gesture read, `learn -o` onto a take: each would replace
    an input by another kind of file."""
    emotion = tmp_path / "mine.json"
    emotion.write_bytes((REPO / "trajectories" / "emotions" / "angry.json").read_bytes())
    gesture = tmp_path / "knock.json"
    gesture.write_bytes((REPO / "trajectories" / "gestures" / "knock.json").read_bytes())
    before = {p.name: p.read_bytes() for p in (emotion, gesture)}
    cases = [
        ["apply", emotion, "knock", "-o", emotion],
        ["apply", f"{emotion}@0.5+sad@0.5", "knock", "-o", emotion],
        ["apply", "angry", gesture, "-o", gesture],
        ["learn", gesture, emotion, "-o", emotion],
    ]
    for argv in cases:
        code, stdout, err = run(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and stdout == "", (argv, err)
        assert f"-o: {argv[-1]}: is also an input" in err, (argv, err)
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before


def test_a_log_named_over_another_file_is_refused_and_leaves_it(tmp_path, serial_port, no_work,
                                                                capsys):
    """`--log` written line by line as the arm moves: over a trajectory it would destroy it."""
    mine = tmp_path / "mine.csv"
    mine.write_text("time,sternum_flex\n0,0\n")
    for argv in (["play", "angry", "knock", "--hw", "--port", serial_port, "--log", mine],
                 ["serve", "--sim", "--log", mine], ["fake-bus", "--log", mine]):
        code, stdout, err = run(argv, capsys)
        assert code == 2 and err.count("\n") == 1 and stdout == "", (argv, err)
        assert f"--log: {mine}: exists and is not a log" in err, (argv, err)
    assert mine.read_text() == "time,sternum_flex\n0,0\n"


def test_hw_header_prints_only_once_the_bus_streams(monkeypatch, capsys, tmp_path):
    from hw.bus import BusError
    from hw.stream import Progress
    from styler.library import Library

    prepared = Library().check(str(write_trajectory(
        keyed_motion([{}, {"elbow_flex": 0.4}, {}], [0.0, 1.0, 2.0]), tmp_path / "g.json")),
        "neutral")
    assert prepared.feasible

    def servos_missing(*args, **kwargs):
        raise BusError("verify", "ID 3 (shoulder_flex) does not answer")

    monkeypatch.setattr(hardware, "play", servos_missing)
    assert hardware.run_play(prepared, port="/dev/pts/99") == 1
    out = capsys.readouterr()
    assert "streaming" not in out.out and "ID 3" in out.err

    def streams(*args, progress, **kwargs):
        progress(Progress("soft_start", 0.0, 1.0, 0.0, "elbow_flex", 1))
        raise BusError("no_reply", "ID 3 (shoulder_flex) stopped answering")

    monkeypatch.setattr(hardware, "play", streams)
    assert hardware.run_play(prepared, port="/dev/pts/99") == 1
    first = capsys.readouterr().out.splitlines()[0]
    assert "checked feasible; streaming at 100 Hz to /dev/pts/99" in first


def test_check_hw_options_returns_the_port_from_the_option_or_the_configuration(serial_port,
                                                                               tmp_path):
    assert hardware.check_hw_options(serial_port) == serial_port
    text = (REPO / "hw" / "arm9.toml").read_text()
    assert 'port = "/dev/ttyUSB0"' in text
    toml = tmp_path / "arm.toml"
    toml.write_text(text.replace('port = "/dev/ttyUSB0"', f'port = "{serial_port}"'))
    assert hardware.check_hw_options(None, config=str(toml)) == serial_port
    gone = tmp_path / "gone.toml"
    gone.write_text(text.replace('port = "/dev/ttyUSB0"', f'port = "{tmp_path / "ttyUSB9"}"'))
    with pytest.raises(InputError, match=r"ttyUSB9 \(the \[bus\] port of .*gone\.toml\): "
                       "cannot open the serial port: no such file"):
        hardware.check_hw_options(None, config=str(gone))


# ---- build-emotions: where it writes -------------------------------------------------------


def fake_checkout(root: Path) -> Path:
    (root / "trajectories" / "emotions").mkdir(parents=True)
    (root / "trajectories" / ".styler-data").write_text("marker\n")
    (root / "trajectories" / "emotions" / "recipes.json").write_text("{}\n")
    return root / "trajectories" / "emotions"


@pytest.fixture()
def installed(tmp_path, monkeypatch):
    """styler as a non-editable install: its built-in emotions in site-packages, no marker."""
    site = tmp_path / "site-packages" / "styler_data" / "trajectories" / "emotions"
    site.mkdir(parents=True)
    monkeypatch.setattr(emotions, "emotions_dir", lambda: site)
    return site


def test_build_emotions_writes_into_the_checkout_of_the_current_folder(tmp_path, installed,
                                                                        monkeypatch, capsys):
    checkout = fake_checkout(tmp_path / "clone")
    assert emotions.default_output(tmp_path / "clone") == (checkout, checkout / "recipes.json")
    calls = []
    monkeypatch.setattr(emotions, "build_emotions",
                        lambda data, out, recipes: calls.append((out, recipes)) or [])
    monkeypatch.chdir(tmp_path / "clone")
    code, out, err = run(["build-emotions", "--data", tmp_path], capsys)
    assert code == 0, err
    assert calls == [(Path("trajectories/emotions"), Path("trajectories/emotions/recipes.json"))]
    assert out == "writing the emotions to trajectories/emotions/\n"


def test_build_emotions_outside_a_checkout_needs_o(tmp_path, installed, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(InputError, match="-o"):
        emotions.default_output()
    with pytest.raises(InputError, match="installed copy"):
        emotions.build_emotions(tmp_path, None)  # the API too: nothing into site-packages
    code, out, err = run(["build-emotions", "--data", tmp_path], capsys)
    assert code == 2 and err.count("\n") == 1 and "-o DIR" in err and out == ""
    assert list(installed.iterdir()) == []


def test_build_emotions_writes_all_or_nothing(tmp_path, monkeypatch):
    """A style with no takes is refused before anything is learned; an error (or Ctrl-C)
    while learning leaves the emotions folder as it was: nothing is written until all are
    learned (it had replaced them one by one, leaving a mixed set)."""
    import styler.motion.files
    import styler.style.transform

    data, out = tmp_path / "data", tmp_path / "out"
    data.mkdir(), out.mkdir()
    (out / "angry.json").write_text("old\n")
    styles = [r.style for r in emotions.read_recipes().emotions]
    for style in ["normal", *styles[:-1]]:  # the last style has no take yet
        (data / f"dataset-1_bow_{style}_001.bvh").write_text("")
    learned = []
    real = styler.style.transform.learn
    monkeypatch.setattr(styler.style.transform, "learn",
                        lambda *a, **k: learned.append(k["name"]) or None)
    with pytest.raises(InputError, match=repr(styles[-1])):
        emotions.build_emotions(data, out)
    assert learned == []
    (data / f"dataset-1_bow_{styles[-1]}_001.bvh").write_text("")

    motion = keyed_motion([{}, {"elbow_flex": 0.5}, {}], [0.0, 0.5, 1.0])
    slower = motion.replace(times=motion.times * 1.2)

    def learn(*args, **kwargs):
        if len(learned) == 2:
            raise KeyboardInterrupt
        learned.append(kwargs["name"])
        return real(motion, slower, name=kwargs["name"])

    monkeypatch.setattr(styler.style.transform, "learn", learn)
    monkeypatch.setattr(styler.motion.files, "read_trajectory", lambda *a, **k: None)
    with pytest.raises(KeyboardInterrupt):
        emotions.build_emotions(data, out)
    assert learned == ["angry", "sad"]
    assert sorted(p.name for p in out.iterdir()) == ["angry.json"]
    assert (out / "angry.json").read_text() == "old\n"


def test_build_emotions_from_a_checkout_writes_there_wherever_it_runs(tmp_path, monkeypatch):
    checkout = fake_checkout(tmp_path / "clone")
    monkeypatch.setattr(emotions, "emotions_dir", lambda: checkout)  # an editable install
    monkeypatch.chdir(tmp_path)
    assert emotions.default_output() == (checkout, checkout / "recipes.json")


# ---- progress -------------------------------------------------------------------------------


def fake_matrix(*, workers, progress):
    cells = [feasibility.Cell("knock", "angry", i, "ok") for i in feasibility.INTENSITIES]
    for k in range(len(cells)):
        progress(k + 1, len(cells))
    return cells


def read_all(master: int) -> str:
    """Everything written to a terminal whose other end has closed (it may come in several
    reads; the end is EIO, a hang guard of 10 s without data aside)."""
    chunks = []
    while select.select([master], [], [], 10)[0]:
        try:
            chunk = os.read(master, 65536)
        except OSError:  # EIO: all read, the other end closed
            break
        if not chunk:
            break
        chunks.append(chunk)
    return b"".join(chunks).decode()


def test_matrix_progress_on_a_terminal_of_unknown_size_and_not_in_a_pipe(monkeypatch, capsys):
    monkeypatch.setattr(feasibility, "matrix", fake_matrix)
    code, out, err = run(["matrix"], capsys)  # stderr captured: not a terminal
    assert code == 0 and err == "" and out.startswith("# The library's feasibility matrix")
    master, slave = os.openpty()  # a terminal whose size nobody set (0 × 0)
    try:
        with os.fdopen(slave, "w") as tty:
            monkeypatch.setattr(sys, "stderr", tty)
            code, out, _ = run(["matrix"], capsys)
        shown = read_all(master)
    finally:
        os.close(master)
    assert code == 0 and "# The library's feasibility matrix" in out
    assert "checking: 0 cells" in shown  # tqdm draws nothing on a terminal of 0 rows
    assert shown.endswith("\r") and "checking" not in out  # cleared; stdout clean


# ---- rendering backends ---------------------------------------------------------------------


NullFunctionError = type("NullFunctionError", (Exception,), {})
"""PyOpenGL's error for a function whose library is missing (by name: importing PyOpenGL here
would pick its platform for the whole test process)."""


class _Missing:
    """A GL context whose library is missing, failing as mujoco.osmesa's does, __del__ too."""

    def __init__(self, width, height):
        raise NullFunctionError("Attempt to call an undefined function OSMesaCreateContextExt")

    def __del__(self):
        self._context.free()


@pytest.mark.filterwarnings("error::pytest.PytestUnraisableExceptionWarning")
def test_a_missing_render_library_is_one_line_saying_what_to_install(monkeypatch):
    from styler.show import render

    monkeypatch.setenv("MUJOCO_GL", "glfw")
    monkeypatch.setattr(mujoco, "GLContext", _Missing)
    with pytest.raises(InputError) as e:  # and the half-made context's __del__ stays quiet
        render.check_backend()
    message = e.value.message
    assert message.startswith("MUJOCO_GL=glfw: ") and "use MUJOCO_GL=egl" in message
    assert "\n" not in message
    assert render._backend_problem("osmesa", NullFunctionError("...")) == (
        "OSMesa is not installed: apt-get install libosmesa6 (Debian/Ubuntu), or use "
        "MUJOCO_GL=egl")
    assert "libegl1" in render._backend_problem("egl", NullFunctionError("..."))


def record_with(backend: str, tmp_path: Path) -> subprocess.CompletedProcess:
    """`styler play --sim --record` of a small gesture with MUJOCO_GL=`backend`, no display."""
    gesture = write_trajectory(keyed_motion([{}, {"elbow_flex": 0.3}, {}], [0.0, 0.5, 1.0]),
                               tmp_path / "g.json")
    env = {k: v for k, v in os.environ.items()
           if k not in ("PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")}
    env["MUJOCO_GL"] = backend
    return subprocess.run([sys.executable, "-m", "styler.cli", "play", "neutral", str(gesture),
                           "--sim", "--record", str(tmp_path / "out.gif")],
                          capture_output=True, text=True, env=env, timeout=120)


def test_a_mujoco_gl_that_mujoco_does_not_know_is_one_line_before_anything_runs(tmp_path):
    """MuJoCo refuses to import under such a MUJOCO_GL: every command that needs it says so in
    one line, exit 2, nothing written; --debug shows MuJoCo's own traceback."""
    p = record_with("bogus", tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr == ("styler: error: MUJOCO_GL=bogus: not an OpenGL backend MuJoCo knows; "
                        "use egl, osmesa or glfw, or leave it unset\n")
    assert p.stdout == "" and not (tmp_path / "out.gif").exists()
    env = {**os.environ, "MUJOCO_GL": "bogus"}
    p = subprocess.run([sys.executable, "-m", "styler.cli", "--debug", "list"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 1 and "Traceback" in p.stderr and "MUJOCO_GL: bogus" in p.stderr


@pytest.mark.skipif(ctypes.util.find_library("OSMesa") is not None, reason="OSMesa is installed")
def test_readme_osmesa_hint_without_osmesa_says_what_to_install(tmp_path):
    p = record_with("osmesa", tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr == ("styler: error: MUJOCO_GL=osmesa: OSMesa is not installed: apt-get "
                        "install libosmesa6 (Debian/Ubuntu), or use MUJOCO_GL=egl\n")
    assert p.stdout == "" and not (tmp_path / "out.gif").exists()  # before anything ran


def test_fix_shows_its_progress_bar_through_every_repair_check(tmp_path, capsys):
    import json

    fast = write_trajectory(keyed_motion([{}, {"elbow_flex": 1.4}, {}], [0.0, 0.25, 0.5]),
                            tmp_path / "fast.json")
    code, out, err = run(["check", "neutral", fast, "--fix", "--no-sim", "--json"], capsys)
    doc = json.loads(out)
    assert code == 0 and doc["repair"]["slowdown"] > 1.0 and err == "", err


def test_ctrl_c_while_the_options_are_parsed_is_a_stated_interruption(monkeypatch, capsys):
    """Ctrl-C before the command runs (modules loading, parser building) ends like one during
    it: "styler: interrupted", status 130, no traceback."""
    cli = importlib.import_module("styler.cli.main")  # the module: styler.cli.main is the function

    def interrupted():
        raise KeyboardInterrupt

    monkeypatch.setattr(cli, "build_parser", interrupted)
    code, out, err = run(["list"], capsys)
    assert (code, out, err) == (130, "", "styler: interrupted\n")


def test_every_evaluation_variant_can_be_named(tmp_path, monkeypatch, capsys):
    """Some variant names hold commas: --variants takes ';', the option repeated, and the old
    comma list wherever it reads one way only (which the names make always)."""
    import styler.library.evaluate as evaluate

    chosen = []
    monkeypatch.setattr(evaluate, "run", lambda data, variants: chosen.append(list(variants))
                        or [])
    names = list(evaluate.VARIANTS)
    assert any("," in n for n in names)
    for i, name in enumerate(names):
        other = names[i - 1]
        both = [other, name]
        for argv, expected in ((["--variants", name], [name]),
                               (["--variants", f"{other}; {name}"], both),
                               (["--variants", other, "--variants", name], both),
                               (["--variants", f"{other},{name}".replace(", ", ",")], both)):
            code, _, err = run(["evaluate", "--data", tmp_path, *argv], capsys)
            assert code == 2 and "no neutral/emotional take pairs" in err, (argv, err)
            assert chosen.pop() == expected, argv
    code, _, err = run(["evaluate", "--data", tmp_path], capsys)
    assert chosen.pop() == names  # all by default
    code, _, err = run(["evaluate", "--data", tmp_path, "--variants", "paper, pooled, nosuch"],
                       capsys)
    assert code == 2 and "unknown variant 'nosuch'" in err and "default, pooled;" in err
    assert chosen == []


def test_a_renderer_that_cannot_render_is_refused_before_anything_runs(tmp_path):
    """GLFW without a display makes an OpenGL context that MuJoCo cannot render in: --record
    is refused up front, in one line, nothing styled or written."""
    p = record_with("glfw", tmp_path)
    assert p.returncode == 2, p.stdout + p.stderr
    assert p.stderr == ("styler: error: MUJOCO_GL=glfw: its OpenGL context cannot render (no "
                        "display?); use MUJOCO_GL=egl\n")
    assert p.stdout == "" and not (tmp_path / "out.gif").exists()


def test_boundaries_beyond_the_motion_name_the_option_and_the_motion(tmp_path, capsys):
    code, out, err = run_cli(["apply", "angry", "knock", "-o", tmp_path / "o.csv",
                              "--boundaries", "100"], capsys)
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert err.startswith("styler: error: --boundaries: boundaries must lie inside (0, ")
    assert err.endswith(" s, the span of knock\n") and list(tmp_path.iterdir()) == []


def test_side_on_takes_that_are_not_bvh_is_said_to_do_nothing(tmp_path, capsys):
    motion = keyed_motion([{}, {"elbow_flex": 0.5}, {}], [0.0, 0.5, 1.0])
    n = write_trajectory(motion, tmp_path / "n.csv")
    e = write_trajectory(motion.replace(times=motion.times * 1.3), tmp_path / "e.csv")
    code, _, err = run_cli(["learn", n, e, "--side", "left", "-o", tmp_path / "t.json"], capsys)
    assert code == 0 and err == (f"styler: warning: --side applies to BVH captures only; {n} "
                                 "is not one (its joint angles are read as they are)\n")
    code, _, err = run_cli(["learn", n, e, "-o", tmp_path / "t.json"], capsys)
    assert code == 0 and err == ""


def test_plot_side_without_a_bvh_reference_is_said_to_do_nothing(tmp_path, capsys):
    code, _, err = run_cli(["plot", "angry", "knock", "-o", tmp_path / "p.png", "--side",
                            "left"], capsys)
    assert code == 0 and err == ("styler: warning: --side applies to a BVH --reference only; "
                                 "none is given\n")
    code, _, err = run_cli(["plot", "angry", "knock", "-o", tmp_path / "p.png"], capsys)
    assert code == 0 and err == ""


def test_tune_takes_an_emotion_by_name_as_every_command_does(tmp_path, capsys):
    """`styler tune angry ...` reads the library's angry (a file path works too); neutral,
    the identity, has nothing to tune."""
    from styler.library import Library
    from styler.style.transform_file import read_transform

    out = tmp_path / "quick.json"
    code, _, err = run_cli(["tune", "angry", "--tempo", "1.2", "-o", out], capsys)
    assert code == 0, err
    tuned, angry = read_transform(out), Library().emotion("angry")
    assert tuned.name == "angry" and tuned.components["tempo"].tuned == pytest.approx(
        1.2 * angry.components["tempo"].tuned)
    code, _, err = run_cli(["tune", "neutral", "--tempo", "1.2", "-o", tmp_path / "n.json"],
                           capsys)
    assert code == 2 and "nothing to tune" in err and not (tmp_path / "n.json").exists()


def test_boundary_times_must_increase_as_in_a_gesture_file(tmp_path, capsys):
    """--boundaries (and learn's per-take ones) are refused out of order, repeated or not
    finite, as a gesture file's are, not silently sorted."""
    for bad, problem in (("2,1", "increase: 1 s after 2 s"), ("1,1", "increase: 1 s after 1 s"),
                         ("1,nan", "finite")):
        code, out, err = run_cli(["apply", "angry", "knock", "-o", tmp_path / "o.csv",
                                  "--boundaries", bad], capsys)
        assert code == 2 and out == "" and err.count("\n") == 1, err
        assert "--boundaries" in err and problem in err, err
    assert list(tmp_path.iterdir()) == []
    code, _, err = run_cli(["apply", "angry", "knock", "-o", tmp_path / "o.csv",
                            "--boundaries", "1,2"], capsys)
    assert code == 0, err
