"""The emulated bus: instruction dispatch to the virtual servos, status replies, injected faults
and the wire-log description of each packet. No I/O and no clock of its own: the server (or a
test) passes the time and writes the replies.

Broadcast packets get replies only for ping and the (fast) sync/bulk reads; those come in
request order. Status Return Level decides which instructions are answered (0 ping, 1 + reads,
2 all). A servo hears a packet when it is alive (not dropped, not rebooting) and listening at
the bus's baud rate; hearing a packet addressed to it (its ID or broadcast) feeds its watchdog.
In a fast read, the reply stops at the first requested servo that does not answer.
"""

from __future__ import annotations

import random
from collections.abc import Iterable
from dataclasses import dataclass, field

from hw import protocol as p
from hw.config import BAUD_RATES, ArmConfig
from hw.fake.control_table import control_table, item_for
from hw.fake.faults import Faults
from hw.fake.motion import ArmMotion
from hw.fake.servo import BAUD_CODES, OVERLOAD, VirtualServo
from hw.units import to_signed
from styler.errors import InputError

TORQUE_ENABLE = 64
READS = {p.READ, p.SYNC_READ, p.FAST_SYNC_READ, p.BULK_READ, p.FAST_BULK_READ}


@dataclass(frozen=True)
class Reply:
    """A status packet to send, after `delay` seconds of return delay time."""

    packet: bytes
    delay: float


@dataclass
class _Slot:
    servo: VirtualServo
    joint: int
    dropped: bool = False
    overloaded: bool = False
    faults: list[tuple[str, float]] = field(default_factory=list)


