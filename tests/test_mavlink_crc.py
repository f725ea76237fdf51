"""common/mavlink_crc: the C-speed X.25 checksum equals the MAVLink C library's bytewise rule."""

from __future__ import annotations

import random

from common.mavlink_crc import crc_x25, frame_crc


def _crc_accumulate(data: bytes, crc: int = 0xFFFF) -> int:
    """``checksum.h`` ``crc_accumulate``, byte by byte, as the MAVLink C library has it."""
    for b in data:
        tmp = (b ^ (crc & 0xFF)) & 0xFF
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def test_check_value_of_crc16_mcrf4xx() -> None:
    assert crc_x25(b"123456789") == 0x6F91  # the catalogue's check value of CRC-16/MCRF4XX
    assert crc_x25(b"") == 0xFFFF


def test_equals_the_bytewise_rule_for_any_data_and_start() -> None:
    rnd = random.Random(29)
    for _ in range(500):
        data = bytes(rnd.randrange(256) for _ in range(rnd.randrange(0, 300)))
        start = rnd.randrange(0x10000)
        assert crc_x25(data, start) == _crc_accumulate(data, start)
        assert crc_x25(bytearray(data), start) == _crc_accumulate(data, start)


def test_frame_crc_covers_the_crc_extra_last() -> None:
    covered = bytes(range(40))
    assert frame_crc(covered, 39) == _crc_accumulate(bytes((39,)), _crc_accumulate(covered))
