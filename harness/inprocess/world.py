"""The in-process world: two vehicle models, the guidance law and f's decision module.

Works with any :class:`sim_bridge.vehicle.Vehicle` (kinematic or JSBSim). Per decision period
(``decision_period`` s) it flies ``decision_period / control_period`` control sub-steps; at each
one the guidance law turns the UAVs' desired attitudes into attitude setpoints, the models
advance ``control_period`` s (f, then each enemy), and endings are checked (COLLISION with any
enemy > OUT > GOAL). In the paper's scenario the enemy flies "simple-fly": constant desired speed
and heading toward G_e, drawn at entry; the variants of docs/scenarios.md add a second enemy
(``extra_enemies``) and enemies that decide at every decision
(:func:`agent.decision.enemy_decision`: pursuit, attacks). f's agent sees the nearest enemy.

Randomness: four Generators, spawned from one seed (:func:`spawn_streams`): entry, f's model,
e's model (every enemy's, in turn), the policy (f's draws, then the enemies' attacks). The compiled
loop in :mod:`harness.inprocess.fastloop` draws from the same four in the same order.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from agent.decision import enemy_decision
from agent.episode import EpisodeAgent, EpisodeStats
from agent.mdp import (
    ENEMY_PURSUIT,
    Ending,
    Scenario,
    check_ending,
    nearest_enemy,
    sample_entry,
    sample_entry_e2,
)
from agent.user_policy import PolicyFaultError
from common.types import DesiredAttitude, VehicleState
from groundstation.guidance import GuidanceParams, attitude_setpoint, guide_function
from harness.inprocess.fastloop import fly_period
from sim_bridge.kinematic import KinematicVehicle
from sim_bridge.vehicle import Vehicle


@dataclass
class Streams:
    """The four random streams of a run."""

    entry: np.random.Generator
    f: np.random.Generator
    e: np.random.Generator
    policy: np.random.Generator


TRAIN, EVALUATE = 0, 1  # purposes: learning and testing draw from unrelated streams


def spawn_streams(seed: int, purpose: int = TRAIN) -> Streams:
    """Independent streams for every consumer from one seed and purpose (SeedSequence.spawn).

    Every policy tested with the same seed meets the same entries (common random numbers).
    """
    ss = np.random.SeedSequence([seed, purpose])
    entry, f, e, policy = (np.random.default_rng(s) for s in ss.spawn(4))
    return Streams(entry, f, e, policy)


@dataclass
class Track:
    """Positions of the UAVs at every control sub-step (m, X North / Y East); ``e2`` the
    second enemy's (empty with one enemy)."""

    f: list[tuple[float, float]] = field(default_factory=list)
    e: list[tuple[float, float]] = field(default_factory=list)
    e2: list[tuple[float, float]] = field(default_factory=list)


