"""MAVLink's frame checksum: CRC-16/MCRF4XX (X.25) over the frame and its message's CRC_EXTRA.

The rule of the MAVLink C library (``checksum.h``: ``crc_accumulate``; ``mavlink_helpers.h``:
``mavlink_finalize_message_buffer``), which PX4 uses: the checksum covers the frame from the
byte after the magic to the end of the payload, then the one CRC_EXTRA byte of the message id
(a hash of the message's definition, so both ends agree on its fields). The CRC_EXTRA values
are pymavlink's (every message id of its ``all`` dialect).
"""

from __future__ import annotations


def _crc_table() -> list[int]:
    table = []
    for i in range(256):
        t = (i ^ (i << 4)) & 0xFF
        table.append(((t << 8) ^ (t << 3) ^ (t >> 4)) & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()
_CRC_EXTRA: dict[int, int] | None = None


def crc_x25(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, X.25) of ``data``, continuing from ``crc``."""
    table = _CRC_TABLE
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


def crc_extras() -> dict[int, int]:
    """Message id → CRC_EXTRA for every message pymavlink knows (loaded on first use)."""
    global _CRC_EXTRA
    if _CRC_EXTRA is None:
        from pymavlink.dialects.v20 import all as dialect  # every message id pymavlink knows

        _CRC_EXTRA = {mid: cls.crc_extra for mid, cls in dialect.mavlink_map.items()}
    return _CRC_EXTRA


def frame_crc(covered: bytes, extra: int) -> int:
    """The checksum of a frame whose ``covered`` bytes run from after the magic to the end of
    the payload, for a message with CRC_EXTRA ``extra``."""
    return crc_x25(bytes((extra,)), crc_x25(covered))
