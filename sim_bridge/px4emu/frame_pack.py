"""MAVLink 2 frames packed byte for byte as pymavlink packs them, without its per-frame objects.

pymavlink's ``MAVLink_message.pack`` builds the payload with the message's own precompiled
``struct.Struct`` (``unpacker``), then ``_pack`` makes a ``MAVLink_header`` object, a
``bytearray``, an ``x25crc`` object and, signed, a ``hashlib.new`` object per frame: about half
the emulator's send path (docs/performance.md, "Cuts made"). Here the payload is still
pymavlink's (its ``pack`` is called with ``_pack`` replaced, for that one call, by a capture of
the payload), and the rest is the MAVLink 2 rule written out once (the MAVLink C library's
``mavlink_finalize_message_buffer`` and ``mavlink_sign_packet``, ``mavlink_helpers.h``, which
PX4 uses):

* payload trailing zero bytes cut, at least one byte kept (MAVLink 2 payload truncation);
* header ``0xFD, len, incompat_flags (0x01 signed), compat_flags 0, seq, sysid, compid,
  msgid (24 bit little-endian)``;
* checksum X.25 over header (without the magic) and payload, then the message's CRC_EXTRA
  (:func:`common.mavlink_crc.crc_x25`), little-endian;
* signed: link id, 48-bit timestamp (10 µs units, little-endian), then the first 6 bytes of
  SHA-256(secret key + everything before the signature).

``tests/test_px4emu_frame_pack.py`` holds it to pymavlink's own pack for every stream, signed
and unsigned.
"""

from __future__ import annotations

import hashlib
import inspect
import struct
from collections.abc import Callable
from typing import Any

from common.mavlink_crc import crc_x25

MAGIC_V2 = 0xFD
IFLAG_SIGNED = 0x01
_HEADER = struct.Struct("<BBBBBBBHB")
_sha256 = hashlib.sha256


class _Capture:
    """Stands in for ``MAVLink_message._pack`` during one ``pack`` call: keeps the payload."""

    __slots__ = ("crc_extra", "payload")

    def __init__(self) -> None:
        self.payload = b""
        self.crc_extra = 0

    def __call__(
        self, mav: Any, crc_extra: int, payload: bytes, force_mavlink1: bool = False
    ) -> bytes:
        self.payload = payload
        self.crc_extra = crc_extra
        return payload


_CAPTURE = _Capture()
_PACKERS: dict[type, Callable[..., bytes] | None] = {}


def payload_packer(cls: type) -> Callable[..., bytes] | None:
    """A function with the signature of ``cls``'s constructor (a pymavlink message class) that
    returns the untruncated payload ``cls(*args, **kwargs).pack`` would frame: the fields in
    wire order (``ordered_fieldnames``, arrays element by element) through the class's own
    ``unpacker`` (``struct.Struct``), as pymavlink's generated ``pack`` passes them, without
    making the message object. Raises what that ``pack`` raises for a field that does not fit.
    None for a class with a ``char`` field (pymavlink encodes strings first). Made once per
    class."""
    if cls in _PACKERS:
        return _PACKERS[cls]
    fn: Callable[..., bytes] | None = None
    if "char" not in cls.fieldtypes:  # type: ignore[attr-defined]
        sig = inspect.signature(cls.__init__)  # type: ignore[misc]
        params = [p for p in sig.parameters.values() if p.name != "self"]
        names = [p.name for p in params]
        if names == list(cls.fieldnames):  # type: ignore[attr-defined]
            lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))  # type: ignore[attr-defined]
            wire = []
            for name in cls.ordered_fieldnames:  # type: ignore[attr-defined]
                n = lengths[name]
                wire += [f"{name}[{k}]" for k in range(n)] if n else [name]
            env: dict[str, Any] = {"_pack": cls.unpacker.pack}  # type: ignore[attr-defined]
            for p in params:
                if p.default is not inspect.Parameter.empty:
                    env[f"_d_{p.name}"] = p.default
            head = ", ".join(
                p.name if p.default is inspect.Parameter.empty else f"{p.name}=_d_{p.name}"
                for p in params
            )
            try:  # the names are pymavlink's fields; one that is a Python keyword cannot be
                exec(f"def pack({head}):\n    return _pack({', '.join(wire)})\n", env)
                fn = env["pack"]
            except SyntaxError:
                fn = None
    _PACKERS[cls] = fn
    return fn


def payload_of(msg: Any) -> tuple[bytes, int]:
    """(untruncated payload, CRC_EXTRA) of a pymavlink message, from its own ``pack``.

    Raises what pymavlink's ``pack`` raises for a field that does not fit its wire type
    (``struct.error``, ``OverflowError``, ...)."""
    d = msg.__dict__
    d["_pack"] = _CAPTURE
    try:
        msg.pack(None)
    finally:
        del d["_pack"]
    return _CAPTURE.payload, _CAPTURE.crc_extra


def frame(
    msgid: int,
    payload: bytes,
    crc_extra: int,
    *,
    seq: int,
    sysid: int,
    compid: int,
    signature: tuple[bytes, int, int] | None = None,
) -> bytes:
    """One MAVLink 2 frame (see the module docstring). ``signature``: (secret key, link id,
    timestamp in 10 µs units) to sign it, None for an unsigned frame."""
    body = payload.rstrip(b"\0") or payload[:1]
    flags = IFLAG_SIGNED if signature is not None else 0
    head = _HEADER.pack(
        MAGIC_V2, len(body), flags, 0, seq, sysid, compid, msgid & 0xFFFF, msgid >> 16
    )
    covered = head[1:] + body
    crc = crc_x25(covered + bytes((crc_extra,)))
    out = head + body + crc.to_bytes(2, "little")
    if signature is None:
        return out
    key, link_id, timestamp = signature
    out += bytes((link_id,)) + timestamp.to_bytes(6, "little")
    return out + _sha256(key + out).digest()[:6]
