"""The ground station's enemies after the first (issue 28, docs/scenarios.md "The wire side").

:class:`Enemies` is a base of :class:`groundstation.station.GroundStation`: what the episode
process needs beyond the paper's one straight enemy, so that the paper's scenario keeps its
code path (and its wire endings) exactly:

* **The second enemy's loiter circle** (:func:`e2_loiter`): 100 m outside the edge it enters
  from (North, X = width, or South, X = 0) at its entry's middle Y, as f's and e's lie 100 m
  outside theirs; before an episode whose drawn edge is the other one, e2's loiter mission is
  moved there (:meth:`Enemies._place_e2`), so every entry is a short way in.
* **Matched departures of N vehicles** (:meth:`Enemies._matched_departures_n`): every UAV
  flies its :class:`~groundstation.entry_route.EntryRoute`; the one furthest behind its due
  arrival leaves first, each other when its estimated arrival puts it where the drawn entry
  does (f and e: the drawn lead; e2: at its edge when the second of f and e enters, as
  :func:`agent.mdp.sample_entry_e2` starts it).
* **The enemies' decisions** (:meth:`Enemies._enemies_decide`): after f's, every enemy's
  :func:`agent.decision.enemy_decision` in order, its new desired attitude sent as its offboard
  setpoint; an enemy's hit ends the step as COLLISION (as in-process,
  ``harness.inprocess.world.World.enemies_decide``).
* **The nearest enemy** f's agent observes (:func:`agent.mdp.nearest_enemy`) and the ending
  against every enemy (:func:`agent.mdp.check_ending2`).

Frame: X North, Y East, metres; headings degrees clockwise from North; speeds m/s.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

from agent.decision import enemy_decision
from agent.mdp import (
    ENEMY_PURSUIT,
    Ending,
    Scenario,
    bearing,
    check_ending,
    check_ending2,
    nearest_enemy,
)
from common.types import DesiredAttitude, VehicleState
from groundstation.entry_route import EntryRoute
from groundstation.episode_types import Phase, WireEpisode
from groundstation.freshness import Freshness, StalePictureError
from groundstation.gap_sweep import MAX_HOLE_S, clock_offset, first_ending, largest_hole
from groundstation.link_watch import LinkWatch
from groundstation.translator import SetpointStream
from groundstation.vehicle_link import VehicleLink

E2_LOITER_OFFSET_M = 100.0
"""How far outside its entry edge the second enemy's loiter centre lies, m (as f's and e's)."""


def e2_loiter(s: Scenario, north: bool) -> tuple[float, float]:
    """The second enemy's loiter centre (x, y) m for entries from the North (X = width) or
    South (X = 0) edge: :data:`E2_LOITER_OFFSET_M` outside it, at Y = ``entry_e2_y``."""
    x = s.width + E2_LOITER_OFFSET_M if north else -E2_LOITER_OFFSET_M
    return x, s.entry_e2_y


def e2_goal(s: Scenario, x: float, y: float) -> tuple[float, float]:
    """The second enemy's goal for its entry at (x, y) m: ``goal_e2_inset`` inside the opposite
    edge at the same Y (:func:`agent.mdp.sample_entry_e2`)."""
    north = x > 0.5 * s.width
    return (s.goal_e2_inset if north else s.width - s.goal_e2_inset), y


