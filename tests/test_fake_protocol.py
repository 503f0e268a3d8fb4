"""Protocol 2.0 framing of the fake bus (hw.protocol), on raw bytes.

Expected bytes are the verified vectors of shared/docs/dynamixel.md; the CRC is checked
against a bit-by-bit implementation written here from the polynomial.
"""

import itertools

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from hw import protocol as p
from hw.config import default_config
from hw.fake.bus import FakeBus


def bitwise_crc(data: bytes) -> int:
    """CRC-16/BUYPASS the slow way: poly 0x8005, init 0, MSB first, no reflection or xor."""
    crc = 0
    for byte in data:
        for bit in range(7, -1, -1):
            top = (crc >> 15) ^ ((byte >> bit) & 1)
            crc = (crc << 1) & 0xFFFF
            if top:
                crc ^= 0x8005
    return crc


def hx(text: str) -> bytes:
    return bytes.fromhex(text)


def test_crc_check_value():
    assert p.crc16(b"123456789") == 0xFEE8
    assert bitwise_crc(b"123456789") == 0xFEE8


@given(st.binary(max_size=300), st.binary(max_size=50))
def test_crc_matches_bitwise_and_continues(a, b):
    assert p.crc16(a) == bitwise_crc(a)
    assert p.crc16(b, p.crc16(a)) == bitwise_crc(a + b)


def test_known_instruction_vectors():
    assert p.encode_instruction(1, p.PING) == hx("FF FF FD 00 01 03 00 01 19 4E")
    assert p.encode_instruction(1, p.READ, hx("84 00 04 00")) == hx(
        "FF FF FD 00 01 07 00 02 84 00 04 00 1D 15")
    assert p.encode_instruction(1, p.WRITE, hx("74 00 00 02 00 00")) == hx(
        "FF FF FD 00 01 09 00 03 74 00 00 02 00 00 CA 89")


def test_known_status_vectors():
    # ping reply of a model 1030 (0x0406), firmware 38 servo
    assert p.encode_status(1, 0, hx("06 04 26")) == hx("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D")
    assert p.encode_status(1, 0) == hx("FF FF FD 00 01 04 00 55 00 A1 0C")
    status = p.decode_status(hx("FF FF FD 00 01 07 00 55 00 06 04 26 65 5D"))
    assert (status.id, status.error, status.params) == (1, 0, hx("06 04 26"))


def test_stuffing_in_a_parameter():
    params = hx("74 00 FF FF FD 00")  # a goal position whose bytes spell the header
    packet = p.encode_instruction(3, p.WRITE, params)
    length = packet[5] | packet[6] << 8
    assert length == 1 + len(params) + 1 + 2  # instruction, params, one stuffed byte, CRC
    assert hx("FF FF FD FD") in packet[7:]
    assert bitwise_crc(packet[:-2]) == packet[-2] | packet[-1] << 8  # CRC over stuffed bytes
    (got,) = p.PacketReader().feed(packet)
    assert (got.id, got.instruction, got.params) == (3, p.WRITE, params)


@given(st.lists(st.sampled_from([0xFF, 0xFD, 0x00, 0x42]), max_size=40).map(bytes))
def test_stuff_round_trip(body):
    stuffed = p.stuff(body)
    assert p.unstuff(stuffed) == body
    i = 0  # read as a receiver does: every FF FF FD in the stream is followed by a stuffed FD
    while i <= len(stuffed) - 3:
        if stuffed[i : i + 3] == hx("FF FF FD"):
            assert stuffed[i + 3 : i + 4] == hx("FD")
            i += 4
        else:
            i += 1


def test_reader_splits_resyncs_and_skips_bad_crc():
    ping = p.encode_instruction(1, p.PING)
    read = p.encode_instruction(2, p.READ, hx("84 00 04 00"))
    bad = bytearray(p.encode_instruction(3, p.PING))
    bad[-1] ^= 0x01
    stream = b"\x00\xff\xfe" + ping + bytes(bad) + b"\xff\xff" + read
    reader = p.PacketReader()
    events = [e for b in stream for e in reader.feed(bytes([b]))]  # one byte at a time
    assert [type(e).__name__ for e in events] == ["Instruction", "CorruptPacket", "Instruction"]
    assert events[0].id == 1 and events[2].params == hx("84 00 04 00")
    assert events[1].id == 3
    assert reader.pending == 0


def test_truncated_packet_is_dropped_after_idle():
    ping = p.encode_instruction(1, p.PING)
    reader = p.PacketReader()
    assert reader.feed(hx("FF FF FD 00 05 40 00 03")) == []  # claims 64 bytes, never sends
    assert reader.feed(ping) == []  # swallowed by the claimed length so far
    events = reader.flush_partial()
    assert [(e.id, e.instruction) for e in events] == [(1, p.PING)]


