"""MAVLink 2 signing on one emulated link, as PX4 does it where it has it (issue 13, item 3).

**PX4 v1.16 has no MAVLink signing.** ``git grep -i -E "signing|SETUP_SIGNING|MAV_SIGN"
v1.16.0 -- src/modules/mavlink/`` finds nothing: its receiver never looks at a signature
(the MAVLink C library, with ``status->signing`` NULL, accepts signed and unsigned frames
alike) and it signs nothing. So the emulator, which otherwise follows v1.16, follows the first
PX4 that has signing: ``src/modules/mavlink/mavlink_sign_control.cpp`` of PX4 main (PR #25284,
merged 2026, released in v1.17), ``MavlinkSignControl``:

* one signing state per MAVLink instance (link), with ``link_id`` = the instance; a key is
  *active* unless the key and its timestamp are all zero (then everything is accepted, nothing
  signed). Evade's emulator starts with the key of the config's ``link.signing`` (PX4 keeps it
  in a file on its storage, ``MAVLINK_SECRET_FILE``), or none;
* SETUP_SIGNING (``check_for_signing``) sets the key and timestamp of the link it arrived on;
  an all-zero key and timestamp turn signing off. In addition here, following PX4 v1.18
  (PR #26894: "an unsigned blank-key message is rejected", key changes must be signed with the
  active key) and evade's partner latch: while a key is active, SETUP_SIGNING is obeyed only
  with a valid signature, and only from the link's latched partner;
* outgoing frames are signed when a key is active (``MAVLINK_SIGNING_FLAG_SIGN_OUTGOING``);
* incoming frames without a valid signature are accepted only for ``unsigned_messages``
  (RADIO_STATUS, ADSB_VEHICLE, COLLISION) or by ``MAV_SIGN_CFG`` (``accept_unsigned``):
  0 = optional (accept all), 1 = required except on USB, 2 = always required. The emulator has
  no USB link, so 1 behaves as 2. Its default here is 0 (as PX4 with signing "off by
  default"); ``evade fly --start-sim`` with ``link.signing`` sets 2.

Timestamps and signatures are checked by :class:`common.signing.Verifier` with the C library's
rules (replays refused per (sysid, compid, link id) stream, a new stream at most 60 s behind).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Callable

from common.signing import (
    MAX_TIMESTAMP,
    UNSIGNED,
    Signer,
    SigningKey,
    Verifier,
    is_signed,
    timestamp_now,
)

RADIO_STATUS, ADSB_VEHICLE, COLLISION = 109, 246, 247
UNSIGNED_ACCEPTED = frozenset({RADIO_STATUS, ADSB_VEHICLE, COLLISION})
"""``unsigned_messages`` of PX4's ``mavlink_sign_control.cpp``."""
PROTO_SIGN_OPTIONAL, PROTO_SIGN_NON_USB, PROTO_SIGN_ALWAYS = 0, 1, 2
"""``MAV_SIGN_CFG`` values (``MavlinkSignControl::PROTO_SIGN``)."""


class LinkSigning:
    """The signing state of one link.

    Args:
        key: the key the link starts with (None: signing off until SETUP_SIGNING).
        link_id: this link's MAVLink link id (PX4: the instance number).
        sign_mode: ``MAV_SIGN_CFG`` now (read on every unsigned frame, as PX4 reads its
            parameter).
    """

    def __init__(
        self,
        key: SigningKey | None,
        link_id: int,
        sign_mode: Callable[[], int] = lambda: PROTO_SIGN_OPTIONAL,
    ) -> None:
        self.link_id, self.sign_mode = link_id, sign_mode
        self.rejected: Counter[str] = Counter()
        self.setups = 0
        self._set(key, 0)

    def _set(self, key: SigningKey | None, initial_timestamp: int) -> None:
        self.key = None if key is None or key.blank else key
        if self.key is None:
            self._signer = self._verifier = None
            return
        self._signer = Signer(self.key, self.link_id)
        self._signer.timestamp = max(initial_timestamp, timestamp_now())
        self._verifier = Verifier(self.key)
        self._verifier.observe_own(self._signer.timestamp)

    @property
    def active(self) -> bool:
        """A key is set: outgoing frames are signed, incoming ones checked."""
        return self.key is not None

    def accept_unsigned(self, msgid: int) -> bool:
        """PX4's ``MavlinkSignControl::accept_unsigned`` (no USB link here)."""
        if msgid in UNSIGNED_ACCEPTED:
            return True
        return self.sign_mode() == PROTO_SIGN_OPTIONAL

    def check(self, frame: bytes, msgid: int) -> tuple[bool, bool]:
        """(accepted, validly signed) for one CRC-valid incoming frame; rejections counted."""
        if self._verifier is None:
            return True, False
        reason = self._verifier._signature_check(frame) if is_signed(frame) else UNSIGNED
        if reason is None:
            return True, True
        if self.accept_unsigned(msgid):
            return True, False
        self.rejected[reason] += 1
        return False, False

    def sign(self, frame: bytes) -> bytes:
        """``frame`` signed if a key is active (a frame that cannot be signed goes unsigned)."""
        if self._signer is None:
            return frame
        out = self._signer.sign(frame)
        if out is None:
            return frame
        assert self._verifier is not None
        self._verifier.observe_own(self._signer.timestamp)
        return out

    def next_signature(self) -> tuple[bytes, int, int] | None:
        """(secret key, link id, timestamp) to sign the next frame sent with
        (:func:`.frame_pack.frame`), exactly as :meth:`sign` would sign that frame packed
        unsigned: this link's key and link id, the next timestamp. One pass instead of two
        (pack, then unpack, re-checksum and sign: ~10 % of the emulator's CPU,
        docs/performance.md); the same bytes (``tests/test_px4emu_send.py``). None without an
        active key; after a signed frame, call :meth:`packed`."""
        if self._signer is None or self.key is None:
            return None
        return self.key.secret, self.link_id, self._signer.next_timestamp()

    def packed(self) -> None:
        """Count a frame signed with :meth:`next_signature` (as :meth:`sign` counts)."""
        if self._signer is not None and self._verifier is not None:
            self._signer.signed += 1
            self._verifier.observe_own(self._signer.timestamp)

    def setup(
        self, secret: bytes, initial_timestamp: int, *, signed: bool, from_partner: bool
    ) -> str | None:
        """SETUP_SIGNING on this link: None if obeyed, else why it was refused (counted)."""
        reason = None
        if self.active and not signed:
            reason = "SETUP_SIGNING not signed with the active key"
        elif not from_partner:
            reason = "SETUP_SIGNING from an address other than the link's partner"
        elif len(secret) != 32:
            reason = "SETUP_SIGNING with a key that is not 32 bytes"
        elif not 0 <= initial_timestamp <= MAX_TIMESTAMP:  # a uint64 field for a 48-bit value
            reason = "SETUP_SIGNING with a timestamp beyond 48 bits"
        if reason is not None:
            self.rejected[reason] += 1
            return reason
        blank = not any(secret) and initial_timestamp == 0
        self._set(
            None if blank else SigningKey(bytes(secret), "SETUP_SIGNING"), int(initial_timestamp)
        )
        self.setups += 1
        return None
