"""The episode state machine of the paper (Sec. 5.2) over two MAVLink autopilots.

Phases (each transition is logged with f's autopilot time):

1. ``MISSION_LOITER`` — both UAVs in AUTO.MISSION on a NAV_LOITER_UNLIM item at their loiter
   points, until both are on their circles.
2. ``OFFBOARD`` — after its random entry delay each UAV streams "simple-fly" attitude setpoints
   (heading to its own goal, speed and height kept) for ``offboard_warmup`` s of autopilot time,
   then switches to OFFBOARD (PX4 wants > 2 Hz for > 1 s first).
3. ``DECIDE`` — once both are inside the region the episode starts: f's
   :class:`agent.episode.EpisodeAgent` decides every ``decision_period`` s of autopilot time and
   the translator (:mod:`groundstation.translator`) streams its setpoints; e keeps simple-fly at
   the constant desired heading it had at the start. Endings are checked on every sample.
4. ``END`` — both back to AUTO.MISSION (MAVSDK's offboard stop passes through AUTO.LOITER).
5. ``RETURN`` — until both are on their loiter circles again.

Every wait is measured in autopilot time (``phase_timeout``) inside a wall-clock watchdog
scaled by the expected speed factor; a silent link for ``link_timeout`` wall s aborts the
episode (:class:`LinkLostError`), which is then marked LINK_LOST and not counted in results.

A user policy that fails a decision (:class:`agent.user_policy.PolicyFaultError`: it raised,
answered no action, or ran over its wall-time budget) ends the episode as ABORT, not counted,
with the fault's one line as the transition's detail, after both vehicles are told to hold
(:meth:`GroundStation.hold_both`).

Not counted either (ABORT, the reason in the transition's detail; issue 13, item 4): a state no
aircraft can reach (:class:`~groundstation.link_types.ImplausibleStateError`, from each link's
:class:`~groundstation.trust.StateCheck`), and a matched entry that put a UAV more than
``entry_tolerance`` m from its drawn starting point (:class:`EntryError`): such an episode
would not start from the state the MDP drew.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable, Sequence

import numpy as np

from agent.episode import EpisodeAgent, EpisodeStats
from agent.mdp import Ending, Scenario, bearing
from agent.user_policy import PolicyFaultError
from common.gc_pauses import freeze_heap
from common.types import DesiredAttitude, VehicleState
from groundstation.enemies import Enemies, e2_loiter
from groundstation.entry_route import EntryRoute
from groundstation.episode_types import (
    EntryError,
    FailsafeError,
    LinkLostError,
    Phase,
    StationSettings,
    Transition,
    WireEpisode,
    draw_entry,
)
from groundstation.freshness import Freshness
from groundstation.guidance import GuidanceParams
from groundstation.link_types import LinkError
from groundstation.takeoff_wait import launched
from groundstation.translator import SetpointStream
from groundstation.vehicle_link import VehicleLink


class GroundStation(Enemies):
    """Flies episodes with f and e (and ``enemies``: e2, …) through their links (its waits:
    :class:`~groundstation.link_watch.LinkWatch`, its enemies after e:
    :class:`~groundstation.enemies.Enemies`)."""

    def __init__(
        self,
        scenario: Scenario,
        f: VehicleLink,
        e: VehicleLink,
        *,
        guidance_f: GuidanceParams,
        guidance_e: GuidanceParams,
        settings: StationSettings,
        rng: np.random.Generator,
        log: Callable[[Transition], None] | None = None,
        observer: Callable[[str, GroundStation], None] | None = None,
        enemies: Sequence[VehicleLink] = (),
    ) -> None:
        if len(enemies) + 1 != scenario.n_enemies:
            raise ValueError(
                f"the scenario has {scenario.n_enemies} enemies, the station got "
                f"{len(enemies) + 1} enemy links"
            )
        self.s, self.f, self.e, self.settings, self.rng = scenario, f, e, settings, rng
        # live views (harness/flight/live_view.py): called in the loop with "phase" after each
        # transition and "sample" on each of f's telemetry samples; must return at once
        self.observer = observer
        self.agent: EpisodeAgent | None = None  # the episode's decision module (observers read)
        self.stream_f = SetpointStream(f, guidance_f, settings.setpoint_rate)
        self.stream_e = SetpointStream(e, guidance_e, settings.setpoint_rate)
        self._more = list(enemies)  # e2 …: links, streams, loiters (groundstation/enemies.py)
        self._more_streams = [
            SetpointStream(link, guidance_e, settings.setpoint_rate) for link in enemies
        ]
        # e2: its North loiter until an entry from the South moves it
        self.loiters = {id(link): e2_loiter(scenario, True) for link in enemies}
        self.des_e: list[DesiredAttitude] = []
        self.log = log
        self.transitions: list[Transition] = []

        self._reboots: dict[int, int] = {}
        self._routes: dict[int, EntryRoute] = {}  # matched entries: each UAV's way in
        self._drawn: dict[int, tuple[float, float]] = {}  # matched entries: drawn start (x, y)
        top = max(scenario.speed_max, scenario.enemy_speed_max, scenario.f_speed)
        for link in self.links:  # what "impossible" means: 3 × the fastest airspeed flown
            link.check.configure(max_airspeed=top, speed_factor=settings.speed_factor)
        self._episode: WireEpisode | None = None
        age, wall = settings.max_picture_age, settings.max_defer_wall
        self.fresh = Freshness(scenario, age, max_defer_wall=wall)  # can the ending be told?
        self._more_fresh = [Freshness(scenario, age, max_defer_wall=wall) for _ in enemies]
        self._next_entry: tuple[float, ...] | None = None

    # -- helpers -----------------------------------------------------------------------------

    def _enter(self, phase: Phase, detail: str = "") -> None:
        tr = Transition(self.f.tel.time or 0.0, time.monotonic(), phase, detail)
        self.transitions.append(tr)
        if self._episode is not None:
            self._episode.transitions.append(tr)
        if self.log is not None:
            self.log(tr)
        if self.observer is not None:
            self.observer("phase", self)

    def _on_circle(self, link: VehicleLink, cx: float, cy: float) -> bool:
        if link.tel.mode != "MISSION" or not link.tel.complete:
            return False
        st = link.state()
        r = self.s.loiter_radius
        return abs(math.hypot(st.x - cx, st.y - cy) - r) <= self.settings.loiter_tolerance * r

    def _both_on_circles(self) -> bool:
        """Every vehicle on its loiter circle (f and e: the paper's two)."""
        return all(self._on_circle(link, *self._loiter_of(link)) for link in self.links)

    def _entered(self, link: VehicleLink) -> bool:
        """Inside the region — through its entry gate when the entry is matched."""
        route = self._routes.get(id(link))
        return self._inside(link.state()) and (route is None or route.on_final)

    def _inside(self, st: VehicleState) -> bool:
        return 0.0 <= st.x <= self.s.width and 0.0 <= st.y <= self.s.length

    def _simple_fly(
        self, link: VehicleLink, speed: float, gx: float, gy: float
    ) -> Callable[[VehicleState], DesiredAttitude]:
        h = self.s.height
        return lambda st: DesiredAttitude(speed, bearing(st.x, st.y, gx, gy), h)

    # -- setup -------------------------------------------------------------------------------

    async def setup(self) -> None:
        """Loiter missions uploaded, both armed, in the air and in AUTO.MISSION on circles."""
        self._enter(Phase.SETUP)
        s = self.s
        for link in self.links:
            await link.set_rates(self.settings.telemetry_rate)
            await link.wait_telemetry(30.0)
            # what came before the picture was complete (an estimator still converging, a
            # vehicle just restarted) is the baseline, not a jump; the check logged it
            link.check.take_violation()
        for link in self.links:
            x, y = self._loiter_of(link)
            await link.upload_loiter(x, y, s.height, s.loiter_radius)
        # From the arming to the loiter circles no decision is made: what PX4's estimator does
        # meanwhile (GPS fusion, a launch detected, a failed catapult launch the HIL simulator's
        # crew retried on the rail — a position step once its GPS is fused again, 7 s of
        # simulation later: EKF2's reset_timeout_max) is logged by the check (trust.py), not
        # raised; the picture once on the circles is the baseline. Seen: a 304 m step in 3.6 s
        # through real PX4 v1.16 SITL on a loaded machine, 201-206 m in 1.1 s after a failed
        # PX4 v1.17 launch, after the takeoff wait had ended (CI, stop 35).
        self._launching = True
        try:
            await self._launch_all()
            await self.return_to_loiter()
        finally:
            self._launching = False
            for link in self.links:
                link.check.take_violation()

    async def _launch_all(self) -> None:
        """Every vehicle armed, launched and in AUTO.MISSION (setup's part after the uploads)."""
        for link in self.links:
            if not link.tel.armed and not link.tel.in_air:
                # what this PX4 line needs before a takeoff (v1.17: a TECS reset in MANUAL;
                # groundstation/px4_lines.py), the same call for every line
                await link.prepare_takeoff()
            if not link.tel.armed:
                await link.arm()
            if not link.tel.in_air:
                await link.takeoff()
                await self._until(launched(link), f"takeoff of {link.settings.name}")
            await link.start_mission()

    async def return_to_loiter(self, why: str = "") -> None:
        """Every vehicle to AUTO.MISSION and onto its loiter circle (``why``: the transition's
        detail)."""
        for link in self.links:
            if link.tel.mode != "MISSION":
                await link.start_mission()
        self._enter(Phase.RETURN, why)
        await self._until(
            self._both_on_circles, "return to the loiter circles", on_sample=self._mission_watch()
        )

    # -- one episode -------------------------------------------------------------------------

    async def run_episode(
        self, agent: EpisodeAgent, entry: tuple[float, ...] | None = None
    ) -> WireEpisode:
        """The paper's episode process once; LINK_LOST / ABORT endings are truncated.

        ``entry``: the episode's start from :func:`draw_entry` (None: drawn from the station's
        rng when the departures begin, as before).
        """
        # the last episode's objects are garbage now, the vehicles on their loiter circles:
        # collect once and freeze the rest, so no full collection pauses this episode's
        # decisions (common/gc_pauses.py: at K = 100 a pause of the old heap dropped MAVSDK's
        # telemetry callbacks and aborted episodes)
        freeze_heap()
        ep = self._episode = WireEpisode(EpisodeStats(), entry=entry)
        self._next_entry = entry
        self.agent = agent
        try:
            await self._fly(agent, ep)
        except PolicyFaultError as exc:  # the user's policy failed a decision: hold, abort
            stats = getattr(agent, "stats", None)  # set by agent.start, where a fault can be
            if isinstance(stats, EpisodeStats):
                stats.sim_time = (self.f.tel.time or 0.0) - ep.start_time
                ep.stats = stats  # the decisions made so far
            ep.stats.ending = Ending.ABORT
            ep.policy_fault = str(exc)
            self._enter(Phase.ABORT, str(exc))
            await self.hold_both()
            self._mode_snapshot(ep, "hold")
        except LinkLostError as exc:
            ep.stats.ending = Ending.LINK_LOST
            self._enter(Phase.ABORT, str(exc))
        except LinkError as exc:  # a phase timed out, or a command failed after its retries
            ep.stats.ending = Ending.ABORT
            self._enter(Phase.ABORT, str(exc))
        finally:
            try:  # every stream stops even when a Ctrl-C lands in the first stop
                await self.stream_f.stop()
            finally:
                try:
                    await self.stream_e.stop()
                finally:
                    try:
                        for stream in self.streams_e[1:]:
                            await stream.stop()
                    finally:
                        self._episode = None
        return ep

    HOLD_TIMEOUT_S = 5.0
    """Wall s each vehicle gets to accept Hold after a policy fault."""

    async def hold_both(self) -> None:
        """Both vehicles to Hold (AUTO.LOITER) now: the setpoint streams stop, a vehicle in
        OFFBOARD leaves it (MAVSDK's offboard stop commands Hold), any other is commanded Hold.
        A vehicle that does not accept within :attr:`HOLD_TIMEOUT_S` is logged (phase ABORT)
        and the other still gets its command."""
        for stream in self.streams:
            await stream.stop()
        for link in self.links:
            try:
                async with asyncio.timeout(self.HOLD_TIMEOUT_S):
                    if link.tel.mode == "OFFBOARD":
                        await link.stop_offboard()
                    else:
                        await link.hold()
            except Exception as exc:  # best effort: log it, go on with the other vehicle
                self._enter(
                    Phase.ABORT,
                    f"{link.where()}: could not command Hold: {type(exc).__name__}: {exc}",
                )
        try:  # both out of OFFBOARD, as their telemetry shows (the modes the episode records)
            await self._until(
                lambda: all(link.tel.mode != "OFFBOARD" for link in self.links),
                "both vehicles out of OFFBOARD",
                timeout=self.HOLD_TIMEOUT_S * self.settings.speed_factor,
            )
        except LinkError as exc:
            self._enter(Phase.ABORT, str(exc))

    def _mode_snapshot(self, ep: WireEpisode, phase: str) -> None:
        ep.modes += [("f", phase, self.f.tel.mode), ("e", phase, self.e.tel.mode)]
        ep.modes += [(link.settings.name, phase, link.tel.mode) for link in self.es[1:]]

    async def _fly(self, agent: EpisodeAgent, ep: WireEpisode) -> None:
        cfg = self.settings
        self._enter(Phase.MISSION_LOITER)
        entry = self._next_entry
        if len(self.es) > 1:  # e2 loiters on the side of its drawn edge: the entry first
            entry = entry or draw_entry(self.rng, self.s, cfg.entry)
            await self._place_e2(entry)
        await self._until(self._both_on_circles, "mission loiter")
        self._mode_snapshot(ep, "mission_loiter")
        if entry is None:
            entry = draw_entry(self.rng, self.s, cfg.entry)
        ep.entry = entry
        e_speed = await self._approach(ep, entry)
        await self._decide(agent, ep, e_speed)
        swept = self._swept
        self._enter(
            Phase.END,
            ep.stats.ending.name.lower()
            + (f" (in a deferred gap, at f's clock {swept[1]:.2f} s)" if swept else ""),
        )
        await self._out_of_offboard_to_loiter()
        self._mode_snapshot(ep, "return")

    async def _approach(self, ep: WireEpisode, entry: tuple[float, ...]) -> float:
        """The departures until both UAVs are inside the region; returns e's speed, m/s.

        A matched entry that misses its draw by more than ``entry_tolerance``
        (:meth:`_check_entry`) is flown again: both UAVs back to their loiter circles, the
        same draw, up to ``entry_attempts`` approaches (a go-around, as a pilot who is not
        where the approach needs him goes around rather than lands). The episode has not begun
        (its decision phase starts after the approach), so nothing of the MDP is drawn or seen
        twice; the last miss is an :class:`EntryError` (ABORT, not counted), as before.
        """
        cfg = self.settings
        attempts = max(1, cfg.entry_attempts)
        for attempt in range(1, attempts + 1):
            if cfg.entry == "matched" and len(self.es) > 1:
                e_speed = await self._matched_departures_n(entry)
            elif cfg.entry == "matched":
                e_speed = await self._matched_departures(entry)
            else:
                e_speed = await self._loiter_departures(entry)
            self._mode_snapshot(ep, "offboard")
            await self._until(
                lambda: all(self._entered(link) for link in self.links),
                "both UAVs inside the region",
            )
            try:
                self._check_entry()
                return e_speed
            except EntryError as exc:
                if attempt == attempts:
                    raise
                await self._go_around(f"{exc}: go-around, approach {attempt + 1} of {attempts}")
        raise AssertionError("unreachable")  # the loop returns or raises

    async def _out_of_offboard_to_loiter(self, why: str = "") -> None:
        """Every stream stopped, every UAV out of OFFBOARD into AUTO.MISSION and back on its
        loiter circle (after an episode's END, and in a go-around; ``why``: RETURN's detail)."""
        for stream in self.streams:
            await stream.stop()
        for link in self.links:
            await link.stop_offboard()
            await link.start_mission()
        await self.return_to_loiter(why)

    async def _go_around(self, why: str) -> None:
        """After a missed entry: back on the loiter circles, then the next approach's loiter."""
        await self._out_of_offboard_to_loiter(why)
        self._enter(Phase.MISSION_LOITER)
        await self._until(self._both_on_circles, "mission loiter")

    def entry_offsets(self) -> dict[str, float]:
        """Each UAV's distance (m) from its drawn start state now (matched entries only)."""
        out = {}
        for link in self.links:
            drawn = self._drawn.get(id(link))
            if drawn is not None:
                st = link.state()
                out[link.settings.name] = math.hypot(st.x - drawn[0], st.y - drawn[1])
        return out

    def _check_entry(self) -> None:
        """EntryError unless both UAVs are within ``entry_tolerance`` m of their drawn start.

        The drawn start is :func:`agent.mdp.sample_entry`'s: the UAV that enters second on
        its edge, the first ``|lead|`` m inside, so this checks the lateral entry point and
        the lead together. "loiter" entries draw no start state and are not checked.
        """
        tol = self.settings.entry_tolerance
        for name, d in self.entry_offsets().items():
            if d > tol:
                raise EntryError(
                    f"{name} entered {d:.0f} m from the drawn entry (tolerance {tol:g} m)"
                )

    async def _loiter_departures(self, entry: tuple[float, ...]) -> float:
        """Entry as the paper's loiter phase gives it: a random departure delay (±max s)."""
        s, cfg = self.s, self.settings
        self._routes, self._drawn = {}, {}
        u_delay, u_speed = entry
        delay = cfg.entry_delay_max * (2.0 * u_delay - 1.0)
        e_speed = s.enemy_speed_min + (s.enemy_speed_max - s.enemy_speed_min) * u_speed
        first, second = (self.f, self.e) if delay >= 0 else (self.e, self.f)
        self._enter(Phase.OFFBOARD, f"{second.settings.name} departs {abs(delay):.1f} s later")
        self.stream_f.start(self._simple_fly(self.f, s.f_speed, s.goal_f_x, s.goal_f_y))
        self.stream_e.start(self._simple_fly(self.e, e_speed, s.goal_e_x, s.goal_e_y))
        streams = {id(self.f): self.stream_f, id(self.e): self.stream_e}
        # both streams warm up together; the second UAV leaves |delay| s after the first
        warm = cfg.offboard_warmup
        t_first, t_second = (first.tel.time or 0.0) + warm, (second.tel.time or 0.0) + warm
        await self._depart(first, streams[id(first)], t_first)
        await self._depart(second, streams[id(second)], t_second + abs(delay))
        return e_speed

    async def _matched_departures(self, entry: tuple[float, ...]) -> float:
        """Entry as in-process: the MDP's own randomisation (:func:`agent.mdp.sample_entry`).

        Each UAV flies from its loiter circle to its drawn entry point on its edge, then
        toward its goal; the second leaves its loiter when its estimated arrival puts it
        ``|lead|`` m behind the first, so the episode starts with the drawn lead.
        """
        s, cfg = self.s, self.settings
        fx, fy, _, ex, ey, _, e_speed = entry
        lead = fy - (s.length - ey)  # > 0: f is this far inside when e enters, < 0: e is
        entry_f, entry_e = (fx, 0.0), (ex, s.length)
        self._enter(
            Phase.OFFBOARD,
            f"entries f ({fx:.0f}, 0) e ({ex:.0f}, {s.length:.0f}) m, lead {lead:+.0f} m",
        )
        goal_f, goal_e = (s.goal_f_x, s.goal_f_y), (s.goal_e_x, s.goal_e_y)
        route_f, route_e = EntryRoute(entry_f, goal_f), EntryRoute(entry_e, goal_e)
        self.stream_f.start(self._via_entry(s.f_speed, route_f))
        self.stream_e.start(self._via_entry(e_speed, route_e))
        self._routes = {id(self.f): route_f, id(self.e): route_e}
        self._drawn = {id(self.f): (fx, fy), id(self.e): (ex, ey)}
        if self._episode is not None:
            self._episode.drawn = {self.f.settings.name: (fx, fy), self.e.settings.name: (ex, ey)}
        first, second = (self.f, self.e) if lead >= 0 else (self.e, self.f)
        routes = {id(self.f): (route_f, s.f_speed), id(self.e): (route_e, e_speed)}
        streams = {id(self.f): self.stream_f, id(self.e): self.stream_e}
        await self._depart(first, streams[id(first)], (first.tel.time or 0.0) + cfg.offboard_warmup)
        (r1, v1), (r2, v2) = routes[id(first)], routes[id(second)]
        gap = abs(lead) / v1  # s the second must arrive after the first

        def second_due() -> bool:
            return r2.eta(second.state(), v2) >= r1.eta(first.state(), v1) + gap - 0.5

        await self._until(
            lambda: second_due() or self._inside(first.state()), "timing of the second departure"
        )
        await self._depart(second, streams[id(second)], (second.tel.time or 0.0))
        return e_speed

    def _via_entry(
        self, speed: float, route: EntryRoute
    ) -> Callable[[VehicleState], DesiredAttitude]:
        h = self.s.height

        def desired(st: VehicleState) -> DesiredAttitude:
            x, y = route.target(st, self._inside(st))
            return DesiredAttitude(speed, bearing(st.x, st.y, x, y), h)

        return desired

    async def _depart(self, link: VehicleLink, stream: SetpointStream, at: float) -> None:
        """Switch ``link`` to OFFBOARD once its clock reaches ``at`` and its setpoint stream has
        run for ``offboard_warmup`` s of autopilot time (PX4 wants > 1 s of > 2 Hz before the
        switch: asking earlier is refused and costs the retries)."""
        warm = self.settings.offboard_warmup

        def ready() -> bool:
            t = link.tel.time or 0.0
            first = stream.first_time
            return first is not None and stream.sent >= 3 and t >= max(at, first + warm)

        await self._until(ready, f"departure of {link.settings.name}")
        await link.start_offboard()
        await self._until(lambda: link.tel.mode == "OFFBOARD", f"OFFBOARD of {link.settings.name}")

    async def _decide(self, agent: EpisodeAgent, ep: WireEpisode, e_speed: float) -> None:
        s, period = self.s, self.settings.decision_period
        f0, e0 = self.f.state(), self.e.state()
        off = "".join(f", {k} {d:.0f} m" for k, d in self.entry_offsets().items())
        self._enter(
            Phase.DECIDE,
            f"f ({f0.x:.0f}, {f0.y:.0f}) e ({e0.x:.0f}, {e0.y:.0f}) m"
            + (f"; from the drawn entry{off}" if off else ""),
        )
        self._mode_snapshot(ep, "decide")
        ep.start_time = f0.time
        self.start_freshness()
        e_heading = bearing(e0.x, e0.y, s.goal_e_x, s.goal_e_y)  # constant from now on
        self.stream_e.desired = lambda st: DesiredAttitude(e_speed, e_heading, s.height)
        self.start_enemies(e_speed, e_heading)  # e2 …: straight to their goals
        des_f = agent.start(f0, self.nearest(), DesiredAttitude(s.f_speed, f0.heading, s.height))
        self.stream_f.desired = lambda st: des_f
        t_next = f0.time
        while True:
            ending = agent.attack_ending()
            t_next += period
            if ending == Ending.NONE:  # the enemies' decisions (pursuit, attack) after f's
                ending = self._enemies_decide()
            if ending == Ending.NONE:
                ending = await self._fly_until(t_next)
            f, e = self.f.state(), self.nearest()
            if ending == Ending.NONE:
                ep.decision_lateness.append(f.time - t_next)
            ending, des = agent.finish_step(f, e, ending, des_f)
            if ending != Ending.NONE:  # an ending found inside a deferred gap: its own time
                t_end = self._swept[1] if self._swept and ending == self._swept[0] else f.time
                agent.stats.sim_time = t_end - ep.start_time
                ep.stats = agent.stats
                return
            des_f = des
            self.stream_f.desired = lambda st, d=des: d

    async def _fly_until(self, t_end: float) -> Ending:
        """Fly until f's autopilot time reaches ``t_end``; the first ending seen on a sample."""
        seen = Ending.NONE

        def watch() -> None:
            nonlocal seen
            for link in self.links:
                if link.tel.mode != "OFFBOARD":  # an autopilot failsafe took over
                    raise FailsafeError(
                        f"{link.where()}: left OFFBOARD for {link.tel.mode} during the episode"
                    )
            # too old a picture near a boundary: wait (StalePictureError: ABORT)
            if seen == Ending.NONE and self.judge_fresh():
                seen = self.ending_now()  # against every enemy

        await self._until(
            lambda: seen != Ending.NONE or (self.f.tel.time or 0.0) >= t_end,
            "decision period",
            on_sample=watch,
            also=self.es,  # an enemy's sample can end a deferral (e's clock caught up)
        )
        return seen
