"""The in-process world: two vehicle models, the guidance law and f's decision module.

Works with any :class:`sim_bridge.vehicle.Vehicle` (kinematic or JSBSim). Per decision period
(``decision_period`` s) it flies ``decision_period / control_period`` control sub-steps; at each
one the guidance law turns both UAVs' desired attitudes into attitude setpoints, both models
advance ``control_period`` s, and endings are checked (COLLISION > OUT > GOAL). The enemy flies
"simple-fly": constant desired speed and heading toward G_e, drawn at entry.

Randomness: four Generators, spawned from one seed (:func:`spawn_streams`): entry, f's model,
e's model, the policy. The compiled loop in :mod:`harness.inprocess.fastloop` draws from the same
four in the same order.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from agent.episode import EpisodeAgent, EpisodeStats
from agent.mdp import Ending, Scenario, check_ending, sample_entry
from agent.user_policy import PolicyFaultError
from common.types import DesiredAttitude, VehicleState
from groundstation.guidance import GuidanceParams, guide_function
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
    """Positions of both UAVs at every control sub-step (m, X North / Y East)."""

    f: list[tuple[float, float]] = field(default_factory=list)
    e: list[tuple[float, float]] = field(default_factory=list)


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
    ) -> None:
        n = decision_period / control_period
        if abs(n - round(n)) > 1e-9 or round(n) < 1:
            raise ValueError("decision_period must be a whole multiple of control_period")
        self.scenario, self.f, self.e, self.streams = scenario, f, e, streams
        self.guidance_f, self.guidance_e = guidance_f, guidance_e
        self.n_control, self.control_period = round(n), control_period
        # Plain-Python twins of the compiled guidance law and ending check, bit for bit the
        # same (tests/test_kinematic_guidance.py, tests/test_fastloop.py): from a Python loop
        # the compiled ones cost microseconds per call in typing their tuple arguments.
        self._guide_f = guide_function(guidance_f)
        self._guide_e = guide_function(guidance_e)
        self._check_ending = getattr(check_ending, "py_func", check_ending)
        self.last_fault: str | None = None  # the last episode's policy fault (run_episode)

    def reset(self) -> tuple[VehicleState, VehicleState, DesiredAttitude, DesiredAttitude]:
        """Place both UAVs at a random entry; returns their states and desired attitudes."""
        s = self.scenario
        fx, fy, fpsi, ex, ey, epsi, ev = sample_entry(self.streams.entry, s)
        self.f.reset(x=fx, y=fy, height=s.height, speed=s.f_speed, heading=fpsi, rng=self.streams.f)
        self.e.reset(x=ex, y=ey, height=s.height, speed=ev, heading=epsi, rng=self.streams.e)
        return (
            self.f.state(),
            self.e.state(),
            DesiredAttitude(s.f_speed, fpsi, s.height),
            DesiredAttitude(ev, epsi, s.height),
        )

    def fly(
        self, des_f: DesiredAttitude, des_e: DesiredAttitude, track: Track | None = None
    ) -> Ending:
        """Fly one decision period; the first ending seen, or Ending.NONE."""
        f, e, dt, scenario = self.f, self.e, self.control_period, self.scenario
        guide_f, guide_e, ending_of = self._guide_f, self._guide_e, self._check_ending
        for _ in range(self.n_control):
            f.step(guide_f(des_f, f.state()), dt)
            e.step(guide_e(des_e, e.state()), dt)
            sf, se = f.state(), e.state()
            if track is not None:
                track.f.append((sf.x, sf.y))
                track.e.append((se.x, se.y))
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
        f, e, _, des_e = self.reset()
        s = self.scenario
        fast = compiled_fly(self) if compiled and track is None else None
        try:
            des_f = agent.start(f, e, DesiredAttitude(s.f_speed, f.heading, s.height))
            while True:
                ending = agent.attack_ending()
                if ending == Ending.NONE:
                    if fast is not None:
                        ending = fast(des_f, des_e)
                    else:
                        ending = self.fly(des_f, des_e, track)
                ending, des_f = agent.finish_step(self.f.state(), self.e.state(), ending, des_f)
                if ending != Ending.NONE:
                    return agent.stats
        except PolicyFaultError as exc:
            self.last_fault = str(exc)
            agent.stats.ending = Ending.ABORT
            agent.stats.sim_time = self.f.state().time
            return agent.stats


def compiled_fly(w: World) -> Callable[[DesiredAttitude, DesiredAttitude], Ending] | None:
    """``w.fly`` as one compiled call when both UAVs are kinematic (else None): the same
    sub-steps, draws and endings (:func:`harness.inprocess.fastloop.fly_period`), ~5× faster."""
    if not (isinstance(w.f, KinematicVehicle) and isinstance(w.e, KinematicVehicle)):
        return None
    f, e, s, n, dt = w.f, w.e, w.scenario, w.n_control, w.control_period

    def fly(des_f: DesiredAttitude, des_e: DesiredAttitude) -> Ending:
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
