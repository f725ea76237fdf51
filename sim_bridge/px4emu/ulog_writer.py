"""A small ULog encoder: the file format PX4's logger writes (``.ulg``).

Written from the ULog spec (PX4 v1.16 docs, "ULog File Format",
docs.px4.io/v1.16/en/dev_log/ulog_file_format.html) and PX4 v1.16 ``src/modules/logger/
messages.h`` (the packed message structs) and ``logger.cpp`` (``write_header``, ``write_info``,
``write_formats``, ``write_add_logged_msg``, the data / logging / sync messages of ``run``):

* header: magic ``ULog`` 0x01 0x12 0x35, file version 1, uint64 timestamp (µs, the autopilot's
  clock at the start of the log);
* definitions: the FLAG_BITS message ('B', right after the header), then formats ('F',
  ``name:type field;type field;…``), information ('I', ``char[n] key`` + value, or
  ``int32_t key`` / ``uint32_t key`` / ``float key``) and parameters ('P', ``int32_t NAME`` or
  ``float NAME``);
* data: ADD_LOGGED_MSG ('A': multi_id, msg_id, topic name), DATA ('D': msg_id + the packed
  fields, ``timestamp`` first), LOGGING ('L': log level as the ASCII digit '0'–'7' as PX4 writes
  ``severity + '0'``, uint64 timestamp, text), SYNC ('S', the 8 magic bytes) and parameter
  changes ('P').

Every message is ``uint16 msg_size`` (without the 3-byte header), ``uint8 msg_type``, payload;
little endian, no padding (PX4 packs its structs with ``#pragma pack(1)`` and logs
``o_size_no_padding`` bytes: a topic here declares only real fields, so there is nothing to pad).

Writes are buffered in memory and go to the file in chunks of at least ``flush_bytes`` (PX4's
log writer thread does the same with its ring buffer), so the per-message cost is one
``struct.pack`` into a bytearray.
"""

from __future__ import annotations

import re
import struct
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import BinaryIO

MAGIC = b"ULog\x01\x12\x35"
FILE_VERSION = 1
SYNC_MAGIC = bytes((0x2F, 0x73, 0x13, 0x20, 0x25, 0x0C, 0xBB, 0x12))
COMPAT_DEFAULT_PARAMETERS = 1 << 0
"""compat_flags[0] bit: the file may hold default parameters ('Q'); unset here (none written)."""
FLUSH_BYTES = 16 * 1024
"""Buffered bytes that trigger a write to the file."""
MAX_MSG_SIZE = 0xFFFF

_CODES = {
    "int8_t": "b", "uint8_t": "B", "int16_t": "h", "uint16_t": "H", "int32_t": "i",
    "uint32_t": "I", "int64_t": "q", "uint64_t": "Q", "float": "f", "double": "d",
    "bool": "?", "char": "c",
}  # fmt: skip
_FIELD = re.compile(r"^([a-z0-9_]+)(?:\[(\d+)\])?$")
_HEADER = struct.Struct("<HB")
_DATA_HEADER = struct.Struct("<HBH")


class ULogError(ValueError):
    """A topic, key or value that ULog cannot carry (bad type, too long, wrong order)."""


def _field_struct(fields: Sequence[tuple[str, str]]) -> tuple[str, int]:
    """The struct codes of ``fields`` ((type, name) pairs) and how many values they take."""
    codes, count = [], 0
    for ftype, name in fields:
        m = _FIELD.match(ftype)
        if m is None or m.group(1) not in _CODES or not name.isidentifier():
            raise ULogError(f"bad ULog field {ftype!r} {name!r}")
        n = int(m.group(2) or 1)
        codes.append(f"{n}{_CODES[m.group(1)]}")
        count += n
    return "".join(codes), count


@dataclass(frozen=True)
class Topic:
    """A logged message format: PX4's uORB topic name and its fields in order.

    ``fields`` are (type, name) pairs, type one of ULog's (``float``, ``uint64_t``, ``bool``,
    …) optionally an array ``float[4]``; the first field must be ``uint64_t timestamp``.
    """

    name: str
    fields: tuple[tuple[str, str], ...]
    struct: struct.Struct = field(init=False, repr=False, compare=False)
    values: int = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not self.fields or self.fields[0] != ("uint64_t", "timestamp"):
            raise ULogError(f"topic {self.name}: the first field must be uint64_t timestamp")
        codes, count = _field_struct(self.fields)
        object.__setattr__(self, "struct", struct.Struct("<" + codes))
        object.__setattr__(self, "values", count)

    def format_string(self) -> str:
        """The FORMAT message's text, ``name:type field;…;``."""
        return self.name + ":" + "".join(f"{t} {n};" for t, n in self.fields)


