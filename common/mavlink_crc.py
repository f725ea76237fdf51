"""MAVLink's frame checksum: CRC-16/MCRF4XX (X.25) over the frame and its message's CRC_EXTRA.

The rule of the MAVLink C library (``checksum.h``: ``crc_accumulate``; ``mavlink_helpers.h``:
``mavlink_finalize_message_buffer``), which PX4 uses: the checksum covers the frame from the
byte after the magic to the end of the payload, then the one CRC_EXTRA byte of the message id
(a hash of the message's definition, so both ends agree on its fields). The CRC_EXTRA values
are pymavlink's (every message id of its ``all`` dialect).
"""

from __future__ import annotations

import binascii

_REFLECT = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Each byte with its bits in reverse order (bit 0 ↔ bit 7)."""
_CRC_EXTRA: dict[int, int] | None = None


def _reflect16(x: int) -> int:
    return (_REFLECT[x & 0xFF] << 8) | _REFLECT[x >> 8]


def crc_x25(data: bytes, crc: int = 0xFFFF) -> int:
    """MAVLink's checksum (CRC-16/MCRF4XX, X.25) of ``data``, continuing from ``crc``.

    MCRF4XX is the bit-reflected form of CRC-16/CCITT (polynomial 0x1021, no final XOR), which
    :func:`binascii.crc_hqx` computes in C: reflecting every input byte, the starting value
    and the result gives the same checksum as the C library's bytewise ``crc_accumulate``
    (``checksum.h``), about ten times faster than a Python loop over the bytes.
    """
    return _reflect16(binascii.crc_hqx(bytes(data).translate(_REFLECT), _reflect16(crc)))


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
    return crc_x25(bytes(covered) + bytes((extra,)))
