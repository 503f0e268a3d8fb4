"""Bus loop rate against the fake bus, through dynamixel-sdk: prints figures, asserts nothing.

For each baud rate: the highest sustained rate of (sync write of 9 goal positions + fast sync
read of 9 present positions), as a fraction of the wire-time ceiling (the cycle's bytes at
10 bits a byte, Return Delay Time 0), and the period jitter of a 100 Hz loop paced by
absolute deadlines. Twice: with the plain SDK (its port busy-waits for replies), and through
`hw.bus.Bus` (write_goals + read, what `styler play --hw` runs each cycle; its port waits in
select(), which leaves the CPU to the fake bus on a small machine).
Run: python benchmarks/bus_loop.py [--seconds S] [--bauds 1000000,4000000]
"""

from __future__ import annotations

import argparse
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from dynamixel_sdk import COMM_SUCCESS, GroupSyncRead, GroupSyncWrite, PacketHandler, PortHandler

REPO = Path(__file__).resolve().parent.parent
IDS = list(range(1, 10))
GOAL, PRESENT, TORQUE, RETURN_DELAY = 116, 132, 64, 9


def cycle_bytes(n: int) -> int:
    """Sync write (4-byte goals) + fast sync read request + its reply, for n servos."""
    return (14 + 5 * n) + (14 + n) + (8 + 8 * n)


def wait_until(deadline: float) -> None:
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        if left > 0.0003:
            time.sleep(left - 0.0003)


def start_bus(baud: int) -> tuple[subprocess.Popen, str]:
    path = os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))
    proc = subprocess.Popen([sys.executable, "-m", "hw.fake", "--baud", str(baud)], cwd=REPO,
                            env={**os.environ, "PYTHONPATH": path}, stdout=subprocess.PIPE,
                            text=True)
    return proc, proc.stdout.readline().strip()


def measure(label: str, baud: int, seconds: float, cycle) -> None:
    """Run `cycle(t) -> ok` flat out, then at 100 Hz on absolute deadlines; print the figures."""
    count = failures = 0
    t0 = time.perf_counter()
    while (now := time.perf_counter()) - t0 < seconds:
        failures += not cycle(now - t0)
        count += 1
    rate = count / (time.perf_counter() - t0)
    ceiling = baud / (10 * cycle_bytes(len(IDS)))

    period, starts, late = 0.01, [], 0
    t0 = time.perf_counter()
    for k in range(int(seconds / period)):
        wait_until(t0 + k * period)
        starts.append(time.perf_counter())
        late += not cycle(starts[-1] - t0)
    jitter = np.abs(np.diff(starts) - period) * 1e6
    print(f"{baud / 1e6:g} Mbps, {label}: {rate:7.1f} Hz sustained = {rate / ceiling:5.1%} of "
          f"the {ceiling:.0f} Hz wire-time ceiling ({failures}/{count} cycles failed); 100 Hz "
          f"loop period jitter p50 {np.percentile(jitter, 50):.1f} µs, "
          f"p99 {np.percentile(jitter, 99):.0f} µs, max {jitter.max():.0f} µs ({late} failed)",
          flush=True)


def wobble(t: float) -> int:
    """A small goal change each cycle (±20 ticks at 0.5 Hz), so every write carries news."""
    return round(20 * math.sin(2 * math.pi * 0.5 * t))


def sdk_loop(path: str, baud: int, seconds: float) -> None:
    """The plain SDK: GroupSyncWrite.txPacket + GroupSyncRead.fastSyncRead."""
    port = PortHandler(path)
    port.openPort()
    try:
        if not port.setBaudRate(baud):
            print(f"{baud}: dynamixel-sdk refuses this rate")
            return
        ph = PacketHandler(2.0)
        for i in IDS:
            ph.write1ByteTxRx(port, i, RETURN_DELAY, 0)
            ph.write1ByteTxRx(port, i, TORQUE, 1)
        reader = GroupSyncRead(port, ph, PRESENT, 4)
        for i in IDS:
            reader.addParam(i)
        reader.fastSyncRead()
        centre = [reader.getData(i, PRESENT, 4) for i in IDS]
        writer = GroupSyncWrite(port, ph, GOAL, 4)
        for i, c in zip(IDS, centre, strict=True):
            writer.addParam(i, list(int(c).to_bytes(4, "little")))

        def cycle(t: float) -> bool:
            w = wobble(t)
            for i, c in zip(IDS, centre, strict=True):
                writer.changeParam(i, list(int(c + w).to_bytes(4, "little")))
            writer.txPacket()
            try:
                return reader.fastSyncRead() == COMM_SUCCESS
            except IndexError:  # the SDK's way of reporting a short fast reply
                return False

        measure("plain SDK", baud, seconds, cycle)
    finally:
        port.closePort()


def bus_loop(path: str, baud: int, seconds: float) -> None:
    """hw.bus.Bus, set up as for streaming: write_goals + read, as each control cycle does."""
    sys.path.insert(0, str(REPO))
    from hw.bus import Bus
    from hw.config import default_config

    with Bus(default_config(), path, baud) as bus:
        centre = bus.read_positions()

        def cycle(t: float) -> bool:
            bus.write_goals(centre + wobble(t))
            return bus.read().failure is None

        measure("hw.bus   ", baud, seconds, cycle)


def run(baud: int, seconds: float) -> None:
    proc, path = start_bus(baud)
    try:
        sdk_loop(path, baud, seconds)
        bus_loop(path, baud, seconds)
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=10)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=5.0)
    parser.add_argument("--bauds", default="1000000,4000000")
    args = parser.parse_args()
    print(f"load average before: {os.getloadavg()[0]:.2f} (2 cores; other load skews these)")
    for baud in (int(b) for b in args.bauds.split(",")):
        run(baud, args.seconds)


if __name__ == "__main__":
    main()
