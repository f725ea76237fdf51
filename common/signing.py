"""MAVLink 2 message signing: a secret key, signing frames, verifying them (issue 13, item 3).

The rules are those of the MAVLink signing spec (mavlink.io, "Message Signing") as the MAVLink C
library implements them (``mavlink_helpers.h``: ``mavlink_sign_packet``,
``mavlink_signature_check``), which PX4 uses:

* signature = the first 6 bytes of SHA-256(key ‖ header ‖ payload ‖ CRC ‖ link id ‖ timestamp),
  appended with the link id (1 byte) and the timestamp (48 bits, little-endian) after the CRC;
  the header's incompat flag 0x01 says a frame is signed (and is covered by the CRC);
* timestamp: 10 µs units since 2015-01-01 00:00:00 UTC; a sender increments it by at least 1 per
  frame (here: max(last + 1, now));
* a stream is (sysid, compid, link id). A frame of a known stream must carry a timestamp newer
  than that stream's last one (a replay is refused); a new stream is refused if its timestamp
  is more than 60 s (6,000,000 units) behind the receiver's own timestamp, or if 16 streams
  (``MAVLINK_MAX_SIGNING_STREAMS``) are already known. The signature is checked *first*: a
  frame with a wrong signature changes no stream's timestamp. (pymavlink 2.4's
  ``check_signature`` stores a new stream's timestamp before it compares the signature, so one
  forged frame with a far-future timestamp locks the real sender's stream out; that is why
  evade verifies here and not with pymavlink.)
* On acceptance the stream's timestamp and the receiver's own (if older) become the frame's.

The key is a :class:`SigningKey`: 32 bytes whose ``repr``/``str`` never show them, read from a
file (32 raw bytes, or 64 hex digits) or an environment variable (64 hex digits) by
:func:`load_key`. Errors name the file or the variable, never a byte of its content.
"""

from __future__ import annotations

import hashlib
import os
import struct
import time
from collections.abc import Callable
from pathlib import Path

from common.mavlink_crc import crc_extras, frame_crc

KEY_LEN = 32
SIGNATURE_LEN = 13
MAX_STREAMS = 16
"""``MAVLINK_MAX_SIGNING_STREAMS`` of the C library."""
STALE_NEW_STREAM = 6_000_000
"""A new stream's timestamp may be at most this far (60 s in 10 µs units) behind ours."""
MAX_TIMESTAMP = 2**48 - 1
"""The largest signing timestamp (48 bits on the wire)."""
EPOCH_2015 = 1_420_070_400
"""2015-01-01 00:00:00 UTC in Unix seconds: the signing timestamp's epoch."""
_MAGIC_V2 = 0xFD
_SIGNED = 0x01


class SigningKeyError(ValueError):
    """A signing key that cannot be used; the message names where it came from, not its bytes."""


class SigningKey:
    """A 32-byte MAVLink signing key that never prints itself."""

    __slots__ = ("_key", "source")

    def __init__(self, key: bytes, source: str = "<key>") -> None:
        if not isinstance(key, bytes | bytearray) or len(key) != KEY_LEN:
            raise SigningKeyError(f"{source}: a signing key is {KEY_LEN} bytes")
        self._key = bytes(key)
        self.source = source

    @property
    def secret(self) -> bytes:
        """The key's bytes (for signing; never log them)."""
        return self._key

    @property
    def blank(self) -> bool:
        """All zero: MAVLink's "signing off" key (SETUP_SIGNING with it disables signing)."""
        return not any(self._key)

    def __repr__(self) -> str:
        return f"SigningKey(from {self.source})"

    __str__ = __repr__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, SigningKey) and other._key == self._key

    def __hash__(self) -> int:
        return hash(("SigningKey", self._key))

    def __reduce__(self) -> tuple[object, ...]:  # pickling would copy the secret out
        raise TypeError("a SigningKey is not pickled")


def _from_text(text: str, source: str) -> bytes:
    hexdigits = "".join(text.split())
    if len(hexdigits) != 2 * KEY_LEN:
        raise SigningKeyError(
            f"{source}: expected {2 * KEY_LEN} hex digits "
            f"({KEY_LEN} bytes), found {len(hexdigits)} characters"
        )
    try:
        return bytes.fromhex(hexdigits)
    except ValueError:
        raise SigningKeyError(
            f"{source}: not hex digits (a key is {2 * KEY_LEN} of 0-9a-f)"
        ) from None


def load_key(*, file: str | Path | None = None, env: str | None = None) -> SigningKey:
    """The key from ``file`` (32 raw bytes, or 64 hex digits and whitespace) or from the
    environment variable ``env`` (64 hex digits). Exactly one of the two.

    Raises:
        SigningKeyError: missing, unreadable, wrong length, not hex, or all zero; the message
            names the file or the variable and never contains the key.
    """
    if (file is None) == (env is None):
        raise SigningKeyError("a signing key comes from exactly one of a file or a variable")
    if env is not None:
        source = f"environment variable {env}"
        text = os.environ.get(env)
        if text is None:
            raise SigningKeyError(f"{source} is not set")
        key = _from_text(text, source)
    else:
        assert file is not None  # exactly one of the two, checked above
        source = f"key file {file}"
        try:
            data = Path(file).read_bytes()
        except IsADirectoryError:
            raise SigningKeyError(f"{source} is a directory") from None
        except OSError as exc:
            raise SigningKeyError(f"{source}: cannot read ({exc.strerror})") from None
        if len(data) == KEY_LEN:
            key = data
        else:
            try:
                text = data.decode("ascii")
            except UnicodeDecodeError:
                raise SigningKeyError(
                    f"{source}: {len(data)} bytes; a key file holds "
                    f"{KEY_LEN} raw bytes or {2 * KEY_LEN} hex digits"
                ) from None
            key = _from_text(text, source)
    if not any(key):
        raise SigningKeyError(f"{source}: an all-zero key means 'signing off' in MAVLink")
    return SigningKey(key, source)


