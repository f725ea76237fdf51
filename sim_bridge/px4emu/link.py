"""The one place where MAVLink frames are parsed: a non-blocking asyncio UDP link.

Each link binds one local UDP port and sends to one remote address, as a PX4 SITL MAVLink
instance does (``mavlink -u <local> -o <remote>``). Like PX4 (``mavlink_main.cpp``: the UDP
source address of received packets becomes the partner), once a datagram arrives the link
replies to its sender's address.

Received frames are parsed with pymavlink in robust mode and put on a bounded queue; nothing
here blocks the event loop. Frames that fail to parse (bad CRC, truncated, garbage) are dropped
and counted, frames addressed to another system or component are dropped and counted, and a
full queue drops and counts the newest frame. Handlers that find a field out of range call
:meth:`MavlinkLink.count_out_of_range`.
"""

from __future__ import annotations

import asyncio
import errno
from dataclasses import dataclass
from struct import error as struct_error

from pymavlink.dialects.v20 import common as mavlink

QUEUE_SIZE = 512
"""Bounded receive queue length, frames."""


@dataclass
class LinkStats:
    """Counters of one link (frames unless stated)."""

    rx_datagrams: int = 0
    rx_frames: int = 0
    rx_malformed: int = 0
    rx_foreign: int = 0
    rx_out_of_range: int = 0
    rx_queue_dropped: int = 0
    tx_frames: int = 0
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
        remote: (host, port) to send to until a partner has spoken.
    """

    def __init__(
        self,
        name: str,
        *,
        sysid: int,
        compid: int,
        bind: tuple[str, int],
        remote: tuple[str, int],
    ) -> None:
        self.name = name
        self.sysid = sysid
        self.compid = compid
        self.bind = bind
        self.remote = remote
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
        """Pack ``msg`` with our ids and the next sequence number and send it now."""
        if self._transport is None:
            return
        try:
            self._transport.sendto(msg.pack(self._mav), self.remote)
            self.stats.tx_frames += 1
        except (OSError, ValueError, TypeError, struct_error):
            self.stats.tx_errors += 1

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
        accepted = False
        for msg in msgs:
            if msg.get_type() == "BAD_DATA":
                self.stats.rx_malformed += 1
                continue
            if not self._addressed_to_us(msg):
                self.stats.rx_foreign += 1
                continue
            accepted = True
            self.stats.rx_frames += 1
            try:
                self._queue.put_nowait(msg)
            except asyncio.QueueFull:
                self.stats.rx_queue_dropped += 1
        if accepted:
            self.remote = addr

    def _addressed_to_us(self, msg: mavlink.MAVLink_message) -> bool:
        target_system = getattr(msg, "target_system", 0)
        if target_system not in (0, self.sysid):
            return False
        target_component = getattr(msg, "target_component", 0)
        return target_component in (0, self.compid)
