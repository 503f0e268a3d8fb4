"""Pictures of arm motion: headless recording to MP4/GIF, with an optional translucent neutral
"ghost" arm, and MuJoCo's interactive viewer.

Headless rendering needs no environment set up front: mujoco binds its OpenGL backend when it
is first imported (from MUJOCO_GL at that moment), so this module picks the context itself each
time it renders — EGL when there is no display and MUJOCO_GL is unset, else what MUJOCO_GL says.
"""

from __future__ import annotations

import contextlib
import copy
import os
import re
import secrets
import sys
import time
import warnings
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from tqdm import tqdm

from styler.errors import InputError
from styler.motion.trajectory import Trajectory
from styler.robot.arm import Arm, load_arm

FORMATS: tuple[str, ...] = (".mp4", ".gif")
"""File extensions `record` writes."""

GHOST_RGBA: tuple[float, float, float, float] = (0.45, 0.7, 1.0, 0.3)
"""Colour of the ghost arm: a pale translucent blue, so it reads as a shadow of the motion."""

GHOST_TOLERANCE = 1e-3
"""A ghost part within this of the arm's own (metres, and rotation-matrix entries) is not drawn."""

SHADOW_SIZE = 2048
"""Largest shadow map rendered, in texels a side."""

MAX_GIF_FPS = 50.0
"""GIF delays are whole centiseconds and browsers slow delays under 20 ms to 100 ms."""


@dataclass(frozen=True)
class Camera:
    """A free camera orbiting a point (mujoco.MjvCamera's terms: metres and degrees).

    `azimuth` is the viewing direction in the x-y plane (0 looks along +x), `elevation` its
    tilt (negative looks down).
    """

    lookat: tuple[float, float, float] = (0.15, -0.12, 0.25)
    distance: float = 1.7
    azimuth: float = 118.0
    elevation: float = -10.0


DEFAULT_CAMERA = Camera()
"""From the arm's front right, framing the arm in any pose, the chest, head and table."""


@dataclass(frozen=True)
class RecordResult:
    """What `record` wrote: the file, how many frames it rendered and at what rate."""

    path: Path
    frames: int
    fps: float


def frames(
    qpos_frames: np.ndarray,
    times: np.ndarray,
    *,
    arm: Arm | None = None,
    ghost: np.ndarray | None = None,
    ghost_times: np.ndarray | None = None,
    fps: float = 30.0,
    size: tuple[int, int] = (640, 480),
    camera: Camera | str = DEFAULT_CAMERA,
    caption: bool = True,
) -> Iterator[np.ndarray]:
    """The rendered images (height, width, 3) uint8 of the arm following `qpos_frames` (n, 9).

    Arguments as in `record`; they are checked here, before the first image is drawn.
    """
    arm = arm or load_arm()
    return _draw(arm, _shot(arm, qpos_frames, times, ghost, ghost_times, fps, size, camera),
                 caption)


def record(
    qpos_frames: np.ndarray,
    times: np.ndarray,
    path: str | Path,
    *,
    arm: Arm | None = None,
    ghost: np.ndarray | None = None,
    ghost_times: np.ndarray | None = None,
    fps: float = 30.0,
    size: tuple[int, int] = (640, 480),
    camera: Camera | str = DEFAULT_CAMERA,
    caption: bool = True,
    progress: bool = False,
) -> RecordResult:
    """Render the arm following `qpos_frames` (n, 9) at `times` (n,) to an MP4 or GIF at `path`.

    Frames are taken every 1/fps s from times[0] to times[-1], joint angles linearly
    interpolated. `ghost` (m, 9) is drawn as a translucent arm at the same instants, sampled at
    `ghost_times` (default: `times`, then m must equal n), holding its first/last pose outside
    them; it is visual only. `size` is (width, height); `camera` a Camera or a camera named in
    the model; `caption` prints the time; `progress` shows a bar when rendering is slow. The
    file is written to a temporary file beside `path` and renamed at the end, so a failure
    leaves `path` as it was. A GIF stores identical consecutive frames once, with their delays
    added up.
    """
    arm = arm or load_arm()
    path = Path(path)
    kind = path.suffix.lower()
    check_output(path, fps)
    shot = _shot(arm, qpos_frames, times, ghost, ghost_times, fps, size, camera)
    if kind == ".mp4" and (shot.width % 2 or shot.height % 2):
        raise InputError(f"{shot.width}x{shot.height}: MP4 (H.264) needs an even width and "
                         "height", field="size")

    tmp = path.with_name(f".{path.stem}.{os.getpid()}-{secrets.token_hex(4)}{kind}")
    os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o666))  # mode from the umask
    try:
        writer = (_Mp4Writer(tmp, shot.width, shot.height, fps) if kind == ".mp4"
                  else _GifWriter(tmp, fps))
        with writer, tqdm(total=len(shot.times), unit="frame", desc=path.name, delay=1.0,
                          disable=not progress, leave=False) as bar:
            for image in _draw(arm, shot, caption):
                writer.append(image)
                bar.update()
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    return RecordResult(path=path, frames=len(shot.times), fps=float(fps))