class FakeBus:
    """Virtual servos on one bus, backed by the arm's motion model."""

    def __init__(self, config: ArmConfig, ids: Iterable[int], baud: int = 1_000_000,
                 faults: Faults | None = None, start: float = 0.0, seed: int | None = None):
        codes = {bps: code for code, bps in BAUD_CODES.items()}
        if baud not in BAUD_RATES:  # those `play --hw` and the configuration accept
            raise InputError(f"{baud} is not one of {', '.join(map(str, BAUD_RATES))}",
                             source="--baud")
        self.baud = baud
        self.faults = faults or Faults()
        self.rng = random.Random(seed)
        self.motion = ArmMotion(config, start=start)
        self.slots: list[_Slot] = []
        known = {j.id: k for k, j in enumerate(config.joints)}
        for servo_id in sorted(set(ids)):
            if servo_id not in known:
                raise InputError(f"servo ID {servo_id} is not in the arm configuration "
                                 f"(IDs {', '.join(map(str, sorted(known)))})", source="--ids")
            k = known[servo_id]
            servo = VirtualServo(control_table(config.joints[k].model), servo_id, codes[baud])
            servo.last_rx = start
            slot = _Slot(servo=servo, joint=k)
            slot.faults = [("drop", t) for i, t in self.faults.drops if i == servo_id]
            slot.faults += [("overload", t) for i, t in self.faults.overloads if i == servo_id]
            self.slots.append(slot)
        missing = self.faults.ids - {s.servo.id for s in self.slots}
        if missing:
            raise InputError(f"fault names servo ID(s) not on the bus: "
                             f"{', '.join(map(str, sorted(missing)))}", source="--fault")
        self._sync(start, force=True)

    @property
    def servos(self) -> list[VirtualServo]:
        return [s.servo for s in self.slots]

    def servo(self, servo_id: int) -> VirtualServo:
        """The servo that currently has an ID (KeyError if none)."""
        for s in self.slots:
            if s.servo.id == servo_id:
                return s.servo
        raise KeyError(servo_id)

    # ---- time ---------------------------------------------------------------------------

    def tick(self, now: float, refresh: bool = False) -> None:
        """Advance the motion model, watchdogs and timed faults to `now`; with `refresh`, also
        every servo's present values (before a packet is served)."""
        self.motion.advance(now)
        feedback = None
        for slot in self.slots:
            servo = slot.servo
            for kind, after in slot.faults:
                if servo.torque_first_on is None or now < servo.torque_first_on + after:
                    continue
                if kind == "drop":
                    slot.dropped = True
                elif not slot.overloaded:
                    slot.overloaded = True
                    servo.hardware_fault(OVERLOAD)
            if refresh or servo.watchdog_due(now):
                feedback = feedback or self.motion.feedback()
                servo.update(feedback[slot.joint], now)
                servo.check_watchdog(now)
        self._sync(now)

    def _sync(self, now: float, force: bool = False) -> None:
        changed = [s for s in self.slots if force or s.servo.drive_changed]
        for slot in changed:
            self.motion.set_drive(slot.joint, slot.servo.drive())
            slot.servo.drive_changed = False
        if force:
            feedback = self.motion.feedback()
            for slot in changed:
                slot.servo.update(feedback[slot.joint], now)

    def _listening(self, now: float) -> list[VirtualServo]:
        return [s.servo for s in self.slots
                if not s.dropped and s.servo.silent_until <= now and s.servo.baud == self.baud]

    # ---- packets ------------------------------------------------------------------------

    def handle(self, packet: p.Instruction | p.CorruptPacket, now: float) -> list[Reply]:
        """Let the servos act on one received packet; the status packets they send back."""
        if isinstance(packet, p.CorruptPacket) or packet.instruction == p.STATUS:
            self.tick(now)
            return []
        self.tick(now, refresh=_needs_present_values(packet))
        by_id: dict[int, VirtualServo] = {}
        target = packet.id
        for servo in self._listening(now):
            servo_id = servo.id
            if target == servo_id or target == p.BROADCAST_ID:
                servo.heard(now)
            by_id.setdefault(servo_id, servo)
        replies = self._dispatch(packet, by_id, now)
        self._sync(now)
        if self.faults.corrupt > 0:
            replies = [self._maybe_corrupt(r) for r in replies]
        return replies

    def _maybe_corrupt(self, reply: Reply) -> Reply:
        if self.faults.corrupt <= 0 or self.rng.random() >= self.faults.corrupt:
            return reply
        data = bytearray(reply.packet)
        data[self.rng.randrange(len(data))] ^= self.rng.randrange(1, 256)
        return Reply(bytes(data), reply.delay)

    def _dispatch(self, packet: p.Instruction, by_id: dict[int, VirtualServo],
                  now: float) -> list[Reply]:
        inst, params, target = packet.instruction, packet.params, packet.id
        broadcast = target == p.BROADCAST_ID
        servo = by_id.get(target)
        if inst == p.PING:
            chosen = sorted(by_id.values(), key=lambda s: s.id) if broadcast else [servo]
            return [self._ping(s, params) for s in chosen if s is not None]
        if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.BULK_READ, p.FAST_BULK_READ, p.SYNC_WRITE,
                    p.BULK_WRITE):
            if not broadcast:
                return self._status(servo, inst, p.ERR_INSTRUCTION)
            return self._group(inst, params, by_id, now)
        if broadcast:
            for s in by_id.values():
                self._unicast(s, inst, params, now)
            return []
        if servo is None:
            return []
        code, data = self._unicast(servo, inst, params, now)
        reply = self._status(servo, inst, code, data)
        if inst == p.REBOOT and code == 0:
            servo.reboot(now)
        return reply

    def _ping(self, servo: VirtualServo, params: bytes) -> Reply:
        if params:
            return Reply(p.encode_status(servo.id, servo.status_error(p.ERR_DATA_LENGTH)),
                         servo.return_delay)
        model = servo.get("model_number")
        data = bytes((model & 0xFF, model >> 8, servo.get("firmware_version")))
        return Reply(p.encode_status(servo.id, servo.status_error(), data), servo.return_delay)

    def _status(self, servo: VirtualServo | None, inst: int, code: int,
                data: bytes = b"") -> list[Reply]:
        if servo is None:
            return []
        level = servo.status_return_level
        if level == 0 or (level == 1 and inst not in READS):
            return []
        return [Reply(p.encode_status(servo.id, servo.status_error(code), data),
                      servo.return_delay)]

    def _unicast(self, servo: VirtualServo, inst: int, params: bytes,
                 now: float) -> tuple[int, bytes]:
        """Carry out a single-servo instruction: (error code, reply data)."""
        if inst == p.READ:
            if len(params) != 4:
                return p.ERR_DATA_LENGTH, b""
            return servo.read(_u16(params, 0), _u16(params, 2))
        if inst in (p.WRITE, p.REG_WRITE):
            if len(params) < 3:
                return p.ERR_DATA_LENGTH, b""
            address, data = _u16(params, 0), params[2:]
            if inst == p.WRITE:
                return servo.write(address, data, now), b""
            return servo.reg_write(address, data), b""
        if inst in (p.ACTION, p.REBOOT):
            if params:
                return p.ERR_DATA_LENGTH, b""
            return (servo.action(now) if inst == p.ACTION else 0), b""
        if inst == p.FACTORY_RESET:
            if len(params) != 1:
                return p.ERR_DATA_LENGTH, b""
            return servo.factory_reset(params[0]), b""
        if inst == p.CLEAR:
            return servo.clear(params), b""
        return p.ERR_INSTRUCTION, b""

    def _group(self, inst: int, params: bytes, by_id: dict[int, VirtualServo],
               now: float) -> list[Reply]:
        parsed = parse_group(inst, params)
        if parsed is None:
            return []
        if inst == p.SYNC_WRITE or inst == p.BULK_WRITE:
            for servo_id, address, data in parsed:
                if servo_id in by_id:
                    by_id[servo_id].write(address, data, now)
            return []
        fast = inst in (p.FAST_SYNC_READ, p.FAST_BULK_READ)
        replies: list[Reply] = []
        entries: list[tuple[int, int, bytes]] = []
        replies_delay = 0.0
        for k, (servo_id, address, length) in enumerate(parsed):
            servo = by_id.get(servo_id)
            if servo is None or servo.status_return_level == 0:
                if not fast:
                    continue
                if not entries:
                    return []
                # the chain stops here: header and LEN as requested, the rest never comes
                rest = [(i, 0, bytes(n)) for i, _, n in parsed[k:]]
                cut = 8 + sum(len(d) + 4 for _, _, d in entries)
                return [Reply(p.encode_fast_status(entries + rest)[:cut], replies_delay)]
            code, data = servo.read(address, length)
            if fast:
                if not entries:
                    replies_delay = servo.return_delay
                entries.append((servo.id, servo.status_error(code), data or bytes(length)))
            else:
                replies.append(Reply(p.encode_status(servo.id, servo.status_error(code), data),
                                     servo.return_delay))
        if fast:
            return [Reply(p.encode_fast_status(entries), replies_delay)] if entries else []
        return replies


