"""The performer's latency, loop jitter and idle CPU, against the fake bus: prints figures and
ratios to the aims, asserts nothing.

Starts `styler fake-bus`, lets the unpowered arm rest, starts `styler serve --hw` on it with a
per-tick goal log, waits for it to have prepared the library ahead, then:
  * latency: N requests `POST /perform` with when=now; for each, from sending the request to the
    `started` event on `WS /events`, and to the first new goal on the wire (the goal log's wall
    time of the tick the event names); p50 and p99 (aim p99 ≤ 100 ms);
  * loop period jitter at 100 Hz while requests arrive at 10 per second (|period − 10 ms|, from
    the goal log's tick times; aim p99 ≤ 2 ms);
  * CPU of the idle performer (breathing, no request) over a few seconds, in % of one core.
Run: python benchmarks/performer.py [--requests 60] [--seconds 20]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import queue
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
from websockets.sync.client import connect

REPO = Path(__file__).resolve().parent.parent
GESTURES = [("wave", "happy"), ("knock", "angry"), ("point", "sad"), ("beckon", "excited"),
            ("offer", "tired")]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def post(url: str, body: dict | None = None) -> dict:
    data = json.dumps(body or {}).encode()
    req = urllib.request.Request(url, data, {"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=30) as r:
            return json.loads(r.read())
    except urllib.error.HTTPError as e:
        return json.loads(e.read())


def get(url: str) -> dict:
    with urllib.request.urlopen(url, timeout=30) as r:
        return json.loads(r.read())


def wait_for_server(url: str, proc: subprocess.Popen, timeout: float = 120.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if proc.poll() is not None:
            raise SystemExit(f"styler serve exited with {proc.returncode}")
        try:
            get(url + "/state")
            return
        except OSError:
            time.sleep(0.1)
    raise SystemExit("styler serve did not answer")


def stop(*procs: subprocess.Popen) -> None:
    """SIGINT each process in turn (the server first: the arm holds), then wait for it."""
    for proc in procs:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()


def cpu_seconds(pid: int) -> float:
    """CPU time (user + system, s) of a process and its children (the control loop's)."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    own = (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    children = [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
                for c in (task / "children").read_text().split()]
    return own + sum(cpu_seconds(c) for c in children)


def ticks_wall(log: Path) -> dict[int, float]:
    out = {}
    for line in log.read_text().splitlines():
        try:
            doc = json.loads(line)
        except ValueError:
            continue
        if "tick" in doc:
            out[doc["tick"]] = doc["wall"]
    return out


