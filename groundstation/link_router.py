"""The link router: one process per run between MAVSDK and every vehicle link.

``python -m groundstation.link_router`` (started by :class:`groundstation.router_client.
LinkRouter`, never by hand) owns the vehicle side of each link — a UDP socket (``udpin://``
binds the port the autopilot sends to, ``udpout://`` sends to a fixed address) or a serial
device (``serial:///dev/ttyACM0:57600``) — and gives MAVSDK a TCP endpoint on 127.0.0.1 for
it (MAVSDK connects with ``tcpout://127.0.0.1:P``). Why a process and TCP:

* **Trust.** MAVSDK's own UDP socket takes datagrams from any local sender. Here the vehicle
  side latches its partner (:class:`groundstation.trust.PartnerFilter`: the first CRC-valid
  frame of the link's autopilot, sysid and component 1; a re-latch only after the partner was
  silent ``silence`` wall s and a HEARTBEAT of the same autopilot comes from the new address,
  as an autopilot that restarted; a ``udpout://`` or serial partner is never re-latched) and
  drops and counts every other sender's frames. The TCP endpoint accepts exactly one
  connection, and only from a socket the parent process (the ground station) owns — checked
  in ``/proc/net/tcp`` and ``/proc/<parent>/fd`` — so no other local process can write into
  MAVSDK's side (a UDP port on loopback could not be such a path).
* **Speed.** Frame checks, signing, tlogs run here, off the ground station's event loop and
  GIL; MAVSDK reads a byte stream from its native TCP connection.

With a key (MAVLink 2 signing) every frame MAVSDK sends is signed (link id 0; one that cannot be
signed — MAVLink 1, an id without CRC_EXTRA — is dropped and counted, never sent unsigned), and
every received frame is verified before MAVSDK sees it. With a tlog path both directions are
recorded as QGroundControl does (:class:`groundstation.tlog.TlogWriter`).

With faults (:class:`groundstation.link_faults.LinkFaults`: loss, delay, jitter, dup, reorder,
cut, and a bandwidth limit in autopilot time at the route's speed factor) the router is the
radio: faults act on the wire, outermost. *Down* faults take each datagram from the vehicle
side (a frame, on a serial link) as it arrives, before signature checks and the partner
filter; *up* faults take each frame MAVSDK sent after signing (and after the tlog, which
records what the ground station sent), each as its own datagram. Frames a fault delays or
queues are released by the select loop's timeout (the next release time; no busy wait). A
direction without faults costs nothing: the route takes the code path it takes without.

With a clock hold (``hold``: PX4 SITL instances with SIH that the run started, each route's
``hold_pid``) the router keeps their clocks together: it reads each one's ``time_boot_ms`` off
the frames it routes and stops the instance that leads (:mod:`groundstation.clock_hold`).

Protocol with the parent: one JSON line on stdin (``{"parent_pid": int, "routes": [{"name",
"url", "sysid", "silence", "tlog", "key", "faults", "speed_factor", "hold_pid"}], "hold":
{"lead_s", "resume_s", "max_hold_wall_s"} or null}``; ``faults`` as
:meth:`LinkFaults.to_dict` gives it or null; the key as hex, only there — never in argv, the
environment, a file or a log line); the router answers one line ``{"ready": {name: port}}`` (or
``{"error": "..."}`` and exit 2). It runs until stdin closes (the parent stopped it, or died),
then writes ``{"stats": {name: {...}}}`` and exits 0. Every loop is bounded by a 0.2 s select
(less when a delayed frame is due sooner).
"""

from __future__ import annotations

import contextlib
import json
import logging
import math
import os
import re
import selectors
import signal
import socket
import sys
import termios
import time
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from common import gc_pauses
from common.processes import enable_crash_traces
from common.signing import Signer, SigningKey, Verifier
from groundstation.clock_hold import TIME_BOOT_MS_IDS, ClockHold, frame_clock
from groundstation.link_faults import FaultEngine, LinkFaults, engines
from groundstation.tlog import TlogWriter
from groundstation.trust import Frame, PartnerFilter, resolve