def check_output(path: str | Path, fps: float = 30.0) -> None:
    """Raise InputError unless `record` can write `path` at `fps`: its extension, its folder,
    the frame rate (checked before anything is simulated or drawn)."""
    path = Path(path)
    kind = path.suffix.lower()
    if kind not in FORMATS:
        raise InputError(
            f"cannot write {path.suffix or 'files without an extension'}; use one of "
            f"{', '.join(FORMATS)}",
            source=str(path),
        )
    from styler.motion.files import check_output as check_writable

    check_writable(path)
    _check_fps(fps)
    if kind == ".gif" and fps > MAX_GIF_FPS:
        raise InputError(f"{fps:g} is too fast for a GIF (at most {MAX_GIF_FPS:g})", field="fps")


def check_backend() -> None:
    """Raise InputError saying what to install or set when offscreen rendering cannot start
    (MUJOCO_GL's OpenGL backend, or EGL when headless): a context is made, and MuJoCo's
    renderer started in it (GLFW without a display makes a context that cannot render)."""
    gl = _gl_context(16, 16)
    try:
        with _quiet():  # GLFW's warnings of a missing display: said below
            gl.make_current()
            mujoco.MjrContext(mujoco.MjModel.from_xml_string("<mujoco/>"),
                              mujoco.mjtFontScale.mjFONTSCALE_100.value).free()
    except mujoco.FatalError:
        chosen = os.environ.get("MUJOCO_GL", "").strip()
        raise InputError("its OpenGL context cannot render (no display?); use MUJOCO_GL=egl",
                         source=f"MUJOCO_GL={chosen}" if chosen
                         else "rendering (MUJOCO_GL unset)") from None
    finally:
        with _quiet():
            gl.free()


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Warnings silenced: GLFW warns of a missing display at every call (check_backend says
    it once, in one line)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def view(
    qpos_frames: np.ndarray,
    times: np.ndarray,
    *,
    arm: Arm | None = None,
    ghost: np.ndarray | None = None,
    ghost_times: np.ndarray | None = None,
    loop: bool = True,
) -> None:
    """Play the motion in real time in MuJoCo's interactive viewer until its window is closed.

    Loops when `loop`, else holds the last pose. `ghost` as in `record`. Raises InputError
    saying why when no display can be opened.
    """
    arm = arm or load_arm()
    motion = _motion(qpos_frames, times, "motion")
    neutral = None
    if ghost is not None:
        neutral = _motion(ghost, times if ghost_times is None else ghost_times, "ghost")
    _require_display()
    import mujoco.viewer  # imported here: it needs glfw, which headless installs may lack

    data = mujoco.MjData(arm.model)
    handle = mujoco.viewer.launch_passive(arm.model, data, show_left_ui=False,
                                          show_right_ui=False)
    with handle:
        with handle.lock():
            _aim(handle.cam, DEFAULT_CAMERA)
        painter = _Painter(arm, handle.user_scn, None, data=data, ghost_only=True)
        start = time.monotonic()
        while handle.is_running():
            elapsed = time.monotonic() - start
            if loop and motion.duration > 0:
                elapsed %= motion.duration
            t = np.array([motion.times[0] + elapsed])
            with handle.lock():
                painter.pose(_sample(motion.times, motion.positions, t)[0],
                             None if neutral is None else
                             _sample(neutral.times, neutral.positions, t)[0])
            handle.sync()
            time.sleep(1 / 60)


def display_problem() -> str | None:
    """Why an interactive window cannot open here, or None when it can."""
    if sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        return ("no display (DISPLAY and WAYLAND_DISPLAY are unset): --view needs a desktop "
                "session; use --record out.mp4 instead")
    try:
        import glfw
    except ImportError:
        return "the viewer needs the glfw package; use --record out.mp4 instead"
    # The viewer initialises GLFW in a background thread and exits the process if that fails,
    # so try it here first, where the failure can be reported.
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ok = glfw.init()
    if not ok:
        # glfw words its errors as "(65550) b'X11: Failed to open display :1'"
        why = "; ".join(re.sub(r"^\(\d+\) b?'(.*)'$", r"\1", str(w.message).strip())
                        for w in caught) or "GLFW failed to start"
        return f"cannot open a window ({why}); use --record out.mp4 instead"
    return None


