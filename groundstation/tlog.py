"""Telemetry logs (.tlog) of the MAVLink the ground station exchanges with a vehicle.

A tlog is what QGroundControl and MAVProxy write: every MAVLink frame, in both directions, each
prefixed by its capture time as a big-endian uint64 of microseconds since the Unix epoch.
pymavlink reads it back (``mavutil.mavlink_connection("f.tlog")``, ``mavlogdump.py f.tlog``).

How the bytes are captured: MAVSDK 4.x (native binding) has no message interception API, but
it has a ``raw://`` connection — MAVSDK parses bytes handed to it
(``pass_received_raw_bytes``) and hands over the bytes it would send
(``subscribe_raw_bytes_to_be_sent``). :class:`TappedMavsdk` uses that: it opens the UDP socket
the URL names itself (``udpin://HOST:PORT`` binds; ``udpout://HOST:PORT`` sends there),
records every frame, and passes it on. Nothing is added to the path — no relay port, no second
hop. Other URLs (serial, TCP) are connected by MAVSDK itself, without a tlog.

This socket is the single place where a UDP link's datagrams enter the ground station, so the
partner latch lives here (:class:`groundstation.trust.PartnerFilter`, as PX4 v1.16 latches its
UDP partner; issue 13, item 4): ``udpin://`` latches the first address that sends a CRC-valid
frame of the link's autopilot (sysid, component 1); other addresses, other sysids and
components and invalid frames are dropped and counted, and MAVSDK's bytes go to the latched
partner only. The tlog holds the frames MAVSDK was given and the bytes it sent — what the
ground station acted on; dropped datagrams are counted (``UdpTap.filter.dropped``), not logged.
Links use the tap whether or not they record a tlog (``writer`` None).

MAVLink 2 signing lives here too, because MAVSDK 4.1 cannot sign (no signing in its
``Configuration``, its C API or its plugins): with a key (``link.signing``) every frame MAVSDK
hands over is signed before it is sent (:class:`common.signing.Signer`, link id 0; a frame that
cannot be signed — MAVLink 1, an id without CRC_EXTRA — is dropped and counted, never sent
unsigned), and every received frame is verified by the partner filter before MAVSDK sees it.
The tlog records the signed frames as they went over the wire; the key itself is in no frame.
"""

from __future__ import annotations

import logging
import re
import socket
import struct
import threading
import time
from pathlib import Path
from typing import Any, BinaryIO

from common.signing import Signer, SigningKey, Verifier
from groundstation.trust import Frame, PartnerFilter, resolve, split_frames

log = logging.getLogger("evade.tlog")


def _not_raw_setup_noise(record: logging.LogRecord) -> bool:
    # MAVSDK warns once when the raw-bytes subscription precedes the raw connection, which
    # TappedMavsdk does on purpose (so the first heartbeat is captured)
    return not record.getMessage().startswith("No raw connection available")


logging.getLogger("evade.mavsdk").addFilter(_not_raw_setup_noise)

_UDP_URL = re.compile(r"^(udpin|udpout)://([^:/]*):(\d+)$")