def _needs_present_values(packet: p.Instruction) -> bool:
    """Whether serving a packet reads present values: every instruction but writes that leave
    Torque Enable alone (switching torque on copies Present into Goal Position)."""
    inst, params = packet.instruction, packet.params
    if inst in (p.WRITE, p.REG_WRITE):
        return len(params) < 3 or _u16(params, 0) <= TORQUE_ENABLE < _u16(params, 0) + len(
            params) - 2
    if inst in (p.SYNC_WRITE, p.BULK_WRITE):
        parsed = parse_group(inst, params) or []
        return any(a <= TORQUE_ENABLE < a + len(d) for _, a, d in parsed)
    return True


def _u16(data: bytes, at: int) -> int:
    return data[at] | data[at + 1] << 8


def parse_group(inst: int, params: bytes) -> list[tuple[int, int, object]] | None:
    """Per-servo (id, address, length or data) of a sync/bulk packet; None when malformed."""
    out: list[tuple[int, int, object]] = []
    if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE):
        if len(params) < 5:
            return None
        address, length = _u16(params, 0), _u16(params, 2)
        rest = params[4:]
        if inst != p.SYNC_WRITE:
            return [(i, address, length) for i in rest] if length else None
        step = length + 1
        if length == 0 or len(rest) % step:
            return None
        return [(rest[k], address, rest[k + 1:k + step]) for k in range(0, len(rest), step)]
    if inst in (p.BULK_READ, p.FAST_BULK_READ):
        if not params or len(params) % 5:
            return None
        for k in range(0, len(params), 5):
            length = _u16(params, k + 3)
            if length == 0:
                return None
            out.append((params[k], _u16(params, k + 1), length))
        return out
    if inst == p.BULK_WRITE:
        k = 0
        while k < len(params):
            if k + 5 > len(params):
                return None
            length = _u16(params, k + 3)
            if length == 0 or k + 5 + length > len(params):
                return None
            out.append((params[k], _u16(params, k + 1), params[k + 5:k + 5 + length]))
            k += 5 + length
        return out or None
    return None


