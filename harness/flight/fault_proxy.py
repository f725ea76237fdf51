"""Faults as a feature (issue 13, item 5): a seeded UDP proxy between ground station and vehicle.

Each vehicle link can be put behind a :class:`FaultProxy` — two asyncio datagram endpoints that
forward MAVLink datagrams both ways and, per direction, lose, delay, jitter, duplicate and
reorder them, or cut the link for N seconds. *Up* is ground station → vehicle (setpoints,
commands, mission items), *down* vehicle → ground station (telemetry). ``evade fly --faults
loss=0.2,jitter=30ms`` or a ``link.faults`` config section turn it on; without faults nothing is
proxied.

What each fault does, per datagram of one direction (the proxy knows datagrams, not frames;
PX4 and the emulator send one frame a datagram):

* ``loss`` p — dropped with probability p.
* ``delay`` d, ``jitter`` j — held for d + U(0, j) seconds. Each datagram draws its own delay,
  so datagrams closer together than j overtake each other, as with Linux netem's ``delay d j``.
* ``dup`` p — sent twice (the copy right behind the original), probability p.
* ``reorder`` p — with probability p held back until the next datagram of the same direction
  has been sent, then sent right after it (swapped with its successor); released after
  :data:`REORDER_HOLD_MAX` s at the latest if nothing follows.
* ``cut`` N (``cut_at`` T, ``cut_every`` P) — every datagram dropped for N s from T s after
  the proxy started, repeated every P s if P > 0.

**All times are wall-clock seconds**: the link between ground station and autopilot is a
wall-clock thing whatever the autopilot's speed factor K. At K = 25 a 40 ms delay is 1 s of
autopilot time, a 2 s cut 50 s: the same fault is K times harsher in autopilot time.

Determinism: each direction of each link draws from its own ``random.Random`` seeded by
``(seed, link name, direction)``, four numbers per datagram in a fixed order whatever the
faults, so the fate of the n-th datagram (lost, duplicated, held back, its delay) is the same
on every run with that seed; only the cut depends on when datagrams arrive.

The proxy runs on its own thread and event loop (:class:`ProxyRunner`), so the ground
station's loop does not delay it and it does not delay the ground station; its CPU time per
datagram is measured (``thread_time``) and reported with its counters.

Layout for a ``udpin://H:P`` link (PX4 SITL, the emulator: the vehicle sends to P): the proxy
binds H:P where the vehicle sends, latches the vehicle's address on its first datagram (later
datagrams from other addresses are dropped and counted as ``foreign``), and forwards to the
ground station, which listens on a fresh port Q instead (``udpin://127.0.0.1:Q``). For
``udpout://H:P`` (the ground station sends first) the proxy listens on Q for the ground station
and forwards to H:P.
"""

from __future__ import annotations

import asyncio
import contextlib
import random
import re
import socket
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

from groundstation.vehicle_link import LinkError
from harness.config.faults import REORDER_HOLD_MAX, DirectionFaults, FaultsConfig

# -- the proxy ------------------------------------------------------------------------------------


@dataclass
class DirectionStats:
    """Counters of one direction (datagrams)."""

    received: int = 0
    sent: int = 0  # copies included
    lost: int = 0
    cut: int = 0
    duplicated: int = 0
    reordered: int = 0
    delayed: int = 0
    send_errors: int = 0


class _Direction:
    """The faults of one direction, applied on the proxy's loop."""

    def __init__(
        self,
        faults: DirectionFaults,
        rng: random.Random,
        loop: asyncio.AbstractEventLoop,
        send: Callable[[bytes], None],
        t0: float,
    ) -> None:
        self.f, self.rng, self.loop, self._send, self.t0 = faults, rng, loop, send, t0
        self.stats = DirectionStats()
        self._held: list[bytes] = []
        self._plain = not faults.active
        self.closed = False  # the proxy closed: datagrams still delayed are dropped

    def _cutting(self, now: float) -> bool:
        f = self.f
        if not f.cut:
            return False
        t = now - self.t0 - f.cut_at
        if t < 0:
            return False
        if f.cut_every:
            t %= f.cut_every
        return t < f.cut

    def push(self, data: bytes) -> None:
        """One datagram arriving for this direction."""
        st = self.stats
        st.received += 1
        if self._plain:
            self._emit(data)
            return
        r = self.rng.random
        u_loss, u_dup, u_reorder, u_jitter = r(), r(), r(), r()  # fixed order: see module doc
        f = self.f
        if self._cutting(self.loop.time()):
            st.cut += 1
            return
        if u_loss < f.loss:
            st.lost += 1
            return
        delay = f.delay + u_jitter * f.jitter
        hold = u_reorder < f.reorder
        dup = u_dup < f.dup
        st.duplicated += dup
        st.reordered += hold
        if delay > 0.0:
            st.delayed += 1
            self.loop.call_later(delay, self._release, data, hold, dup)
        else:
            self._release(data, hold, dup)

    def _release(self, data: bytes, hold: bool, dup: bool) -> None:
        if hold:
            self._held.append(data)
            self.loop.call_later(REORDER_HOLD_MAX, self._expire, data)
            if dup:
                self._emit(data)  # the copy goes now: the original comes after the successor
            return
        self._emit(data)
        if dup:
            self._emit(data)

    def _expire(self, data: bytes) -> None:
        if any(d is data for d in self._held):
            self._held = [d for d in self._held if d is not data]
            self._out(data)

    def _emit(self, data: bytes) -> None:
        self._out(data)
        if self._held:
            held, self._held = self._held, []
            for d in held:
                self._out(d)

    def _out(self, data: bytes) -> None:
        if self.closed:
            return
        try:
            self._send(data)
            self.stats.sent += 1
        except OSError:
            self.stats.send_errors += 1


