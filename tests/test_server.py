"""`styler serve` as a robot developer runs it: the server in one process, `styler fake-bus` in
another, a real HTTP client (urllib) and a real WebSocket client (websockets): queue order,
cut-ins without a jump, mood, markers, stop, bad requests, the joint ranges on the wire, a lost
port, SIGINT/SIGTERM (the arm holds), SIGKILL (the bus watchdog stops the servos); and the
simulation backend."""

from __future__ import annotations

import contextlib
import json
import signal
import socket
import subprocess
import sys
import threading
import time
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dynamixel_sdk")
pytest.importorskip("fastapi")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from test_hw_bus import (
    GOAL,
    PRESENT,
    REPO,
    STYLER_FAKE_BUS,
    TICKS_PER_RAD,
    TORQUE,
    WATCHDOG,
    FakeServos,
    dxl,
    env,
    fake_servos,
    favour,
    limit_ticks,
)
from test_hw_stream import ELBOW, IDS, assert_still, there_and_back
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

from styler.motion.files import write_trajectory
from styler.robot.arm import load_arm

ENDS = ("refused", "failed", "cancelled")

WAIT = 60.0
"""s before a wait for a state gives up (a hang guard on a loaded machine, not a timing)."""

NOD = {"format": "styler.gesture", "version": 1, "name": "nod",
       "description": "a small raise of the forearm and back, with a marker (test gesture)",
       "rate": 100, "interpolation": "minjerk",
       "keyframes": [{"t": 0.0, "pose": "rest"},
                     {"t": 1.0, "pose": {"elbow_flex": 0.9, "wrist_flex": 0.3}, "hold": 0.1,
                      "marker": "contact"},
                     {"t": 2.2, "pose": "rest"}]}
TURN = {"format": "styler.gesture", "version": 1, "name": "turn",
        "description": "a turn of the forearm and back (test gesture)",
        "rate": 100, "interpolation": "minjerk",
        "keyframes": [{"t": 0.0, "pose": "rest"},
                      {"t": 0.8, "pose": {"wrist_pron": 0.6, "shoulder_rot": 0.2}},
                      {"t": 1.6, "pose": "rest"}]}


# ---- helpers ----------------------------------------------------------------------------------


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_until(condition, what: str, proc: subprocess.Popen | None = None):
    """Poll until `condition()` is truthy (returns it); fails if `proc` exits first."""
    deadline = time.monotonic() + WAIT
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if proc is not None and proc.poll() is not None:
            raise AssertionError(f"exited {proc.returncode} waiting for {what}: "
                                 f"{proc.communicate()}")
        time.sleep(0.1)  # gently: the machine also runs the control loop and the fake bus
    raise AssertionError(f"no {what} within {WAIT:g} s")


class Events:
    """A WebSocket client on /events, collecting every event in a background thread."""

    def __init__(self, url: str):
        self.stack = contextlib.ExitStack()
        self.ws = self.stack.enter_context(connect(url, open_timeout=WAIT))
        self.items: list[dict] = []
        self.cond = threading.Condition()
        self.closed = False
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        try:
            for message in self.ws:
                with self.cond:
                    self.items.append(json.loads(message))
                    self.cond.notify_all()
        except ConnectionClosed:
            pass
        with self.cond:
            self.closed = True
            self.cond.notify_all()

    def mark(self) -> int:
        with self.cond:
            return len(self.items)

    def wait(self, since: int = 0, **match) -> dict:
        """The first event from index `since` on whose fields equal `match`; fails at once
        if the performance awaited ends otherwise (refused, failed, cancelled)."""
        deadline = time.monotonic() + WAIT
        with self.cond:
            while True:
                for e in self.items[since:]:
                    if all(e.get(k) == v for k, v in match.items()):
                        return e
                    if "id" in match and e["id"] == match["id"] and e["event"] in ENDS \
                            and match.get("event") not in ENDS:
                        raise AssertionError(f"{match['id']} ended {e} before {match}")
                left = deadline - time.monotonic()
                if left <= 0 or self.closed:
                    raise AssertionError(f"no event {match}; got {self.items[since:]}")
                self.cond.wait(left)

    def since(self, index: int) -> list[dict]:
        with self.cond:
            return list(self.items[index:])

    def close(self) -> None:
        self.stack.close()
        self.thread.join(timeout=10)


