"""Rendering: frames land where the arm is, files have the frames and size asked for, the ghost
is visual only, failures leave no files behind, and --view explains why it cannot open."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import imageio.v3 as iio
import mujoco
import numpy as np
import pytest
from PIL import Image

from styler.errors import InputError
from styler.robot.arm import JOINTS, load_arm
from styler.show import render

W, H = 160, 120
ARM = load_arm()
REST = ARM.rest_pose()


def pose(**angles: float) -> np.ndarray:
    q = REST.copy()
    for name, value in angles.items():
        q[JOINTS.index(name)] = value
    return q


SIDE = pose(shoulder_abd=1.4)  # arm straight out to the right
FORWARD = pose(shoulder_flex=1.4)  # arm straight out in front


def still(q: np.ndarray, duration: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    return np.stack([q, q]), np.array([0.0, duration])


def ramp(a: np.ndarray, b: np.ndarray, duration: float) -> tuple[np.ndarray, np.ndarray]:
    t = np.linspace(0.0, duration, 11)
    return a + (t / duration)[:, None] * (b - a), t


def image(q: np.ndarray, ghost: np.ndarray | None = None) -> np.ndarray:
    """One rendered picture of the arm held at q (and the ghost at `ghost`)."""
    positions, times = still(q)
    g = None if ghost is None else still(ghost)[0]
    shots = render.frames(positions, times, ghost=g, fps=1, size=(W, H), caption=False)
    return next(iter(shots)).astype(int)


def pixel(point: np.ndarray, camera: render.Camera = render.DEFAULT_CAMERA) -> tuple[int, int]:
    """Row and column where a world point appears: a pinhole camera built from the camera's
    orbit parameters and the model's vertical field of view, independently of MuJoCo."""
    az, el = np.radians(camera.azimuth), np.radians(camera.elevation)
    forward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    eye = np.asarray(camera.lookat) - camera.distance * forward
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    v = point - eye
    scale = (H / 2) / np.tan(np.radians(ARM.model.vis.global_.fovy) / 2)
    col = W / 2 + scale * (v @ right) / (v @ forward)
    row = H / 2 - scale * (v @ up) / (v @ forward)
    return round(row), round(col)


def changed_near(a: np.ndarray, b: np.ndarray, point: np.ndarray, radius: int = 3) -> bool:
    r, c = pixel(point)
    assert 0 <= r < H and 0 <= c < W, "the point is outside the picture"
    window = np.abs(a - b)[max(r - radius, 0):r + radius + 1, max(c - radius, 0):c + radius + 1]
    return bool(window.sum(axis=2).max() > 60)


def hand(q: np.ndarray) -> np.ndarray:
    return ARM.site_path(q[None], "hand")[0]


def gif_frames(path: Path) -> tuple[int, int]:
    """Number of frames of a GIF and their total delay in ms."""
    with Image.open(path) as im:
        n, total = 0, 0
        for k in range(im.n_frames):
            im.seek(k)
            n += 1
            total += im.info["duration"]
    return n, total