log = logging.getLogger("evade.router")

_UDP = re.compile(r"^(udpin|udpout)://([^:/]*):(\d+)$")
_SERIAL = re.compile(r"^serial://(/[^:]+)(?::(\d+))?$")
_BAUDS = {9600: termios.B9600, 19200: termios.B19200, 38400: termios.B38400,
          57600: termios.B57600, 115200: termios.B115200, 230400: termios.B230400,
          460800: termios.B460800, 921600: termios.B921600}  # fmt: skip
BATCH_WAIT_S = 0.0005
"""Wall seconds the router waits after a wake that moved fewer than :data:`BATCH_DATAGRAMS`
(at most this much latency, 2.5 ms of autopilot time at K = 5, for far fewer system calls)."""
BATCH_DATAGRAMS = 16
MAX_BUFFER = 1 << 20
"""Bytes of MAVSDK's stream kept waiting for the rest of a frame (beyond: resynchronised)."""


def stream_frames(buf: bytearray) -> list[bytes]:
    """Cut the complete MAVLink 1/2 frames off the front of ``buf`` (a TCP byte stream; bytes
    before a magic are skipped); a partial frame stays in ``buf``."""
    out: list[bytes] = []
    i, n = 0, len(buf)
    while i < n:
        magic = buf[i]
        if magic not in (0xFD, 0xFE):
            i += 1
            continue
        if i + 3 > n:
            break
        size = 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0) if magic == 0xFD else 8 + buf[i + 1]
        if i + size > n:
            break
        out.append(bytes(buf[i : i + size]))
        i += size
    del buf[:i]
    return out


def socket_owner_ok(conn: socket.socket, listen_port: int, pid: int) -> bool:
    """Whether the peer of ``conn`` (accepted on 127.0.0.1:``listen_port``) is a socket that
    process ``pid`` holds: the peer's entry in ``/proc/net/tcp`` gives its inode, which must be
    one of ``/proc/<pid>/fd``'s ``socket:[inode]`` links. False when it cannot be told."""
    try:
        peer_port = conn.getpeername()[1]
        want_local, want_remote = f"0100007F:{peer_port:04X}", f"0100007F:{listen_port:04X}"
        inode = None
        for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
            cols = line.split()
            if len(cols) > 9 and cols[1] == want_local and cols[2] == want_remote:
                inode = cols[9]
                break
        if inode is None:
            return False
        target = f"socket:[{inode}]"
        fd_dir = Path(f"/proc/{pid}/fd")
        return any(os.readlink(fd) == target for fd in fd_dir.iterdir() if _is_link(fd))
    except OSError:
        return False


def _is_link(path: Path) -> bool:
    try:
        return path.is_symlink()
    except OSError:
        return False


@dataclass
class Route:
    """One vehicle link: its vehicle-side channel, MAVSDK's TCP endpoint, filter and signer."""

    name: str
    url: str
    filter: PartnerFilter
    listener: socket.socket
    udp: socket.socket | None = None
    serial_fd: int | None = None
    client: socket.socket | None = None
    signer: Signer | None = None
    tlog: TlogWriter | None = None
    pending: bytearray = field(default_factory=bytearray)  # MAVSDK's partial frame
    pending_serial: bytearray = field(default_factory=bytearray)  # the device's partial frame
    stats: Counter[str] = field(default_factory=Counter)
    faults: LinkFaults | None = None
    speed_factor: float = 1.0  # K: autopilot s per wall s (the faults' rate limit)
    up: FaultEngine[None] | None = None  # None: no up faults (the plain path)
    down: FaultEngine[tuple[str, int]] | None = None  # None: no down faults
    hold_pid: int | None = None  # the SITL process the clock hold may stop (None: never)

    @property
    def port(self) -> int:
        """MAVSDK's TCP port on 127.0.0.1."""
        return int(self.listener.getsockname()[1])


