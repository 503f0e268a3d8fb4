"""A soak of `styler serve --hw` on the fake bus: random gestures, emotions, moods, cut-ins and
stops for a while; prints what went wrong (nothing, one hopes) and the figures, asserts nothing.

Checked from the per-tick goal log and the events: no fault; no goal outside the joint limits;
no jump (every per-tick goal change within the servo's no-load speed); the memory of the server
(RSS) over time; how many performances ended in each state.
Run: python benchmarks/soak.py [--minutes 10] [--seed 1]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import random
import re
import subprocess
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path

import numpy as np
from performer import free_port, get, post, stop, wait_for_server
from websockets.sync.client import connect

from hw.config import load_config
from hw.units import TICKS_PER_RAD

GESTURES = ["beckon", "bow", "cheer", "drink", "knock", "offer", "point", "think", "wave"]
EMOTIONS = [None, "angry", "sad", "happy", "tired", "proud", "excited", "angry@0.6+tired@0.4"]


def rss_mb(pid: int) -> float:
    """Resident memory (MB) of a process and its children (the control loop's)."""
    own = float("nan")
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            own = int(line.split()[1]) / 1024
    children = [int(c) for task in Path(f"/proc/{pid}/task").iterdir()
                for c in (task / "children").read_text().split()]
    return own + sum(rss_mb(c) for c in children)


def refusal_kind(reason: str) -> str:
    """A refusal's reason without its particulars (ids, figures), to count them by kind."""
    return re.sub(r"\b(p\d+|[\d.]+)\b", "#", reason)[:90]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--seed", type=int, default=1)
    args = parser.parse_args()
    rng = random.Random(args.seed)
    env = {**os.environ, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    tmp = Path(tempfile.mkdtemp(prefix="styler-soak-"))
    bus = subprocess.Popen(["styler", "fake-bus"], stdout=subprocess.PIPE, text=True, env=env)
    pty = bus.stdout.readline().strip()
    time.sleep(3.0)  # the unpowered arm rests on its stops
    port, log = free_port(), tmp / "goals.jsonl"
    out = open(tmp / "serve.out", "w")  # noqa: SIM115 (closed with the processes)
    serve = subprocess.Popen(["styler", "serve", "--hw", "--port", pty, "--http-port", str(port),
                              "--log", str(log)], stdout=out, stderr=subprocess.STDOUT,
                             text=True, env=env)
    url = f"http://127.0.0.1:{port}"
    states: Counter = Counter()
    faults: list[dict] = []
    memory: list[tuple[float, float]] = []
    requests = Counter()
    refusals: Counter = Counter()
    infeasible: list[dict] = []  # the first infeasible refusals, with their violations
    started: list[str] = []
    asked: dict[str, dict] = {}  # id -> the request's body
    stack = contextlib.ExitStack()  # the event socket, closed however it ends
    try:
        wait_for_server(url, serve)
        ws = stack.enter_context(connect(f"ws://127.0.0.1:{port}/events"))
        done = threading.Event()

        def listen() -> None:
            while not done.is_set():
                try:
                    event = json.loads(ws.recv(timeout=0.5))
                except TimeoutError:
                    continue
                except Exception:
                    return
                if event["event"] in ("done", "cancelled", "refused", "failed"):
                    states[event["event"]] += 1
                if event["event"] == "refused":
                    refusals[refusal_kind(event.get("reason", ""))] += 1
                    if event.get("refusal") == "infeasible" and len(infeasible) < 3:
                        doc = get(f"{url}/performances/{event['id']}")
                        infeasible.append({"asked": asked.get(event["id"]),
                                           "violations": doc.get("violations", [])[:2]})
                if event["event"] == "started":
                    started.append(event["id"])
                if event["event"] == "fault":
                    faults.append({**event, "playing": asked.get(started[-1]) if started
                                   else None})

        threading.Thread(target=listen, daemon=True).start()
        t0 = time.monotonic()
        next_memory = t0
        while time.monotonic() - t0 < args.minutes * 60 and not faults:
            if time.monotonic() >= next_memory:
                memory.append((time.monotonic() - t0, rss_mb(serve.pid)))
                next_memory += 30.0
            r = rng.random()
            if r < 0.6:
                body = {"gesture": rng.choice(GESTURES),
                        "when": rng.choice(["queue", "queue", "now", "if_idle"]),
                        "blend": rng.choice([0.2, 0.3, 0.6])}
                emotion = rng.choice(EMOTIONS)
                if emotion:
                    body["emotion"] = emotion
                    body["intensity"] = rng.choice([0.5, 1.0, 1.3])
                answer = post(url + "/perform", body)
                if "id" in answer:
                    asked[answer["id"]] = body
                requests["perform"] += 1
            elif r < 0.8:
                post(url + "/mood", {"emotion": rng.choice(EMOTIONS), "intensity": 1.0,
                                     "ramp": rng.choice([0.0, 1.0, 3.0])})
                requests["mood"] += 1
            elif r < 0.9:
                post(url + "/stop")
                requests["stop"] += 1
            else:
                get(url + "/state")
                requests["state"] += 1
            time.sleep(rng.uniform(0.2, 3.0))
        memory.append((time.monotonic() - t0, rss_mb(serve.pid)))
        final = get(url + "/state")
        done.set()
    finally:
        stack.close()
        stop(serve, bus)
        out.close()

    config = load_config()
    lo, hi = config.limit_ticks()
    speed = np.array([j.servo.no_load_speed for j in config.joints])
    goals, ticks = [], []
    for line in log.read_text().splitlines():
        doc = json.loads(line)
        if "goal" in doc:
            goals.append(doc["goal"])
            ticks.append(doc["tick"])
    goals, ticks = np.array(goals), np.array(ticks)
    outside = int(np.count_nonzero((goals < lo) | (goals > hi)))
    step = np.abs(np.diff(goals, axis=0)) / np.maximum(np.diff(ticks), 1)[:, None]
    limit = speed / 100.0 * TICKS_PER_RAD  # ticks per 10 ms tick at no-load speed
    jumps = int(np.count_nonzero(step > limit))
    worst = float(np.max(step / limit)) if len(step) else float("nan")
    print(f"soak: {args.minutes:g} min, requests {dict(requests)}, performances ended "
          f"{dict(states)}")
    print(f"refusals by reason: {dict(refusals)}")
    for refusal in infeasible:
        print(f"  infeasible: {refusal}")
    print(f"faults: {len(faults)} {faults[:1]}")
    print(f"goals: {len(goals)} ticks, {outside} values outside the joint limits, {jumps} "
          f"per-tick steps faster than no-load speed (largest step {worst:.2f} of it)")
    print(f"changes of the plan the loop refused (it had got to them first, made again "
          f"further ahead): {final['outrun']}; commits planned again: {final['replans']}")
    print(f"server output: {(tmp / 'serve.out').read_text().strip()!r}")
    print("server RSS (MB, with its control loop) over time: "
          + ", ".join(f"{t:.0f}s {m:.0f}" for t, m in memory))
    if len(memory) > 2:
        print(f"memory growth from the first sample: {memory[-1][1] - memory[1][1]:+.1f} MB")


if __name__ == "__main__":
    main()
