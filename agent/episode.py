"""The decision module of one episode: observe, choose, resolve attacks, reward, learn.

:class:`EpisodeAgent` is what the Python paths plug in — the world loop in
``harness.inprocess.world`` and the ground station over MAVLink. It never moves a vehicle: the
caller flies one decision period with the desired attitude it hands out, then reports the new states
and the ending it saw. The decision step itself is :mod:`agent.decision` (compiled, also called by
the fast loop in ``harness.inprocess.fastloop`` and by the Gymnasium env); this class only holds an
episode's state around it, so both give the same episodes bit for bit (``tests/test_fastloop.py``).

Order of one decision step
    1. :meth:`EpisodeAgent.start` / :meth:`EpisodeAgent.finish_step` chose a from s
       (:func:`agent.decision.choose_action`) and :func:`agent.decision.begin_decision`
       updated the desired attitude and drew the attack; :meth:`EpisodeAgent.attack_ending`
       reports that draw's outcome — a success ends the step before anything moves;
    2. the caller flies the period and checks endings (COLLISION > OUT > GOAL) as it goes;
    3. :meth:`EpisodeAgent.finish_step`: :func:`agent.decision.end_decision` (reward, step cap
       → TIMEOUT, terminated or truncated), the next action a' from s', and — when learning —
       the Sarsa update with Q(s', a') = 0 only for terminated endings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.decision import begin_decision, choose_action, choose_and_begin, end_decision
from agent.learner import Learner
from agent.mdp import Ending, Scenario, observe
from agent.policies import NO_FIXED_RULE, P_LEARNED, Policy
from agent.sarsa import q_values_into
from common.types import DesiredAttitude, VehicleState


@dataclass
class EpisodeStats:
    """What the run store records of one episode."""

    ending: Ending = Ending.NONE
    steps: int = 0
    ret: float = 0.0
    q_sum: float = 0.0  # Σ Q(s, a) over decisions (NaN-free only with a learner)
    sim_time: float = 0.0  # seconds of simulated (or autopilot) time

    @property
    def mean_q(self) -> float:
        """Mean Q(s, a) of the chosen actions (NaN without a learner)."""
        return self.q_sum / self.steps if self.steps else float("nan")


class EpisodeAgent:
    """f's decision module. With ``learning`` the Sarsa learner both acts and learns."""

    def __init__(
        self,
        scenario: Scenario,
        rng: np.random.Generator,
        *,
        max_steps: int,
        policy: Policy | None = None,
        learner: Learner | None = None,
        learning: bool = False,
    ) -> None:
        if learning and learner is None:
            raise ValueError("learning needs a learner")
        if not learning and policy is None:
            raise ValueError("a non-learning agent needs a policy")
        self.scenario, self.rng, self.max_steps = scenario, rng, max_steps
        self.policy, self.learner, self.learning = policy, learner, learning
        self._q = np.empty(6)

    # -- episode ---------------------------------------------------------------------------

    def start(self, f: VehicleState, e: VehicleState, desired: DesiredAttitude) -> DesiredAttitude:
        """Begin an episode from the entry states; returns the desired attitude to fly."""
        self.stats = EpisodeStats()
        if self.learner is None:
            self.stats.q_sum = float("nan")  # no Q to report
        if self.policy is not None:
            self.policy.reset()
        if self.learning:
            assert self.learner is not None  # learning: __init__ checked the learner
            self.learner.start_episode()
        self.obs = observe(f, e, self.scenario)
        self.idx = self.learner.encode(self.obs) if self.learner is not None else None
        if self.learning:
            assert self.idx is not None
            return self._choose_and_decide(self.obs, self.idx, f, desired)
        self.action = self._choose(self.obs, self.idx)
        return self._decide(f, desired)

    def attack_ending(self) -> Ending:
        """The attack drawn at this decision: ATTACK on success, else NONE (then fly)."""
        return self._attack

    def finish_step(
        self, f: VehicleState, e: VehicleState, ending: Ending, desired: DesiredAttitude
    ) -> tuple[Ending, DesiredAttitude]:
        """Close the step after the flight; returns (final ending or NONE, next desired)."""
        st = self.stats
        st.steps += 1
        st.sim_time = f.time
        if self.learner is not None and self.idx is not None:
            q_values_into(self.learner.w, self.idx, self.idx.shape[0], self._q)
            st.q_sum += self._q[self.action]
        r, end, terminated = end_decision(
            self.action, int(ending), st.steps, self.max_steps, self.scenario
        )
        ending = Ending(end)
        st.ret += r
        obs2 = observe(f, e, self.scenario)
        idx2 = None
        a2 = -1
        next_desired = None
        if not terminated:
            idx2 = self.learner.encode(obs2) if self.learner is not None else None
            if ending == Ending.NONE and self.learning:
                # the next decision now, before the update (it reads neither w nor z): the
                # same draws in the same order, one crossing into numba
                prev = self.idx, self.action
                assert idx2 is not None  # learning: there is a learner
                next_desired = self._choose_and_decide(obs2, idx2, f, desired)
                a2 = self.action
                self.idx, self.action = prev
            elif ending == Ending.NONE or self.learning:
                a2 = self._choose(obs2, idx2)
        if self.learning:
            assert self.learner is not None and self.idx is not None
            self.learner.update(self.idx, self.action, r, idx2, a2, terminated=terminated)
        if ending != Ending.NONE:
            st.ending = ending
            return ending, desired
        self.obs, self.idx, self.action = obs2, idx2, a2
        if next_desired is not None:
            return Ending.NONE, next_desired
        return Ending.NONE, self._decide(f, desired)

    # -- internals -------------------------------------------------------------------------

    def _choose(self, obs: np.ndarray, idx: np.ndarray | None) -> int:
        if self.learning:
            assert self.learner is not None and idx is not None
            q_values_into(self.learner.w, idx, idx.shape[0], self._q)
            a, _ = choose_action(
                P_LEARNED,
                True,
                self.learner.config.epsilon,
                obs,
                self._q,
                0,
                NO_FIXED_RULE,
                self.rng,
            )
            return int(a)
        assert self.policy is not None  # not learning: __init__ checked the policy
        return int(self.policy.act(obs, self.rng))

    def _choose_and_decide(
        self, obs: np.ndarray, idx: np.ndarray, f: VehicleState, desired: DesiredAttitude
    ) -> DesiredAttitude:
        """Learning: :func:`agent.decision.choose_and_begin` — the action (set as
        ``self.action``), the new desired attitude and the attack drawn, in one call."""
        assert self.learner is not None
        q_values_into(self.learner.w, idx, idx.shape[0], self._q)
        a, speed, heading, ending = choose_and_begin(
            self.learner.config.epsilon,
            obs,
            self._q,
            desired.speed,
            desired.heading,
            f.x,
            f.y,
            self.scenario,
            self.rng,
        )
        self.action = int(a)
        self._attack = Ending(ending)
        return DesiredAttitude(float(speed), float(heading), desired.height)

    def _decide(self, f: VehicleState, desired: DesiredAttitude) -> DesiredAttitude:
        """:func:`agent.decision.begin_decision`: the new desired attitude, the attack drawn."""
        speed, heading, ending = begin_decision(
            self.action, self.obs, desired.speed, desired.heading, f.x, f.y, self.scenario, self.rng
        )
        self._attack = Ending(ending)
        return DesiredAttitude(float(speed), float(heading), desired.height)
