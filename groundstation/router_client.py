"""The ground station's handle on its link router process (:mod:`groundstation.link_router`).

``with LinkRouter([RouteSpec("f", "udpin://127.0.0.1:14540", 1), ...]) as router:`` starts the
router, waits for its endpoints, and ``router.url("f")`` is what MAVSDK connects to
(``tcpout://127.0.0.1:P``). The key of a signed route goes to the router on its stdin only.
:meth:`LinkRouter.watch` resolves when the router dies (its stdout closes: at once, no polling),
so a run aborts its episode with the reason; :meth:`LinkRouter.stop` closes its stdin, reads
its final counters and waits for it (bounded), killing its process group if it does not go.
It is started with :func:`common.processes.spawn` (its own process group; no PDEATHSIG: it
ends when its stdin closes, which the parent's death does too).

Every ``fly`` path uses :func:`routed` (links of a run); the field tools (``preflight``,
``mission``, ``fence``, ``doctor``'s emulator check) use :func:`routed_settings` (the link
settings of one tool run), so tlogs, signing and the partner latch are the router's for them
too, and :func:`foreign_dropped` gives the count their summary line prints.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import os
import subprocess
import sys
import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from types import TracebackType
from typing import IO, Any

from common.processes import spawn, terminate
from common.signing import SigningKey
from groundstation.link_faults import LinkFaults
from groundstation.link_types import LinkSettings


class RouterError(RuntimeError):
    """The router could not start, or died; the message says why."""


@dataclass(frozen=True)
class RouteSpec:
    """One vehicle link for the router.

    Attributes:
        name: the vehicle's name ("f", "e").
        url: its vehicle-side URL (``udpin://HOST:PORT``, ``udpout://HOST:PORT``,
            ``serial:///dev/DEV:BAUD``).
        sysid: the autopilot's MAVLink system id (the partner latch's); None: the first
            autopilot (component 1) of any sysid, then kept to it (for tools that report the
            sysid they find, ``evade preflight``).
        silence: wall seconds a latched UDP partner must be silent before a re-latch.
        tlog: record both directions to this file (None: no tlog).
        key: MAVLink 2 signing key (None: no signing).
        faults: the link's faults (None: none; :mod:`groundstation.link_faults`), applied by
            the router on the wire: up after signing, down before verification and the
            partner filter.
        speed_factor: K, autopilot seconds per wall second of the run: the faults'
            ``rate_bps`` and ``queue_s`` are autopilot time (the others wall time).
        hold_pid: the PX4 SITL process (SIH) behind this link that the router's clock hold
            may stop while its clock leads (:mod:`groundstation.clock_hold`); None: never.
    """

    name: str
    url: str
    sysid: int | None
    silence: float = 3.0
    tlog: str | None = None
    key: SigningKey | None = None
    faults: LinkFaults | None = None
    speed_factor: float = 1.0
    hold_pid: int | None = None

    def __post_init__(self) -> None:
        if not (math.isfinite(self.speed_factor) and self.speed_factor > 0):
            raise ValueError(f"{self.name}: speed_factor must be > 0, got {self.speed_factor}")

    def plain(self) -> dict[str, Any]:
        """The route as the router's stdin takes it (the key as hex, for that pipe only)."""
        return {"name": self.name, "url": self.url, "sysid": self.sysid,
                "silence": self.silence, "tlog": self.tlog,
                "key": None if self.key is None else self.key.secret.hex(),
                "faults": None if self.faults is None else self.faults.to_dict(),
                "speed_factor": self.speed_factor, "hold_pid": self.hold_pid}  # fmt: skip


@dataclass(frozen=True)
class ClockHoldSpec:
    """The router's clock hold for the routes with a ``hold_pid`` (groundstation/clock_hold.py):
    the leader is stopped past ``lead_s`` autopilot s of lead, let go at ``resume_s``, and no
    hold lasts more than ``max_hold_wall_s`` wall s."""

    lead_s: float
    resume_s: float
    max_hold_wall_s: float = 0.5

    def plain(self) -> dict[str, float]:
        """As the router's stdin takes it."""
        return {"lead_s": self.lead_s, "resume_s": self.resume_s,
                "max_hold_wall_s": self.max_hold_wall_s}  # fmt: skip