def decode_value(address: int, data: bytes) -> int | list[int] | str:
    """A written value for the wire log: signed little-endian of the item's size, a list for a
    span of several items, hex when the bytes do not line up with items."""
    item = item_for(address, len(data))
    end = address + len(data)
    if item is not None:
        return int(to_signed(int.from_bytes(data, "little"), len(data)))
    items = [i for i in control_table("XM430-W350").items if address <= i.address < end]
    if not items or items[0].address != address or items[-1].end != end:
        return data.hex()
    return [int(to_signed(int.from_bytes(data[i.address - address:i.end - address], "little"),
                          i.size)) for i in items]


def describe(packet: p.Instruction | p.CorruptPacket, t: float) -> dict:
    """The wire-log line (a JSON object) for a received packet."""
    entry: dict = {"t": round(t, 6)}
    if isinstance(packet, p.CorruptPacket):
        entry.update(inst="crc_error", id=packet.id)
        return entry
    inst, params = packet.instruction, packet.params
    name = p.INSTRUCTION_NAMES.get(inst)
    if name is None:
        entry.update(inst="unknown", code=inst, id=packet.id)
        return entry
    entry["inst"] = name
    if inst in (p.SYNC_READ, p.FAST_SYNC_READ, p.SYNC_WRITE, p.BULK_READ, p.FAST_BULK_READ,
                p.BULK_WRITE):
        parsed = parse_group(inst, params)
        if parsed is None:
            entry.update(id=packet.id, malformed=True, params=params.hex())
        elif inst in (p.SYNC_READ, p.FAST_SYNC_READ):
            entry.update(addr=parsed[0][1], len=parsed[0][2], ids=[i for i, _, _ in parsed])
        elif inst == p.SYNC_WRITE:
            entry.update(addr=parsed[0][1], len=len(parsed[0][2]),
                         data={str(i): decode_value(a, d) for i, a, d in parsed})
        elif inst == p.BULK_WRITE:
            entry["writes"] = [{"id": i, "addr": a, "len": len(d), "value": decode_value(a, d)}
                               for i, a, d in parsed]
        else:
            entry["reads"] = [{"id": i, "addr": a, "len": n} for i, a, n in parsed]
        return entry
    entry["id"] = packet.id
    if inst == p.READ and len(params) == 4:
        entry.update(addr=_u16(params, 0), len=_u16(params, 2))
    elif inst in (p.WRITE, p.REG_WRITE) and len(params) >= 3:
        data = params[2:]
        entry.update(addr=_u16(params, 0), len=len(data), value=decode_value(_u16(params, 0),
                                                                              data))
    elif inst == p.FACTORY_RESET and len(params) == 1:
        entry["option"] = params[0]
    elif params and inst not in (p.CLEAR,):
        entry.update(malformed=True, params=params.hex())
    return entry