def timestamp_now(wall: Callable[[], float] = time.time) -> int:
    """Now as a signing timestamp (10 µs units since 2015-01-01 UTC)."""
    return max(0, int((wall() - EPOCH_2015) * 100_000))


def is_signed(frame: bytes) -> bool:
    """A MAVLink 2 frame with the signed flag set."""
    return len(frame) >= 3 and frame[0] == _MAGIC_V2 and bool(frame[2] & _SIGNED)


def _signature(key: bytes, signed_part: bytes) -> bytes:
    return hashlib.sha256(key + signed_part).digest()[:6]


class Signer:
    """Signs the frames one sender sends on one link (``link_id`` 0..255).

    ``sign`` takes an unsigned MAVLink 2 frame (as pymavlink or MAVSDK packs it), sets the
    signed flag, recomputes the CRC (it covers the flags) and appends the signature block.
    Returns None for what cannot be signed: a MAVLink 1 frame, a malformed frame, or a message
    id without a known CRC_EXTRA.
    """

    def __init__(
        self, key: SigningKey, link_id: int = 0, wall: Callable[[], float] = time.time
    ) -> None:
        if not 0 <= link_id <= 255:
            raise ValueError(f"link id must be 0..255, got {link_id}")
        self.key, self.link_id, self._wall = key, link_id, wall
        self.timestamp = 0  # the last timestamp sent
        self.signed = 0

    def next_timestamp(self) -> int:
        """The timestamp of the next frame: now, but always past the last one (at most the
        48-bit maximum, which the wall clock reaches in 2104)."""
        self.timestamp = min(MAX_TIMESTAMP, max(self.timestamp + 1, timestamp_now(self._wall)))
        return self.timestamp

    def sign(self, frame: bytes) -> bytes | None:
        """``frame`` signed (see the class doc), or None."""
        if len(frame) < 12 or frame[0] != _MAGIC_V2:
            return None
        length = frame[1]
        if len(frame) != 12 + length + (SIGNATURE_LEN if frame[2] & _SIGNED else 0):
            return None
        msgid = frame[7] | frame[8] << 8 | frame[9] << 16
        extra = crc_extras().get(msgid)
        if extra is None:
            return None
        body = bytearray(frame[: 10 + length])
        body[2] |= _SIGNED
        crc = frame_crc(bytes(body[1:]), extra)
        body += struct.pack("<H", crc)
        body.append(self.link_id)
        body += struct.pack("<Q", self.next_timestamp())[:6]
        body += _signature(self.key.secret, bytes(body))
        self.signed += 1
        return bytes(body)


UNSIGNED = "unsigned"
BAD_SIGNATURE = "bad signature"
REPLAYED = "timestamp not newer than its stream's (replay)"
STALE = "new stream's timestamp more than 60 s old"
TOO_MANY_STREAMS = "too many signing streams"


class Verifier:
    """Checks incoming frames of one receiver (see the module doc for the rules).

    ``accept_unsigned(msgid)`` decides about frames without a valid signature (unsigned, or
    signed wrongly: the C library asks its ``accept_unsigned_callback`` for both); it may be
    None (accept none). ``streams`` maps (sysid, compid, link id) to the last accepted
    timestamp; ``timestamp`` is the receiver's own (raise it with :meth:`observe_own`).
    """

    def __init__(
        self,
        key: SigningKey,
        accept_unsigned: Callable[[int], bool] | None = None,
        wall: Callable[[], float] = time.time,
    ) -> None:
        self.key = key
        self.accept_unsigned = accept_unsigned
        self.streams: dict[tuple[int, int, int], int] = {}
        self.timestamp = timestamp_now(wall)

    def observe_own(self, timestamp: int) -> None:
        """Our own sender's timestamp (a receiver's clock is never behind what it sent)."""
        self.timestamp = max(self.timestamp, timestamp)

    def check(self, frame: bytes) -> str | None:
        """None if ``frame`` (one whole, CRC-valid frame) is accepted, else the reason."""
        msgid = _msgid(frame)
        reason = self._signature_check(frame) if is_signed(frame) else UNSIGNED
        if reason is None:
            return None
        if self.accept_unsigned is not None and msgid is not None and self.accept_unsigned(msgid):
            return None
        return reason

    def _signature_check(self, frame: bytes) -> str | None:
        n = len(frame)
        if n < 12 + SIGNATURE_LEN or n != 12 + frame[1] + SIGNATURE_LEN:
            return BAD_SIGNATURE
        if _signature(self.key.secret, frame[:-6]) != frame[-6:]:
            return BAD_SIGNATURE
        link_id = frame[-13]
        ts = int.from_bytes(frame[-12:-6], "little")
        stream = (frame[5], frame[6], link_id)
        last = self.streams.get(stream)
        if last is None:
            if len(self.streams) >= MAX_STREAMS:
                return TOO_MANY_STREAMS
            if ts + STALE_NEW_STREAM < self.timestamp:
                return STALE
        elif ts <= last:
            return REPLAYED
        self.streams[stream] = ts
        self.timestamp = max(self.timestamp, ts)
        return None


def _msgid(frame: bytes) -> int | None:
    if len(frame) >= 10 and frame[0] == _MAGIC_V2:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return None
