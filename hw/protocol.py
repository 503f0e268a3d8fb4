"""Dynamixel Protocol 2.0 framing, written from the ROBOTIS e-manual (not from the SDK).

CRC-16/BUYPASS, byte stuffing, instruction and status packet encoding (including the fast
sync read reply), and `PacketReader`, which cuts packets out of a byte stream and
resynchronises after garbage, truncation or a bad CRC. Every byte is examined a bounded number
of times, so feeding any input finishes in time linear in its length.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC
STATUS = 0x55
MAX_LENGTH = 1024
"""Largest LEN field accepted; longer claims are treated as line noise."""

PING, READ, WRITE, REG_WRITE, ACTION, FACTORY_RESET, REBOOT, CLEAR = 1, 2, 3, 4, 5, 6, 8, 0x10
SYNC_READ, SYNC_WRITE, FAST_SYNC_READ = 0x82, 0x83, 0x8A
BULK_READ, BULK_WRITE, FAST_BULK_READ = 0x92, 0x93, 0x9A

INSTRUCTION_NAMES = {
    PING: "ping", READ: "read", WRITE: "write", REG_WRITE: "reg_write", ACTION: "action",
    FACTORY_RESET: "factory_reset", REBOOT: "reboot", CLEAR: "clear", SYNC_READ: "sync_read",
    SYNC_WRITE: "sync_write", FAST_SYNC_READ: "fast_sync_read", BULK_READ: "bulk_read",
    BULK_WRITE: "bulk_write", FAST_BULK_READ: "fast_bulk_read",
}

# Status ERR byte: bit 7 is the hardware alert, the low 7 bits one of these codes.
ERR_RESULT_FAIL, ERR_INSTRUCTION, ERR_CRC = 0x01, 0x02, 0x03
ERR_DATA_RANGE, ERR_DATA_LENGTH, ERR_DATA_LIMIT, ERR_ACCESS = 0x04, 0x05, 0x06, 0x07
ALERT = 0x80


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _crc_table()


def _crc_pair_table() -> list[int]:
    """The CRC register after two bytes, indexed by (register ^ the two bytes), in the byte
    order of a native 16-bit word so that `memoryview.cast("H")` can feed it."""
    table = _CRC_TABLE
    # two zero bytes through a register x: linear in x, so G(hi·256 + lo) = G(hi·256) ^ G(lo),
    # where G(lo) is the byte table's entry and G(hi·256) takes both look-ups
    high = [((table[hi] << 8) & 0xFFFF) ^ table[table[hi] >> 8] for hi in range(256)]
    pairs = [h ^ g for h in high for g in table]
    if sys.byteorder == "big":
        return pairs
    swap = [(x >> 8) | (x & 0xFF) << 8 for x in range(65536)]
    return [swap[pairs[swap[y]]] for y in range(65536)]


_CRC_PAIRS = _crc_pair_table()


def crc16(data: bytes | bytearray | memoryview, crc: int = 0) -> int:
    """CRC-16/BUYPASS (poly 0x8005, init 0, MSB first, no reflection, no final xor).

    `crc` continues a running CRC, as the fast sync read reply needs. Two bytes per step.
    """
    table = _CRC_TABLE
    n = len(data)
    if n < 8:
        for b in data:
            crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ b]
        return crc
    view = memoryview(data).cast("B")
    pairs = _CRC_PAIRS
    reg = crc if sys.byteorder == "big" else (crc >> 8) | (crc & 0xFF) << 8
    for word in view[:n & ~1].cast("H"):
        reg = pairs[reg ^ word]
    crc = reg if sys.byteorder == "big" else (reg >> 8) | (reg & 0xFF) << 8
    if n & 1:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ view[n - 1]]
    return crc


STUFF_MARK = b"\xff\xff\xfd"
"""Without it in a field, stuffing and unstuffing leave the field as it is."""


def stuff(body: bytes) -> bytes:
    """Insert an 0xFD after every FF FF FD in the instruction/params field."""
    if STUFF_MARK not in body:
        return bytes(body)
    out = bytearray()
    for b in body:
        out.append(b)
        if b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Remove the 0xFD added after every FF FF FD (inverse of `stuff`)."""
    if STUFF_MARK not in body:
        return bytes(body)
    out = bytearray()
    i = 0
    while i < len(body):
        b = body[i]
        out.append(b)
        stuffed = b == 0xFD and len(out) >= 3 and out[-3] == 0xFF and out[-2] == 0xFF
        if stuffed and i + 1 < len(body) and body[i + 1] == 0xFD:
            i += 1
        i += 1
    return bytes(out)


