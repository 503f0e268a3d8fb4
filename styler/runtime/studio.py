"""The studio page of `styler serve` (issue 11): choose, check, preview and perform any
gesture × emotion from a browser. Static files from styler/runtime/static (no build step, no
network), and the endpoints behind them:

    GET /                             the page; GET /static/{file}: its script and style
    GET /library                      gesture and emotion names (with descriptions), joints
    GET /check?gesture&emotion&intensity     the verdict, and what --fix would do
    GET /preview?gesture&emotion&intensity   GIF: the motion in MuJoCo, the neutral as a ghost
    GET /plot?gesture&emotion&intensity&torque=1   PNG: joint angles styled vs neutral (+torque)
    GET /hardware                     servo health with --hw (the simulation has none)

Checks, renders and plots run in one worker process (spawned on first use), so they never
hold the interpreter the control loop runs in; results are cached by choice.
"""

from __future__ import annotations

import asyncio
import math
import multiprocessing
import os
import tempfile
import threading
from collections import OrderedDict
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import APIRouter
from fastapi.responses import FileResponse, JSONResponse, Response

from styler.errors import InputError
from styler.library import Library
from styler.robot.arm import JOINTS
from styler.style.transform import MAX_INTENSITY

STATIC = Path(__file__).with_name("static")
TYPES = {".html": "text/html; charset=utf-8", ".js": "text/javascript; charset=utf-8",
         ".css": "text/css; charset=utf-8"}

PREVIEW_FPS = 6.0
"""Frames per second of a preview GIF (small and quick to render)."""

PREVIEW_SIZE = (320, 240)
"""Width and height of a preview, pixels."""

PLOT_JOINTS = 3
"""Joints a plot shows by default: those the styled motion moves most."""

CACHE_SIZE = 48
"""Results kept per kind (verdicts, previews, plots)."""


