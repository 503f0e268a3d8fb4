"""The README's Python snippets (the API, the performer), run as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PORT = "/dev/ttyUSB0"


def snippet(after: str) -> str:
    """The first ```python block after the line beginning `after`."""
    section = (REPO / "README.md").read_text().split(f"\n{after}", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def python_api_snippet() -> str:
    return snippet("### Python API")


def run_python(code: str, tmp_path: Path) -> subprocess.CompletedProcess:
    # it renders nothing, but importing mujoco binds MUJOCO_GL's backend: keep the caller's
    # choice, else EGL (headless); never a PyOpenGL platform left over from another test
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL") or "egl"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    return subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)


@pytest.mark.skipif(Path(PORT).exists(), reason=f"{PORT} exists: the snippet would drive it")
def test_the_python_api_snippet_runs_as_written(tmp_path):
    code = python_api_snippet()
    assert f'play(prepared, backend="hw", port="{PORT}")' in code
    done = run_python(code, tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    feasible, hardware = done.stdout.splitlines()
    assert feasible == "True ()"  # fix=True makes the angry knock feasible, no violations
    assert hardware.startswith(f"{PORT}: cannot open the serial port")  # caught, one line
    assert (tmp_path / "angry_knock.csv").read_text().startswith("time,sternum_flex,")


def test_the_performer_snippet_plays_what_it_says(tmp_path):
    """The performer in Python: the wave cuts in on the knock (if it still plays) and plays,
    then the bow; leaving the block stops the arm and ends the performer."""
    code = snippet("**In Python**, the same without a server")
    code += ("\nprint(knock.state, knock.reason)\nprint(wave.state)\n"
             "print(performer.state()['stopped_by'])\n")
    done = run_python(code, tmp_path)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    known, knock, wave, ended = done.stdout.splitlines()
    duration, markers = known.split(" ", 1)
    assert float(duration) > 0 and "contact" in markers  # before it started
    # the wave cuts in on the knock, unless (a loaded machine) styling it outlasted the knock
    assert knock.startswith("cancelled cut in by") or knock == "done ", knock
    assert wave == "done"
    assert ended == "close"  # the with block stopped it smoothly, then the safe state
