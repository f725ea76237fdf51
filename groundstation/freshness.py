"""Can the ground station's picture tell the episode's ending? (issue 13, item 5: faults).

The ending of a decision step is checked on every telemetry sample of f (:mod:`.station`), on
the newest position of each UAV. Through a lossy, jittery or cut link — or a MAVSDK that drops
callbacks on a loaded machine — those positions can be old: e's newest position may be from
0.5 s before f's, or f's clock may jump a second between two samples. On such a picture a
collision can be seen that never happened, or one that did can pass unseen between samples.

:class:`Freshness` bounds how old the picture is, in autopilot seconds, at each sample:

* ``lag_f`` — f's clock now minus f's clock when its newest position arrived;
* ``lag_e`` — the same for e, plus how far e's clock has fallen behind f's since the decision
  phase began (both autopilots run at the same K, so their clocks advance together);
* ``gap`` — f's clock since the previous sample checked (a gap in the samples).

Up to ``max_age`` (autopilot s; 0.25 s by default, 2.5 telemetry periods at 10 Hz) the picture
is taken as it is. Each boundary is weighed with the ages it depends on: the collision radius
with f's and e's, the goal radius and the region's edge with f's alone (so e's clock falling
behind f's, as two PX4 instances stepping at different paces do, never hides f reaching the
goal). Beyond it, the positions are uncertain by ``u = speed × age`` (f's and e's
airspeeds; the relative position by the sum). Far from every ending's boundary — the collision
radius around e, the goal radius, the region's edge — an old picture changes no ending: the
sample is judged. Within ``u`` of one, the sample is not judged and the next one is waited for
(the gap since the last judged sample is part of the age, so no ending can slip by unseen:
if the next picture is more than ``u`` from every boundary, no boundary was crossed in
between). When a fresh picture comes after a gap longer than ``max_age`` (deferred samples,
or samples that did not come) near a boundary, the caller judges every position sample inside
the gap (groundstation/gap_sweep.py): an ending entered and left inside it is not missed.

Still near a boundary with the age past ``max_defer`` (4 × ``max_age``) *and* the wait past
``max_defer_wall`` wall seconds, the ending cannot be told and the episode is aborted with the
reason (:class:`StalePictureError`). The wall term is for high speed factors: at K = 100 one
autopilot second is 10 wall ms, a stall of a busy host's scheduler; a link that is gone does
not come back within :data:`DEFER_WALL_S`, one that was late does. The wait counts from the
first deferred sample (an age past ``max_age``), so where the age grows from ``max_age`` to
``max_defer`` in more than :data:`DEFER_WALL_S` of wall time (K ≤ 7.5 with the defaults) the
autopilot bound alone decides, as before; at K = 10 the abort comes up to 0.25 autopilot s
later.

The reference of e's clock against f's is the clocks' offset at the phase's start, the median
of the recent arrivals (:func:`groundstation.gap_sweep.clock_offset`): one arrival's readings
are off by up to 0.2 s of autopilot time at K = 100, and an offset read off by that much
made every sample of the phase look that much older.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import Protocol

from agent.mdp import Scenario
from common.types import VehicleState
from groundstation.link_types import LinkError

DEFER_WALL_S = 0.1
"""Wall s a deferral near a boundary may last past ``max_defer`` before the abort (see the
module doc: 10 autopilot s at K = 100; at K ≤ 7.5 the autopilot bound alone decides). Chosen
from the stalls of e's telemetry at K = 100 (docs/performance.md, the round-6 A/B: aborts of
4–9 autopilot s, 40–90 wall ms)."""


class StalePictureError(LinkError):
    """The picture was too old, near an ending's boundary, to tell the ending."""


class _Tel(Protocol):
    time: float | None
    pos_time: float | None