def _require_display() -> None:
    problem = display_problem()
    if problem:
        raise InputError(problem, source="--view")


@dataclass(frozen=True, eq=False)
class _Shot:
    """What to draw: the frame instants, the arm's and the ghost's poses then, the picture."""

    times: np.ndarray  # (k,) s
    poses: np.ndarray  # (k, 9)
    ghost: np.ndarray | None  # (k, 9)
    width: int
    height: int
    camera: mujoco.MjvCamera


def _shot(arm: Arm, positions: np.ndarray, times: np.ndarray, ghost: np.ndarray | None,
          ghost_times: np.ndarray | None, fps: float, size: tuple[int, int],
          camera: Camera | str) -> _Shot:
    motion = _motion(positions, times, "motion")
    neutral = None
    if ghost is not None:
        neutral = _motion(ghost, times if ghost_times is None else ghost_times, "ghost")
    _check_fps(fps)
    width, height = _size(arm.model, size)
    at = motion.times[0] + np.arange(int(np.floor(motion.duration * fps + 1e-9)) + 1) / fps
    return _Shot(
        times=at,
        poses=_sample(motion.times, motion.positions, at),
        ghost=None if neutral is None else _sample(neutral.times, neutral.positions, at),
        width=width,
        height=height,
        camera=_camera(arm.model, camera),
    )


def _check_fps(fps: float) -> None:
    if not (np.isfinite(fps) and fps > 0):
        raise InputError(f"must be a positive number of frames per second, got {fps:g}",
                         field="fps")


def _draw(arm: Arm, shot: _Shot, caption: bool) -> Iterator[np.ndarray]:
    with _Offscreen(arm.model, shot.width, shot.height) as screen:
        painter = _Painter(arm, screen.scene, shot.camera)
        for k, t in enumerate(shot.times):
            painter.pose(shot.poses[k], None if shot.ghost is None else shot.ghost[k])
            text = _caption(t - shot.times[0], shot.ghost is not None) if caption else None
            yield screen.read(text)


class _Offscreen:
    """An offscreen OpenGL framebuffer with a MuJoCo scene, read back as RGB images."""

    def __init__(self, model: mujoco.MjModel, width: int, height: int):
        # A smaller shadow map than the model's: on a CPU (llvmpipe) a 4096² map costs about
        # 0.13 s a frame, a 2048² one half that, and looks the same at video sizes.
        model = copy.copy(model)
        model.vis.quality.shadowsize = min(model.vis.quality.shadowsize, SHADOW_SIZE)
        self.rect = mujoco.MjrRect(0, 0, width, height)
        self.scene = mujoco.MjvScene(model, maxgeom=4 * model.ngeom + 100)
        self._pixels = np.empty((height, width, 3), dtype=np.uint8)
        self._gl = _gl_context(width, height)
        self._gl.make_current()
        font = mujoco.mjtFontScale.mjFONTSCALE_100 if height < 720 else (
            mujoco.mjtFontScale.mjFONTSCALE_150)
        self._context = mujoco.MjrContext(model, font.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)

    def read(self, caption: tuple[str, str] | None = None) -> np.ndarray:
        """Draw the scene (with a caption in the top left corner) and return its pixels."""
        self._gl.make_current()
        mujoco.mjr_render(self.rect, self.scene, self._context)
        if caption:
            mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, mujoco.mjtGridPos.mjGRID_TOPLEFT,
                               self.rect, caption[0], caption[1], self._context)
        mujoco.mjr_readPixels(self._pixels, None, self.rect, self._context)
        return np.flipud(self._pixels).copy()  # OpenGL's rows run bottom to top

    def __enter__(self) -> _Offscreen:
        return self

    def __exit__(self, *exc: object) -> None:
        self._gl.make_current()
        self._context.free()
        self._gl.free()


