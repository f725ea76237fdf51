"""The link router's fault model (issue 23, item 1): a pure, seeded radio per direction.

*Up* is ground station → vehicle (setpoints, commands), *down* vehicle → ground station
(telemetry). :class:`LinkFaults` (JSON through :meth:`LinkFaults.to_dict` /
:meth:`LinkFaults.from_dict`, so it travels in a ``RouteSpec`` to the router process) holds one
:class:`DirectionFaults` each way; :class:`FaultEngine` applies one direction to datagrams on a
clock it is given (no sockets, no threads, no sleeping: the router calls
:meth:`FaultEngine.push` when a datagram arrives and :meth:`FaultEngine.release` when
:meth:`FaultEngine.next_time` has come).

**Time bases.** Every ``now`` given to the engine is in wall seconds of one monotonic clock
(the router's ``time.monotonic()``); ``t0`` is that clock when the router started.

* ``delay``, ``jitter``, ``cut``, ``cut_at``, ``cut_every`` and :data:`REORDER_HOLD_MAX` are
  **wall seconds**, exactly as in the earlier proxy (harness/faults.py): the link between ground
  station and autopilot is a wall-clock thing whatever the speed factor K (at K = 25 a 40 ms delay
  is 1 s of autopilot time). Keeping them lets the harness move ``--faults`` to the router
  unchanged.
* ``rate_bps`` and ``queue_s`` are **autopilot time**: the channel carries ``rate_bps / 8``
  bytes per autopilot second, ``K * rate_bps / 8`` bytes per wall second, K being the route's
  ``speed_factor``. At K times the speed the autopilot sends K times the bytes per wall second,
  so a 57600 bps radio is as full at K = 25 as it is at K = 1. K is the nominal factor the run
  asked for (an autopilot lagging behind it under load gets a slightly roomier channel).

What happens to one datagram of a direction, in this order (the fault unit is the datagram
as it crosses the wire; the router makes every frame MAVSDK sends its own datagram when the
up direction has faults, as MAVSDK's own UDP socket did):

1. Four random numbers are drawn, in a fixed order whatever the faults (loss, dup, reorder,
   jitter; the stream of the earlier proxy (harness/faults.py), seeded by ``(seed, link name,
   direction)``): the fate of the n-th datagram is the same on every run with that seed; only the
   cut and the queue's overflow depend on when datagrams arrive.
2. ``cut`` N s from ``cut_at`` T s after ``t0``, every ``cut_every`` P s if P > 0: dropped
   (``cut``).
3. ``rate_bps`` R > 0: the datagram joins the channel's FIFO and occupies ``len * 8 / R``
   autopilot seconds of it once those ahead have gone (``queued`` if it had to wait). If its
   transmission would end more than ``queue_s`` autopilot seconds after it arrived (a radio's
   buffer of ``queue_s * R / 8`` bytes, the one in transmission included), it is dropped
   (``overflow``) and takes no channel time. Bits are ``len * 8``: a UART at 57600 baud 8N1
   carries 5760 bytes/s, i.e. ``rate_bps=46080``.
4. ``loss`` p: lost on the air with probability p (``lost``) — after the channel, so a lost
   datagram still took its channel time.
5. ``delay`` d + U(0, ``jitter`` j) wall s after it left the channel (``delayed`` if > 0): each
   datagram draws its own delay, so datagrams closer than j overtake each other (netem).
6. ``reorder`` p: held back until the next datagram of this direction is passed on, then
   passed on right after it; at most :data:`REORDER_HOLD_MAX` wall s (``reordered``).
   ``dup`` p: a copy passed on too (``duplicated``; the copy takes no channel time: the
   network repeats it). A held datagram's copy goes at once, the original after the successor.

``sent`` counts what the engine passed on (copies included); ``unsent`` what it still held
when the stats were taken (at the router's exit: dropped).
"""

from __future__ import annotations

import heapq
import math
import random
import re
from dataclasses import asdict, dataclass, fields
from typing import Any, Generic, TypeVar

REORDER_HOLD_MAX = 0.2
"""Wall s a datagram held back for reordering waits for a successor (as
the earlier proxy (harness/faults.py))."""

QUEUE_S = 2.0
"""Default ``queue_s``: autopilot seconds of channel time the rate limit's FIFO holds."""

