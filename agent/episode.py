"""The decision module of one episode: observe, choose, resolve attacks, reward, learn.

:class:`EpisodeAgent` is what every path plugs in — the Python world loop in
``harness.world``, the Gymnasium wrapper and the ground station over MAVLink. It never moves a
vehicle: the caller flies one decision period with the desired attitude it hands out, then
reports the new states and the ending it saw. The compiled fast loop in ``harness.fastloop``
follows exactly the same order of operations and random draws (a test checks bit equality).

Order of one decision step
    1. (at the decision) the action a was chosen from s; the desired attitude is updated with
       :func:`agent.mdp.apply_action` at f's position; if a is ATTACK, one draw from the policy
       Generator decides success with P(d_fe) — a success ends the step before anything moves;
    2. the caller flies the period and checks endings (COLLISION > OUT > GOAL) as it goes;
    3. :meth:`EpisodeAgent.finish_step`: reward (eq. 5), step cap → TIMEOUT (truncated), the
       next action a' from s', and — when learning — the Sarsa update with Q(s', a') = 0 only
       for terminated endings.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from agent.mdp import (
    ATTACK,
    Ending,
    Scenario,
    attack_probability,
    next_desired,
    observe,
    step_reward,
)
from agent.policies import Policy
from agent.sarsa import SarsaLearner, epsilon_greedy, q_values_into
from agent.tiles import TileCoder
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
        learner: SarsaLearner | None = None,
        coder: TileCoder | None = None,
        learning: bool = False,
    ) -> None:
        if learning and (learner is None or coder is None):
            raise ValueError("learning needs a learner and a tile coder")
        if not learning and policy is None:
            raise ValueError("a non-learning agent needs a policy")
        self.scenario, self.rng, self.max_steps = scenario, rng, max_steps
        self.policy, self.learner, self.coder, self.learning = policy, learner, coder, learning
        self._q = np.empty(6)

    # -- episode ---------------------------------------------------------------------------

    def start(self, f: VehicleState, e: VehicleState, desired: DesiredAttitude) -> DesiredAttitude:
        """Begin an episode from the entry states; returns the desired attitude to fly."""
        self.stats = EpisodeStats()
        if self.learner is None or self.coder is None:
            self.stats.q_sum = float("nan")  # no Q to report
        if self.policy is not None:
            self.policy.reset()
        if self.learning:
            self.learner.start_episode()
        self.obs = observe(f, e, self.scenario)
        self.idx = self.coder.encode(self.obs) if self.coder is not None else None
        self.action = self._choose(self.obs, self.idx)
        return self._decide(f, desired)

    def attack_ending(self) -> Ending:
        """Resolve an attack chosen at this decision (one draw); ATTACK on success."""
        if self.action != ATTACK:
            return Ending.NONE
        p = attack_probability(self.obs[6], self.scenario.attack_scale)
        return Ending.ATTACK if self.rng.random() < p else Ending.NONE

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
        r = step_reward(self.action, int(ending), self.scenario)
        st.ret += r
        if ending == Ending.NONE and st.steps >= self.max_steps:
            ending = Ending.TIMEOUT
        obs2 = observe(f, e, self.scenario)
        idx2 = None
        a2 = -1
        if not ending.terminated:
            idx2 = self.coder.encode(obs2) if self.coder is not None else None
            if ending == Ending.NONE or self.learning:
                a2 = self._choose(obs2, idx2)
        if self.learning:
            self.learner.update(self.idx, self.action, r, idx2, a2, terminated=ending.terminated)
        if ending != Ending.NONE:
            st.ending = ending
            return ending, desired
        self.obs, self.idx, self.action = obs2, idx2, a2
        return Ending.NONE, self._decide(f, desired)

    # -- internals -------------------------------------------------------------------------

    def _choose(self, obs: np.ndarray, idx: np.ndarray | None) -> int:
        if self.learning:
            q_values_into(self.learner.w, idx, idx.shape[0], self._q)
            a = int(epsilon_greedy(self._q, self.learner.config.epsilon, self.rng))
        else:
            a = int(self.policy.act(obs, self.rng))
        return a

    def _decide(self, f: VehicleState, desired: DesiredAttitude) -> DesiredAttitude:
        return next_desired(self.action, desired, f, self.scenario)