class LinkRouter:
    """A running router; a context manager (started on entry, stopped on exit)."""

    def __init__(
        self, routes: list[RouteSpec], log_path: str | Path | None = None,
        start_timeout: float = 30.0, hold: ClockHoldSpec | None = None,
    ) -> None:  # fmt: skip
        self.routes = routes
        self.hold = hold
        self.log_path = log_path
        self.start_timeout = start_timeout
        self.proc: subprocess.Popen[bytes] | None = None
        self.ports: dict[str, int] = {}
        self.final_stats: dict[str, Any] = {}
        self._lines: list[str] = []
        self._reader: threading.Thread | None = None
        self._ready = threading.Event()
        self._gone = threading.Event()
        self._stopping = False
        self._stopped = False
        self._log: IO[bytes] | None = None

    def start(self) -> dict[str, str]:
        """Start the router; each route's MAVSDK URL. RouterError if it cannot."""
        self._log = open(self.log_path, "ab") if self.log_path else None  # noqa: SIM115
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = spawn(
            [sys.executable, "-m", "groundstation.link_router"], env=env, pdeathsig=False,
            stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=self._log if self._log is not None else subprocess.DEVNULL,
        )  # fmt: skip
        assert self.proc.stdin is not None
        spec = {"parent_pid": os.getpid(), "routes": [r.plain() for r in self.routes],
                "hold": None if self.hold is None else self.hold.plain()}  # fmt: skip
        self.proc.stdin.write((json.dumps(spec) + "\n").encode())
        self.proc.stdin.flush()
        self._reader = threading.Thread(target=self._read, name="router stdout", daemon=True)
        self._reader.start()
        if not self._ready.wait(self.start_timeout):
            self.stop()
            raise RouterError(f"the link router did not start within {self.start_timeout:g} s")
        first = json.loads(self._lines[0]) if self._lines else {}
        if "ready" not in first:
            self.stop()
            raise RouterError(f"the link router did not start: {first.get('error', 'it died')}")
        self.ports = {k: int(v) for k, v in first["ready"].items()}
        return {name: self.url(name) for name in self.ports}

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for raw in self.proc.stdout:  # bounded by the process: EOF when it exits
            self._lines.append(raw.decode(errors="replace").strip())
            self._ready.set()
        self._ready.set()
        self._gone.set()

    def url(self, name: str) -> str:
        """MAVSDK's connection URL for vehicle ``name``."""
        return f"tcpout://127.0.0.1:{self.ports[name]}"

    @property
    def alive(self) -> bool:
        """Whether the router process is running."""
        return self.proc is not None and self.proc.poll() is None and not self._gone.is_set()

    async def watch(self) -> str:
        """Resolve when the router process ends, with the reason ("" when :meth:`stop` ended
        it). Its stdout closing is the event: at once, no polling."""
        await asyncio.get_running_loop().run_in_executor(None, self._gone.wait)
        if self._stopping:
            return ""
        rc = self.proc.wait() if self.proc is not None else None
        return f"the link router died (exit status {rc})"

    def cpu_s(self) -> float | None:
        """CPU seconds (user + system) the router process has used so far (Linux /proc)."""
        if self.proc is None:
            return None
        try:
            fields = Path(f"/proc/{self.proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def stop(self, timeout: float = 5.0) -> dict[str, Any]:
        """Stop the router (close its stdin), return its final counters (empty if none;
        ``cpu_s``: the process's CPU seconds, beside each route's counters)."""
        if self.proc is None or self._stopped:
            return self.final_stats
        cpu = self.cpu_s()
        self._stopping = True
        with contextlib.suppress(OSError, ValueError):
            assert self.proc.stdin is not None
            self.proc.stdin.close()
        try:
            self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            terminate(self.proc, grace=timeout)  # the group: SIGTERM, then SIGKILL
        if self._reader is not None:
            self._reader.join(timeout)
        for line in self._lines:
            with contextlib.suppress(ValueError):
                msg = json.loads(line)
                if "stats" in msg:
                    self.final_stats = msg["stats"]
                    if cpu is not None:
                        self.final_stats["cpu_s"] = cpu
        if self._log is not None:
            self._log.close()
            self._log = None
        self._stopped = True
        return self.final_stats

    def __enter__(self) -> LinkRouter:
        self.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:  # fmt: skip
        self.stop()


def route_specs(
    settings: Sequence[LinkSettings], *, key: SigningKey | None = None,
    tlog_dir: Path | None = None, faults: LinkFaults | None = None, speed_factor: float = 1.0,
    any_sysid: bool = False,
) -> list[RouteSpec]:  # fmt: skip
    """One route per link: its URL, sysid (None with ``any_sysid``), re-latch silence
    (``link_timeout``), key (``key``, else the link's own ``signing``), tlog
    ``<tlog_dir>/<name>.tlog`` and ``faults`` (each link its own random streams, by its name)."""
    return [
        RouteSpec(
            s.name, s.url, None if any_sysid else s.sysid, silence=s.link_timeout,
            key=key if key is not None else s.signing,
            tlog=str(tlog_dir / f"{s.name}.tlog") if tlog_dir is not None else None,
            faults=faults if faults is not None and faults.active else None,
            speed_factor=speed_factor,
        )
        for s in settings
    ]  # fmt: skip


def _through(s: LinkSettings, url: str) -> LinkSettings:
    """``s`` with MAVSDK pointed at the router's endpoint ``url``; signing and the tlog are the
    router's now (a link with ``via`` never opens its own socket)."""
    return replace(s, via=url, signing=None, tlog=None)


@contextlib.contextmanager
def routed_settings(
    settings: Sequence[LinkSettings], *, key: SigningKey | None = None,
    tlog_dir: Path | None = None, log_path: str | Path | None = None, any_sysid: bool = False,
) -> Iterator[tuple[dict[str, LinkSettings], LinkRouter]]:  # fmt: skip
    """One router for the links ``settings`` of a tool run (:func:`route_specs`): yields each
    link's settings through it (by name) and the router; stops it on exit (its final counters
    in ``router.final_stats``, :func:`foreign_dropped`). RouterError if it cannot start."""
    router = LinkRouter(
        route_specs(settings, key=key, tlog_dir=tlog_dir, any_sysid=any_sysid),
        log_path=log_path,
    )
    urls = router.start()
    try:
        yield {s.name: _through(s, urls[s.name]) for s in settings}, router
    finally:
        router.stop()


@contextlib.contextmanager
def routed(links: list[Any], *, key: SigningKey | None = None, tlog_dir: Path | None = None,
           log_path: str | Path | None = None, faults: LinkFaults | None = None,
           speed_factor: float = 1.0, hold_pids: Sequence[int] | None = None,
           hold: ClockHoldSpec | None = None) -> Any:  # fmt: skip
    """Start one router for ``links`` (:class:`~groundstation.vehicle_link.VehicleLink`, not
    yet connected) and point each link's MAVSDK at it (``settings.via``); the router then owns
    their URLs, signs with ``key``, records ``<tlog_dir>/<name>.tlog`` and applies ``faults``
    to every link (:func:`route_specs`) at speed factor ``speed_factor``; with ``hold`` and
    ``hold_pids`` (one SITL process per link, in order) it keeps their clocks together
    (:mod:`groundstation.clock_hold`). Yields the router; stops it on exit (its final counters
    in ``router.final_stats``)."""
    specs = route_specs([link.settings for link in links], key=key, tlog_dir=tlog_dir,
                        faults=faults, speed_factor=speed_factor)  # fmt: skip
    if hold is not None and hold_pids is not None:
        specs = [replace(s, hold_pid=pid) for s, pid in zip(specs, hold_pids, strict=True)]
    router = LinkRouter(specs, log_path=log_path, hold=hold if hold_pids else None)
    urls = router.start()
    try:
        for link in links:
            link.settings = _through(link.settings, urls[link.settings.name])
        yield router
    finally:
        router.stop()


def foreign_dropped(stats: dict[str, Any]) -> dict[str, int]:
    """Per link, the frames and datagrams of senders other than the latched partner that the
    router dropped (``foreign_dropped`` of its final counters; the ``cpu_s`` entry skipped)."""
    return {n: int(st.get("foreign_dropped", 0)) for n, st in stats.items() if isinstance(st, dict)}


def emergency_hold(
    url: str, sysid: int, key: SigningKey | None = None, timeout: float = 3.0
) -> bool:
    """After the router died: send DO_SET_MODE AUTO.LOITER (PX4 custom main 4, sub 3,
    ``commander/px4_custom_mode.h``) straight to the vehicle of ``udpin://`` ``url``, signed
    with ``key``, once its next datagram shows where it is. True if sent; bounded by
    ``timeout`` wall seconds. The vehicle's own failsafe (offboard loss: ``COM_OBL_RC_ACT``)
    holds it if this cannot be sent."""
    import re
    import socket
    import time

    from pymavlink.dialects.v20 import common as mavlink

    from common.signing import Signer

    m = re.match(r"^udpin://([^:/]*):(\d+)$", url)
    if m is None:
        return False
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((m.group(1) or "0.0.0.0", int(m.group(2))))
        sock.settimeout(0.2)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                _, addr = sock.recvfrom(65535)
            except TimeoutError:
                continue
            mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
            frame = mavlink.MAVLink_command_long_message(
                sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, 1, 4, 3, 0, 0, 0, 0
            ).pack(mav)
            signer = Signer(key) if key is not None else None
            for _ in range(3):  # a lost datagram; PX4 ACKs each, the mode changes once
                out = signer.sign(frame) if signer is not None else frame
                if out:
                    sock.sendto(out, addr)
            return True
        return False
    except OSError:
        return False
    finally:
        sock.close()