class TlogWriter:
    """Appends timestamped frames to a tlog; safe to call from several threads."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._lock = threading.Lock()
        self._last_us = 0
        self.frames = 0

    def write(self, *datagrams: bytes) -> None:
        """Record the frames of datagrams (either direction) at the current time."""
        frames = [f for d in datagrams for f in split_frames(d)]
        with self._lock:
            if self._file is None:
                return
            us = max(time.time_ns() // 1000, self._last_us)  # monotonic in the file
            self._last_us = us
            stamp = struct.pack(">Q", us)
            self._file.write(stamp + stamp.join(frames))
            self.frames += len(frames)

    def flush(self) -> None:
        """Push buffered frames to the file."""
        with self._lock:
            if self._file is not None:
                self._file.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None


class UdpTap:
    """The UDP end of one vehicle link, owned here instead of by MAVSDK, recording a tlog.

    ``deliver`` is called (on the tap's receive thread) with the bytes of the frames the partner
    filter passed, after ``observe`` (if given) saw each of them; :meth:`send` sends MAVSDK's
    bytes to the latched partner only. Both directions go to ``writer`` (None: no tlog).
    ``sysid``: the autopilot expected (None: the first one heard); ``silence``: wall s after
    which a silent partner may be replaced (:class:`~groundstation.trust.PartnerFilter`).
    """

    def __init__(
        self,
        url: str,
        writer: TlogWriter | None,
        deliver: Any,
        *,
        sysid: int | None = None,
        silence: float = 3.0,
        observe: Any = None,
        signing: SigningKey | None = None,
    ) -> None:
        m = _UDP_URL.match(url)
        if m is None:
            raise ValueError(f"not a udpin:// or udpout:// URL: {url}")
        kind, host, port = m.group(1), m.group(2) or "0.0.0.0", int(m.group(3))
        self.writer, self._deliver, self._observe = writer, deliver, observe
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        fixed: tuple[str, int] | None = None
        if kind == "udpin":
            self._sock.bind((host, port))
        else:
            self._sock.bind(("0.0.0.0" if host in ("", "0.0.0.0") else _local_for(host), 0))
            fixed = resolve(host, port)
        self.signer = Signer(signing) if signing is not None else None
        self.unsignable = 0  # frames MAVSDK gave that could not be signed (dropped)
        self._send_lock = threading.Lock()
        verifier = Verifier(signing) if signing is not None else None
        self.filter = PartnerFilter(sysid, silence, fixed, name=url, verifier=verifier)
        self._sock.settimeout(0.2)  # how often the receive thread checks for stop
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._receive, name=f"tlog {url}", daemon=True)

    def start(self) -> None:
        """Start receiving (once MAVSDK has its raw connection)."""
        self._thread.start()

    def _receive(self) -> None:
        sock = self._sock
        while not self._stop.is_set():
            try:
                data, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            except OSError:
                if self._stop.is_set():
                    return
                continue  # e.g. ICMP port unreachable reported on a later recv
            frames: list[Frame] = self.filter.accept(data, addr)
            # what else has queued up goes in one call each to the log and to MAVSDK (its
            # raw parser takes a byte stream): at K = 25 PX4 sends ~1,000 datagrams/s a link
            for _ in range(63):
                try:
                    data, addr = sock.recvfrom(65535, socket.MSG_DONTWAIT)
                except OSError:  # BlockingIOError: nothing more queued
                    break
                frames += self.filter.accept(data, addr)
            if not frames:
                continue
            if self._observe is not None:
                for fr in frames:
                    self._observe(fr)
            raw = [fr.raw for fr in frames]
            if self.writer is not None:
                self.writer.write(*raw)
            if not self._stop.is_set():
                self._deliver(b"".join(raw))

    def send(self, data: bytes) -> None:
        """Send bytes MAVSDK wants sent to the latched partner (dropped until there is one)."""
        remote = self.filter.destination()
        if remote is None or self._stop.is_set():
            return
        if self.signer is None:
            self._send(data, remote)
            return
        # MAVSDK sends from several threads: timestamps must go out in the order they were
        # taken, or the vehicle refuses the older one as a replay
        with self._send_lock:
            data = self._sign(data)
            if data:
                self._send(data, remote)

    def _send(self, data: bytes, remote: tuple[str, int]) -> None:
        if self.writer is not None:
            self.writer.write(data)
        try:
            self._sock.sendto(data, remote)
        except OSError as exc:  # the vehicle went away; MAVSDK's own timeouts handle it
            log.debug("tlog tap: send to %s failed: %s", remote, exc)

    def _sign(self, data: bytes) -> bytes:
        """Each frame of MAVSDK's bytes signed (those that cannot be: dropped, counted)."""
        assert self.signer is not None
        out = []
        for frame in split_frames(data):
            signed = self.signer.sign(frame)
            if signed is None:
                self.unsignable += 1
                if self.unsignable == 1:
                    log.warning(
                        "%s: a frame MAVSDK sent cannot be signed (MAVLink 1 or an "
                        "unknown id): dropped, and counted from now on",
                        self.filter.name,
                    )
                continue
            out.append(signed)
        if self.filter.verifier is not None:
            self.filter.verifier.observe_own(self.signer.timestamp)
        return b"".join(out)

    def close(self) -> None:
        """Stop the receive thread (before MAVSDK is destroyed), close socket and log."""
        self._stop.set()
        if self._thread.is_alive() and self._thread is not threading.current_thread():
            self._thread.join(timeout=2.0)
        self._sock.close()
        if self.writer is not None:
            self.writer.close()
        if self.filter.dropped:
            log.info("%s: dropped %s", self.filter.name, dict(self.filter.dropped))


def _local_for(host: str) -> str:
    return "127.0.0.1" if host.startswith("127.") else "0.0.0.0"


def taps(url: str) -> bool:
    """True if a tlog can be recorded for ``url`` (UDP in or out)."""
    return _UDP_URL.match(url) is not None


def tapped_mavsdk(
    configuration: Any,
    tlog: str | Path | None,
    *,
    sysid: int | None = None,
    silence: float = 3.0,
    observe: Any = None,
    signing: SigningKey | None = None,
) -> Any:
    """An asyncio ``Mavsdk`` whose UDP connection goes through a :class:`UdpTap`.

    Use in place of ``Mavsdk(configuration)``: ``add_any_connection(url)`` with a UDP URL opens
    the socket here (partner latched for ``sysid``, recorded to ``tlog`` unless None) and gives
    MAVSDK a ``raw://`` connection; ``destroy()`` stops the capture first (MAVSDK must not be
    fed bytes after it is gone), then MAVSDK.
    """
    from mavsdk.asyncio import Mavsdk

    class TappedMavsdk(Mavsdk):
        """asyncio ``Mavsdk`` with its UDP link latched and recorded."""

        tap: UdpTap | None = None

        async def add_any_connection(self, connection_url: str, *args: Any) -> Any:
            if self.tap is not None or not taps(connection_url):
                log.info("no tap for %s (only UDP links are latched and recorded)", connection_url)
                return await super().add_any_connection(connection_url, *args)
            raw = self._mavsdk  # the synchronous binding: the raw-bytes calls live there
            writer = TlogWriter(tlog) if tlog else None
            try:
                tap = UdpTap(
                    connection_url,
                    writer,
                    raw.pass_received_raw_bytes,
                    sysid=sysid,
                    silence=silence,
                    observe=observe,
                    signing=signing,
                )
            except Exception:
                if writer is not None:
                    writer.close()
                raise
            self.tap = tap
            # subscribed before the raw connection exists: MAVSDK's first heartbeat goes out
            raw.subscribe_raw_bytes_to_be_sent(tap.send)
            handle = await super().add_any_connection("raw://", *args)
            tap.start()  # only now: MAVSDK warns about bytes passed without a raw connection
            return handle

        def destroy(self) -> None:
            if self.tap is not None:
                self.tap.close()
                self.tap = None
            super().destroy()

    return TappedMavsdk(configuration)


def record_links(run_dir: str | Path, *links: Any) -> list[Path]:
    """Have each :class:`~groundstation.vehicle_link.VehicleLink` record ``<run_dir>/<name>.tlog``.

    Call before the links connect. Returns the tlog paths of the links that can be recorded
    (UDP URLs); the others connect as before, without a tlog.
    """
    import dataclasses

    paths = []
    for link in links:
        if taps(link.settings.url):
            path = Path(run_dir) / f"{link.settings.name}.tlog"
            link.settings = dataclasses.replace(link.settings, tlog=str(path))
            paths.append(path)
    return paths