class Freshness:
    """The age bound of one decision phase (see the module doc)."""

    def __init__(
        self,
        scenario: Scenario,
        max_age: float = 0.25,
        max_defer: float | None = None,
        *,
        max_defer_wall: float = DEFER_WALL_S,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        self.s, self.max_age = scenario, max_age
        self.max_defer = 4.0 * max_age if max_defer is None else max_defer
        self.max_defer_wall, self._wall = max_defer_wall, wall
        self.deferred = 0  # samples not judged this phase (too old near a boundary)
        self.near_now = False  # whether the last sample checked was near a boundary
        self._f0 = self._e0 = 0.0
        self._prev: float | None = None
        self._waiting_since: float | None = None  # wall s the current deferral began
        self.worst = 0.0  # the largest age seen this phase, autopilot s

    @property
    def offset(self) -> float:
        """f's clock minus e's this phase, autopilot s (the reference of ``behind``)."""
        return self._f0 - self._e0

    @property
    def judged_at(self) -> float | None:
        """f's clock at the last judged sample, autopilot s (None before the phase)."""
        return self._prev

    def start(self, f: _Tel, e: _Tel, offset: float | None = None) -> None:
        """The decision phase begins: f's clock now, and e's against it by ``offset`` (f's
        minus e's, autopilot s; :func:`groundstation.gap_sweep.clock_offset`), else by e's
        reading now."""
        self._f0 = f.time or 0.0
        self._e0 = self._f0 - offset if offset is not None else e.time or 0.0
        self._prev = f.time
        self._waiting_since = None
        self.worst = 0.0
        self.deferred = 0

    def commit(self, t: float | None) -> None:
        """The sample at f's clock ``t`` (autopilot s) was judged: the next gap counts from it."""
        self._prev = t
        self._waiting_since = None

    def lags(self, f: _Tel, e: _Tel) -> tuple[float, float, float]:
        """(f's position lag, e's position lag, gap since the last judged sample), autopilot s."""
        tf, te = f.time or 0.0, e.time or 0.0
        gap = tf - self._prev if self._prev is not None else 0.0
        lag_f = tf - (f.pos_time if f.pos_time is not None else tf)
        behind = (tf - self._f0) - (te - self._e0)  # e's clock behind f's since the start
        lag_e = te - (e.pos_time if e.pos_time is not None else te) + behind
        return abs(lag_f), abs(lag_e), gap

    def ages(self, f: _Tel, e: _Tel) -> tuple[float, float]:
        """(f's, e's) picture age now, autopilot s, the gap since the last judged sample in."""
        lag_f, lag_e, gap = self.lags(f, e)
        return max(lag_f, gap), max(lag_e, gap)

    def check(
        self, f: _Tel, e: _Tel, fs: VehicleState, es: VehicleState, *, commit: bool = True
    ) -> bool:
        """Whether the ending may be judged on this sample (False: wait for a fresher one).

        Each boundary is weighed with the ages it depends on: the collision radius with f's
        and e's, the goal radius and the region's edge with f's alone — e's clock falling
        behind f's (two PX4 instances stepping at different paces) leaves f's reaching the
        goal as plain to see as before. A fresh picture after a long gap is judged: the
        caller sweeps the gap (groundstation/gap_sweep.py). With ``commit`` False a judged
        sample is not yet taken as the last judged one (:meth:`commit`: the ground station
        judges f against every enemy at once).

        Raises:
            StalePictureError: the picture is older than ``max_defer`` near a boundary, and
                has been for ``max_defer_wall`` wall s.
        """
        age_f, age_e = self.ages(f, e)
        self.worst = max(self.worst, age_f, age_e)
        near = self.near(fs, es, age_f, age_e)
        self.near_now = bool(near)
        if not near:
            if commit:
                self.commit(f.time)
            return True
        needs_e = any(text.startswith("collision") for text in near)
        age = max(age_f, age_e) if needs_e else age_f
        lag_f, lag_e, _ = self.lags(f, e)
        lag = max(lag_f, lag_e) if needs_e else lag_f
        if lag <= self.max_age:
            # only the gap since the last judged sample is long (deferred samples, or a late
            # decision): a fresher sample cannot shorten it; judge this one, the gap swept
            if commit:
                self.commit(f.time)
            return True
        now = self._wall()
        if self._waiting_since is None:
            self._waiting_since = now
        if age > self.max_defer and now - self._waiting_since >= self.max_defer_wall:
            raise StalePictureError(
                f"telemetry {age:.2f} s of autopilot time old (f {age_f:.2f} s, e {age_e:.2f} s;"
                f" more than {self.max_defer:g} s) near the "
                + ", ".join(near)
                + ": the ending cannot be told"
            )
        self.deferred += 1
        return False

    def near(self, fs: VehicleState, es: VehicleState, age_f: float, age_e: float) -> list[str]:
        """The ending boundaries within the positions' uncertainty (speed × age), each only
        when an age it depends on is past ``max_age`` (the collision radius: f's or e's; the
        goal radius and the region's edge: f's)."""
        s = self.s
        near = []
        if max(age_f, age_e) > self.max_age:
            u_fe = fs.speed * age_f + es.speed * age_e
            d_fe = math.hypot(fs.x - es.x, fs.y - es.y)
            if abs(d_fe - s.collision_radius) <= u_fe:
                near.append(f"collision radius (f–e {d_fe:.0f} m ± {u_fe:.0f} m)")
        if age_f > self.max_age:
            u_f = fs.speed * age_f
            d_fg = math.hypot(fs.x - s.goal_f_x, fs.y - s.goal_f_y)
            if abs(d_fg - s.goal_radius) <= u_f:
                near.append(f"goal radius (f–goal {d_fg:.0f} m ± {u_f:.0f} m)")
            edge = min(fs.x, s.width - fs.x, fs.y, s.length - fs.y)
            if abs(edge) <= u_f:
                near.append(f"region edge (f {edge:.0f} m from it ± {u_f:.0f} m)")
        return near