class Enemies(LinkWatch):
    """The N-enemy parts of the episode process (see the module doc)."""

    s: Scenario
    fresh: Freshness  # f's picture against e's
    _more_fresh: Sequence[Freshness] = ()  # against each enemy's after e
    des_e: list[DesiredAttitude]  # the enemies' desired attitudes in the decision phase
    loiters: dict[int, tuple[float, float]]  # the loiter centre of each enemy after e, by id
    _routes: dict[int, EntryRoute]
    _drawn: dict[int, tuple[float, float]]
    _episode: WireEpisode | None
    _swept: tuple[Ending, float] | None = None  # an ending found inside a gap, at f's clock

    def _enter(self, phase: Phase, detail: str = "") -> None:  # GroundStation's
        raise NotImplementedError

    def _inside(self, st: VehicleState) -> bool:  # GroundStation's
        raise NotImplementedError

    def _via_entry(
        self, speed: float, route: EntryRoute
    ) -> Callable[[VehicleState], DesiredAttitude]:  # GroundStation's
        raise NotImplementedError

    async def _depart(self, link: VehicleLink, stream: SetpointStream, at: float) -> None:
        raise NotImplementedError  # GroundStation's

    @property
    def es(self) -> list[VehicleLink]:
        """Every enemy's link: e, then e2, …"""
        return [self.e, *self._more]

    @property
    def streams_e(self) -> list[SetpointStream]:
        """Every enemy's setpoint stream, in the order of :attr:`es`."""
        return [self.stream_e, *self._more_streams]

    @property
    def freshes(self) -> list[Freshness]:
        """One :class:`Freshness` per enemy: f's picture against that enemy's."""
        return [self.fresh, *self._more_fresh]

    def _loiter_of(self, link: VehicleLink) -> tuple[float, float]:
        """The loiter centre (x, y) m of ``link``'s vehicle."""
        s = self.s
        if link is self.f:
            return s.loiter_f_x, s.loiter_f_y
        if link is self.e:
            return s.loiter_e_x, s.loiter_e_y
        return self.loiters[id(link)]

    # -- the picture -------------------------------------------------------------------------

    def nearest(self) -> VehicleState:
        """The state of the enemy nearest to f (the one f's agent observes)."""
        if len(self.es) == 1:
            return self.e.state()
        f, states = self.f.state(), [link.state() for link in self.es]
        e2 = states[-1]
        k = nearest_enemy(f.x, f.y, states[0].x, states[0].y, e2.x, e2.y, len(states))
        return states[int(k)]

    def ending_now(self) -> Ending:
        """The ending the picture shows now against every enemy (COLLISION > OUT > GOAL); an
        ending found inside the gap before it (:meth:`judge_fresh`) comes first."""
        if self._swept is not None:
            return self._swept[0]
        f, e = self.f.state(), self.e.state()
        if len(self.es) == 1:
            return Ending(check_ending(f.x, f.y, e.x, e.y, self.s))
        e2 = self.es[-1].state()
        return Ending(check_ending2(f.x, f.y, e.x, e.y, e2.x, e2.y, len(self.es), self.s))

    def start_freshness(self) -> None:
        """The decision phase begins: each enemy's clock against f's by the clocks' offset
        over the recent arrivals (groundstation/gap_sweep.py ``clock_offset``)."""
        self._swept = None
        for fr, link in zip(self.freshes, self.es, strict=True):
            fr.start(self.f.tel, link.tel, clock_offset(self.f.tel.clock_log, link.tel.clock_log))

    def judge_fresh(self) -> bool:
        """Whether every enemy's picture with f's may be judged on this sample (each
        :class:`Freshness` checked; StalePictureError: ABORT). When the gap since the last
        judged sample is longer than the picture's ``max_age`` and a boundary is near, every
        position sample inside it is judged first (groundstation/gap_sweep.py): the first
        ending there is the episode's (:meth:`ending_now`)."""
        f = self.f.state()
        freshes = self.freshes
        oks = [
            fr.check(self.f.tel, link.tel, f, link.state(), commit=False)
            for fr, link in zip(freshes, self.es, strict=True)
        ]
        if not all(oks):
            return False
        t0 = freshes[0].judged_at
        if (
            t0 is not None
            and f.time - t0 > freshes[0].max_age
            and any(fr.near_now for fr in freshes)
        ):
            found = self._sweep(t0, f.time)
            if self._swept is None:  # the first one found is the episode's
                self._swept = found
        for fr in freshes:
            fr.commit(f.time)
        return True

    def _sweep(self, t0: float, t1: float) -> tuple[Ending, float] | None:
        """The first ending in the gap (t0, t1] of f's clock (autopilot s) on the tracks.

        Raises:
            StalePictureError: a vehicle's track has a hole longer than ``MAX_HOLE_S`` in it.
        """
        tracks = [self.f.tel.track, *(link.tel.track for link in self.es)]
        offsets = [0.0, *(fr.offset for fr in self.freshes)]
        limit = MAX_HOLE_S
        for link, track, off in zip([self.f, *self.es], tracks, offsets, strict=True):
            newest = track[-1][0] + off if track else t0
            hole = largest_hole(track, t0 - off, min(t1, newest) - off)
            if hole > limit:
                raise StalePictureError(
                    f"{link.settings.name}'s positions have a hole of {hole:.2f} s of autopilot"
                    f" time (more than {limit:g} s) in a gap near an ending's boundary: the"
                    " ending cannot be told"
                )
        return first_ending(tracks[0], tracks[1:], offsets[1:], t0, t1, self.s)

    # -- the second enemy's loiter -----------------------------------------------------------

    async def _place_e2(self, entry: tuple[float, ...]) -> None:
        """Before the loiter wait: e2's loiter mission on the side of its drawn edge."""
        if len(self.es) < 2 or len(entry) < 11:
            return
        link = self.es[1]
        centre = e2_loiter(self.s, entry[7] > 0.5 * self.s.width)
        if self.loiters.get(id(link)) == centre:
            return
        self.loiters[id(link)] = centre
        self._enter(
            Phase.MISSION_LOITER, f"{link.settings.name} to its loiter at {centre[0]:.0f} m"
        )
        await link.upload_loiter(centre[0], centre[1], self.s.height, self.s.loiter_radius)
        await link.start_mission()

    # -- matched departures of every UAV -----------------------------------------------------

    async def _matched_departures_n(self, entry: tuple[float, ...]) -> float:
        """Matched entries with two enemies: ``entry`` is f's and e's sample_entry, then e2's
        sample_entry_e2; returns e's speed (e2's is its drawn one, :meth:`start_enemies`)."""
        s, cfg = self.s, self.settings
        fx, fy, _, ex, ey, _, e_speed, x2, y2, _, v2 = entry
        lead = fy - (s.length - ey)  # > 0: f is this far inside when e enters, < 0: e is
        e2 = self.es[1]
        routes = {
            id(self.f): (EntryRoute((fx, 0.0), (s.goal_f_x, s.goal_f_y)), s.f_speed),
            id(self.e): (EntryRoute((ex, s.length), (s.goal_e_x, s.goal_e_y)), e_speed),
            id(e2): (EntryRoute((x2, y2), e2_goal(s, x2, y2)), v2),
        }
        self._enter(
            Phase.OFFBOARD,
            f"entries f ({fx:.0f}, 0) e ({ex:.0f}, {s.length:.0f}) {e2.settings.name} "
            f"({x2:.0f}, {y2:.0f}) m, lead {lead:+.0f} m",
        )
        streams = {id(self.f): self.stream_f, id(self.e): self.stream_e, id(e2): self.streams_e[1]}
        for link in (self.f, self.e, e2):
            route, speed = routes[id(link)]
            streams[id(link)].start(self._via_entry(speed, route))
        self._routes = {k: r for k, (r, _) in routes.items()}
        self._drawn = {id(self.f): (fx, fy), id(self.e): (ex, ey), id(e2): (x2, y2)}
        if self._episode is not None:
            self._episode.drawn = {
                link.settings.name: self._drawn[id(link)] for link in (self.f, self.e, e2)
            }
        first = self.f if lead >= 0 else self.e
        v_first = routes[id(first)][1]
        gap = abs(lead) / v_first  # s the second of f and e arrives after the first; e2 with it
        due = {id(first): 0.0}
        for link in (self.f, self.e, e2):
            due.setdefault(id(link), gap)

        def late(link: VehicleLink) -> float:  # estimated arrival minus due arrival, s
            route, speed = routes[id(link)]
            return route.eta(link.state(), speed) - due[id(link)]

        await self._until(
            lambda: all(st.sent >= 3 for st in streams.values()), "setpoint streams of the UAVs"
        )
        links = [self.f, self.e, e2]
        pacer = max(links, key=late)  # the furthest behind its arrival leaves first
        await self._depart(pacer, streams[id(pacer)], (pacer.tel.time or 0.0) + cfg.offboard_warmup)
        waiting = [lk for lk in links if lk is not pacer]
        while waiting:
            await self._until(
                lambda: (
                    self._inside(pacer.state())
                    or any(late(lk) >= late(pacer) - 0.5 for lk in waiting)
                ),
                "timing of the departures",
            )
            go = [
                lk for lk in waiting if self._inside(pacer.state()) or late(lk) >= late(pacer) - 0.5
            ]
            for link in go:
                await self._depart(link, streams[id(link)], link.tel.time or 0.0)
                waiting.remove(link)
        return e_speed

    # -- the decision phase ------------------------------------------------------------------

    def start_enemies(self, e_speed: float, e_heading: float) -> None:
        """At the decision phase's start: each enemy's desired attitude (e: ``e_speed``,
        ``e_heading`` as the caller set it; e2 …: its drawn speed, heading to its goal)."""
        s = self.s
        self.des_e = [DesiredAttitude(e_speed, e_heading, s.height)]
        for k, link in enumerate(self.es[1:], start=1):
            st = link.state()
            entry = self._episode.entry if self._episode is not None else None
            speed = float(entry[10]) if entry is not None and len(entry) >= 11 else s.f_speed
            x, y = self._drawn.get(id(link), (st.x, st.y))
            gx, gy = e2_goal(s, x, y)
            d = DesiredAttitude(speed, bearing(st.x, st.y, gx, gy), s.height)
            self.des_e.append(d)
            self.streams_e[k].desired = lambda _st, d=d: d

    def _enemies_decide(self) -> Ending:
        """Every enemy's decision after f's (:func:`agent.decision.enemy_decision`, draws from
        the agent's policy stream), each new desired attitude streamed as its setpoint;
        COLLISION when an enemy's attack hit f (the enemies after it do not decide)."""
        s = self.s
        agent = getattr(self, "agent", None)
        if (not s.enemy_attack and s.enemy_mode != ENEMY_PURSUIT) or agent is None:
            return Ending.NONE  # enemy_decision would change nothing and draw nothing
        f = self.f.state()
        for k, link in enumerate(self.es):
            e, d = link.state(), self.des_e[k]
            speed, heading, ending = enemy_decision(
                e.x, e.y, d.speed, d.heading, f.x, f.y, s, agent.rng
            )
            new = DesiredAttitude(float(speed), float(heading), d.height)
            self.des_e[k] = new
            self.streams_e[k].desired = lambda _st, d=new: d
            if ending:
                return Ending(ending)
        return Ending.NONE
