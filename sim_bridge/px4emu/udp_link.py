"""The one place where MAVLink frames are parsed: a non-blocking asyncio UDP link.

Each link binds one local UDP port and sends to one remote address, as a PX4 SITL MAVLink
instance does (``mavlink -u <local> -o <remote>``).

Partner latching, as PX4 v1.16 (``src/modules/mavlink/mavlink_receiver.cpp``,
``MavlinkReceiver::run``, UDP branch after ``recvfrom``; ``mavlink_main.cpp``,
``Mavlink::init_udp`` and the ``-t`` option): PX4 sends to 127.0.0.1:<remote port> until its
*client source address* is initialised, initialises it **once** from the source address of the
first datagram it receives (at once when the default partner is localhost, else after 3 s of
uptime), and never changes it again for the life of the instance; with an explicit partner
(``-t <ip>``) it is initialised at start and never latched at all. Frames from other addresses
are still parsed and handled (PX4 has no source filter: MAVLink 2 signing is what protects a
link), but replies and streams keep going to the latched partner. Here:

* remote host on loopback (the SITL default): the link latches the source address of the
  first datagram that carries at least one CRC-valid frame, then never re-points. (PX4 latches
  on *any* first datagram, even garbage; requiring a valid frame is stricter, so line noise or
  a port scan cannot capture the link before the ground station speaks.)
* any other remote host: the partner is fixed, as PX4's ``-t``.

Received frames are parsed with pymavlink in robust mode and put on a bounded queue; nothing
here blocks the event loop. Frames that fail to parse (bad CRC, truncated, garbage) are dropped
and counted; so are frames of an unknown message id, whose CRC pymavlink cannot check (its
``UNKNOWN_<id>`` carries no CRC_EXTRA, so it is never "accepted"). Frames addressed to another
system or component are dropped and counted, and a full queue drops and counts the newest
frame. Handlers that find a field out of range call :meth:`MavlinkLink.count_out_of_range`.

MAVLink 2 signing (:mod:`.signing`, PX4 main's ``MavlinkSignControl``; PX4 v1.16 has none): with
a key active on the link every frame sent is signed, and a received frame without a valid
signature (unsigned, wrongly signed, replayed, stale) is dropped and counted
(``rx_signature_rejected``) before it can latch the partner or reach a handler, unless PX4
accepts it unsigned (RADIO_STATUS, ADSB_VEHICLE, COLLISION, or ``MAV_SIGN_CFG`` 0).
SETUP_SIGNING is handled here, for this link only (``rx_setup_signing`` counts those obeyed).
"""

from __future__ import annotations

import asyncio
import errno
import ipaddress
import math
from dataclasses import dataclass
from struct import error as struct_error
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.frame_pack import frame, payload_of
from sim_bridge.px4emu.signing import LinkSigning

QUEUE_SIZE = 512
"""Bounded receive queue length, frames."""
FLT_MAX = 3.4028234663852886e38
"""Largest finite float32."""
_INT_RANGES = {
    f"{sign}int{bits}_t": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
    for sign in ("", "u")
    for bits in (8, 16, 32, 64)
}


@dataclass
class LinkStats:
    """Counters of one link (frames unless stated)."""

    rx_datagrams: int = 0
    rx_frames: int = 0
    rx_malformed: int = 0
    rx_unknown: int = 0
    rx_foreign: int = 0
    rx_other_source: int = 0
    rx_out_of_range: int = 0
    rx_queue_dropped: int = 0
    rx_signature_rejected: int = 0
    rx_setup_signing: int = 0
    tx_frames: int = 0
    tx_clamped: int = 0
    tx_errors: int = 0


class PortInUseError(OSError):
    """A UDP port the emulator must bind is taken."""

    def __init__(self, host: str, port: int, what: str) -> None:
        super().__init__(errno.EADDRINUSE, f"UDP port {host}:{port} ({what}) is already in use")
        self.host = host
        self.port = port
        self.what = what

    def __str__(self) -> str:
        return f"UDP port {self.host}:{self.port} ({self.what}) is already in use"


class _Protocol(asyncio.DatagramProtocol):
    def __init__(self, link: MavlinkLink) -> None:
        self._link = link

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self._link._on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:
        # ICMP port unreachable when nobody listens yet: normal for UDP, just count it.
        self._link.stats.tx_errors += 1