class _Endpoint(asyncio.DatagramProtocol):
    def __init__(self, on_datagram: Callable[[bytes, tuple[str, int]], None]) -> None:
        self.on_datagram = on_datagram
        self.errors = 0

    def datagram_received(self, data: bytes, addr: tuple[str, int]) -> None:
        self.on_datagram(data, addr)

    def error_received(self, exc: Exception) -> None:  # e.g. ICMP port unreachable
        self.errors += 1


class FaultProxy:
    """The proxy of one vehicle link (see the module doc). Start and stop on one event loop.

    Args:
        name: the link's name ("f", "e"), also part of the random streams' seed.
        listen: where the proxy binds for the side that sends first.
        target: where it forwards to (the side whose address is known).
        faults: per direction.
        seed: the faults' seed.
        vehicle_listens: True when the vehicle is the side that sends first (``udpin://``
            ground-station links), so listen → target is *down*.
    """

    def __init__(
        self,
        name: str,
        listen: tuple[str, int],
        target: tuple[str, int],
        faults: FaultsConfig,
        seed: int,
        *,
        vehicle_listens: bool = True,
    ) -> None:
        self.name, self.listen, self.target = name, listen, target
        self.faults, self.seed, self.vehicle_listens = faults, seed, vehicle_listens
        self.client: tuple[str, int] | None = None  # the side that sent first
        self.foreign = 0
        self.up: _Direction | None = None
        self.down: _Direction | None = None
        self._to_target: _Direction
        self._to_listen: _Direction
        self._listen_tr: asyncio.DatagramTransport | None = None
        self._target_tr: asyncio.DatagramTransport | None = None

    def rng(self, direction: str) -> random.Random:
        """The random stream of ``direction`` (``"up"`` / ``"down"``)."""
        return random.Random(f"evade-faults:{self.seed}:{self.name}:{direction}")

    async def start(self) -> None:
        """Bind both endpoints (OSError if ``listen`` is taken)."""
        loop = asyncio.get_running_loop()
        t0 = loop.time()
        inward, outward = ("down", "up") if self.vehicle_listens else ("up", "down")
        # the directions exist before the first datagram can arrive
        self._to_target = _Direction(
            self._faults(inward), self.rng(inward), loop, self._to_server, t0
        )
        self._to_listen = _Direction(
            self._faults(outward), self.rng(outward), loop, self._to_client, t0
        )
        self.down, self.up = (
            (self._to_target, self._to_listen)
            if self.vehicle_listens
            else (self._to_listen, self._to_target)
        )
        self._target_tr, _ = await loop.create_datagram_endpoint(
            lambda: _Endpoint(self._from_target), remote_addr=self.target
        )
        self._listen_tr, _ = await loop.create_datagram_endpoint(
            lambda: _Endpoint(self._from_listen), local_addr=self.listen
        )

    def _to_server(self, data: bytes) -> None:
        assert self._target_tr is not None
        self._target_tr.sendto(data)

    def _faults(self, direction: str) -> DirectionFaults:
        return self.faults.up if direction == "up" else self.faults.down

    @property
    def address(self) -> tuple[str, int]:
        """Where the proxy listens (host, port)."""
        assert self._listen_tr is not None
        return self._listen_tr.get_extra_info("sockname")[:2]

    def _from_listen(self, data: bytes, addr: tuple[str, int]) -> None:
        if self.client is None:
            self.client = addr
        elif addr != self.client:
            self.foreign += 1
            return
        self._to_target.push(data)

    def _from_target(self, data: bytes, addr: tuple[str, int]) -> None:
        self._to_listen.push(data)

    def _to_client(self, data: bytes) -> None:
        if self.client is None:
            raise OSError("nobody to send to yet")
        assert self._listen_tr is not None
        self._listen_tr.sendto(data, self.client)

    def close(self) -> None:
        """Close both endpoints (datagrams still delayed are dropped)."""
        for side in (self.up, self.down):
            if side is not None:
                side.closed = True
        for tr in (self._listen_tr, self._target_tr):
            if tr is not None:
                tr.close()

    def stats(self) -> dict[str, Any]:
        """Counters per direction, plus datagrams from a foreign address."""
        out: dict[str, Any] = {"foreign": self.foreign}
        for d in ("up", "down"):
            side = getattr(self, d)
            out[d] = vars(side.stats).copy() if side is not None else {}
        return out