def _frame(packet_id: int, body: bytes) -> bytes:
    """Header, ID, LEN and CRC around an already stuffed instruction/params field."""
    length = len(body) + 2
    head = HEADER + bytes((packet_id, length & 0xFF, length >> 8))
    crc = crc16(head + body)
    return head + body + bytes((crc & 0xFF, crc >> 8))


def encode_instruction(packet_id: int, instruction: int, params: bytes = b"") -> bytes:
    """An instruction packet (stuffed, with CRC), as a host sends it."""
    return _frame(packet_id, stuff(bytes((instruction,)) + bytes(params)))


def encode_status(packet_id: int, error: int, params: bytes = b"") -> bytes:
    """A status packet (stuffed, with CRC), as a servo replies."""
    return _frame(packet_id, stuff(bytes((STATUS, error)) + bytes(params)))


def encode_fast_status(entries: Sequence[tuple[int, int, bytes]]) -> bytes:
    """The single reply to a fast sync/bulk read: entries of (id, error, data), in order.

    ID 0xFE, LEN = 1 + Σ(len(data) + 4); per servo [ERR, ID, data, CRC_L, CRC_H], where each
    CRC is the running CRC from the packet's first byte to the end of that servo's data (so the
    last one is the packet's CRC). Never stuffed.
    """
    length = 1 + sum(len(d) + 4 for _, _, d in entries)
    out = bytearray(HEADER + bytes((BROADCAST_ID, length & 0xFF, length >> 8, STATUS)))
    crc, done = 0, 0
    for servo_id, error, data in entries:
        out += bytes((error, servo_id))
        out += data
        crc = crc16(out[done:], crc)  # the previous CRC bytes, then this segment
        out += bytes((crc & 0xFF, crc >> 8))
        done = len(out) - 2
    return bytes(out)


@dataclass(frozen=True)
class Instruction:
    """A received instruction packet with a valid CRC (params unstuffed)."""

    id: int
    instruction: int
    params: bytes
    size: int  # bytes on the wire, stuffing included


@dataclass(frozen=True)
class CorruptPacket:
    """A complete packet whose CRC did not match: the servos ignore it."""

    id: int
    size: int


@dataclass(frozen=True)
class Status:
    """A decoded (non-fast) status packet, for tests and host-side checks."""

    id: int
    error: int
    params: bytes


def decode_status(packet: bytes) -> Status:
    """Check and decode one whole status packet; ValueError if it is not one."""
    if len(packet) < 11 or packet[:4] != HEADER:
        raise ValueError("not a status packet")
    length = packet[5] | packet[6] << 8
    if len(packet) != 7 + length:
        raise ValueError("length field does not match")
    if crc16(packet[:-2]) != (packet[-2] | packet[-1] << 8):
        raise ValueError("bad CRC")
    body = unstuff(packet[7:-2])
    if body[0] != STATUS:
        raise ValueError("not a status packet")
    return Status(id=packet[4], error=body[1], params=body[2:])


class PacketReader:
    """Incremental parser: feed bytes, get Instruction and CorruptPacket events.

    Resynchronises by searching for the next FF FF FD 00 header; a bad CRC or an impossible
    length drops one byte and searches again. A partial packet waits for more bytes until
    `flush_partial()` (called by the server when the line goes idle) gives up on it.
    """

    def __init__(self) -> None:
        self._buf = bytearray()

    @property
    def pending(self) -> int:
        """Bytes buffered but not yet consumed."""
        return len(self._buf)

    def feed(self, data: bytes | Iterable[int]) -> list[Instruction | CorruptPacket]:
        """Add received bytes and return every packet completed by them, in order."""
        self._buf += bytes(data)
        events: list[Instruction | CorruptPacket] = []
        buf = self._buf
        start = 0
        while True:
            i = buf.find(HEADER, start)
            if i < 0:
                # keep a possible header prefix at the end
                keep = next((k for k in (3, 2, 1) if buf.endswith(HEADER[:k])), 0)
                start = len(buf) - keep
                break
            if len(buf) - i < 7:
                start = i
                break
            length = buf[i + 5] | buf[i + 6] << 8
            if length < 3 or length > MAX_LENGTH:
                start = i + 1
                continue
            end = i + 7 + length
            if len(buf) < end:
                start = i
                break
            packet = bytes(buf[i:end])
            if crc16(packet[:-2]) != (packet[-2] | packet[-1] << 8):
                events.append(CorruptPacket(id=packet[4], size=len(packet)))
                start = i + 1
                continue
            body = unstuff(packet[7:-2])
            events.append(Instruction(id=packet[4], instruction=body[0], params=body[1:],
                                      size=len(packet)))
            start = end
        del buf[:start]
        return events

    def flush_partial(self) -> list[Instruction | CorruptPacket]:
        """Give up on an incomplete packet: drop its first byte and parse what follows."""
        if not self._buf:
            return []
        del self._buf[0]
        return self.feed(b"")
