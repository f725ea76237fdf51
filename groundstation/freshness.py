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
between). Still near a boundary with the age past ``max_defer`` (4 × ``max_age``) the ending
cannot be told and the episode is aborted with the reason (:class:`StalePictureError`).
"""

from __future__ import annotations

import math
from typing import Protocol

from agent.mdp import Scenario
from common.types import VehicleState
from groundstation.link_types import LinkError


class StalePictureError(LinkError):
    """The picture was too old, near an ending's boundary, to tell the ending."""


class _Tel(Protocol):
    time: float | None
    pos_time: float | None


class Freshness:
    """The age bound of one decision phase (see the module doc)."""

    def __init__(
        self, scenario: Scenario, max_age: float = 0.25, max_defer: float | None = None
    ) -> None:
        self.s, self.max_age = scenario, max_age
        self.max_defer = 4.0 * max_age if max_defer is None else max_defer
        self.deferred = 0  # samples not judged this phase (too old near a boundary)
        self._f0 = self._e0 = 0.0
        self._prev: float | None = None
        self.worst = 0.0  # the largest age seen this phase, autopilot s

    def start(self, f: _Tel, e: _Tel) -> None:
        """The decision phase begins: both clocks' readings now are the reference."""
        self._f0, self._e0 = f.time or 0.0, e.time or 0.0
        self._prev = f.time
        self.worst = 0.0
        self.deferred = 0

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

    def check(self, f: _Tel, e: _Tel, fs: VehicleState, es: VehicleState) -> bool:
        """Whether the ending may be judged on this sample (False: wait for a fresher one).

        Each boundary is weighed with the ages it depends on: the collision radius with f's
        and e's, the goal radius and the region's edge with f's alone — e's clock falling
        behind f's (two PX4 instances stepping at different paces) leaves f's reaching the
        goal as plain to see as before.

        Raises:
            StalePictureError: the picture is older than ``max_defer`` near a boundary.
        """
        age_f, age_e = self.ages(f, e)
        self.worst = max(self.worst, age_f, age_e)
        near = self.near(fs, es, age_f, age_e)
        if not near:
            self._prev = f.time  # judged: the next gap counts from here
            return True
        needs_e = any(text.startswith("collision") for text in near)
        age = max(age_f, age_e) if needs_e else age_f
        lag_f, lag_e, _ = self.lags(f, e)
        lag = max(lag_f, lag_e) if needs_e else lag_f
        if age <= self.max_defer and lag <= self.max_age:
            # only the gap since the last judged sample is long (a late decision): a fresher
            # sample cannot shorten it, waiting would only let it grow; judge this one
            self._prev = f.time
            return True
        if age > self.max_defer:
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