@dataclass
class ProxyRunner:
    """Runs :class:`FaultProxy` s on a thread of their own (a context manager).

    ``cpu_s``: the thread's CPU time over its life (``time.thread_time``), after exit.
    """

    proxies: list[FaultProxy]
    cpu_s: float = 0.0
    wall_s: float = 0.0
    _loop: asyncio.AbstractEventLoop | None = None
    _thread: threading.Thread | None = None
    _ready: threading.Event = field(default_factory=threading.Event)
    _error: BaseException | None = None

    def __enter__(self) -> ProxyRunner:
        self._thread = threading.Thread(target=self._main, name="fault-proxy", daemon=True)
        self._thread.start()
        if not self._ready.wait(10.0):
            raise RuntimeError("the fault proxy did not start within 10 s")
        if self._error is not None:
            self._thread.join(5.0)
            raise self._error
        return self

    def __exit__(self, *exc: object) -> None:
        if self._loop is not None and self._thread is not None and self._thread.is_alive():
            self._loop.call_soon_threadsafe(self._stop.set)
            self._thread.join(10.0)

    def _main(self) -> None:
        async def run() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = asyncio.Event()
            started: list[FaultProxy] = []
            try:
                for p in self.proxies:
                    await p.start()
                    started.append(p)
            except BaseException as exc:  # a port taken: said by __enter__
                self._error = exc
                for p in started:
                    p.close()
                self._ready.set()
                return
            c0, w0 = time.thread_time(), time.monotonic()
            self._ready.set()
            try:
                await self._stop.wait()
            finally:
                for p in self.proxies:
                    p.close()
                self.cpu_s, self.wall_s = time.thread_time() - c0, time.monotonic() - w0

        asyncio.run(run())

    def stats(self) -> dict[str, Any]:
        """Per link: counters per direction; the proxy thread's CPU µs per datagram forwarded."""
        links = {p.name: p.stats() for p in self.proxies}
        n = sum(d.get("received", 0) for s in links.values() for d in (s["up"], s["down"]))
        return {
            "links": links,
            "datagrams": n,
            "cpu_s": self.cpu_s,
            "wall_s": self.wall_s,
            "cpu_us_per_datagram": self.cpu_s / n * 1e6 if n else None,
            "cpu_share": self.cpu_s / self.wall_s if self.wall_s else None,
        }


# -- wiring into a run ----------------------------------------------------------------------------

_UDP = re.compile(r"^(udpin|udpout)://([^:/\s]+):(\d{1,5})$")


def _free_udp_port(host: str = "127.0.0.1") -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind((host, 0))
        return int(s.getsockname()[1])


def plan(name: str, url: str, faults: FaultsConfig, seed: int) -> tuple[FaultProxy, str]:
    """The proxy for one link and the URL the ground station connects to instead.

    Raises:
        LinkError: for a link that is not UDP (faults are injected on datagrams).
    """
    m = _UDP.match(url)
    if m is None:
        raise LinkError(f"link.{name}.url {url}: faults need a udpin:// or udpout:// link")
    kind, host, port = m.group(1), m.group(2), int(m.group(3))
    q = _free_udp_port()
    if kind == "udpin":  # the vehicle sends to host:port; the ground station moves to q
        return FaultProxy(name, (host, port), ("127.0.0.1", q), faults, seed), (
            f"udpin://127.0.0.1:{q}"
        )
    return FaultProxy(
        name, ("127.0.0.1", q), (host, port), faults, seed, vehicle_listens=False
    ), f"udpout://127.0.0.1:{q}"


class FaultLayer:
    """The fault proxies of a run's links (a context manager; a no-op without faults).

    ``urls``: the URL each link's ground-station side connects to (the proxy's when faulty).
    """

    def __init__(self, urls: dict[str, str], faults: FaultsConfig, seed: int) -> None:
        self.faults = faults
        self.urls = dict(urls)
        self.runner: ProxyRunner | None = None
        if faults.active:
            seed = faults.seed if faults.seed is not None else seed
            proxies = []
            for name, url in urls.items():
                proxy, self.urls[name] = plan(name, url, faults, seed)
                proxies.append(proxy)
            self.runner = ProxyRunner(proxies)

    def __enter__(self) -> FaultLayer:
        if self.runner is not None:
            try:
                self.runner.__enter__()
            except OSError as exc:
                raise LinkError(f"fault proxy: cannot bind ({exc})") from None
        return self

    def __exit__(self, *exc: object) -> None:
        if self.runner is not None:
            self.runner.__exit__(*exc)

    def stats(self) -> dict[str, Any] | None:
        """The proxies' counters and cost (None without faults)."""
        if self.runner is None:
            return None
        return {"faults": self.faults.describe(), **self.runner.stats()}


@contextlib.contextmanager
def proxied(urls: dict[str, str], faults: FaultsConfig, seed: int = 0) -> Iterator[FaultLayer]:
    """``with proxied({"f": url}, faults) as layer:`` — connect to ``layer.urls["f"]``."""
    with FaultLayer(urls, faults, seed) as layer:
        yield layer