def _open_serial(dev: str, baud: int) -> int:
    fd = os.open(dev, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
    attrs = termios.tcgetattr(fd)
    attrs[0] = attrs[1] = attrs[3] = 0  # raw: no input, output or local processing
    attrs[2] = termios.CS8 | termios.CREAD | termios.CLOCAL
    attrs[4] = attrs[5] = _BAUDS[baud]
    attrs[6][termios.VMIN], attrs[6][termios.VTIME] = 0, 0
    termios.tcsetattr(fd, termios.TCSANOW, attrs)
    return fd


def open_route(spec: dict[str, Any]) -> Route:
    """The vehicle side and MAVSDK's endpoint of one route spec (see the module doc)."""
    url, name = str(spec["url"]), str(spec["name"])
    faults = LinkFaults.from_dict(spec["faults"]) if spec.get("faults") else None  # before any
    speed_factor = float(spec.get("speed_factor", 1.0))  # socket is opened: nothing to leak
    if not (math.isfinite(speed_factor) and speed_factor > 0):
        raise ValueError(f"{name}: speed_factor must be > 0, got {speed_factor}")
    key = SigningKey(bytes.fromhex(spec["key"]), "per-run") if spec.get("key") else None
    verifier = Verifier(key) if key is not None else None
    sysid = spec.get("sysid")
    silence = float(spec.get("silence", 3.0))
    listener = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
    listener.bind(("127.0.0.1", 0))
    listener.listen(4)
    if (m := _UDP.match(url)) is not None:
        kind, host, port = m.group(1), m.group(2) or "0.0.0.0", int(m.group(3))
        udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        udp.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        fixed = None
        if kind == "udpin":
            udp.bind((host, port))
        else:
            udp.bind(("127.0.0.1" if host.startswith("127.") else "0.0.0.0", 0))
            fixed = resolve(host, port)
        udp.setblocking(False)
        filt = PartnerFilter(sysid, silence, fixed, name=name, verifier=verifier,
                             partner_crc=False)  # fmt: skip
        route = Route(name, url, filt, listener, udp=udp)
    elif (m := _SERIAL.match(url)) is not None:
        baud = int(m.group(2) or 57600)
        if baud not in _BAUDS:
            raise ValueError(f"{url}: baud {baud} not one of {sorted(_BAUDS)}")
        fd = _open_serial(m.group(1), baud)
        filt = PartnerFilter(sysid, silence, ("serial", 0), name=name, verifier=verifier)
        route = Route(name, url, filt, listener, serial_fd=fd)
    else:
        raise ValueError(f"{url}: the router takes udpin://, udpout:// or serial:// URLs")
    route.signer = Signer(key) if key is not None else None
    route.tlog = TlogWriter(spec["tlog"]) if spec.get("tlog") else None
    route.faults, route.speed_factor = faults, speed_factor
    route.hold_pid = int(spec["hold_pid"]) if spec.get("hold_pid") is not None else None
    return route


class Router:
    """The routes and their select loop (one thread: nothing here is shared)."""

    def __init__(
        self, routes: list[Route], parent_pid: int, hold: dict[str, float] | None = None
    ) -> None:
        self.routes, self.parent_pid = routes, parent_pid
        self.hold: ClockHold | None = None
        self._pidfds: dict[str, int] = {}  # route → its SITL process (pidfd: no pid reuse)
        held = [r for r in routes if r.hold_pid is not None]
        if hold is not None and len(held) >= 2:
            for r in held:
                assert r.hold_pid is not None
                with contextlib.suppress(OSError):  # gone already: nothing to hold
                    self._pidfds[r.name] = os.pidfd_open(r.hold_pid)
            if len(self._pidfds) >= 2:
                self.hold = ClockHold(list(self._pidfds), **hold)
        t0 = time.monotonic()  # the faults' cut schedules count from here
        for r in routes:
            if r.faults is not None:
                r.up, r.down = engines(r.faults, r.name, t0, r.speed_factor)
        self.faulty = [r for r in routes if r.up is not None or r.down is not None]
        self.sel = selectors.DefaultSelector()
        for r in routes:
            self.sel.register(r.listener, selectors.EVENT_READ, ("accept", r))
            if r.udp is not None:
                self.sel.register(r.udp, selectors.EVENT_READ, ("vehicle", r))
            else:
                self.sel.register(r.serial_fd, selectors.EVENT_READ, ("vehicle", r))
        self.sel.register(sys.stdin.fileno(), selectors.EVENT_READ, ("parent", None))

    def run(self) -> None:
        """Route until the parent closes stdin."""
        while True:
            moved = 0
            for sk, _ in self.sel.select(timeout=self._timeout()):
                what, route = sk.data
                if what == "parent":
                    if not os.read(sys.stdin.fileno(), 4096):
                        return
                elif what == "accept":
                    self._accept(route)
                elif what == "vehicle":
                    moved += self._from_vehicle(route)
                else:
                    self._from_mavsdk(route)
            if self.faulty:
                self._release()
            if self.hold is not None:
                self._signal(self.hold.tick(time.monotonic()))
            if 0 < moved < BATCH_DATAGRAMS:
                # a few datagrams a wake: wait a moment so that the next wake takes more (one
                # select, one write to MAVSDK per batch instead of per datagram)
                time.sleep(BATCH_WAIT_S)

    def _timeout(self) -> float:
        """Wall s until the first delayed or queued datagram, or a hold's bound, is due (at
        most 0.2)."""
        first = 0.2 + time.monotonic()
        if self.hold is not None and (due := self.hold.due()) is not None:
            first = min(first, due)
        for r in self.faulty:
            for engine in (r.up, r.down):
                t = engine.next_time() if engine is not None else None
                if t is not None and t < first:
                    first = t
        return max(0.0, first - time.monotonic())

    def _release(self) -> None:
        """Pass on what the faults have released by now (both directions of each route)."""
        now = time.monotonic()
        for r in self.faulty:
            if r.down is not None and (out := r.down.release(now)):
                self._to_mavsdk(r, [fr for data, addr in out for fr in r.filter.accept(data, addr)])
            if r.up is not None and (up := r.up.release(now)):
                self._to_vehicle(r, [data for data, _ in up])

    def _accept(self, r: Route) -> None:
        conn, _ = r.listener.accept()
        if r.client is not None or not socket_owner_ok(conn, r.port, self.parent_pid):
            r.stats["connections refused (not the ground station's, or a second one)"] += 1
            conn.close()
            return
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conn.settimeout(2.0)  # a send to a MAVSDK that stopped reading gives up
        r.client = conn
        self.sel.register(conn, selectors.EVENT_READ, ("mavsdk", r))

    def _from_vehicle(self, r: Route) -> int:
        """Move what the vehicle sent to MAVSDK; the number of datagrams (or reads) taken."""
        if r.down is not None:
            return self._from_vehicle_faulty(r, r.down)
        frames = []
        taken = 0
        if r.udp is not None:
            for _ in range(64):  # what has queued up, in one write to MAVSDK
                try:
                    data, addr = r.udp.recvfrom(65535)
                except OSError:  # BlockingIOError: nothing more; ICMP errors: go on
                    break
                taken += 1
                frames += r.filter.accept(data, addr)
            r.stats["datagrams from the vehicle side"] += taken
        else:
            taken = self._read_serial(r)
            for raw in stream_frames(r.pending_serial):
                frames += r.filter.accept(raw, ("serial", 0))
        if frames:
            self._to_mavsdk(r, frames)
        return taken

    def _read_serial(self, r: Route) -> int:
        """Append what the device has to ``r.pending_serial``; 1 if it had bytes, else 0."""
        assert r.serial_fd is not None
        try:
            data = os.read(r.serial_fd, 65536)
        except BlockingIOError:
            data = b""
        r.pending_serial += data
        return 1 if data else 0

    def _from_vehicle_faulty(self, r: Route, down: FaultEngine[tuple[str, int]]) -> int:
        """:meth:`_from_vehicle` through the down faults: each datagram (a serial link: each
        frame) enters them as it arrives; what they release goes to the partner filter."""
        now = time.monotonic()
        out: list[tuple[bytes, tuple[str, int]]] = []
        taken = 0
        if r.udp is not None:
            for _ in range(64):
                try:
                    data, addr = r.udp.recvfrom(65535)
                except OSError:
                    break
                taken += 1
                out += down.push(data, now, addr)
            r.stats["datagrams from the vehicle side"] += taken
        else:
            taken = self._read_serial(r)
            for raw in stream_frames(r.pending_serial):
                out += down.push(raw, now, ("serial", 0))
        frames = [fr for data, addr in out for fr in r.filter.accept(data, addr)]
        if frames:
            self._to_mavsdk(r, frames)
        return taken

    def _clock(self, r: Route, frames: list[Frame]) -> None:
        """The clock hold reads the newest ``time_boot_ms`` of ``frames`` (the partner's)."""
        assert self.hold is not None
        for fr in reversed(frames):
            if fr.msgid in TIME_BOOT_MS_IDS and fr.compid == 1:
                t = frame_clock(fr.msgid, fr.payload)
                if t is not None:
                    self._signal(self.hold.observe(r.name, t, time.monotonic()))
                return

    def _signal(self, actions: list[tuple[str, bool]]) -> None:
        """Stop (SIGSTOP) or let go (SIGCONT) the SITL processes the hold names."""
        for name, stop in actions:
            with contextlib.suppress(OSError):  # it has exited: PX4's stop reaps it
                signal.pidfd_send_signal(
                    self._pidfds[name], signal.SIGSTOP if stop else signal.SIGCONT
                )

    def _to_mavsdk(self, r: Route, frames: list[Frame]) -> None:
        """Write ``frames`` (the partner filter's) to MAVSDK in one write, and to the tlog."""
        if not frames:
            return
        if self.hold is not None and r.name in self._pidfds:
            self._clock(r, frames)
        raw = b"".join(fr.raw for fr in frames)
        if r.tlog is not None:
            r.tlog.write(raw)
        if r.client is None:
            r.stats["frames before MAVSDK connected"] += len(frames)
            return
        try:
            r.client.sendall(raw)
            r.stats["frames to MAVSDK"] += len(frames)
        except OSError:
            r.stats["frames lost: MAVSDK not reading"] += len(frames)

    def _from_mavsdk(self, r: Route) -> None:
        assert r.client is not None
        try:
            data = r.client.recv(65536)
        except OSError:
            data = b""
        if not data:  # MAVSDK closed its connection: a new one may come (its reconnect)
            self.sel.unregister(r.client)
            r.client.close()
            r.client = None
            return
        r.pending += data
        if len(r.pending) > MAX_BUFFER:
            r.stats["bytes from MAVSDK discarded (no frame)"] += len(r.pending)
            r.pending.clear()
        out = []
        for frame in stream_frames(r.pending):
            if r.signer is not None:
                signed = r.signer.sign(frame)
                if signed is None:
                    r.stats["frames MAVSDK sent that cannot be signed (dropped)"] += 1
                    continue
                frame = signed
            out.append(frame)
        if not out:
            return
        if r.signer is not None and r.filter.verifier is not None:
            r.filter.verifier.observe_own(r.signer.timestamp)
        if r.tlog is not None:
            r.tlog.write(b"".join(out))
        if r.up is None:
            self._to_vehicle(r, out)
            return
        now = time.monotonic()  # the up faults: each frame is its own datagram on the wire
        self._to_vehicle(r, [data for frame in out for data, _ in r.up.push(frame, now, None)])

    def _to_vehicle(self, r: Route, frames: list[bytes]) -> None:
        """Send ``frames`` to the vehicle: one datagram (one datagram each with up faults) to
        the latched partner, or one write to the device."""
        if not frames:
            return
        if r.udp is not None:
            dest = r.filter.destination()
            if dest is None:
                r.stats["frames to the vehicle before its partner latched (dropped)"] += len(frames)
                return
            with contextlib.suppress(OSError):  # the vehicle went away: MAVSDK's timeouts
                if r.up is None:
                    r.udp.sendto(b"".join(frames), dest)
                else:
                    for frame in frames:
                        r.udp.sendto(frame, dest)
        else:
            assert r.serial_fd is not None
            with contextlib.suppress(OSError):
                os.write(r.serial_fd, b"".join(frames))
        r.stats["frames to the vehicle"] += len(frames)

    def stats(self) -> dict[str, dict[str, Any]]:
        """Each route's counters and its partner filter's drops (and its faults' counters)."""
        out: dict[str, dict[str, Any]] = {}
        for r in self.routes:
            f = r.filter
            out[r.name] = {
                **dict(r.stats), "dropped": dict(f.dropped), "foreign_dropped":
                sum(f.dropped.values()), "relatches": f.relatches, "delivered": f.delivered,
                "partner": None if f.partner is None else list(f.partner),
                "signing": r.signer is not None,
            }  # fmt: skip
            if r.faults is not None:  # per direction: the engine's counters (None: no faults)
                faults: dict[str, Any] = {
                    "spec": r.faults.describe(),
                    "speed_factor": r.speed_factor,
                }
                for d, engine in (("up", r.up), ("down", r.down)):
                    faults[d] = engine.stats() if engine is not None else None
                out[r.name]["faults"] = faults
            if self.hold is not None and r.name in self._pidfds:
                out[r.name]["clock_hold"] = {
                    "holds": self.hold.holds[r.name],
                    "held_wall_s": round(self.hold.held_wall_s[r.name], 4),
                    "rebases": self.hold.rebases, "lead_s": self.hold.lead_s,
                }  # fmt: skip
        return out

    def close(self) -> None:
        """Let every held process go; close every socket, device, pidfd and tlog."""
        if self.hold is not None:
            self._signal(self.hold.release_all(time.monotonic()))
        for fd in self._pidfds.values():
            os.close(fd)
        for r in self.routes:
            for s in (r.client, r.udp, r.listener):
                if s is not None:
                    s.close()
            if r.serial_fd is not None:
                os.close(r.serial_fd)
            if r.tlog is not None:
                r.tlog.close()


def _say(obj: dict[str, Any]) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> int:
    """Read the routes from stdin, route until stdin closes, report the stats (module doc)."""
    enable_crash_traces()
    gc_pauses.enable()  # its own process: the heap is frozen before it routes
    logging.basicConfig(level=logging.WARNING, stream=sys.stderr,
                        format="router %(levelname)s %(message)s")  # fmt: skip
    line = sys.stdin.readline()
    try:
        spec = json.loads(line)
        routes = [open_route(r) for r in spec["routes"]]
        if spec.get("hold") is not None:
            h = spec["hold"]
            spec["hold"] = {k: float(h[k]) for k in ("lead_s", "resume_s", "max_hold_wall_s")}
            ClockHold(["a", "b"], **spec["hold"])  # a bad hold is refused here
    except (ValueError, KeyError, TypeError, OSError) as exc:
        _say({"error": f"{type(exc).__name__}: {exc}"})
        return 2
    hold = spec.get("hold")
    router = Router(routes, int(spec.get("parent_pid") or os.getppid()), hold)
    gc_pauses.freeze_heap()  # no full collection holds the frames from here on
    _say({"ready": {r.name: r.port for r in routes}, "t": time.time()})
    try:
        router.run()
    except KeyboardInterrupt:
        pass
    finally:
        stats = router.stats()
        router.close()
    _say({"stats": stats})
    return 0


if __name__ == "__main__":
    sys.exit(main())