def pct(values, q) -> float:
    return float(np.percentile(values, q)) if len(values) else float("nan")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--requests", type=int, default=60)
    parser.add_argument("--seconds", type=float, default=20.0, help="of 10 req/s for jitter")
    args = parser.parse_args()
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    tmp = Path(tempfile.mkdtemp(prefix="styler-bench-"))
    # the fake bus prints its port, then nothing; the server's output goes to a file (an
    # unread pipe would fill and block it)
    bus = subprocess.Popen(["styler", "fake-bus"], stdout=subprocess.PIPE, text=True, env=env)
    pty = bus.stdout.readline().strip()
    out = open(tmp / "serve.out", "w")  # noqa: SIM115 (closed with the processes)
    time.sleep(3.0)  # the unpowered arm comes to rest on its stops
    port, log = free_port(), tmp / "goals.jsonl"
    serve = subprocess.Popen(["styler", "serve", "--hw", "--port", pty, "--http-port", str(port),
                              "--log", str(log)], stdout=out, stderr=subprocess.STDOUT,
                             text=True, env=env)
    url = f"http://127.0.0.1:{port}"
    stack = contextlib.ExitStack()  # the event socket, closed however it ends
    try:
        wait_for_server(url, serve)
        events: queue.Queue = queue.Queue()
        ws = stack.enter_context(connect(f"ws://127.0.0.1:{port}/events"))
        listening = threading.Event()
        listening.set()

        def listen() -> None:
            while listening.is_set():
                try:
                    msg = ws.recv(timeout=0.5)
                except TimeoutError:
                    continue
                except Exception:
                    return
                events.put((time.time(), json.loads(msg)))

        threading.Thread(target=listen, daemon=True).start()

        # the server styles and checks every gesture × emotion pair in the background first
        began = time.monotonic()
        while (ahead := get(url + "/state")["prepared_ahead"])[0] < ahead[1]:
            time.sleep(0.5)
        ahead_s = time.monotonic() - began

        # idle CPU
        time.sleep(2.0)
        c0, w0 = cpu_seconds(serve.pid), time.monotonic()
        time.sleep(5.0)
        idle_cpu = 100 * (cpu_seconds(serve.pid) - c0) / (time.monotonic() - w0)

        # latency: when=now, one at a time, waiting for each started event
        to_event, to_wire, started_ticks, refused = [], [], [], []
        first_of_kind = []  # the first request of each pair styles it (no cache)
        for k in range(args.requests):
            gesture, emotion = GESTURES[k % len(GESTURES)]
            sent = time.time()
            reply = post(url + "/perform", {"gesture": gesture, "emotion": emotion,
                                            "when": "now"})
            pid = reply.get("id")
            if not pid or reply.get("state") == "refused":
                refused.append(reply.get("error") or reply.get("reason", ""))
                continue
            deadline = time.time() + 10
            while time.time() < deadline:
                try:
                    at, event = events.get(timeout=1.0)
                except queue.Empty:
                    continue
                if event.get("id") == pid and event["event"] in ("started", "refused"):
                    if event["event"] == "started":
                        to_event.append(at - sent)
                        first_of_kind.append(k < len(GESTURES))
                        started_ticks.append((sent, event.get("tick")))
                    break
            time.sleep(0.3 + 0.2 * (k % 3))  # cut in at different moments of the gesture
        walls = ticks_wall(log)
        to_wire = [walls[t] - s for s, t in started_ticks if t in walls]
        state = get(url + "/state")
        replans, outrun = state["replans"], state["outrun"]

        # jitter while 10 requests a second arrive (queue, now and if_idle mixed)
        first_tick = max(walls) if walls else 0
        t_end = time.monotonic() + args.seconds
        k = 0
        while time.monotonic() < t_end:
            gesture, emotion = GESTURES[k % len(GESTURES)]
            when = ("now", "queue", "if_idle")[k % 3]
            threading.Thread(target=post, args=(url + "/perform", {
                "gesture": gesture, "emotion": emotion, "when": when}), daemon=True).start()
            if k % 20 == 19:
                threading.Thread(target=post, args=(url + "/stop",), daemon=True).start()
            k += 1
            time.sleep(0.1)
        walls = ticks_wall(log)
        ticks = sorted(t for t in walls if t > first_tick)
        wall = np.array([walls[t] for t in ticks])
        periods = np.diff(wall) / np.maximum(np.diff(np.array(ticks)), 1)
        jitter = np.abs(periods - 0.01) * 1e3
        listening.clear()
    finally:
        stack.close()
        stop(serve, bus)
        out.close()

    ms = 1e3
    print(f"prepared ahead: {ahead[1]} gesture x emotion pairs in {ahead_s:.1f} s after the "
          "server answered")
    print(f"latency POST /perform (when=now) -> started event, {len(to_event)} requests: "
          f"p50 {pct(to_event, 50) * ms:.1f} ms, p99 {pct(to_event, 99) * ms:.1f} ms "
          f"(aim p99 <= 100 ms: ratio {pct(to_event, 99) * ms / 100:.2f})")
    warm = [x for x, first in zip(to_event, first_of_kind, strict=True) if not first]
    cold = [x for x, first in zip(to_event, first_of_kind, strict=True) if first]
    print(f"  of which {len(warm)} of a pair styled before: p50 {pct(warm, 50) * ms:.1f} ms, "
          f"p99 {pct(warm, 99) * ms:.1f} ms, max {max(warm, default=0) * ms:.1f} ms; "
          f"{len(cold)} first of their pair (styled, checked and repaired first): "
          f"max {max(cold, default=0) * ms:.1f} ms")
    print(f"  cut-ins planned again further ahead (planning outlasted the lead): {replans}, "
          f"of which the loop refused (it had got to the splice first): {outrun}")
    slowest = np.argsort(to_event)[::-1][:3]
    print("  slowest: " + ", ".join(f"request {k} {to_event[k] * ms:.0f} ms" for k in slowest))
    print(f"latency POST /perform (when=now) -> first new goal on the wire, {len(to_wire)}: "
          f"p50 {pct(to_wire, 50) * ms:.1f} ms, p99 {pct(to_wire, 99) * ms:.1f} ms "
          f"(ratio {pct(to_wire, 99) * ms / 100:.2f})")
    print(f"loop period jitter at 100 Hz under 10 req/s, {len(jitter)} periods: "
          f"p50 {pct(jitter, 50):.3f} ms, p99 {pct(jitter, 99):.3f} ms, max {jitter.max():.1f} ms "
          f"(aim p99 <= 2 ms: ratio {pct(jitter, 99) / 2:.2f})")
    if refused:
        print(f"{len(refused)} requests refused or failed, first: {refused[0]}")
    print(f"idle performer CPU (server and control loop): {idle_cpu:.1f} % of one core "
          f"(sys.executable {sys.executable})")


if __name__ == "__main__":
    main()
