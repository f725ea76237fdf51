"""MAVLink 2 frames of the HIL messages, packed and read with precompiled ``struct`` formats.

The HIL simulator sends five or six frames per 4 ms step to each PX4 and reads one back;
pymavlink's ``*_encode(...).pack(mav)`` builds a message object, a header object and runs its
checksum in Python (about 7–20 µs a frame here), and its parser walks a frame through a
byte-at-a-time state machine (about 14 µs per HIL_ACTUATOR_CONTROLS). This module produces and
reads the same bytes:

* :class:`FrameWriter` — one sender's frames (its system/component id and its one sequence
  counter over every message, as pymavlink's ``MAVLink.seq``): the payload packed with the
  message class's own ``struct`` format (pymavlink's ``unpacker``: the fields in wire order,
  sorted by size, extensions last), trailing zero bytes dropped (MAVLink 2 payload truncation,
  at least one byte kept), the 10-byte header, and the X.25 checksum over header, payload and
  the message's CRC_EXTRA (:func:`common.mavlink_crc.crc_x25`, C speed). Unsigned, as the
  simulator link is (PX4's ``SimulatorMavlink`` neither signs nor checks signatures).
  ``tests/test_px4sim_frames.py`` checks the bytes equal pymavlink's for the same fields.
* :class:`ActuatorReader` — HIL_ACTUATOR_CONTROLS read straight from whole, valid, unsigned
  MAVLink 2 frames at the start of the stream; anything else (another message, a MAVLink 1
  frame, a partial frame, garbage, a bad checksum) goes to pymavlink's robust parser with
  everything after it, so what is decoded, dropped and resynchronised is what that parser
  alone would do.
"""

from __future__ import annotations

import struct
from binascii import crc_hqx
from collections.abc import Callable
from operator import itemgetter
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

MAGIC_V2 = 0xFD
HEADER_LEN = 10
CHECKSUM_LEN = 2
IFLAG_SIGNED = 0x01


_REFLECT = bytes(int(f"{i:08b}"[::-1], 2) for i in range(256))
"""Each byte with its bits in reverse order (what :func:`common.mavlink_crc.crc_x25` does to
turn ``binascii.crc_hqx``'s CRC-16/CCITT into MAVLink's bit-reflected X.25)."""


class MessageFormat:
    """The wire layout of one pymavlink message class: ``reorder`` takes the values in the
    order of the class's ``*_encode`` arguments (``fieldnames``, array fields flattened in
    place: HIL_STATE_QUATERNION's quaternion as four floats) to wire order (None: the same
    order), ``pack`` packs them in wire order into the untruncated payload."""

    def __init__(self, cls: type) -> None:
        self.name: str = cls.msgname
        self.msgid: int = cls.id
        self.crc_extra: int = cls.crc_extra
        self.tail = bytes((cls.crc_extra,))
        """The CRC_EXTRA byte the checksum covers after the payload."""
        self.msgid_bytes = cls.id.to_bytes(3, "little")
        self._struct = struct.Struct(cls.unpacker.format)
        widths = [n or 1 for n in cls.array_lengths]
        start, flat = 0, {}
        for name, width in zip(cls.fieldnames, widths, strict=True):
            flat[name] = list(range(start, start + width))
            start += width
        order = [i for name in cls.ordered_fieldnames for i in flat[name]]
        self.pack = self._struct.pack
        self.reorder: Callable[[tuple[Any, ...]], tuple[Any, ...]] | None = (
            None if order == list(range(start)) else itemgetter(*order)
        )


HIL_SENSOR = MessageFormat(mavlink.MAVLink_hil_sensor_message)
HIL_GPS = MessageFormat(mavlink.MAVLink_hil_gps_message)
HIL_STATE_QUATERNION = MessageFormat(mavlink.MAVLink_hil_state_quaternion_message)
HEARTBEAT = MessageFormat(mavlink.MAVLink_heartbeat_message)
SYSTEM_TIME = MessageFormat(mavlink.MAVLink_system_time_message)