class ULogWriter:
    """Writes one ULog file to ``stream`` (an open binary file); call :meth:`close` at the end.

    Order, as the format requires: construct (header and flag bits), then :meth:`format`,
    :meth:`info` and :meth:`parameter` (the definitions), then :meth:`add_logged`,
    :meth:`data`, :meth:`logging`, :meth:`sync` and :meth:`parameter` (changes).

    Args:
        stream: where the bytes go (owned: closed by :meth:`close`).
        timestamp_us: the header's timestamp, µs of the autopilot's clock.
        flush_bytes: buffered bytes that trigger a write.
    """

    def __init__(
        self, stream: BinaryIO, timestamp_us: int, *, flush_bytes: int = FLUSH_BYTES
    ) -> None:
        self._stream = stream
        self._buf = bytearray()
        self._flush_bytes = flush_bytes
        self._defining = True
        self._formats: dict[str, Topic] = {}
        self._subscriptions: list[struct.Struct] = []
        self.bytes_written = 0
        """Bytes handed to the file so far (excluding the buffer)."""
        self._buf += MAGIC + bytes((FILE_VERSION,)) + struct.pack("<Q", int(timestamp_us))
        flags = bytes((0,) * 8) + bytes((0,) * 8) + struct.pack("<3Q", 0, 0, 0)
        self._message("B", flags)

    # -- definitions -------------------------------------------------------------------------
    def format(self, topic: Topic) -> None:
        """The FORMAT ('F') of ``topic`` (once per topic name)."""
        self._definition("format")
        if topic.name in self._formats:
            raise ULogError(f"format {topic.name} written twice")
        self._formats[topic.name] = topic
        self._message("F", topic.format_string().encode("ascii"))

    def info(self, key: str, value: str | int | float, *, unsigned: bool = False) -> None:
        """An INFORMATION message ('I'): a string as ``char[n] key``, an int as ``int32_t``
        (``uint32_t`` with ``unsigned``), a float as ``float``."""
        self._definition("info")
        self._message("I", self._key_value(key, value, unsigned=unsigned))

    def parameter(self, name: str, value: int | float) -> None:
        """A PARAMETER message ('P'): ``int32_t NAME`` for an int, ``float NAME`` otherwise.

        In the definitions it is the parameter's value at the start; in the data section, a
        change (PX4's ``write_changed_parameters``)."""
        if isinstance(value, bool):
            value = int(value)
        self._message("P", self._key_value(name, value, unsigned=False))

    # -- data --------------------------------------------------------------------------------
    def add_logged(self, topic: Topic, multi_id: int = 0) -> int:
        """ADD_LOGGED_MSG ('A') for a topic whose format was written; its msg_id (0, 1, …)."""
        if topic.name not in self._formats:
            raise ULogError(f"no format written for {topic.name}")
        self._defining = False
        msg_id = len(self._subscriptions)
        if msg_id > 0xFFFF or not 0 <= multi_id <= 0xFF:
            raise ULogError("msg_id or multi_id out of range")
        size = _DATA_HEADER.size - _HEADER.size + topic.struct.size
        if size > MAX_MSG_SIZE:
            raise ULogError(f"topic {topic.name} is too large for one message")
        packer = struct.Struct(_DATA_HEADER.format + topic.struct.format[1:])
        self._subscriptions.append(packer)
        name = topic.name.encode("ascii")
        self._message("A", struct.pack("<BH", multi_id, msg_id) + name)
        return msg_id

    def data(self, msg_id: int, values: Sequence[float | int | bool]) -> None:
        """A DATA message ('D') of subscription ``msg_id``: the topic's field values flattened
        (arrays element by element), timestamp (µs) first."""
        packer = self._subscriptions[msg_id]
        size = packer.size - _HEADER.size
        self._buf += packer.pack(size, 0x44, msg_id, *values)
        if len(self._buf) >= self._flush_bytes:
            self.flush()

    def logging(self, level: int, timestamp_us: int, text: str) -> None:
        """A LOGGING message ('L'): ``level`` 0 (emergency) … 7 (debug) as Linux's and
        MAV_SEVERITY's, written as the ASCII digit like PX4; text cut to 127 bytes."""
        self._defining = False
        raw = text.encode("utf-8", "replace")[:127]
        level = min(7, max(0, int(level)))
        self._message("L", struct.pack("<BQ", ord("0") + level, int(timestamp_us)) + raw)

    def sync(self) -> None:
        """A SYNC message ('S'): the magic a reader can resynchronise on (PX4: every 500 ms)."""
        self._defining = False
        self._message("S", SYNC_MAGIC)

    # -- file --------------------------------------------------------------------------------
    def flush(self) -> None:
        """Write the buffered bytes to the file (no fsync)."""
        if self._buf:
            self._stream.write(self._buf)
            self.bytes_written += len(self._buf)
            self._buf = bytearray()
        self._stream.flush()

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if self._stream.closed:
            return
        try:
            self.flush()
        finally:
            self._stream.close()

    # -- internals ---------------------------------------------------------------------------
    def _definition(self, what: str) -> None:
        if not self._defining:
            raise ULogError(f"{what} after the definitions section ended")

    def _message(self, kind: str, payload: bytes) -> None:
        if len(payload) > MAX_MSG_SIZE:
            raise ULogError(f"ULog '{kind}' message of {len(payload)} bytes is too long")
        self._buf += _HEADER.pack(len(payload), ord(kind)) + payload
        if len(self._buf) >= self._flush_bytes:
            self.flush()

    @staticmethod
    def _key_value(key: str, value: str | int | float, *, unsigned: bool) -> bytes:
        if isinstance(value, str):
            raw = value.encode("utf-8")
            k = f"char[{len(raw)}] {key}".encode("ascii")
        elif isinstance(value, int):
            ctype = "uint32_t" if unsigned else "int32_t"
            raw = struct.pack("<I" if unsigned else "<i", value)
            k = f"{ctype} {key}".encode("ascii")
        else:
            raw = struct.pack("<f", float(value))
            k = f"float {key}".encode("ascii")
        if len(k) > 255:
            raise ULogError(f"ULog key {key!r} is too long")
        return bytes((len(k),)) + k + raw