def test_the_arm_is_drawn_where_its_hand_is():
    side, forward = image(SIDE), image(FORWARD)
    # where each hand is, the picture changes when the hand moves away ...
    assert changed_near(side, forward, hand(SIDE))
    assert changed_near(side, forward, hand(FORWARD))
    # ... and the table and floor in the bottom right corner stay as they were
    assert np.abs(side - forward)[-H // 6:, -W // 6:].max() == 0


def test_the_ghost_is_drawn_where_its_hand_is_and_leaves_the_arm_as_it_was():
    rgba = ARM.model.geom_rgba.copy()
    alone = image(SIDE)
    with_ghost = image(SIDE, ghost=FORWARD)
    assert changed_near(alone, with_ghost, hand(FORWARD))
    # the ghost is drawn into the picture, not into the model
    np.testing.assert_array_equal(ARM.model.geom_rgba, rgba)
    # the arm's own hand, away from the ghost, is drawn as before
    r, c = pixel(hand(SIDE))
    assert np.abs(alone - with_ghost)[r - 1:r + 2, c - 1:c + 2].max() == 0


def test_the_arm_shows_through_the_ghost():
    back = pose(shoulder_flex=-0.9, shoulder_abd=0.3)  # seen behind the ghost's hand out right
    r, c = pixel(hand(SIDE))
    assert np.abs(image(back) - image(REST))[r, c].sum() > 60  # the arm is there ...
    in_front = image(back, ghost=SIDE)
    assert np.abs(in_front - image(back))[r, c].sum() > 30  # ... the ghost's hand in front ...
    assert np.abs(in_front - image(REST, ghost=SIDE))[r, c].sum() > 30  # ... lets it through


def test_a_ghost_in_the_arms_own_pose_changes_nothing():
    np.testing.assert_array_equal(image(FORWARD, ghost=FORWARD), image(FORWARD))


def test_the_ghost_holds_its_last_pose_when_it_is_shorter():
    positions, times = still(SIDE, 1.0)
    ghost, ghost_times = ramp(REST, FORWARD, 0.5)
    shots = np.array(list(render.frames(positions, times, ghost=ghost, ghost_times=ghost_times,
                                        fps=4, size=(W, H), caption=False)), dtype=int)
    assert len(shots) == 5  # 0, 0.25, ..., 1.0 s
    assert np.abs(shots[0] - shots[2]).max() > 0  # the ghost moves until 0.5 s ...
    np.testing.assert_array_equal(shots[2], shots[3])  # ... and stays there after
    np.testing.assert_array_equal(shots[2], shots[4])
    np.testing.assert_array_equal(shots[4], image(SIDE, ghost=FORWARD))


def test_mp4_has_the_frames_and_size_asked_for(tmp_path):
    positions, times = ramp(SIDE, FORWARD, 0.5)
    out = tmp_path / "arm.mp4"
    result = render.record(positions, times, out, fps=10, size=(W, H), caption=False)
    video = iio.imread(out, index=None).astype(int)
    assert video.shape == (6, H, W, 3)  # 0 to 0.5 s every 0.1 s
    assert result == render.RecordResult(path=out, frames=6, fps=10.0)
    # frames of a moving arm differ; the first one shows the arm where the first pose has it
    assert np.abs(video[0] - video[-1]).mean() > 0.5
    assert changed_near(video[0], video[-1], hand(SIDE))
    assert np.abs(video[0] - image(SIDE)).mean() < 3  # H.264 is lossy: about right


def test_gif_has_the_frames_size_and_timing_asked_for(tmp_path):
    positions, times = ramp(SIDE, FORWARD, 0.6)
    out = tmp_path / "arm.gif"
    render.record(positions, times, out, fps=15, size=(W, H))
    shots = iio.imread(out, index=None)
    assert shots.shape[:3] == (10, H, W)  # 0 to 0.6 s every 1/15 s
    n, total = gif_frames(out)
    assert n == 10
    assert total == pytest.approx(10 / 15 * 1000, abs=10)  # centisecond delays, no drift
    assert np.abs(shots[0].astype(int) - shots[-1]).sum(axis=-1).max() > 60


def test_a_still_motion_records_identical_frames(tmp_path):
    positions, times = still(FORWARD, 0.4)
    out = tmp_path / "still.mp4"
    render.record(positions, times, out, fps=10, size=(W, H), caption=False)
    video = iio.imread(out, index=None).astype(int)
    assert len(video) == 5
    assert np.abs(video[0] - video[-1]).mean() < 0.5


def test_files_are_readable_by_others_like_any_new_file(tmp_path):
    positions, times = still(REST, 0.1)
    out = tmp_path / "arm.gif"
    render.record(positions, times, out, fps=10, size=(W, H))
    umask = os.umask(0)
    os.umask(umask)
    assert out.stat().st_mode & 0o777 == 0o666 & ~umask


@pytest.mark.parametrize("name", ["arm.avi", "arm", "arm.png"])
def test_an_unknown_extension_is_refused_naming_the_file_and_the_formats(tmp_path, name):
    positions, times = still(REST)
    with pytest.raises(InputError) as err:
        render.record(positions, times, tmp_path / name)
    assert str(tmp_path / name) in str(err.value)
    assert ".mp4" in str(err.value) and ".gif" in str(err.value)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("change", "field"),
    [
        ({"size": (161, 120)}, "size"),  # H.264 needs even sizes
        ({"size": (0, 120)}, "size"),
        ({"size": (4000, 120)}, "size"),  # beyond the model's offscreen buffer
        ({"fps": 0}, "fps"),
        ({"camera": "no_such_camera"}, "camera"),
        ({"positions": np.zeros((2, 8))}, "positions"),
        ({"times": np.array([0.0, 0.0])}, "times"),
        ({"ghost": np.zeros((3, 9))}, "positions"),  # a ghost needs its own times when longer
    ],
)
def test_bad_arguments_are_input_errors_naming_the_field(tmp_path, change, field):
    positions, times = still(REST)
    args = {"positions": positions, "times": times, "size": (W, H)} | change
    positions, times = args.pop("positions"), args.pop("times")
    with pytest.raises(InputError) as err:
        render.record(positions, times, tmp_path / "arm.mp4", **args)
    assert err.value.field == field
    assert list(tmp_path.iterdir()) == []