class FrameWriter:
    """Unsigned MAVLink 2 frames from one sender, the bytes pymavlink's ``pack`` gives.

    Args:
        sysid, compid: the sender's ids.

    Attributes:
        seq: the next frame's sequence number (0..255), advanced by every frame.
    """

    def __init__(self, sysid: int, compid: int) -> None:
        self.sysid, self.compid = int(sysid), int(compid)
        self.seq = 0

    def frame(self, fmt: MessageFormat, *values: Any) -> bytes:
        """One frame of message ``fmt`` with ``values`` in ``fieldnames`` order."""
        if fmt.reorder is not None:
            values = fmt.reorder(values)
        payload = fmt.pack(*values).rstrip(b"\x00") or b"\x00"  # MAVLink 2 truncation
        seq = self.seq
        self.seq = (seq + 1) & 0xFF
        # magic, length, incompat flags 0, compat flags 0, seq, sysid, compid, msgid (3 bytes)
        body = bytes((len(payload), 0, 0, seq, self.sysid, self.compid)) + fmt.msgid_bytes + payload
        # crc_x25(body + CRC_EXTRA) inline (common/mavlink_crc.py): reflect, CCITT, reflect back
        c = crc_hqx((body + fmt.tail).translate(_REFLECT), 0xFFFF)
        return b"\xfd" + body + bytes((_REFLECT[c >> 8], _REFLECT[c & 0xFF]))


_ACT_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
_ACT_TAIL = bytes((mavlink.MAVLink_hil_actuator_controls_message.crc_extra,))
_ACT = struct.Struct(mavlink.MAVLink_hil_actuator_controls_message.unpacker.format)
_ACT_LEN = _ACT.size


class Actuators:
    """The fields of one HIL_ACTUATOR_CONTROLS the simulator uses (pymavlink's names)."""

    __slots__ = ("controls", "flags", "mode", "time_usec")

    def __init__(self, time_usec: int, flags: int, controls: list[float], mode: int) -> None:
        self.time_usec, self.flags, self.controls, self.mode = time_usec, flags, controls, mode

    def get_type(self) -> str:
        return "HIL_ACTUATOR_CONTROLS"


class ActuatorReader:
    """PX4's byte stream to messages: HIL_ACTUATOR_CONTROLS decoded here, the rest by
    pymavlink's robust parser (which every byte goes to once it holds a partial frame).

    ``parse(data)`` returns what ``parse_buffer`` of a robust pymavlink parser returns for the
    same stream, except that HIL_ACTUATOR_CONTROLS are :class:`Actuators` (the same
    ``time_usec``, ``flags``, ``controls`` and ``mode``).

    Robust, so it never falls behind the stream: in robust mode pymavlink returns garbage as
    BAD_DATA and goes on with the next byte, so one ``parse_buffer`` call consumes all it was
    given. Without it (as the simulator once had it) the first bad prefix raises, and after it
    each call consumes one byte and returns: under garbage the buffer grew by every read while
    the parser advanced a byte a read, the HIL_ACTUATOR_CONTROLS behind it were never parsed,
    and lockstep stepped once per timeout (``make fuzz``: 0.32 s of physics in 117 s).
    """

    def __init__(self) -> None:
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.fast = 0
        """Frames decoded here (the rest went to pymavlink)."""

    def buf_len(self) -> int:
        """Bytes held for a frame not yet complete."""
        return self.parser.buf_len()

    def parse(self, data: bytes) -> list[Any]:
        """Every message completed by ``data``."""
        out: list[Any] = []
        i, n = 0, len(data)
        if self.parser.buf_len() == 0:
            while n - i >= HEADER_LEN and data[i] == MAGIC_V2:
                plen = data[i + 1]
                end = i + HEADER_LEN + plen + CHECKSUM_LEN
                if (
                    data[i + 2] != 0  # signed or unknown incompat flags: pymavlink's rules
                    or data[i + 7] != _ACT_ID
                    or data[i + 8] != 0
                    or data[i + 9] != 0
                    or plen > _ACT_LEN
                    or end > n
                ):
                    break
                c = crc_hqx((data[i + 1 : end - 2] + _ACT_TAIL).translate(_REFLECT), 0xFFFF)
                if data[end - 2] != _REFLECT[c >> 8] or data[end - 1] != _REFLECT[c & 0xFF]:
                    break  # a bad checksum: pymavlink's to report and resynchronise
                payload = data[i + HEADER_LEN : end - 2]
                if plen < _ACT_LEN:
                    payload += bytes(_ACT_LEN - plen)  # MAVLink 2 dropped trailing zeros
                v = _ACT.unpack(payload)
                out.append(Actuators(v[0], v[1], list(v[2:18]), v[18]))
                self.fast += 1
                i = end
        if i < n:
            out.extend(self.parser.parse_buffer(data[i:] if i else data) or [])
        return out
