"""`styler serve`: the performer over HTTP and a WebSocket (FastAPI on uvicorn), a thin layer in
which every endpoint is one `Performer` call.

    GET  /state                       pose, velocity, mood, playing, queue, backend, fault
    POST /perform                     {"gesture", "emotion"?, "intensity"?, "when"?, "blend"?}
                                      → 202 the performance {"id", "state", "duration",
                                      "markers", ...}; 409 busy (when=if_idle); 422 infeasible
                                      even after repair (with "violations")
    GET  /performances/{id}           the performance; POST /performances/{id}/cancel
    POST /mood                        {"emotion": spec | null, "intensity"?, "ramp"?,
                                      "restyle"?: "next" | "now"} → the mood
    POST /stop                        smooth stop, queue cleared; POST /estop: the safe state
    WS   /events                      every performer event as one JSON object per message

Every error is `{"error": "one line"}`: 400 bad input (naming the valid choices; also a gesture
and emotion that cannot be styled together, e.g. a tempo off by orders of magnitude), 404
unknown id or path, 500 a request whose planning failed (a bug; the performer runs on), 503 the
performer has ended (after a fault or an estop: every command but /estop, with the same reason;
/state says which, "stopped_by" and "safe_state").
"""

from __future__ import annotations

import asyncio
import contextlib
import ipaddress
import json
import math
import queue
import signal
import socket
import sys
import threading
import time
from typing import Any, Literal, TextIO

import numpy as np
import uvicorn
from fastapi import FastAPI, Request, WebSocket
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict
from starlette.exceptions import HTTPException
from starlette.websockets import WebSocketDisconnect

from styler.errors import InputError
from styler.library import Library
from styler.motion.numbers import is_integer
from styler.runtime.performance import WHEN, Performance
from styler.runtime.performer import Performer

HOST, PORT = "127.0.0.1", 8765
DRAIN_WAIT = 2.0
"""s a shutdown waits, after the arm has stopped, for the WebSockets to send the last events."""

EXIT_INTERRUPTED, EXIT_TERMINATED = 130, 143


class _Body(BaseModel):
    model_config = ConfigDict(extra="forbid", strict=True)


class PerformRequest(_Body):
    """POST /perform."""

    gesture: str
    emotion: str | None = None
    intensity: float | None = None
    when: Literal[WHEN] = "queue"  # type: ignore[valid-type]
    blend: float = 0.3


class MoodRequest(_Body):
    """POST /mood."""

    emotion: str | None
    intensity: float = 1.0
    ramp: float = 1.0
    restyle: Literal["next", "now"] = "next"


BODIES = {"/perform": PerformRequest, "/mood": MoodRequest}