def test_a_missing_folder_is_an_input_error(tmp_path):
    positions, times = still(REST)
    with pytest.raises(InputError, match="does not exist"):
        render.record(positions, times, tmp_path / "nowhere" / "arm.mp4", size=(W, H))


@pytest.mark.parametrize("name", ["arm.mp4", "arm.gif"])
def test_a_failure_while_rendering_leaves_the_old_file_and_nothing_else(tmp_path, monkeypatch,
                                                                        name):
    out = tmp_path / name
    out.write_bytes(b"the previous recording")
    calls = []
    read_pixels = mujoco.mjr_readPixels

    def fail_on_third_frame(*args):
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("the GPU fell over")
        return read_pixels(*args)

    monkeypatch.setattr(render.mujoco, "mjr_readPixels", fail_on_third_frame)
    positions, times = ramp(SIDE, FORWARD, 0.5)
    with pytest.raises(RuntimeError, match="fell over"):
        render.record(positions, times, out, fps=10, size=(W, H))
    assert len(calls) == 3
    assert list(tmp_path.iterdir()) == [out]
    assert out.read_bytes() == b"the previous recording"


def test_view_without_a_display_says_why_and_what_to_do(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    positions, times = still(REST)
    with pytest.raises(InputError) as err:
        render.view(positions, times)
    message = str(err.value)
    assert "no display" in message and "--record" in message
    assert "\n" not in message


def test_view_with_a_display_that_cannot_be_opened_says_so(monkeypatch):
    # The viewer itself would exit the whole process here; view() must fail cleanly first.
    pytest.importorskip("glfw")
    monkeypatch.setenv("DISPLAY", ":4711")  # no X server listens there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    positions, times = still(REST)
    with pytest.raises(InputError, match="cannot open a window"):
        render.view(positions, times)


def test_renders_headless_whatever_mujoco_was_imported_with(tmp_path):
    # mujoco binds its OpenGL backend at import; render must work when it was imported
    # first, with no display and MUJOCO_GL unset (the way `styler` imports it via arm.py).
    env = {k: v for k, v in os.environ.items()
           if k not in ("DISPLAY", "WAYLAND_DISPLAY", "MUJOCO_GL", "PYOPENGL_PLATFORM")}
    env["PYTHONPATH"] = os.pathsep.join([str(Path(render.__file__).parents[1]),
                                         env.get("PYTHONPATH", "")])
    script = (
        "import mujoco, numpy as np\n"
        "from styler.robot.arm import load_arm\n"
        "from styler.show.render import record\n"
        "q = np.stack([load_arm().rest_pose()] * 2)\n"
        f"print(record(q, np.array([0.0, 0.2]), {str(tmp_path / 'a.mp4')!r}, fps=10,"
        " size=(64, 48)).frames)\n"
    )
    done = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True,
                          text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "3"
    assert iio.imread(tmp_path / "a.mp4", index=None).shape == (3, 48, 64, 3)