_EPS = 1e-9  # s: float slack of the queue bound (N datagrams that fit exactly do fit)

# field → (low, high) of its allowed range, inclusive
_RANGES: dict[str, tuple[float, float]] = {
    "loss": (0.0, 1.0),
    "delay": (0.0, 10.0),
    "jitter": (0.0, 10.0),
    "dup": (0.0, 1.0),
    "reorder": (0.0, 1.0),
    "cut": (0.0, 3600.0),
    "cut_at": (0.0, 1e6),
    "cut_every": (0.0, 1e6),
    "rate_bps": (0.0, 1e10),
    "queue_s": (1e-3, 3600.0),
}


@dataclass(frozen=True)
class DirectionFaults:
    """The faults of one direction (the module doc says what each does, in which order).

    Attributes:
        loss: probability a datagram is lost, [0, 1].
        delay: wall seconds every datagram is held, [0, 10].
        jitter: up to this many wall seconds more, uniform, [0, 10].
        dup: probability a datagram is passed on twice, [0, 1].
        reorder: probability a datagram is swapped with its successor, [0, 1].
        cut: wall seconds the direction drops everything, [0, 3600] (0: no cut).
        cut_at: wall seconds after the router's start the (first) cut begins.
        cut_every: wall seconds from one cut's start to the next (0: once); > ``cut``.
        rate_bps: channel rate in bits per autopilot second (0: no limit).
        queue_s: autopilot seconds of channel time the rate limit's FIFO holds; beyond, a
            datagram is dropped as ``overflow``.
    """

    loss: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    dup: float = 0.0
    reorder: float = 0.0
    cut: float = 0.0
    cut_at: float = 0.0
    cut_every: float = 0.0
    rate_bps: float = 0.0
    queue_s: float = QUEUE_S

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, bool) or not isinstance(v, int | float):
                raise ValueError(f"{f.name}: a number, got {v!r}")
            lo, hi = _RANGES[f.name]
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ValueError(f"{f.name}: {v!r} not in [{lo:g}, {hi:g}]")
            object.__setattr__(self, f.name, float(v))
        if self.cut_every and self.cut_every <= self.cut:
            raise ValueError(
                f"cut_every ({self.cut_every:g} s) must be longer than the cut ({self.cut:g} s)"
            )

    @property
    def active(self) -> bool:
        """Whether this direction changes anything (else the router does not consult it)."""
        return any(
            (self.loss, self.delay, self.jitter, self.dup, self.reorder, self.cut, self.rate_bps)
        )

    def describe(self) -> str:
        """Compact text in the ``--faults`` syntax (``"none"`` when inactive)."""
        parts = [
            f"{k}={getattr(self, k):g}" for k in ("loss", "dup", "reorder") if getattr(self, k)
        ]
        parts += [
            f"{k}={getattr(self, k) * 1e3:g}ms" for k in ("delay", "jitter") if getattr(self, k)
        ]
        if self.cut:
            parts.append(
                f"cut={self.cut:g}s@{self.cut_at:g}s"
                + (f"/{self.cut_every:g}s" if self.cut_every else "")
            )
        if self.rate_bps:
            parts.append(f"rate={self.rate_bps:g}bps")
            if self.queue_s != QUEUE_S:
                parts.append(f"queue={self.queue_s:g}s")
        return ",".join(parts) or "none"

    def to_dict(self) -> dict[str, float]:
        """Every field, as JSON takes it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> DirectionFaults:
        """The inverse of :meth:`to_dict` (missing fields take their defaults).

        Raises:
            ValueError: an unknown key, a value that is not a number or out of its range.
        """
        unknown = set(data) - {f.name for f in fields(cls)}
        if unknown:
            raise ValueError(f"unknown fault {sorted(unknown)[0]!r}")
        return cls(**data)


@dataclass(frozen=True)
class LinkFaults:
    """The faults of one link, per direction, and their seed.

    Attributes:
        up: ground station → vehicle.
        down: vehicle → ground station.
        seed: the random streams' seed (with the link's name and the direction), >= 0.
    """

    up: DirectionFaults = DirectionFaults()
    down: DirectionFaults = DirectionFaults()
    seed: int = 0

    def __post_init__(self) -> None:
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ValueError(f"seed: a whole number >= 0, got {self.seed!r}")

    @property
    def active(self) -> bool:
        """Whether either direction has a fault."""
        return self.up.active or self.down.active

    def describe(self) -> str:
        """``up …; down …``, one text when both are the same, or ``"none"``."""
        if not self.active:
            return "none"
        if self.up == self.down:
            return self.up.describe()
        return f"up {self.up.describe()}; down {self.down.describe()}"

    def to_dict(self) -> dict[str, Any]:
        """``{"up": {...}, "down": {...}, "seed": int}``, as JSON takes it."""
        return {"up": self.up.to_dict(), "down": self.down.to_dict(), "seed": self.seed}

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> LinkFaults:
        """The inverse of :meth:`to_dict` (missing keys take their defaults).

        Raises:
            ValueError: an unknown key or a bad value (the message names it).
        """
        unknown = set(data) - {"up", "down", "seed"}
        if unknown:
            raise ValueError(f"faults: unknown key {sorted(unknown)[0]!r}")
        out: dict[str, Any] = {"seed": data.get("seed", 0)}
        for d in ("up", "down"):
            try:
                out[d] = DirectionFaults.from_dict(dict(data.get(d) or {}))
            except (ValueError, TypeError) as exc:
                raise ValueError(f"faults.{d}: {exc}") from None
        return cls(**out)


_RATE = re.compile(r"([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([kKmM]?)(?:bps|bit/s)?")


def parse_rate(text: str) -> float:
    """``"57600bps"``, ``"57.6kbps"``, ``"1Mbps"`` or ``"57600"`` → bits per second.

    Raises:
        ValueError: not such a rate.
    """
    m = _RATE.fullmatch(text.strip())
    if m is None:
        raise ValueError(f"{text!r} is not a rate (e.g. 57600bps, 57.6kbps, 1Mbps)")
    return float(m.group(1)) * {"": 1.0, "k": 1e3, "m": 1e6}[m.group(2).lower()]


def stream(seed: int, name: str, direction: str) -> random.Random:
    """The random stream of one direction of link ``name`` (the earlier proxy (harness/faults.py)'s
    seeding)."""
    return random.Random(f"evade-faults:{seed}:{name}:{direction}")


A = TypeVar("A")
"""What travels with each datagram untouched (the router: the sender's address)."""

_RELEASE, _EXPIRE = 0, 1

COUNTERS = (
    "received",
    "sent",
    "lost",
    "cut",
    "overflow",
    "duplicated",
    "reordered",
    "delayed",
    "queued",
    "queued_max_bytes",
)
"""A direction's counters (:meth:`FaultEngine.stats` adds ``unsent``); the names
the earlier proxy (harness/faults.py)'s ``DirectionStats`` has mean the same here."""


class FaultEngine(Generic[A]):
    """One direction's faults on a given clock (see the module doc for order and time bases).

    Args:
        faults: this direction's faults.
        rng: its random stream (:func:`stream`).
        t0: wall s (the caller's monotonic clock) the cut schedule counts from.
        speed_factor: K, autopilot seconds per wall second (for ``rate_bps`` / ``queue_s``).
    """

    def __init__(
        self,
        faults: DirectionFaults,
        rng: random.Random,
        t0: float = 0.0,
        speed_factor: float = 1.0,
    ) -> None:
        if not (math.isfinite(speed_factor) and speed_factor > 0):
            raise ValueError(f"speed_factor: > 0, got {speed_factor!r}")
        self.faults, self.rng, self.t0, self.speed_factor = faults, rng, t0, speed_factor
        self._bytes_per_s = faults.rate_bps * speed_factor / 8.0  # bytes per wall s
        self._queue_wall = faults.queue_s / speed_factor  # wall s of channel time
        self._free = -math.inf  # wall s the channel is free from
        self._heap: list[tuple[float, int, int, bytes, A, bool, bool]] = []
        self._held: list[tuple[int, bytes, A]] = []
        self._seq = 0
        self.counts = dict.fromkeys(COUNTERS, 0)

    def _cutting(self, now: float) -> bool:
        f = self.faults
        if not f.cut:
            return False
        t = now - self.t0 - f.cut_at
        if t < 0:
            return False
        if f.cut_every:
            t %= f.cut_every
        return t < f.cut

    def _at(self, t: float, kind: int, data: bytes, addr: A, hold: bool, dup: bool) -> int:
        self._seq += 1
        heapq.heappush(self._heap, (t, self._seq, kind, data, addr, hold, dup))
        return self._seq

    def push(self, data: bytes, now: float, addr: A) -> list[tuple[bytes, A]]:
        """One datagram arriving at wall s ``now``; what is to be passed on now, in order
        (this one if it goes at once, and whatever else has come due)."""
        c, f = self.counts, self.faults
        c["received"] += 1
        r = self.rng.random
        u_loss, u_dup, u_reorder, u_jitter = r(), r(), r(), r()  # fixed order: see module doc
        if self._cutting(now):
            c["cut"] += 1
            return self.release(now)
        t = now
        if self._bytes_per_s:
            start = max(self._free, now)
            end = start + len(data) / self._bytes_per_s
            if end - now > self._queue_wall + _EPS:
                c["overflow"] += 1
                return self.release(now)
            c["queued"] += start > now
            backlog = round((end - now) * self._bytes_per_s)  # bytes, this one's included
            c["queued_max_bytes"] = max(c["queued_max_bytes"], backlog)
            self._free = t = end
        if u_loss < f.loss:
            c["lost"] += 1
            return self.release(now)
        delay = f.delay + u_jitter * f.jitter
        hold, dup = u_reorder < f.reorder, u_dup < f.dup
        c["delayed"] += delay > 0.0
        c["reordered"] += hold
        c["duplicated"] += dup
        self._at(t + delay, _RELEASE, data, addr, hold, dup)
        return self.release(now)

    def next_time(self) -> float | None:
        """Wall s of the next release (or a held datagram's expiry); None: nothing waits."""
        return self._heap[0][0] if self._heap else None

    def release(self, now: float) -> list[tuple[bytes, A]]:
        """Everything due by wall s ``now``, in order (events in time order, ties first come
        first)."""
        out: list[tuple[bytes, A]] = []
        heap = self._heap
        while heap and heap[0][0] <= now:
            t, seq, kind, data, addr, hold, dup = heapq.heappop(heap)
            if kind == _EXPIRE:
                for i, held in enumerate(self._held):
                    if held[0] == seq:  # still held (not passed on behind a successor yet)
                        del self._held[i]
                        self._out(held[1], held[2], out)
                        break
            elif hold:
                if dup:
                    self._emit(data, addr, out)  # the copy now, the original after the next
                expiry = self._at(t + REORDER_HOLD_MAX, _EXPIRE, b"", addr, False, False)
                self._held.append((expiry, data, addr))
            else:
                self._emit(data, addr, out)
                if dup:
                    self._emit(data, addr, out)
        return out

    def _emit(self, data: bytes, addr: A, out: list[tuple[bytes, A]]) -> None:
        self._out(data, addr, out)
        if self._held:
            held, self._held = self._held, []
            for _, d, a in held:
                self._out(d, a, out)

    def _out(self, data: bytes, addr: A, out: list[tuple[bytes, A]]) -> None:
        out.append((data, addr))
        self.counts["sent"] += 1

    def stats(self) -> dict[str, int]:
        """Datagram counters (``queued_max_bytes``: the FIFO's largest backlog in bytes, the
        datagram in transmission included; ``unsent``: held now, dropped if the router stops)."""
        waiting = sum(1 for e in self._heap if e[2] == _RELEASE) + len(self._held)
        return {**self.counts, "unsent": waiting}


def engines(
    faults: LinkFaults, name: str, t0: float, speed_factor: float = 1.0
) -> tuple[FaultEngine[Any] | None, FaultEngine[Any] | None]:
    """The (up, down) engines of link ``name`` (None for a direction without faults), their
    cut schedules from wall s ``t0``, their rate limits at speed factor ``speed_factor``."""
    out: list[FaultEngine[Any] | None] = []
    for d in ("up", "down"):
        f: DirectionFaults = getattr(faults, d)
        out.append(
            FaultEngine(f, stream(faults.seed, name, d), t0, speed_factor) if f.active else None
        )
    return out[0], out[1]