class World:
    """f and e in one process, flown by the shared guidance law."""

    def __init__(
        self,
        scenario: Scenario,
        f: Vehicle,
        e: Vehicle,
        streams: Streams,
        *,
        guidance_f: GuidanceParams,
        guidance_e: GuidanceParams,
        decision_period: float,
        control_period: float,
        extra_enemies: Sequence[Vehicle] = (),
    ) -> None:
        n = decision_period / control_period
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError("decision_period must be a whole multiple of control_period")
        if 1 + len(extra_enemies) != scenario.n_enemies:
            raise ValueError(
                f"the scenario has {scenario.n_enemies} enemies, the world got "
                f"{1 + len(extra_enemies)} enemy models"
            )
        self.scenario, self.f, self.e, self.streams = scenario, f, e, streams
        self.enemies: list[Vehicle] = [e, *extra_enemies]
        self.des_e: list[DesiredAttitude] = []  # the enemies' desired attitudes (reset, decide)
        self.guidance_f, self.guidance_e = guidance_f, guidance_e
        self.n_control, self.control_period = round(n), control_period
        # Plain-Python twins of the compiled guidance law and ending check, bit for bit the
        # same (tests/test_kinematic_guidance.py, tests/test_fastloop.py): from a Python loop
        # the compiled ones cost microseconds per call in typing their tuple arguments.
        self._guide_f = guide_function(guidance_f)
        self._guide_e = guide_function(guidance_e)
        self._check_ending = getattr(check_ending, "py_func", check_ending)
        self._nearest = getattr(nearest_enemy, "py_func", nearest_enemy)
        # Models with step_guided (JSBSim) take the law and the desired attitude in one call:
        # the same law on the same arguments, without the setpoint tuple between (bit for bit)
        self._law = getattr(attitude_setpoint, "py_func", attitude_setpoint)
        self._guided = all(hasattr(v, "step_guided") for v in (f, *self.enemies))
        self.last_fault: str | None = None  # the last episode's policy fault (run_episode)

    def reset(self) -> tuple[VehicleState, VehicleState, DesiredAttitude, DesiredAttitude]:
        """Place the UAVs at a random entry; returns f's and the first enemy's states and
        desired attitudes (every enemy's desired attitude is in :attr:`des_e`)."""
        s = self.scenario
        fx, fy, fpsi, ex, ey, epsi, ev = sample_entry(self.streams.entry, s)
        entries = [(ex, ey, epsi, ev)]
        if s.n_enemies > 1:
            entries.append(sample_entry_e2(self.streams.entry, s))
        self.f.reset(x=fx, y=fy, height=s.height, speed=s.f_speed, heading=fpsi, rng=self.streams.f)
        self.des_e = []
        for vehicle, (x, y, heading, speed) in zip(self.enemies, entries, strict=True):
            vehicle.reset(
                x=x, y=y, height=s.height, speed=speed, heading=heading, rng=self.streams.e
            )
            self.des_e.append(DesiredAttitude(speed, heading, s.height))
        return (
            self.f.state(),
            self.e.state(),
            DesiredAttitude(s.f_speed, fpsi, s.height),
            self.des_e[0],
        )

    def nearest(self) -> VehicleState:
        """The state of the enemy nearest to f (the one f's agent observes)."""
        f, states = self.f.state(), [e.state() for e in self.enemies]
        e2 = states[-1]
        k = self._nearest(f.x, f.y, states[0].x, states[0].y, e2.x, e2.y, len(states))
        return states[k]

    def enemies_decide(self) -> Ending:
        """Every enemy's decision in turn (:func:`agent.decision.enemy_decision`, draws from the
        policy stream): updates :attr:`des_e`; Ending.COLLISION when an enemy's attack hit f
        (the enemies after it do not decide), else Ending.NONE."""
        s = self.scenario
        if not s.enemy_attack and s.enemy_mode != ENEMY_PURSUIT:
            return Ending.NONE  # enemy_decision would change nothing and draw nothing
        f = self.f.state()
        for k, vehicle in enumerate(self.enemies):
            e, d = vehicle.state(), self.des_e[k]
            speed, heading, ending = enemy_decision(
                e.x, e.y, d.speed, d.heading, f.x, f.y, self.scenario, self.streams.policy
            )
            self.des_e[k] = DesiredAttitude(float(speed), float(heading), d.height)
            if ending:
                return Ending(ending)
        return Ending.NONE

    def fly(
        self,
        des_f: DesiredAttitude,
        des_e: DesiredAttitude | None = None,
        track: Track | None = None,
    ) -> Ending:
        """Fly one decision period; the first ending seen, or Ending.NONE.

        ``des_e``: the first enemy's desired attitude (None: :attr:`des_e`'s, as the enemies'
        decisions left it); the other enemies fly theirs from :attr:`des_e`."""
        f, dt, scenario = self.f, self.control_period, self.scenario
        guide_f, guide_e, ending_of = self._guide_f, self._guide_e, self._check_ending
        if des_e is not None:
            self.des_e[0] = des_e
        pairs = list(zip(self.enemies, self.des_e, strict=True))
        n = len(pairs)
        last = self.enemies[-1]
        rc2 = scenario.collision_radius * scenario.collision_radius
        guided, law, gf, ge = self._guided, self._law, self.guidance_f, self.guidance_e
        for _ in range(self.n_control):
            if guided:
                f.step_guided(law, gf, des_f, dt)  # type: ignore[attr-defined]
                for e, d in pairs:
                    e.step_guided(law, ge, d, dt)  # type: ignore[attr-defined]
            else:
                f.step(guide_f(des_f, f.state()), dt)
                for e, d in pairs:
                    e.step(guide_e(d, e.state()), dt)
            sf, se, s2 = f.state(), self.e.state(), last.state()
            if track is not None:
                track.f.append((sf.x, sf.y))
                track.e.append((se.x, se.y))
                if n > 1:
                    track.e2.append((s2.x, s2.y))
            # agent.mdp.check_ending2, in Python: a collision with the second enemy first
            if n > 1:
                dx, dy = s2.x - sf.x, s2.y - sf.y
                if dx * dx + dy * dy < rc2:
                    return Ending.COLLISION
            ending = ending_of(sf.x, sf.y, se.x, se.y, scenario)
            if ending:
                return Ending(ending)
        return Ending.NONE

    def run_episode(
        self, agent: EpisodeAgent, track: Track | None = None, *, compiled: bool = False
    ) -> EpisodeStats:
        """One whole episode with ``agent`` deciding for f.

        ``compiled`` (and no ``track``): each period flown by :func:`compiled_fly` when both
        UAVs are kinematic — the same sub-steps, draws and endings as :meth:`fly`, ~5× faster
        (the world loop of a user policy, whose decisions stay in Python).

        A user policy that fails a decision (:class:`agent.user_policy.PolicyFaultError`) ends
        the episode there as ``Ending.ABORT`` (not counted); the fault's one-line message is
        left in :attr:`last_fault` (None after an episode without one).
        """
        self.last_fault = None
        f, _, _, _ = self.reset()
        s = self.scenario
        fast = compiled_fly(self) if compiled and track is None else None
        try:
            des_f = agent.start(f, self.nearest(), DesiredAttitude(s.f_speed, f.heading, s.height))
            while True:
                ending = agent.attack_ending()
                if ending == Ending.NONE:
                    ending = self.enemies_decide()
                if ending == Ending.NONE:
                    ending = fast(des_f, None) if fast is not None else self.fly(des_f, None, track)
                ending, des_f = agent.finish_step(self.f.state(), self.nearest(), ending, des_f)
                if ending != Ending.NONE:
                    return agent.stats
        except PolicyFaultError as exc:
            self.last_fault = str(exc)
            agent.stats.ending = Ending.ABORT
            agent.stats.sim_time = self.f.state().time
            return agent.stats


def compiled_fly(
    w: World,
) -> Callable[[DesiredAttitude, DesiredAttitude | None], Ending] | None:
    """``w.fly`` as one compiled call when both UAVs are kinematic and there is one enemy (else
    None): the same sub-steps, draws and endings (:func:`harness.inprocess.fastloop.
    fly_period`), ~5× faster. ``des_e`` None: the enemy's from ``w.des_e``."""
    if not (isinstance(w.f, KinematicVehicle) and isinstance(w.e, KinematicVehicle)):
        return None
    if len(w.enemies) > 1:
        return None
    f, e, s, n, dt = w.f, w.e, w.scenario, w.n_control, w.control_period

    def fly(des_f: DesiredAttitude, des_e: DesiredAttitude | None = None) -> Ending:
        if des_e is None:
            des_e = w.des_e[0]
        else:
            w.des_e[0] = des_e
        return Ending(
            fly_period(
                f.x,
                f.params,
                w.guidance_f,
                des_f.speed,
                des_f.heading,
                des_f.height,
                e.x,
                e.params,
                w.guidance_e,
                des_e.speed,
                des_e.heading,
                des_e.height,
                n,
                dt,
                f.rng,
                e.rng,
                s,
            )
        )

    return fly