@dataclass(frozen=True)
class Choice:
    """A validated gesture × emotion × intensity."""

    gesture: str
    emotion: str
    intensity: float

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready view."""
        return {"gesture": self.gesture, "emotion": self.emotion, "intensity": self.intensity}


def parse_choice(library: Library, gesture: str | None, emotion: str | None,
                 intensity: str | None) -> Choice:
    """The choice from query strings; InputError (naming the field) for anything wrong."""
    if not gesture:
        raise InputError(f"choose one: {', '.join(library.gesture_names())}", field="gesture")
    library.gesture(gesture)  # unknown names raise, listing the known ones
    emotion = (emotion or "neutral").strip()
    library.blend(emotion)  # a blend that does not parse raises here
    text = "1" if intensity is None else intensity.strip()
    try:
        x = float(text)
    except ValueError:
        raise InputError(f"must be a number from 0 to {MAX_INTENSITY:g}, got {text!r}",
                         field="intensity") from None
    if not (math.isfinite(x) and 0 <= x <= MAX_INTENSITY):
        raise InputError(f"must be 0 to {MAX_INTENSITY:g}, got {text}", field="intensity")
    return Choice(gesture, emotion, round(x, 3))


# ---- the worker process -------------------------------------------------------------------

_library: Library | None = None
_prepared: OrderedDict = OrderedDict()


def _init_worker(library: Library, parent: int) -> None:
    """Runs in the worker: remember the library; exit when the server process is gone."""
    global _library
    _library = library

    def watch() -> None:
        while os.getppid() == parent:
            threading.Event().wait(1.0)
        os._exit(0)

    threading.Thread(target=watch, daemon=True).start()


def _prepare(choice: Choice):
    """The choice styled, checked and (if needed) repaired, memoised in the worker."""
    if choice not in _prepared:
        _prepared[choice] = _library.check(choice.gesture, choice.emotion, choice.intensity,
                                           fix=True)
        while len(_prepared) > 16:
            _prepared.popitem(last=False)
    return _prepared[choice]


def _verdict(choice: Choice) -> dict[str, Any]:
    """The physics check of the styled motion as it is, and what --fix does about it."""
    from styler.library.repair import format_repair
    from styler.physics.check import UNITS, format_report

    p = _prepare(choice)
    fixed = p.repair
    report = fixed.original if fixed is not None else p.report
    violations = [{"kind": v.kind, "joint": v.joint, "time": v.time, "value": v.value,
                   "limit": v.limit, "unit": UNITS.get(v.kind, ""), "duration": v.duration,
                   "source": v.source} for v in report.violations]
    if fixed is None:
        fix = {"needed": False, "feasible": True, "text": "nothing to fix: feasible as styled"}
    else:
        fix = {"needed": True, "feasible": fixed.feasible, "slowdown": fixed.slowdown,
               "intensity": fixed.intensity, "reason": fixed.reason,
               "text": format_repair(fixed)}
    return {**choice.to_dict(), "feasible": report.feasible, "duration": p.styled.duration,
            "neutral_duration": p.neutral.duration, "violations": violations, "fix": fix,
            "report": format_report(report)}


def _preview(choice: Choice) -> bytes:
    """GIF of the motion as it would play (repaired if --fix changes it), in simulation, with
    the neutral as a ghost: the picture of `play --sim --record x.gif --ghost`."""
    from styler.physics.sim import simulate
    from styler.show import render

    p = _prepare(choice)
    motion = p.playable or p.styled
    sim = simulate(motion, hold=0.3)
    with tempfile.TemporaryDirectory(prefix="styler-preview-") as tmp:
        path = Path(tmp) / "preview.gif"
        render.record(sim.qpos, sim.times, path, fps=PREVIEW_FPS, size=PREVIEW_SIZE,
                      ghost=p.neutral.positions, ghost_times=p.neutral.times + sim.times[0])
        return path.read_bytes()


def _plot(choice: Choice, torque: bool, joints: tuple[str, ...]) -> bytes:
    """PNG of joint angles, styled against neutral (and torque against the servo band)."""
    from styler.physics.check import required_torques
    from styler.show.plot import plot_angles

    p = _prepare(choice)
    if not joints:
        span = np.ptp(p.styled.positions, axis=0)
        joints = tuple(JOINTS[j] for j in sorted(np.argsort(span)[::-1][:PLOT_JOINTS]))
    tq = required_torques(p.styled) if torque else None
    with tempfile.TemporaryDirectory(prefix="styler-plot-") as tmp:
        path = Path(tmp) / "plot.png"
        plot_angles(path, p.neutral, p.styled, joints=joints, torque=tq,
                    title=f"{choice.emotion} {choice.gesture} at {choice.intensity:g}")
        return path.read_bytes()


# ---- the server side ----------------------------------------------------------------------


class Worker:
    """One spawned worker process and a cache of its results (futures, so a request made
    while the same one is under way waits for it instead of starting another)."""

    def __init__(self, library: Library):
        self.library = library
        self._pool: ProcessPoolExecutor | None = None
        self._lock = threading.Lock()
        self._cache: OrderedDict[tuple, Future] = OrderedDict()

    def _executor(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                1, mp_context=multiprocessing.get_context("spawn"), initializer=_init_worker,
                initargs=(self.library, os.getpid()))
        return self._pool

    def submit(self, fn, *args) -> Future:
        """The (cached) future of fn(*args) in the worker."""
        key = (fn.__name__, *args)
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                return self._cache[key]
            try:
                future = self._executor().submit(fn, *args)
            except BrokenProcessPool:  # the worker died: start another
                self._pool = None
                future = self._executor().submit(fn, *args)
            self._cache[key] = future
            while len(self._cache) > 3 * CACHE_SIZE:
                self._cache.popitem(last=False)
        future.add_done_callback(lambda f: self._forget(key, f))
        return future

    def _forget(self, key: tuple, future: Future) -> None:
        """Drop a failed result from the cache (the next request tries again)."""
        if not future.cancelled() and future.exception() is None:
            return
        with self._lock:
            if self._cache.get(key) is future:
                del self._cache[key]
            if not future.cancelled() and isinstance(future.exception(), BrokenProcessPool):
                self._pool = None

    async def run(self, fn, *args):
        """Await fn(*args) in the worker, off the event loop."""
        return await asyncio.wrap_future(self.submit(fn, *args))

    def close(self) -> None:
        """End the worker process."""
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)


def _hardware(performer) -> dict[str, Any]:
    """Each servo's last health reading (hw), or a note that the simulation has none."""
    state = performer.state()
    backend = performer.backend
    doc: dict[str, Any] = {"backend": backend.name, "running": state["running"],
                           "fault": state["fault"], "servos": None}
    if backend.name != "hw":
        doc["note"] = "the simulation has no servo health to read"
        return doc
    from hw.bus import decode_hardware_error

    health = performer.health
    servos = []
    for k, servo in enumerate(backend.config.joints):
        entry: dict[str, Any] = {"joint": servo.joint, "id": servo.id, "hardware_error": None,
                                 "errors": [], "temperature": None, "voltage": None}
        if health is not None:
            if health.hardware_error is not None:
                bits = int(health.hardware_error[k])
                entry.update(hardware_error=bits, errors=list(decode_hardware_error(bits)))
            if health.temperature is not None:
                entry["temperature"] = float(health.temperature[k])
            if health.voltage is not None:
                entry["voltage"] = float(health.voltage[k])
        servos.append(entry)
    doc.update(servos=servos, read=health is not None,
               port=getattr(backend, "port", None) or backend.config.bus.port)
    return doc


