"""The bus's packet handler against replies that arrive late: a status of another read must
never be taken for this one's data (it was: 197 rad 'tracking errors' after a silent cycle)."""

from __future__ import annotations

from dynamixel_sdk import COMM_RX_TIMEOUT, COMM_SUCCESS

from hw import protocol
from hw.bus import _PacketHandler


def handler_replying(*packets: bytes) -> _PacketHandler:
    replies = iter(packets)
    handler = _PacketHandler()

    def rx(port, fast):
        try:
            return list(next(replies)), COMM_SUCCESS
        except StopIteration:
            return [], COMM_RX_TIMEOUT

    handler.rxPacket = rx
    return handler


def test_a_late_status_of_another_length_is_skipped():
    health = protocol.encode_status(3, 0, bytes(range(21)))  # a late 21-byte health reply
    position = protocol.encode_status(3, 0, (2048).to_bytes(4, "little"))
    data, result, error = handler_replying(health, position).readRx(None, 3, 4)
    assert result == COMM_SUCCESS and error == 0
    assert bytes(data) == (2048).to_bytes(4, "little")


def test_a_status_of_another_servo_is_skipped_and_silence_is_a_timeout():
    other = protocol.encode_status(2, 0, (100).to_bytes(4, "little"))
    mine = protocol.encode_status(3, 0x80, (7).to_bytes(4, "little"))
    data, result, error = handler_replying(other, mine).readRx(None, 3, 4)
    assert bytes(data) == (7).to_bytes(4, "little") and error == 0x80
    data, result, _ = handler_replying(protocol.encode_status(3, 0, bytes(21))).readRx(None, 3, 4)
    assert result == COMM_RX_TIMEOUT and data == []