def test_fast_status_layout():
    entries = [(1, 0x00, hx("00 08 00 00")), (2, 0x80, hx("FF FF FF FF")), (7, 0, hx("10"))]
    packet = p.encode_fast_status(entries)
    length = packet[5] | packet[6] << 8
    assert packet[:8] == hx("FF FF FD 00 FE") + bytes((length & 0xFF, length >> 8, 0x55))
    assert length == 1 + sum(len(d) + 4 for _, _, d in entries)
    assert len(packet) == 7 + length
    at = 8
    for servo_id, error, data in entries:
        assert packet[at] == error and packet[at + 1] == servo_id
        end = at + 2 + len(data)
        assert packet[at + 2:end] == data
        assert packet[end] | packet[end + 1] << 8 == bitwise_crc(packet[:end])
        at = end + 2
    assert at == len(packet)


def test_decode_status_rejects_garbage():
    with pytest.raises(ValueError):
        p.decode_status(hx("FF FF FD 00 01 04 00 55 00 A1 0D"))
    with pytest.raises(ValueError):
        p.decode_status(b"\x00" * 11)


# ---- fuzz: the parser and the dispatcher take anything, in bounded time -----------------

VALID = [
    p.encode_instruction(1, p.PING),
    p.encode_instruction(p.BROADCAST_ID, p.PING),
    p.encode_instruction(2, p.READ, hx("84 00 04 00")),
    p.encode_instruction(3, p.WRITE, hx("40 00 01")),
    p.encode_instruction(3, p.WRITE, hx("74 00 00 08 00 00")),
    p.encode_instruction(p.BROADCAST_ID, p.SYNC_WRITE,
                         hx("74 00 04 00 01 00 08 00 00 02 FF FF FD 00")),
    p.encode_instruction(p.BROADCAST_ID, p.FAST_SYNC_READ, hx("84 00 04 00 01 02 03")),
    p.encode_instruction(p.BROADCAST_ID, p.SYNC_READ, hx("84 00 04 00 03 01")),
    p.encode_instruction(p.BROADCAST_ID, p.BULK_READ, hx("01 84 00 04 00 02 40 00 01 00")),
    p.encode_instruction(p.BROADCAST_ID, p.FAST_BULK_READ, hx("01 84 00 04 00 02 40 00 01 00")),
    p.encode_instruction(p.BROADCAST_ID, p.BULK_WRITE, hx("01 41 00 01 00 01")),
    p.encode_instruction(4, p.REBOOT),
    p.encode_instruction(5, p.REG_WRITE, hx("41 00 01")),
    p.encode_instruction(p.BROADCAST_ID, p.ACTION),
    p.encode_instruction(6, p.FACTORY_RESET, hx("02")),
    p.encode_instruction(7, p.CLEAR, hx("01 44 58 4C 22")),
    p.encode_instruction(8, 0x77, hx("01 02")),
]


@st.composite
def mutated_streams(draw):
    parts = []
    for _ in range(draw(st.integers(1, 6))):
        kind = draw(st.sampled_from(["valid", "flip", "truncate", "garbage", "splice"]))
        packet = bytearray(draw(st.sampled_from(VALID)))
        if kind == "flip":
            for _ in range(draw(st.integers(1, 3))):
                packet[draw(st.integers(0, len(packet) - 1))] ^= draw(st.integers(1, 255))
        elif kind == "truncate":
            packet = packet[:draw(st.integers(0, len(packet) - 1))]
        elif kind == "garbage":
            packet = bytearray(draw(st.binary(max_size=64)))
        elif kind == "splice":
            packet += draw(st.sampled_from([b"\xff\xff\xfd\x00", b"\xff\xff\xfd\xfd", b"\xff"]))
        parts.append(bytes(packet))
    return b"".join(parts)


@pytest.fixture(scope="module")
def bus():
    return FakeBus(default_config(), range(1, 10), start=0.0)


@settings(max_examples=300, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(stream=st.one_of(mutated_streams(), st.binary(max_size=400)),
       cuts=st.lists(st.integers(0, 400), max_size=5))
def test_any_stream_is_parsed_and_served_without_error(bus, stream, cuts):
    reader = p.PacketReader()
    bounds = sorted({0, len(stream), *[c for c in cuts if c <= len(stream)]})
    events = []
    for a, b in itertools.pairwise(bounds):
        events += reader.feed(stream[a:b])
        assert reader.pending <= 7 + p.MAX_LENGTH  # never buffers more than one packet
    flushes = 0
    while reader.pending:  # the idle timeout: every flush consumes at least one byte
        events += reader.flush_partial()
        flushes += 1
        assert flushes <= len(stream)
    now = 1.0
    for event in events:
        assert isinstance(event, p.Instruction | p.CorruptPacket)
        now += 0.001
        for reply in bus.handle(event, now):
            assert reply.packet[:4] == p.HEADER
            assert p.crc16(reply.packet[:-2]) == reply.packet[-2] | reply.packet[-1] << 8


@given(st.sampled_from(VALID), st.integers(1, 255), st.data())
def test_a_flipped_byte_never_passes_as_an_instruction(packet, flip, data):
    broken = bytearray(packet)
    broken[data.draw(st.integers(0, len(packet) - 1))] ^= flip
    reader = p.PacketReader()
    events = reader.feed(bytes(broken))
    while reader.pending:
        events += reader.flush_partial()
    # CRC-16 catches every error burst of up to 16 bits
    assert not any(isinstance(e, p.Instruction) for e in events)