class MavlinkLink:
    """One MAVLink 2 UDP link of one vehicle.

    Args:
        name: label for errors and logs ("api", "gcs").
        sysid, compid: our own ids (frames are sent with them; targeted frames for other
            ids are dropped).
        bind: (host, port) to bind.
        remote: (host, port) to send to until a partner has spoken (loopback host), or for
            good (any other host: PX4's ``-t``); see the module docstring.
        signing: this link's signing state (None: no signing, as PX4 v1.16).

    Attributes:
        remote: where frames go now.
        latched: True once the partner address is fixed (never changes after).
    """

    def __init__(
        self,
        name: str,
        *,
        sysid: int,
        compid: int,
        bind: tuple[str, int],
        remote: tuple[str, int],
        signing: LinkSigning | None = None,
    ) -> None:
        self.name = name
        self.signing = signing
        self.sysid = sysid
        self.compid = compid
        self.bind = bind
        self.remote = remote
        self.latched = not _is_loopback(remote[0])
        self.stats = LinkStats()
        self._mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._mav.robust_parsing = True
        self._parser = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._parser.robust_parsing = True
        self._queue: asyncio.Queue[mavlink.MAVLink_message] = asyncio.Queue(QUEUE_SIZE)
        self._transport: asyncio.DatagramTransport | None = None

    async def open(self) -> None:
        """Bind the socket; raise :class:`PortInUseError` naming the port if taken."""
        loop = asyncio.get_running_loop()
        try:
            transport, _ = await loop.create_datagram_endpoint(
                lambda: _Protocol(self), local_addr=self.bind
            )
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise PortInUseError(self.bind[0], self.bind[1], f"{self.name} link") from None
            raise
        self._transport = transport  # type: ignore[assignment]

    def close(self) -> None:
        """Close the socket (idempotent)."""
        if self._transport is not None:
            self._transport.close()
            self._transport = None

    def count_out_of_range(self) -> None:
        """Count a well-formed frame whose content a handler rejected as out of range."""
        self.stats.rx_out_of_range += 1

    def send(self, msg: mavlink.MAVLink_message) -> None:
        """Pack ``msg`` with our ids and the next sequence number and send it now.

        A field that does not fit its wire type (an int32 overflow, a float beyond float32,
        NaN in an integer) is clamped to the type's range (NaN → 0) and the frame sent anyway,
        counted as ``tx_clamped``: no value can silence a stream.
        """
        transport = self._transport
        if transport is None:
            return
        try:
            try:
                payload, crc_extra = payload_of(msg)
            except (ValueError, TypeError, OverflowError, struct_error):
                clamp_fields(msg)
                payload, crc_extra = payload_of(msg)
                self.stats.tx_clamped += 1
            self._send_frame(transport, msg.get_msgId(), payload, crc_extra)
        except (OSError, ValueError, TypeError, OverflowError, struct_error):
            self.stats.tx_errors += 1

    def send_payload(self, msgid: int, payload: bytes, crc_extra: int) -> None:
        """Frame and send a message given as its payload (what :meth:`send` does after packing;
        :func:`sim_bridge.px4emu.telemetry.build_payload`), with our ids and the next sequence
        number."""
        transport = self._transport
        if transport is None:
            return
        try:
            self._send_frame(transport, msgid, payload, crc_extra)
        except (OSError, ValueError, TypeError, OverflowError, struct_error):
            self.stats.tx_errors += 1

    def _send_frame(self, transport: Any, msgid: int, payload: bytes, crc_extra: int) -> None:
        """Frame ``payload`` (signed if the link signs), send it, count it."""
        signing = self.signing
        signature = signing.next_signature() if signing is not None else None
        mav = self._mav
        data = frame(msgid, payload, crc_extra, seq=mav.seq, sysid=self.sysid,
                     compid=self.compid, signature=signature)  # fmt: skip
        if signature is not None:
            signing.packed()  # type: ignore[union-attr]
        # one sequence counter per link, as PX4's mavlink_finalize_message_chan per channel
        mav.seq = (mav.seq + 1) % 256
        transport.sendto(data, self.remote)
        self.stats.tx_frames += 1

    async def recv(self) -> mavlink.MAVLink_message:
        """The next accepted frame (waits)."""
        return await self._queue.get()

    def _on_datagram(self, data: bytes, addr: tuple[str, int]) -> None:
        self.stats.rx_datagrams += 1
        try:
            msgs = self._parser.parse_buffer(data) or []
        except Exception:  # pymavlink raises on some malformed input despite robust mode
            self.stats.rx_malformed += 1
            self._parser = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            self._parser.robust_parsing = True
            return
        if self._parser.buf_len() > 0:
            # a UDP datagram carries whole frames: a partial one at its end is malformed and
            # must not swallow the start of the next datagram
            self.stats.rx_malformed += 1
            self._parser = mavlink.MAVLink(None, srcSystem=self.sysid, srcComponent=self.compid)
            self._parser.robust_parsing = True
        valid = [m for m in msgs if self._crc_valid(m)]
        signed: set[int] = set()  # ids of the frames with a valid signature
        if self.signing is not None and self.signing.active:
            kept = []
            for m in valid:
                ok, good = self.signing.check(bytes(m.get_msgbuf()), m.get_msgId())
                if ok:
                    kept.append(m)
                    if good:
                        signed.add(id(m))
                else:
                    self.stats.rx_signature_rejected += 1
            valid = kept
        if not valid:
            return
        if not self.latched:
            self.remote = (addr[0], addr[1])  # the first partner, for good (PX4 v1.16)
            self.latched = True
        elif (addr[0], addr[1]) != self.remote:
            self.stats.rx_other_source += 1
        for msg in valid:
            if not self._addressed_to_us(msg):
                self.stats.rx_foreign += 1
                continue
            if msg.get_msgId() == mavlink.MAVLINK_MSG_ID_SETUP_SIGNING:
                self._setup_signing(msg, id(msg) in signed, (addr[0], addr[1]) == self.remote)
                continue
            self.stats.rx_frames += 1
            try:
                self._queue.put_nowait(msg)
            except asyncio.QueueFull:
                self.stats.rx_queue_dropped += 1

    def _setup_signing(
        self, msg: mavlink.MAVLink_message, signed: bool, from_partner: bool
    ) -> None:
        """SETUP_SIGNING for this link (:meth:`.signing.LinkSigning.setup`); PX4 v1.16 and a
        link built without signing ignore it."""
        if self.signing is None:
            return
        if msg.target_system != self.sysid:  # PX4 main: SETUP_SIGNING is for one system
            self.stats.rx_foreign += 1
            return
        secret = bytes(msg.secret_key)[:32].ljust(32, b"\0")  # pymavlink strips trailing zeros
        timestamp = int(msg.initial_timestamp)
        refused = self.signing.setup(secret, timestamp, signed=signed, from_partner=from_partner)
        if refused is None:
            self.stats.rx_setup_signing += 1
        else:
            self.stats.rx_signature_rejected += 1

    def _crc_valid(self, msg: mavlink.MAVLink_message) -> bool:
        """False (and counted) for BAD_DATA and for CRC-less frames of unknown message ids."""
        if isinstance(msg, mavlink.MAVLink_bad_data) or msg.get_type() == "BAD_DATA":
            self.stats.rx_malformed += 1
            return False
        if isinstance(msg, mavlink.MAVLink_unknown) or msg.get_type().startswith("UNKNOWN_"):
            self.stats.rx_unknown += 1
            return False
        return True

    def _addressed_to_us(self, msg: mavlink.MAVLink_message) -> bool:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.sysid):
            return False
        target_component = getattr(msg, "target_component", 0)
        return target_component in (0, self.compid)


def _is_loopback(host: str) -> bool:
    """True for a loopback address or name (PX4's default partner 127.0.0.1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _clamp(value: object, ftype: str) -> object:
    """``value`` within wire type ``ftype`` (ints rounded and clamped, NaN → 0; float32 clamped
    to ±FLT_MAX, NaN kept); other types unchanged."""
    if isinstance(value, (bytes, str)):
        return value
    if ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        try:
            v = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return 0
        if math.isnan(v):
            return 0
        if math.isinf(v):
            return hi if v > 0 else lo
        return int(min(hi, max(lo, round(v))))
    if ftype == "float":
        try:
            v = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError):
            return math.nan
        return v if math.isnan(v) else min(FLT_MAX, max(-FLT_MAX, v))
    return value


def clamp_fields(msg: mavlink.MAVLink_message) -> None:
    """Clamp every field of ``msg`` in place to its wire type (see :meth:`MavlinkLink.send`)."""
    for name, ftype in zip(msg.fieldnames, msg.fieldtypes, strict=True):
        value = getattr(msg, name)
        if isinstance(value, (list, tuple)):
            setattr(msg, name, [_clamp(v, ftype) for v in value])
        else:
            setattr(msg, name, _clamp(value, ftype))
