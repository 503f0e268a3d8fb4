"""`styler fake-bus`: the emulated servos behind a pseudo-terminal, until SIGINT/SIGTERM.

The first line of stdout is the pty's path: open it with dynamixel-sdk like a U2D2. Replies
go out when they would have fully arrived on a real bus: after the instruction's own wire
time, the Return Delay Time and the reply's wire time at the emulated baud (10 bits a byte),
plus any `delay=` fault. Bytes sent while the client's port is set to another speed (read
from the pty's termios, which the client sets) are noise to the servos, as on a real bus:
no reply. With `--log`, one JSON line per received packet. It asks for
real-time scheduling as the control loop does: servos never wait for a busy host, and an
emulator starved by other processes would answer late (without the permission it runs at
normal priority).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import signal
import sys
import termios
import time
import tty
from typing import TextIO

from hw import protocol as p
from hw.config import BAUD_RATES, check_baud, load_config
from hw.fake.bus import FakeBus, describe
from hw.fake.faults import parse_faults
from hw.realtime import ask_realtime
from styler.errors import InputError
from styler.motion.files import check_log

BITS_PER_BYTE = 10
"""8N1 framing: start bit, 8 data bits, stop bit."""

IDLE_FLUSH = 0.005
"""Seconds of silence after which an incomplete packet is given up (the firmware's timeout)."""

SPIN = 0.0003
"""Last stretch before a deadline that is busy-waited rather than slept, s."""

POLL = 0.002

LISTEN = 0.001
"""Seconds after the bus goes quiet during which input is polled without sleeping: a host in a
fast loop sends its next packet within this, and waking from a sleep would add the scheduler's
latency to the packet's arrival (a real servo hears the bytes as they come)."""
"""Longest wait for input, s: the motion model and watchdogs advance at least this often."""


SPEEDS = {getattr(termios, f"B{bps}"): bps for bps in BAUD_RATES if hasattr(termios, f"B{bps}")}
"""termios speed code -> bit/s, for the rates the servos may be set to."""


def client_baud(fd: int) -> int | None:
    """The speed a client set on the pty (either side of it: the pair shares one termios), in
    bit/s; 0 for a speed that is not a servo rate, None when the pty cannot say."""
    try:
        speed = termios.tcgetattr(fd)[5]  # ospeed
    except termios.error:
        return None
    return SPEEDS.get(speed, 0)


class _ArgumentError(Exception):
    pass


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line instead of usage + error
        raise _ArgumentError(message)


def parse_ids(text: str) -> list[int]:
    """Servo IDs from ranges and lists: "1-9", "1,3,5", "1-3,7"."""
    ids: list[int] = []
    for part in text.split(","):
        part = part.strip()
        lo, sep, hi = part.partition("-")
        try:
            first, last = (int(lo), int(hi)) if sep else (int(part), int(part))
        except ValueError:
            raise InputError(f"{part!r} is not an ID or a range like 1-9", source="--ids") from None
        if not 0 <= first <= last <= p.MAX_ID:
            raise InputError(f"{part!r}: IDs must be 0..{p.MAX_ID}, low to high", source="--ids")
        ids.extend(range(first, last + 1))
    if len(set(ids)) < len(ids):
        again = sorted({i for i in ids if ids.count(i) > 1})
        raise InputError(f"ID {again[0]} is given twice", source="--ids")
    return ids


def _wait_until(deadline: float) -> None:
    while True:
        left = deadline - time.perf_counter()
        if left <= 0:
            return
        if left > SPIN:
            time.sleep(left - SPIN)


class Server:
    """The pty, the byte stream and the timing around a FakeBus."""

    def __init__(self, bus: FakeBus, log: TextIO | None, t0: float):
        self.bus = bus
        self.log = log
        self.t0 = t0
        self.byte_time = BITS_PER_BYTE / bus.baud
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        os.set_blocking(self.master, False)
        self.path = os.ttyname(self.slave)
        self.reader = p.PacketReader()
        self.bus_free = 0.0
        self.stop = False

    def now(self) -> float:
        return time.perf_counter() - self.t0

    def close(self) -> None:
        os.close(self.master)
        os.close(self.slave)

    def serve(self) -> None:
        last_rx = last_tick = 0.0
        while not self.stop:
            listening = self.now() - self.bus_free < LISTEN
            try:
                ready, _, _ = select.select([self.master], [], [], 0.0 if listening else POLL)
            except InterruptedError:
                continue
            now = self.now()
            if ready:
                try:
                    data = os.read(self.master, 65536)
                except (BlockingIOError, InterruptedError):
                    data = b""
                if data and not self._heard(data, now):
                    data = b""
                if data:
                    last_rx = now
                    self._process(self.reader.feed(data), now)
            elif self.reader.pending and now - last_rx > IDLE_FLUSH:
                while self.reader.pending:
                    self._process(self.reader.flush_partial(), now)
            elif listening and now - last_tick < POLL:
                continue  # nothing yet: poll again at once
            last_tick = self.now()
            self.bus.tick(last_tick)

    def _heard(self, data: bytes, now: float) -> bool:
        """Whether the servos can make out bytes the client sent: only at their own baud (a
        partial packet heard before is lost with them; the wire log says what happened)."""
        baud = client_baud(self.master)
        if baud is None or baud == self.bus.baud:
            return True
        self.reader = p.PacketReader()
        if self.log is not None:
            self.log.write(json.dumps({"t": round(now, 6), "inst": "wrong_baud",
                                       "baud": baud, "bytes": len(data)}) + "\n")
            self.log.flush()
        return False

    def _process(self, packets: list[p.Instruction | p.CorruptPacket], arrival: float) -> None:
        cursor = max(arrival, self.bus_free)
        for packet in packets:
            cursor += packet.size * self.byte_time  # the instruction's own time on the wire
            if self.log is not None:
                self.log.write(json.dumps(describe(packet, cursor)) + "\n")
                self.log.flush()
            replies = self.bus.handle(packet, cursor)
            if replies:
                cursor += self.bus.faults.delay  # once per instruction, like adapter latency
            for reply in replies:
                cursor += reply.delay + len(reply.packet) * self.byte_time
                _wait_until(self.t0 + cursor)
                os.write(self.master, reply.packet)
        self.bus_free = cursor


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(prog="styler fake-bus",
                     description="the emulated servos behind a pseudo-terminal, until "
                     "SIGINT/SIGTERM; the first line printed is the port to use",
                     epilog="example: styler fake-bus --fault overload=6@2.0  "
                     "(then: styler play angry knock --hw --port <the printed path>)")
    parser.add_argument("--ids", default=None,
                        help="servo IDs on the bus, e.g. 1-9 or 1,3,5 (default: the config's)")
    parser.add_argument("--baud", type=int, default=None,
                        help="emulated line rate in bit/s (default: the config's, 1000000)")
    parser.add_argument("--log", default=None, help="write a JSON-lines wire log to this file")
    parser.add_argument("--fault", action="append", default=[], metavar="SPEC",
                        help="drop=ID@T, overload=ID@T, corrupt=P, delay=MS (repeatable)")
    parser.add_argument("--config", default=None, help="arm configuration TOML")
    parser.add_argument("--seed", type=int, default=None, help="random seed for corrupt=")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the fake bus; 0 after SIGINT/SIGTERM, 2 on bad arguments."""
    try:
        args = build_parser().parse_args(argv)
        config = load_config(args.config)
        ids = parse_ids(args.ids) if args.ids is not None else list(config.ids)
        faults = parse_faults(args.fault)
        t0 = time.perf_counter()
        check_baud(args.baud)
        bus = FakeBus(config, ids, baud=config.bus.baud if args.baud is None else args.baud,
                      faults=faults, start=0.0,
                      seed=args.seed)
        if args.log:
            check_log(args.log)
        log = open(args.log, "w", encoding="utf-8") if args.log else None  # noqa: SIM115
    except _ArgumentError as e:
        print(f"styler: error: {e}", file=sys.stderr)
        return 2
    except InputError as e:
        print(f"styler: error: {e.message}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"styler: error: {args.log}: {e.strerror or e}", file=sys.stderr)
        return 2

    server = Server(bus, log, t0)

    def stop(signum, frame):
        server.stop = True

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        ask_realtime()  # before the path: once it is printed, the emulator keeps time
        print(server.path, flush=True)
        server.serve()
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        server.close()
        if log is not None:
            log.close()
    return 0
