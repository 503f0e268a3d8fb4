"""The README's Python API snippet, run as written."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
PORT = "/dev/ttyUSB0"


def python_api_snippet() -> str:
    """The first ```python block under "### Python API"."""
    section = (REPO / "README.md").read_text().split("### Python API", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


@pytest.mark.skipif(Path(PORT).exists(), reason=f"{PORT} exists: the snippet would drive it")
def test_the_python_api_snippet_runs_as_written(tmp_path):
    code = python_api_snippet()
    assert f'play(prepared, backend="hw", port="{PORT}")' in code
    # it renders nothing, but importing mujoco binds MUJOCO_GL's backend: keep the caller's
    # choice, else EGL (headless); never a PyOpenGL platform left over from another test
    env = {k: v for k, v in os.environ.items() if k != "PYOPENGL_PLATFORM"}
    env["MUJOCO_GL"] = os.environ.get("MUJOCO_GL") or "egl"
    env["PYTHONPATH"] = os.pathsep.join(p for p in (str(REPO), env.get("PYTHONPATH")) if p)
    done = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and "Traceback" not in done.stderr, done.stderr
    feasible, hardware = done.stdout.splitlines()
    assert feasible == "True ()"  # fix=True makes the angry knock feasible, no violations
    assert hardware.startswith(f"{PORT}: cannot open the serial port")  # caught, one line
    assert (tmp_path / "angry_knock.csv").read_text().startswith("time,sternum_flex,")