def clean(value: Any) -> Any:
    """JSON-ready: numpy scalars and arrays as Python values, nan and ±inf as None."""
    if isinstance(value, dict):
        return {str(k): clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple | np.ndarray):
        return [clean(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _reply(doc: Any, status: int = 200) -> JSONResponse:
    return JSONResponse(clean(doc), status_code=status)


def _error(message: str, status: int, **extra: Any) -> JSONResponse:
    return _reply({"error": message, **extra}, status)


def _validation_message(request: Request, exc: RequestValidationError) -> str:
    """One line for the first problem of a request body."""
    first = exc.errors()[0]
    loc = ".".join(str(p) for p in first.get("loc", ()) if p != "body")
    kind = first.get("type", "")
    model = BODIES.get(request.url.path)
    fields = ", ".join(model.model_fields) if model else ""
    if kind == "json_invalid":
        return f"the body is not valid JSON ({first.get('ctx', {}).get('error', first['msg'])})"
    if kind == "extra_forbidden":
        return f"unknown field {loc!r}; use {fields}"
    if not loc and kind == "missing":
        return f"the request needs a JSON object as its body ({fields})"
    if not loc:
        return f"the body must be a JSON object ({fields}): {first['msg']}"
    return f"{loc}: {first['msg']}"


def _handle(handle: Performance) -> dict[str, Any]:
    """A performance as the API shows it: with why it was refused, if it was."""
    doc = handle.to_dict()
    if handle.refusal:
        doc["refusal"] = handle.refusal
    return doc


def _performance(handle: Performance) -> JSONResponse:
    """A fresh or refused handle as the reply of POST /perform."""
    doc = _handle(handle)
    if handle.state == "failed":  # planning it raised: bad input, or a bug (this request's only)
        return _reply({**doc, "error": handle.reason}, 400 if handle.refusal == "invalid" else 500)
    if handle.state != "refused":
        return _reply(doc, 202)
    doc["error"] = handle.reason
    if handle.refusal == "busy":
        return _reply(doc, 409)
    doc.setdefault("violations", [])
    return _reply(doc, 422)


class _JsonBodies:
    """ASGI middleware: every request body is read as JSON, whatever its content type says
    (`curl -d` labels it a form)."""

    def __init__(self, app):
        self.app = app

    async def __call__(self, scope, receive, send):
        if scope["type"] == "http":
            headers = [(k, v) for k, v in scope["headers"] if k != b"content-type"]
            scope = {**scope, "headers": [*headers, (b"content-type", b"application/json")]}
        await self.app(scope, receive, send)


def create_app(performer: Performer) -> FastAPI:
    """The HTTP and WebSocket API over a started performer (see the module docstring)."""
    app = FastAPI(title="styler", summary="emotional motion styling of a robot arm, live")
    app.add_middleware(_JsonBodies)

    @app.exception_handler(RequestValidationError)
    async def bad_body(request: Request, exc: RequestValidationError) -> JSONResponse:
        return _error(_validation_message(request, exc), 400)

    @app.exception_handler(InputError)
    async def bad_input(request: Request, exc: InputError) -> JSONResponse:
        if exc.field == "performer":
            return _error(exc.problem, 503)  # the reason, as /state "ended" says it
        return _error(exc.message, 404 if exc.field == "id" else 400, field=exc.field)

    @app.exception_handler(HTTPException)
    async def http_error(request: Request, exc: HTTPException) -> JSONResponse:
        if exc.status_code == 404 and exc.detail == "Not Found":
            return _error(f"no endpoint {request.method} {request.url.path}; see /docs", 404)
        return _error(str(exc.detail), exc.status_code)

    @app.exception_handler(Exception)
    async def bug(request: Request, exc: Exception) -> JSONResponse:
        return _error(f"internal error: {exc!r}", 500)

    # plain `def` endpoints: FastAPI runs them in its thread pool, off the event loop (perform
    # styles and checks in the caller's thread, 50–250 ms)

    @app.get("/state")
    def state() -> JSONResponse:
        return _reply(performer.state())

    @app.post("/perform", status_code=202)
    def perform(body: PerformRequest) -> JSONResponse:
        handle = performer.perform(body.gesture, body.emotion, body.intensity, body.when,
                                   body.blend)
        response = _performance(handle)
        response.headers["Location"] = f"/performances/{handle.id}"
        return response

    @app.get("/performances/{performance_id}")
    def performance(performance_id: str) -> JSONResponse:
        return _reply(_handle(performer.performance(performance_id)))

    @app.post("/performances/{performance_id}/cancel")
    def cancel(performance_id: str) -> JSONResponse:
        handle = performer.performance(performance_id)
        performer.cancel(handle)
        return _reply(_handle(handle))

    @app.post("/mood")
    def mood(body: MoodRequest) -> JSONResponse:
        return _reply(performer.set_mood(body.emotion, body.intensity, body.ramp,
                                         body.restyle).to_dict())

    @app.post("/stop")
    def stop() -> JSONResponse:
        performer.stop()
        return _reply(performer.state())

    @app.post("/estop")
    def estop() -> JSONResponse:
        return _reply({"safe_state": performer.estop(), **performer.state()})

    app.state.feeds = feeds = set()

    @app.websocket("/events")
    async def events(ws: WebSocket) -> None:
        q = performer.subscribe(_Feed())  # before the handshake ends: no event is missed
        feeds.add(q)
        ready: asyncio.Queue[dict] = asyncio.Queue()
        threading.Thread(target=_pump, args=(q, asyncio.get_running_loop(), ready),
                         daemon=True, name="events-pump").start()
        gone = None
        try:
            await ws.accept()
            gone = asyncio.ensure_future(_until_closed(ws))
            while True:
                event = asyncio.ensure_future(ready.get())
                await asyncio.wait({event, gone}, return_when=asyncio.FIRST_COMPLETED)
                if not event.done():
                    event.cancel()
                    break
                await ws.send_text(json.dumps(clean(event.result())))
                q.sent += 1
        except (WebSocketDisconnect, RuntimeError, OSError):  # the client left as we sent
            pass
        finally:
            feeds.discard(q)
            performer.unsubscribe(q)
            q.put(None)  # ends the pump
            if gone is not None:
                gone.cancel()

    from styler.runtime.studio import studio_routes  # the studio page at / (issue 11)

    app.include_router(studio_routes(performer))
    return app


class _Feed:
    """A WebSocket's queue of events, counting those put in and those sent on, so that a
    shutdown can wait until the last ones have left (`idle`)."""

    def __init__(self) -> None:
        self._q: queue.SimpleQueue = queue.SimpleQueue()
        self.put_in = self.sent = 0

    def put(self, event: dict | None) -> None:
        if event is not None:
            self.put_in += 1
        self._q.put(event)

    def get(self) -> dict | None:
        return self._q.get()

    def idle(self) -> bool:
        """Every event put in has been sent."""
        return self.sent >= self.put_in


def _pump(q, loop: asyncio.AbstractEventLoop, ready: asyncio.Queue) -> None:
    """Hands a subscriber's events (a blocking queue) to the event loop, until None."""
    while (event := q.get()) is not None:
        try:
            loop.call_soon_threadsafe(ready.put_nowait, event)
        except RuntimeError:  # the loop has closed
            return


async def _until_closed(ws: WebSocket) -> None:
    """Returns when the client closes the socket (what it sends is ignored)."""
    with contextlib.suppress(WebSocketDisconnect):
        while (await ws.receive())["type"] != "websocket.disconnect":
            pass


# ---- the server process ------------------------------------------------------------------


def is_loopback(host: str) -> bool:
    """Whether `host` names this machine only (127.0.0.0/8, ::1, localhost)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def listen(host: str, port: int, allow_remote: bool = False) -> socket.socket:
    """A bound, listening TCP socket; InputError for a host beyond this machine without
    `allow_remote`, a port beyond 0..65535 (0: any free one, which `serve` prints), or an
    address that cannot be had."""
    if not (is_integer(port) and 0 <= port <= 65535):
        raise InputError(f"must be 1 to 65535 (or 0: any free port), got {port!r}",
                         field="--http-port")
    if not is_loopback(host) and not allow_remote:
        raise InputError(f"{host} would accept connections from other machines, and the API "
                         "moves the arm without authentication; add --allow-remote to mean it",
                         field="--http-host")
    try:
        infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
        family, kind, proto, _, address = infos[0]
        sock = socket.socket(family, kind, proto)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind(address)
        sock.listen(128)
    except OSError as e:
        raise InputError(f"cannot listen on {host}:{port}: {e.strerror or e}",
                         field="--http-port") from None
    return sock


class _Server(uvicorn.Server):
    """uvicorn's server, remembering the first signal that asked it to stop. From then on its
    performer takes no new gesture or mood (a request still in flight gets a 503), and the arm
    is stopped and put in its safe state *before* the server closes its connections, so that
    every WebSocket gets the last events (`cancelled`, `stopped`); a second signal closes at
    once."""

    signal: int | None = None
    performer: Performer | None = None
    feeds: set[_Feed] | None = None
    final = ""  # the performer's settle(), once made

    def handle_exit(self, sig: int, frame) -> None:
        first = self.signal is None
        if first:
            self.signal = sig
        if first and self.performer is not None:
            self.performer.refuse_new("the server is shutting down")
            threading.Thread(target=self._settle_then_exit, args=(sig,), daemon=True,
                             name="serve-settle").start()
            return
        super().handle_exit(sig, frame)

    def _settle_then_exit(self, sig: int) -> None:
        self.final = self.performer.settle("the server is shutting down")
        deadline = time.monotonic() + DRAIN_WAIT
        while time.monotonic() < deadline and not (
                self.performer.delivered() and all(f.idle() for f in list(self.feeds or ()))):
            time.sleep(0.01)
        super().handle_exit(sig, None)


def serve(performer: Performer, host: str = HOST, port: int = PORT, *,
          allow_remote: bool = False, sock: socket.socket | None = None,
          out: TextIO | None = None, err: TextIO | None = None) -> int:
    """Start the performer, answer HTTP and WebSocket requests until SIGINT or SIGTERM, then
    stop the arm smoothly, put it in its safe state and release the backend. Prints where it
    listens, one line per fault, and the arm's final state; returns the exit status (0, 130
    after SIGINT, 143 after SIGTERM)."""
    out, err = out or sys.stdout, err or sys.stderr
    sock = sock or listen(host, port, allow_remote)
    host, port = sock.getsockname()[:2]
    if not is_loopback(host):
        print(f"styler serve: warning: listening on {host}:{port}, beyond this machine: "
              "anyone who can reach it can move the arm", file=err, flush=True)
    app = create_app(performer)
    config = uvicorn.Config(app, log_level="warning", access_log=False,
                            timeout_graceful_shutdown=2, lifespan="off")
    server = _Server(config)
    server.performer = performer
    server.feeds = app.state.feeds
    # from now on a signal stops the server, even one that comes before it runs (uvicorn
    # installs its own while it runs, then restores these and raises the signal again)
    previous = {s: signal.signal(s, server.handle_exit) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            performer.start()
        except BaseException:
            performer.close()
            raise
        faults = performer.subscribe()
        watcher = threading.Thread(target=_report_faults, args=(faults, err), daemon=True)
        watcher.start()
        where = f"http://{host}:{port}" if ":" not in host else f"http://[{host}]:{port}"
        print(f"styler serve: {_backend_text(performer)} at {performer.rate:g} Hz, control "
              f"loop at {performer.loop_priority}; listening on {where} (Ctrl-C to stop)",
              file=out, flush=True)
        try:
            server.run(sockets=[sock])
        finally:
            final = server.final or performer.settle("the server is shutting down")
            performer.unsubscribe(faults)
            faults.put(None)
            performer.close()
    finally:
        sock.close()
        for s, handler in previous.items():
            signal.signal(s, handler)
    why = {signal.SIGINT: "interrupted (Ctrl-C)", signal.SIGTERM: "terminated (SIGTERM)"}
    print(f"styler serve: {why.get(server.signal, 'stopped')}; {final}", file=out, flush=True)
    return {signal.SIGINT: EXIT_INTERRUPTED, signal.SIGTERM: EXIT_TERMINATED}.get(
        server.signal, 0)


def _backend_text(performer: Performer) -> str:
    backend = performer.backend
    if backend.name == "hw":
        return f"hw on {backend.port or backend.config.bus.port}"
    return "sim (MuJoCo in real time)"


def _report_faults(q, err: TextIO) -> None:
    """One line on stderr per fault event."""
    while (event := q.get()) is not None:
        if event["event"] == "fault":
            print(f"styler serve: fault: {event.get('message')}", file=err, flush=True)


def run(*, sim: bool, port: str | None = None, config: str | None = None,
        baud: int | None = None, rate: float = 100.0, http_host: str = HOST,
        http_port: int = PORT, log: str | None = None, idle: bool = True,
        prepare_ahead: bool = True, allow_remote: bool = False, out: TextIO | None = None,
        err: TextIO | None = None) -> int:
    """`styler serve`: bind the address first (a taken port fails before the arm is touched),
    then open the backend and serve. InputError for bad input; a bus that is not as configured
    prints one line and returns 1."""
    from hw.bus import BusError
    from hw.config import watchdog_warning
    from styler.runtime.backends import HwBackend, SimBackend

    sock = listen(http_host, http_port, allow_remote)
    try:
        backend = SimBackend(log=log) if sim else HwBackend(port, config=config, baud=baud,
                                                            log=log)
        if not sim and (unguarded := watchdog_warning(backend.config)) is not None:
            print(f"styler serve: warning: {unguarded}", file=err or sys.stderr)
        # beyond this machine, names only: a client must not make it read the host's files
        library = Library(files=is_loopback(sock.getsockname()[0]))
        performer = Performer(backend, rate=rate, idle=idle, prepare_ahead=prepare_ahead,
                              library=library)
        return serve(performer, sock=sock, out=out, err=err)
    except BusError as e:
        print(f"styler serve: bus: {e.message}", file=err or sys.stderr)
        return 1
    finally:
        sock.close()