class Server:
    """`styler serve ARGS --http-port P --log LOG` in another process, once it answers /state."""

    def __init__(self, tmp: Path, *args: str):
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.log = tmp / f"serve{time.monotonic_ns()}.jsonl"
        self.lines = JsonLines(self.log)
        self.proc = subprocess.Popen(
            [sys.executable, "-m", "styler.cli", "serve", *map(str, args), "--http-port",
             str(self.port), "--log", str(self.log), "--no-prepare-ahead"], cwd=REPO, env=env(),
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        favour(self.proc)
        self.state = wait_until(self._state, "answer to GET /state", self.proc)
        self.events = Events(f"ws://127.0.0.1:{self.port}/events")

    def _state(self) -> dict | None:
        try:
            return self.get("/state")[1]
        except OSError:
            return None

    def request(self, method: str, path: str, body=None, raw: bytes | None = None):
        data = raw if raw is not None else None if body is None else json.dumps(body).encode()
        request = urllib.request.Request(self.url + path, data, method=method,
                                         headers={"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(request, timeout=WAIT) as r:
                return r.status, json.load(r)
        except urllib.error.HTTPError as e:
            with e:
                return e.code, json.load(e)

    def get(self, path: str):
        return self.request("GET", path)

    def post(self, path: str, body=None, raw: bytes | None = None):
        return self.request("POST", path, body, raw)

    def perform(self, status: int = 202, **body) -> dict:
        code, doc = self.post("/perform", body)
        assert code == status, json.dumps(doc)
        return doc

    def wait(self, since: int = 0, **match) -> dict:
        """`Events.wait`, saying why the performance awaited ended otherwise."""
        try:
            return self.events.wait(since, **match)
        except AssertionError as e:
            if "id" not in match:
                raise
            doc = self.get(f"/performances/{match['id']}")[1]
            raise AssertionError(f"{e}; {json.dumps(doc)}") from None

    def idle(self) -> dict:
        """/state once nothing plays or waits."""
        return wait_until(lambda: (s := self.get("/state")[1])["playing"] is None
                          and not s["queue"] and s, "an idle performer", self.proc)

    def ticks_logged(self) -> list[dict]:
        return self.lines.read()

    def finish(self, sig: int = signal.SIGTERM) -> tuple[int, str, str]:
        self.events.close()
        if self.proc.poll() is None:
            self.proc.send_signal(sig)
        out, err = self.proc.communicate(timeout=WAIT)
        return self.proc.returncode, out, err

    def kill(self) -> None:
        self.events.close()
        if self.proc.poll() is None:
            self.proc.kill()
        self.proc.communicate(timeout=WAIT)


class JsonLines:
    """A JSON-lines file that another process is still writing, read incrementally: every
    complete line so far."""

    def __init__(self, path: Path):
        self.path = path
        self.offset = 0
        self.lines: list[dict] = []

    def read(self) -> list[dict]:
        if self.path.exists():
            with self.path.open("rb") as f:
                f.seek(self.offset)
                chunk = f.read()
            complete = chunk[:chunk.rfind(b"\n") + 1]
            self.offset += len(complete)
            self.lines += [json.loads(line) for line in complete.splitlines()]
        return self.lines


_wire: dict[Path, JsonLines] = {}


def goal_writes(bus: FakeServos) -> list[dict[int, int]]:
    """Every goal write on the wire so far, in order, as {id: ticks} (read from the fake's
    log, while another process holds the port)."""
    reader = _wire.setdefault(bus.wire_log, JsonLines(bus.wire_log))
    return [{int(i): v for i, v in e["data"].items()} for e in reader.read()
            if e["inst"] == "sync_write" and e["addr"] == GOAL]


def full_writes(bus: FakeServos) -> np.ndarray:
    """The goal writes to all nine servos (the control loop's), ticks in joint order."""
    rows = [[w[i] for i in IDS] for w in goal_writes(bus) if len(w) == len(IDS)]
    return np.array(rows, dtype=float).reshape(-1, len(IDS))


def goals_in_force(bus: FakeServos) -> dict[int, int]:
    """The last goal written to each servo."""
    last: dict[int, int] = {}
    for w in goal_writes(bus):
        last.update(w)
    return last


def assert_within_speed(ticks: list[dict], unit: float = TICKS_PER_RAD,
                        rate: float = 100.0) -> None:
    """From one logged control tick to the next (`tick`: the plan's, so that ticks skipped
    after an overrun count), no goal moves faster than its servo's no-load speed: no jump."""
    speed = np.array([s.no_load_speed for s in load_arm().servos])
    goals = np.array([t["goal"] for t in ticks], dtype=float) / unit
    elapsed = np.diff([t["tick"] for t in ticks]) / rate
    assert len(goals) > 1 and (elapsed > 0).all()
    pace = np.abs(np.diff(goals, axis=0)) / elapsed[:, None]
    k, j = np.unravel_index(np.argmax(pace / speed), pace.shape)
    assert (pace <= speed).all(), (f"tick {ticks[k + 1]['tick']}: joint {j} at "
                                   f"{pace[k, j]:.2f} rad/s, its servo {speed[j]:.2f}")


def assert_in_ranges(goals: np.ndarray) -> None:
    lo, hi = limit_ticks()
    assert len(goals) and (goals >= lo).all() and (goals <= hi).all()


def rested(bus: FakeServos) -> FakeServos:
    """The fake arm once it has come to rest unpowered: the chest on its back stop. The test's
    own port is closed again, so that only the server talks on the bus."""
    lo, _ = limit_ticks()
    wait_until(lambda: (bus.read(1, PRESENT, 4) or 1 << 20) <= lo[0],
               "the chest on its back stop")
    bus.port.closePort()
    bus.port = None
    return bus


def playing(server: Server, since: int = 0, **body) -> dict:
    """POST /perform and wait for its started event; the handle."""
    handle = server.perform(**body)
    server.wait(since, event="started", id=handle["id"])
    return handle


@pytest.fixture(scope="module")
def gestures(tmp_path_factory) -> dict[str, str]:
    folder = tmp_path_factory.mktemp("gestures")
    paths = {}
    for name, doc in (("nod", NOD), ("turn", TURN)):
        paths[name] = str(folder / f"{name}.json")
        Path(paths[name]).write_text(json.dumps(doc))
    beyond = folder / "beyond.json"  # the elbow past straight: infeasible even after repair
    write_trajectory(there_and_back({ELBOW: -0.5}), beyond)
    paths["beyond"] = str(beyond)
    cut = folder / "cut.csv"  # the last row cut short, and a file that is not text
    write_trajectory(there_and_back({ELBOW: 0.5}), cut)
    cut.write_text(cut.read_text()[:-40])
    paths["cut"] = str(cut)
    paths["binary"] = str(folder / "binary.csv")
    Path(paths["binary"]).write_bytes(b"\xff\xfetime\n")
    return paths


class Shared:
    """A rested fake arm and `styler serve --hw` on it, shared by the tests that leave it idle;
    started again for the next test if one ended it with a fault, so that faults do not
    cascade from one test into the next."""

    def __init__(self, factory):
        self.factory = factory
        self.bus: FakeServos | None = None
        self.server: Server | None = None

    def get(self) -> tuple[Server, FakeServos]:
        server = self.server
        if server is None or server.proc.poll() is not None or not server.get("/state")[1][
                "running"]:
            self.close()
            tmp = self.factory.mktemp("serve")
            self.bus = rested(FakeServos(tmp, command=STYLER_FAKE_BUS))
            self.server = Server(tmp, "--hw", "--port", self.bus.path)
        return self.server, self.bus

    def close(self) -> None:
        if self.server is not None:
            self.server.finish()
            self.server = None
        if self.bus is not None:
            self.bus.stop()
            self.bus = None


@pytest.fixture(scope="module")
def shared(tmp_path_factory):
    one = Shared(tmp_path_factory)
    yield one
    one.close()


@pytest.fixture
def served(shared) -> Server:
    return shared.get()[0]


@pytest.fixture
def bus(shared, served) -> FakeServos:
    return shared.bus


@pytest.fixture
def fake(tmp_path):
    yield from fake_servos(tmp_path, STYLER_FAKE_BUS)


# ---- faults and signals: a server of their own ------------------------------------------------


def test_a_lost_port_is_a_fault_event_and_the_server_keeps_answering(fake, tmp_path, gestures):
    bus = rested(fake())
    server = Server(tmp_path, "--hw", "--port", bus.path)
    try:
        playing(server, gesture=gestures["nod"], emotion="neutral")
        # another styler on the bus is refused before it sends a packet: the performer plays on
        scan = subprocess.run([sys.executable, "-m", "styler.cli", "servos", "scan", "--port",
                               bus.path, "--ids", "1-9"], cwd=REPO, env=env(),
                              capture_output=True, text=True, timeout=WAIT)
        assert (scan.returncode, scan.stderr) == (
            2, f"styler: error: {bus.path}: in use by another process\n")
        assert server.get("/state")[1]["running"]
        bus.proc.kill()  # the adapter pulled
        fault = server.wait(event="fault")
        assert fault["kind"] == "port" and "serial port lost" in fault["message"]
        state = server.get("/state")[1]
        assert not state["running"] and "serial port lost" in state["fault"]
        assert "bus watchdog stops them" in state["fault"]
        code, doc = server.post("/perform", {"gesture": gestures["nod"]})
        assert code == 503 and "serial port lost" in doc["error"]
    finally:
        code, out, err = server.finish(signal.SIGINT)
    assert code == 130
    assert "Traceback" not in err
    faults = [line for line in err.splitlines() if "fault" in line]
    assert len(faults) == 1 and "serial port lost" in faults[0], err
    assert "interrupted (Ctrl-C)" in out.splitlines()[-1]


def test_a_servo_fault_states_its_own_shutdown_and_the_studio_shows_its_error(fake, tmp_path,
                                                                            gestures):
    bus = rested(fake("--fault", "overload=6@1.0"))  # 1 s after the server's setup
    server = Server(tmp_path, "--hw", "--port", bus.path)
    try:  # the fault may come before the event socket is connected: /state says it
        state = wait_until(lambda: (s := server.get("/state")[1])["fault"] and s, "the fault",
                           server.proc)
        hardware = server.get("/hardware")[1]
    finally:
        code, _, err = server.finish(signal.SIGINT)
    assert state["fault"] == ("ID 6 (elbow_flex) reports a hardware error: overload (0x20); the "
                              "other servos holding position; ID 6 (elbow_flex): torque off by "
                              "its own shutdown") and not state["running"]
    errors = {s["id"]: (s["hardware_error"], s["errors"]) for s in hardware["servos"]}
    assert errors.pop(6) == (0x20, ["overload"])
    assert all(e == (0, []) for e in errors.values()), errors
    assert code == 130 and "Traceback" not in err
    torque = bus.registers(TORQUE, 1)
    assert torque.pop(6) == 0 and set(torque.values()) == {1}


@pytest.mark.parametrize("sig, status, words", [
    (signal.SIGINT, 130, "interrupted (Ctrl-C)"),
    (signal.SIGTERM, 143, "terminated (SIGTERM)"),
], ids=["sigint", "sigterm"])
def test_a_signal_stops_serving_and_the_arm_holds(fake, tmp_path, gestures, sig, status, words):
    bus = rested(fake())
    server = Server(tmp_path, "--hw", "--port", bus.path)
    playing(server, gesture=gestures["nod"], emotion="neutral")
    code, out, err = server.finish(sig)
    assert code == status, err
    last = out.splitlines()[-1]
    assert words in last and "stopped smoothly" in last and "all servos holding position" in last
    assert "Traceback" not in err
    assert_in_ranges(full_writes(bus))
    assert_within_speed(server.ticks_logged())  # up to the hold, which is goal = present
    assert set(bus.registers(TORQUE, 1).values()) == {1}
    assert bus.registers(GOAL, 4) == goals_in_force(bus)
    assert_still(bus, IDS)


def test_a_shutdown_sends_the_last_events_before_the_websocket_closes(tmp_path, gestures):
    """Ctrl-C while a gesture plays: a client on /events learns that it was cancelled and
    that the arm stopped, before the server closes the socket."""
    server = Server(tmp_path, "--sim")
    try:
        handle = playing(server, gesture=gestures["nod"], emotion="neutral")
        mark = server.events.mark()
        server.proc.send_signal(signal.SIGINT)
        cancelled = server.events.wait(mark, event="cancelled", id=handle["id"])
        assert cancelled["reason"] == "the server is shutting down"
        assert server.events.wait(mark, event="stopped")
    finally:
        code, out, err = server.finish(signal.SIGINT)
    assert code == 130 and "stopped smoothly" in out.splitlines()[-1], err


def test_a_killed_server_leaves_the_servos_stopped_by_their_watchdog(fake, tmp_path, gestures):
    bus = rested(fake())
    server = Server(tmp_path, "--hw", "--port", bus.path)
    playing(server, gesture=gestures["nod"], emotion="neutral")
    server.kill()
    time.sleep(1.0)  # 5 × the 200 ms watchdog, without a packet that would feed it
    assert set(bus.registers(WATCHDOG, 1).values()) == {0xFF}  # tripped
    assert set(bus.registers(TORQUE, 1).values()) == {1}
    assert_still(bus, IDS)
    port, ph = bus.sdk()
    assert ph.write4ByteTxRx(port, 1, GOAL, 2048) == (dxl.COMM_SUCCESS, 0x04)  # refused


# ---- the simulation, and what fails before anything starts ------------------------------------


def test_serve_sim_plays_in_mujoco(tmp_path, gestures):
    server = Server(tmp_path, "--sim")
    try:
        assert server.state["backend"] == "sim"
        mark = server.events.mark()
        handle = server.perform(gesture=gestures["nod"], emotion="neutral")
        done = server.wait(mark, event="done", id=handle["id"])
        marker = server.wait(mark, event="marker", id=handle["id"])
        assert marker["t"] < done["t"]
        state = server.get("/state")[1]
        assert all(isinstance(v, float) for v in state["pose"])
    finally:
        code, out, err = server.finish(signal.SIGTERM)
    assert code == 143 and "terminated (SIGTERM)" in out.splitlines()[-1], err
    ticks = server.ticks_logged()
    logged = np.array([t["goal"] for t in ticks])
    arm = load_arm()
    assert len(logged) > 200
    assert (logged >= arm.lower - 1e-9).all() and (logged <= arm.upper + 1e-9).all()
    assert_within_speed(ticks, unit=1.0)


def test_after_an_estop_every_command_answers_503_with_the_reason(tmp_path, gestures):
    """The e-stopped performer says so in /state (by what, the arm's safe state) and refuses
    /perform, /mood, /stop and a cancel alike; /estop is obeyed again."""
    server = Server(tmp_path, "--sim")
    try:
        handle = server.perform(gesture=gestures["nod"], emotion="neutral")
        code, stopped = server.post("/estop")
        assert code == 200 and stopped["stopped_by"] == "estop" and stopped["safe_state"]
        state = server.get("/state")[1]
        assert not state["running"] and state["fault"] is None
        assert state["stopped_by"] == "estop" and state["safe_state"] == stopped["safe_state"]
        assert "emergency stop" in state["ended"] and "restart styler serve" in state["ended"]
        for path, body in (("/perform", {"gesture": gestures["nod"]}), ("/stop", None),
                           ("/mood", {"emotion": "sad"}),
                           (f"/performances/{handle['id']}/cancel", None)):
            code, doc = server.post(path, body)
            assert (code, doc["error"]) == (503, state["ended"]), path
        assert server.post("/estop")[0] == 200
    finally:
        code, out, err = server.finish(signal.SIGTERM)
    assert code == 143 and "emergency stop" in out.splitlines()[-1], err


def run_serve(*args: str) -> tuple[int, str, str]:
    proc = subprocess.run([sys.executable, "-m", "styler.cli", "serve", *args], cwd=REPO,
                          env=env(), capture_output=True, text=True, timeout=WAIT)
    return proc.returncode, proc.stdout, proc.stderr


def test_another_host_needs_an_explicit_flag_and_a_taken_port_is_one_line():
    code, _, err = run_serve("--sim", "--http-host", "0.0.0.0")
    assert code == 2 and err.count("\n") == 1 and "--allow-remote" in err
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        code, _, err = run_serve("--sim", "--http-port", str(port))
    assert code == 2 and err.count("\n") == 1 and f"cannot listen on 127.0.0.1:{port}" in err
    code, _, err = run_serve("--http-port", "1")
    assert code == 2 and "--sim" in err and "--hw" in err


def test_a_log_that_cannot_be_written_is_one_line_from_the_loops_process(tmp_path):
    """The backend opens in the control loop's own process; its errors still reach the user
    as one line and exit 2, as from any command."""
    missing = tmp_path / "no" / "such" / "goals.jsonl"
    code, _, err = run_serve("--sim", "--no-prepare-ahead", "--http-port", str(free_port()),
                             "--log", str(missing))
    assert code == 2 and err.count("\n") == 1 and str(missing) in err
    assert "Traceback" not in err


# ---- one server, many requests (last: the shared server stops when the module ends) ----------


def test_a_fresh_server_starts_from_the_rested_arm(served):
    state = served.idle()
    assert state["backend"] == "hw" and state["running"] and state["fault"] is None
    assert len(state["pose"]) == 9 and len(state["velocity"]) == 9
    assert state["mood"] == {"emotion": None, "intensity": 1.0, "ramp": 1.0}
    first = served.ticks_logged()[0]
    lo, _ = limit_ticks()
    assert first["present"][0] <= lo[0]  # the chest on its back stop, just past its range
    assert first["goal"][0] == lo[0]  # entered from the range's edge


def test_two_queued_performances_start_in_order(served, gestures):
    served.idle()
    mark = served.events.mark()
    first = served.perform(gesture=gestures["nod"], emotion="neutral")
    second = served.perform(gesture=gestures["turn"])
    assert first["state"] == second["state"] == "queued"
    served.wait(mark, event="done", id=second["id"])
    mine = [(e["event"], e["id"]) for e in served.events.since(mark)
            if e["id"] in (first["id"], second["id"])]
    assert mine == [("queued", first["id"]), ("queued", second["id"]),
                    ("started", first["id"]), ("marker", first["id"]), ("done", first["id"]),
                    ("started", second["id"]), ("done", second["id"])]
    code, doc = served.get(f"/performances/{second['id']}")
    assert code == 200 and doc["state"] == "done" and doc["emotion"].startswith("mood:")


def test_if_idle_while_busy_is_409_and_queues_nothing(served, gestures):
    served.idle()
    mark = served.events.mark()
    handle = playing(served, mark, gesture=gestures["nod"], emotion="neutral")
    refused = served.perform(409, gesture=gestures["turn"], when="if_idle")
    assert refused["state"] == "refused" and refused["refusal"] == "busy" and refused["error"]
    assert served.get("/state")[1]["queue"] == []
    served.wait(mark, event="done", id=handle["id"])


def test_now_cuts_in_without_a_jump(served, gestures):
    served.idle()
    mark = served.events.mark()
    before = len(served.ticks_logged())
    first = playing(served, mark, gesture=gestures["nod"], emotion="neutral")
    cut = served.perform(gesture=gestures["turn"], emotion="neutral", when="now", blend=0.3)
    assert cut["state"] == "queued"
    served.wait(mark, event="done", id=cut["id"])
    mine = [(e["event"], e["id"]) for e in served.events.since(mark)
            if e["id"] in (first["id"], cut["id"]) and e["event"] != "marker"]
    assert mine == [("queued", first["id"]), ("started", first["id"]), ("queued", cut["id"]),
                    ("cancelled", first["id"]), ("started", cut["id"]), ("done", cut["id"])]
    cancelled = served.wait(mark, event="cancelled", id=first["id"])
    assert cancelled["reason"] == f"cut in by {cut['id']}"
    ticks = served.ticks_logged()[before:]
    assert len(ticks) > 100
    assert_within_speed(ticks)


def test_mood_changes_the_state_emits_an_event_and_styles_the_next_gesture(served, gestures):
    served.idle()
    mark = served.events.mark()
    code, mood = served.post("/mood", {"emotion": "sad", "intensity": 0.8, "ramp": 0.5})
    assert code == 200 and mood == {"emotion": "sad", "intensity": 0.8, "ramp": 0.5}
    event = served.wait(mark, event="mood")
    assert (event["emotion"], event["intensity"], event["ramp"]) == ("sad", 0.8, 0.5)
    assert served.get("/state")[1]["mood"] == mood
    handle = playing(served, mark, gesture=gestures["nod"])
    served.wait(mark, event="done", id=handle["id"])
    doc = served.get(f"/performances/{handle['id']}")[1]
    assert doc["emotion"].startswith("mood:") and "sad" in doc["emotion"]
    code, mood = served.post("/mood", {"emotion": None})
    assert code == 200 and served.get("/state")[1]["mood"]["emotion"] is None


def test_a_marker_is_stated_before_and_emitted_as_it_passes(served, gestures):
    served.idle()
    mark = served.events.mark()
    handle = served.perform(gesture=gestures["nod"], emotion="neutral")
    assert handle["duration"] == pytest.approx(2.2, abs=0.05)
    assert [m["name"] for m in handle["markers"]] == ["contact"]
    assert handle["markers"][0]["t"] == pytest.approx(1.0, abs=0.05)
    done = served.wait(mark, event="done", id=handle["id"])
    started = served.wait(mark, event="started", id=handle["id"])
    marker = served.wait(mark, event="marker", id=handle["id"])
    assert marker["name"] == "contact" and marker["at"] == handle["markers"][0]["t"]
    assert started["t"] < marker["t"] < done["t"]


def test_stop_decelerates_to_a_hold_and_clears_the_queue(served, gestures):
    served.idle()
    mark = served.events.mark()
    first = playing(served, mark, gesture=gestures["nod"], emotion="neutral")
    queued = served.perform(gesture=gestures["turn"])
    code, state = served.post("/stop")
    assert code == 200 and state["queue"] == []
    served.wait(mark, event="stopped")
    for handle in (first, queued):
        assert served.wait(mark, event="cancelled", id=handle["id"])
        assert served.get(f"/performances/{handle['id']}")[1]["state"] == "cancelled"
    held = len(served.ticks_logged())
    wait_until(lambda: len(served.ticks_logged()) >= held + 50, "50 more ticks")
    after = np.array([t["goal"] for t in served.ticks_logged()[held - 1:]])
    assert (after == after[0]).all()  # the goals no longer change: a hold
    assert served.get("/state")[1]["playing"] is None
    assert_within_speed(served.ticks_logged())


def test_bad_requests_name_the_choices_and_queue_nothing(served, gestures):
    served.idle()
    mark = served.events.mark()
    cases = [
        ({"gesture": "waev"}, ("unknown gesture 'waev'", "knock", "wave")),
        ({"gesture": "wave", "emotion": "grumpy"}, ("unknown emotion", "angry", "sad")),
        ({"gesture": "wave", "intensity": "loud"}, ("intensity",)),
        ({"gesture": "wave", "intensity": 7}, ("intensity", "0 to 2")),
        ({"gesture": "wave", "when": "later"}, ("'queue', 'now' or 'if_idle'",)),
        ({"gesture": "wave", "blend": -1}, ("blend",)),
        ({"gesture": "wave", "colour": "red"}, ("unknown field 'colour'", "gesture")),
        ({"emotion": "angry"}, ("gesture", "required")),
        ([1, 2], ("JSON object",)),
        ({"gesture": gestures["cut"]}, ("cut.csv", "values, the header has 10")),
        ({"gesture": gestures["binary"]}, ("binary.csv", "not a UTF-8 text file")),
    ]
    for body, words in cases:
        code, doc = served.post("/perform", body)
        assert code == 400, (body, doc)
        assert set(doc) <= {"error", "field"} and "\n" not in doc["error"], doc
        for w in words:
            assert w in doc["error"], (body, doc)
    for body in ({"gesture": gestures["binary"]}, {"gesture": "/no/such/gesture.json"}):
        code, doc = served.post("/perform", body)  # a file's problem, and which field gave it
        assert code == 400 and doc["field"] == "gesture", doc
    code, doc = served.post("/perform", raw=b'{"gesture": "wave",')
    assert code == 400 and "not valid JSON" in doc["error"]
    code, doc = served.post("/mood", {"emotion": "grumpy"})
    assert code == 400 and "angry" in doc["error"]
    code, doc = served.get("/performances/p999999")
    assert code == 404 and "p999999" in doc["error"]
    code, doc = served.post("/performances/p999999/cancel")
    assert code == 404
    code, doc = served.get("/no/such/thing")
    assert code == 404 and "error" in doc
    infeasible = served.perform(422, gesture=gestures["beyond"], emotion="neutral")
    assert infeasible["state"] == "refused" and infeasible["refusal"] == "infeasible"
    assert "limit" in {v["kind"] for v in infeasible["violations"]}
    # nothing was queued: a sentinel event after them all, and no queued event before it
    served.post("/mood", {"emotion": None})
    served.wait(mark, event="mood")
    assert [e for e in served.events.since(mark) if e["event"] in ("queued", "started")] == []
    assert served.get("/state")[1]["queue"] == []


def test_cancel_a_queued_performance(served, gestures):
    served.idle()
    mark = served.events.mark()
    first = playing(served, mark, gesture=gestures["nod"], emotion="neutral")
    second = served.perform(gesture=gestures["turn"])
    code, doc = served.post(f"/performances/{second['id']}/cancel")
    assert code == 200 and doc["state"] == "cancelled"
    served.wait(mark, event="done", id=first["id"])
    assert not [e for e in served.events.since(mark)
                if e["id"] == second["id"] and e["event"] == "started"]


def test_no_goal_outside_the_joint_ranges_on_the_wire_nor_in_the_log(served, bus, gestures):
    served.idle()
    handle = served.perform(gesture=gestures["nod"], emotion="neutral")
    served.wait(event="done", id=handle["id"])
    wire = full_writes(bus)
    assert_in_ranges(wire)
    ticks = served.ticks_logged()
    assert_within_speed(ticks)
    logged = np.array([t["goal"] for t in ticks], dtype=float)
    assert_in_ranges(logged)
    # the log is what went on the wire, cycle for cycle
    n = min(len(wire), len(logged))
    assert n > 200 and (logged[:n] == wire[:n]).all()


@pytest.mark.parametrize("args, words", [
    (("--sim", "--http-port", "70000"), "--http-port: must be 1 to 65535"),
    (("--sim", "--http-port", "-1"), "--http-port: must be 1 to 65535"),
    (("--sim", "--port", "/dev/pts/0"), "--port: only with --hw"),
    (("--sim", "--baud", "57600"), "--baud: only with --hw"),
    (("--sim", "--config", "x.toml"), "--config: only with --hw"),
    (("--sim", "--log", "nodir/x.jsonl"), "--log: nodir/x.jsonl: folder nodir does not exist"),
    (("--sim", "--rate", "1e9"), "--rate: must be 10 to 500 Hz for the sim backend"),
    (("--sim", "--rate", "0"), "--rate: must be 10 to 500 Hz for the sim backend"),
], ids=["port-high", "port-negative", "serial-port", "baud", "config", "log", "rate", "rate0"])
def test_options_that_do_not_apply_or_are_out_of_range_are_one_line(args, words):
    """As `play` refuses them (the same checks): nothing starts, one line, exit 2."""
    code, out, err = run_serve(*args, "--no-prepare-ahead")
    assert code == 2 and err.count("\n") == 1 and words in err, err
    assert "listening" not in out


def test_port_0_listens_on_a_free_port_it_can_name():
    from styler.runtime.server import listen

    sock = listen("127.0.0.1", 0)
    try:
        assert sock.getsockname()[1] > 0
    finally:
        sock.close()