class _Painter:
    """Poses the arm (and the ghost arm) in a scene from joint angles: kinematics only."""

    def __init__(self, arm: Arm, scene: mujoco.MjvScene, camera: mujoco.MjvCamera | None, *,
                 data: mujoco.MjData | None = None, ghost_only: bool = False):
        self._model = arm.model
        self._qadr = arm.qpos_index
        self._scene = scene
        self._camera = camera
        self._ghost_only = ghost_only  # the viewer draws the arm itself; only add the ghost
        self._data = data if data is not None else mujoco.MjData(arm.model)
        self._ghost_data = mujoco.MjData(arm.model)
        self._option = mujoco.MjvOption()
        self._perturb = mujoco.MjvPerturb()

    def pose(self, q: np.ndarray, ghost: np.ndarray | None) -> None:
        """Set the arm to `q` and draw the ghost at `ghost` (both (9,), JOINTS order)."""
        self._data.qpos[self._qadr] = q
        mujoco.mj_kinematics(self._model, self._data)
        mujoco.mj_camlight(self._model, self._data)
        if self._ghost_only:
            self._scene.ngeom = 0
        else:
            mujoco.mjv_updateScene(self._model, self._data, self._option, None, self._camera,
                                   mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
            for k in range(self._scene.ngeom):
                # the table shadowing itself speckles its faces ("shadow acne") at a shadow
                # map size a CPU renders quickly; the arm's shadows are the ones that matter
                geom = self._scene.geoms[k]
                if geom.category == mujoco.mjtCatBit.mjCAT_STATIC:
                    geom.castshadow = 0
        if ghost is None:
            return
        self._ghost_data.qpos[self._qadr] = ghost
        mujoco.mj_kinematics(self._model, self._ghost_data)
        moved = (np.linalg.norm(self._ghost_data.geom_xpos - self._data.geom_xpos, axis=1)
                 > GHOST_TOLERANCE) | (
            np.abs(self._ghost_data.geom_xmat - self._data.geom_xmat).max(axis=1)
            > GHOST_TOLERANCE)
        first = self._scene.ngeom
        mujoco.mjv_addGeoms(self._model, self._ghost_data, self._option, self._perturb,
                            mujoco.mjtCatBit.mjCAT_DYNAMIC.value, self._scene)
        for k in range(first, self._scene.ngeom):
            geom = self._scene.geoms[k]
            if geom.objtype == mujoco.mjtObj.mjOBJ_GEOM and not moved[geom.objid]:
                # where the ghost coincides with the arm it would only tint it: skip it
                geom.type = mujoco.mjtGeom.mjGEOM_NONE
                continue
            geom.rgba[:] = GHOST_RGBA
            geom.transparent = 1
            geom.castshadow = 0
            geom.matid = -1
            geom.emission = 0.25
            geom.segid = -1


class _Mp4Writer:
    """H.264 MP4 through the ffmpeg binary that imageio-ffmpeg ships."""

    def __init__(self, path: Path, width: int, height: int, fps: float):
        import imageio_ffmpeg

        self._frames = imageio_ffmpeg.write_frames(
            str(path), (width, height), fps=fps, codec="libx264", quality=8,
            macro_block_size=2, ffmpeg_log_level="error",
            output_params=["-movflags", "+faststart"],
        )
        self._frames.send(None)

    def append(self, frame: np.ndarray) -> None:
        self._frames.send(np.ascontiguousarray(frame))

    def __enter__(self) -> _Mp4Writer:
        return self

    def __exit__(self, *exc: object) -> None:
        self._frames.close()


class _GifWriter:
    """Animated GIF through Pillow, looping, with per-frame delays that keep real time."""

    def __init__(self, path: Path, fps: float):
        self._path = path
        self._fps = fps
        self._frames: list[Any] = []

    def append(self, frame: np.ndarray) -> None:
        from PIL import Image

        self._frames.append(Image.fromarray(frame).quantize(256, dither=Image.Dither.NONE))

    def __enter__(self) -> _GifWriter:
        return self

    def __exit__(self, exc_type: object, *exc: object) -> None:
        if exc_type is not None or not self._frames:
            return
        # Delays are whole centiseconds: round the frame start times, not each delay, so
        # rounding errors do not add up over the clip.
        ticks = np.round(np.arange(len(self._frames) + 1) * 100 / self._fps).astype(int)
        delays = (np.diff(ticks) * 10).tolist()
        first, *rest = self._frames
        first.save(self._path, format="GIF", save_all=True, append_images=rest,
                   duration=delays, loop=0, disposal=1)


def _gl_context(width: int, height: int) -> Any:
    """An OpenGL context: EGL when headless with MUJOCO_GL unset, otherwise MUJOCO_GL's choice."""
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend and sys.platform.startswith("linux") and not (
        os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")
    ):
        backend = "egl"
    hook = sys.unraisablehook
    sys.unraisablehook = _ignore  # a half-made context's __del__ fails too: not news
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        else:
            GLContext = mujoco.GLContext
        with _quiet():
            return GLContext(width, height)
    except Exception as exc:  # leaving this block frees the half-made context, hook in place
        problem = _backend_problem(backend, exc)
    finally:
        sys.unraisablehook = hook
    chosen = os.environ.get("MUJOCO_GL", "").strip()
    raise InputError(problem, source=f"MUJOCO_GL={chosen}" if chosen else
                     f"rendering ({backend or 'default OpenGL'}, MUJOCO_GL unset)")


INSTALL = {
    "osmesa": ("OSMesa", "apt-get install libosmesa6", "egl"),
    "egl": ("EGL", "apt-get install libegl1 libgl1-mesa-dri", "osmesa"),
}
"""Per headless backend: its library, how to install it (Debian/Ubuntu), the alternative."""


def _backend_problem(backend: str, exc: Exception) -> str:
    """One line: why the OpenGL context failed and what to install or set instead."""
    if isinstance(exc, ImportError) and "PYOPENGL_PLATFORM" in str(exc):
        return (f"PYOPENGL_PLATFORM={os.environ.get('PYOPENGL_PLATFORM')} selects another "
                "OpenGL platform; unset PYOPENGL_PLATFORM")
    if backend not in INSTALL:
        return (f"cannot create an OpenGL context ({exc}); without a working display, use "
                "MUJOCO_GL=egl")
    library, install, other = INSTALL[backend]
    # PyOpenGL raises NullFunctionError when the library itself is missing
    if type(exc).__name__ == "NullFunctionError" or isinstance(exc, ImportError | OSError):
        return f"{library} is not installed: {install} (Debian/Ubuntu), or use MUJOCO_GL={other}"
    return f"cannot create an {library} context ({exc}); {install}, or use MUJOCO_GL={other}"


def _ignore(_: object) -> None:
    return None


def _motion(positions: np.ndarray, times: np.ndarray, what: str) -> Trajectory:
    """Validate a motion the way every trajectory is validated, naming which one is wrong."""
    try:
        return Trajectory(times=np.asarray(times, dtype=float),
                          positions=np.asarray(positions, dtype=float))
    except InputError as exc:
        raise exc.at(source=what) from None


def _sample(times: np.ndarray, positions: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Positions linearly interpolated at `at`, holding the end poses outside `times`."""
    at = np.clip(at, times[0], times[-1])
    k = np.clip(np.searchsorted(times, at, side="right") - 1, 0, len(times) - 2)
    w = ((at - times[k]) / (times[k + 1] - times[k]))[:, None]
    return positions[k] * (1 - w) + positions[k + 1] * w


def _size(model: mujoco.MjModel, size: tuple[int, int]) -> tuple[int, int]:
    try:
        width, height = (int(v) for v in size)
    except (TypeError, ValueError):
        raise InputError(f"must be (width, height) in pixels, got {size!r}", field="size") from None
    limit = (model.vis.global_.offwidth, model.vis.global_.offheight)
    if not (0 < width <= limit[0] and 0 < height <= limit[1]):
        raise InputError(f"{width}x{height} is outside 1x1 to {limit[0]}x{limit[1]} pixels "
                         "(the model's offscreen buffer)", field="size")
    return width, height


def _camera(model: mujoco.MjModel, camera: Camera | str) -> mujoco.MjvCamera:
    view_camera = mujoco.MjvCamera()
    if isinstance(camera, str):
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA.value, camera)
        if cam_id < 0:
            raise InputError(f"the model has no camera named {camera!r}", field="camera")
        view_camera.type = mujoco.mjtCamera.mjCAMERA_FIXED.value
        view_camera.fixedcamid = cam_id
    else:
        _aim(view_camera, camera)
    return view_camera


def _aim(view_camera: mujoco.MjvCamera, camera: Camera) -> None:
    view_camera.type = mujoco.mjtCamera.mjCAMERA_FREE.value
    view_camera.lookat[:] = camera.lookat
    view_camera.distance = camera.distance
    view_camera.azimuth = camera.azimuth
    view_camera.elevation = camera.elevation


def _caption(t: float, with_ghost: bool) -> tuple[str, str]:
    labels, values = ["t"], [f"{t:5.2f} s"]
    if with_ghost:
        labels.append("ghost")
        values.append("neutral")
    return "\n".join(labels), "\n".join(values)