def studio_routes(performer) -> APIRouter:
    """The studio's page and endpoints over a performer (see the module docstring)."""
    from styler.runtime.server import clean

    router = APIRouter()
    library: Library = performer.library
    worker = Worker(library)
    names: dict[str, Any] = {}

    def choice(gesture, emotion, intensity) -> Choice:
        return parse_choice(library, gesture, emotion, intensity)

    @router.get("/", include_in_schema=False)
    def page() -> FileResponse:
        return FileResponse(STATIC / "index.html", media_type=TYPES[".html"],
                            headers={"Cache-Control": "no-cache"})

    @router.get("/static/{name}", include_in_schema=False)
    def static(name: str) -> FileResponse:
        path = STATIC / name
        if Path(name).name != name or path.suffix not in TYPES or not path.is_file():
            raise InputError(f"no static file {name!r}", field="id")
        return FileResponse(path, media_type=TYPES[path.suffix],
                            headers={"Cache-Control": "no-cache"})

    @router.get("/library")
    def library_names() -> JSONResponse:
        if not names:
            gestures = {n: library.gesture(n).metadata.get("description", "")
                        for n in library.gesture_names()}
            emotions = {"neutral": "the gesture as authored"}
            for n in library.emotion_names()[1:]:
                emotions[n] = library.emotion(n).description
            names.update(gestures=gestures, emotions=emotions, joints=list(JOINTS),
                         max_intensity=MAX_INTENSITY, backend=performer.backend.name)
        return JSONResponse(names)

    @router.get("/check")
    async def check(gesture: str | None = None, emotion: str | None = None,
                    intensity: str | None = None) -> JSONResponse:
        c = await asyncio.to_thread(choice, gesture, emotion, intensity)
        return JSONResponse(clean(await worker.run(_verdict, c)))

    @router.get("/preview")
    async def preview(gesture: str | None = None, emotion: str | None = None,
                      intensity: str | None = None) -> Response:
        c = await asyncio.to_thread(choice, gesture, emotion, intensity)
        return Response(await worker.run(_preview, c), media_type="image/gif",
                        headers={"Cache-Control": "max-age=3600"})

    @router.get("/plot")
    async def plot(gesture: str | None = None, emotion: str | None = None,
                   intensity: str | None = None, torque: str = "0",
                   joints: str = "") -> Response:
        c = await asyncio.to_thread(choice, gesture, emotion, intensity)
        picked = tuple(j for j in joints.split(",") if j)
        for j in picked:
            if j not in JOINTS:
                raise InputError(f"unknown joint {j!r}; use {', '.join(JOINTS)}",
                                 field="joints")
        png = await worker.run(_plot, c, torque not in ("", "0", "false"), picked)
        return Response(png, media_type="image/png", headers={"Cache-Control": "max-age=3600"})

    @router.get("/hardware")
    def hardware() -> JSONResponse:
        return JSONResponse(clean(_hardware(performer)))

    return router
