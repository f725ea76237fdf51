"""Policies behind one small interface: random, fixed-rule, learned (greedy Q) and to-goal.

A policy sees the 8 state variables of :mod:`agent.mdp` once per decision and returns an action
index; ``reset`` starts a new episode. Randomness only through the Generator passed to ``act``.

Fixed-rule (the paper's Algorithm 2), as evade reads it
    1. If the enemy is closer than ``near`` (100 m): attack if more than ``cooldown`` (10)
       decision steps have passed since the last attack (or none was made yet), else fly to the
       goal (a0).
    2. Otherwise, if the enemy lies within ``cone`` (2.5°) of f's flying direction (its heading
       ψ_f): if the enemy is on the right side (relative bearing > 0), *increase* the flying
       angle (a3, turn right), else decrease it (a4) — as printed. ``turn="away"`` flips this
       (turn away from the side the enemy is on); the ablation in docs/reproduction.md measures
       both.
    3. Otherwise fly to the goal (a0).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np
from numba import njit

from agent.learner import Learner
from agent.mdp import ATTACK, LEFT, N_ACTIONS, RIGHT, TO_GOAL, wrap180
from agent.sarsa import argmax_random_tie, epsilon_greedy, q_values_into

P_RANDOM, P_FIXED_RULE, P_LEARNED, P_TO_GOAL = range(4)
POLICY_IDS = {
    "random": P_RANDOM,
    "fixed-rule": P_FIXED_RULE,
    "to-goal": P_TO_GOAL,
    "learned": P_LEARNED,
}
"""The one registry of built-in policies: name → compiled id, in the order results list them."""
POLICY_NAMES = tuple(POLICY_IDS)

NEVER_ATTACKED = 1 << 30
"""The fixed rule's "steps since the last attack" before any attack of the episode."""
_NO_Q = np.zeros(N_ACTIONS)
_NO_OBS = np.zeros(8)  # for the policies that never read the state


@njit(cache=True)
def fixed_rule_action(
    obs: np.ndarray,
    steps_since_attack: int,
    relative_bearings: bool,
    near: float,
    cooldown: int,
    cone: float,
    turn_sign: float,
) -> int:
    """Algorithm 2 on the 8 state variables. ``turn_sign`` +1 as printed, −1 to turn away."""
    if obs[6] < near:
        return ATTACK if steps_since_attack > cooldown else TO_GOAL
    rel = wrap180(obs[7] if relative_bearings else obs[7] - obs[1])
    if abs(rel) < cone:
        right = rel > 0.0
        if turn_sign < 0.0:
            right = not right
        return RIGHT if right else LEFT
    return TO_GOAL


@njit(cache=True)
def random_action(rng: np.random.Generator) -> int:
    """Uniform over the 6 actions with one draw."""
    return int(rng.random() * N_ACTIONS)


def fixed_rule_params(
    *,
    relative_bearings: bool = False,
    near: float = 100.0,
    cooldown: int = 10,
    cone: float = 2.5,
    turn: str = "as_printed",
) -> np.ndarray:
    """Algorithm 2's parameters packed for :func:`choose_action`.

    [relative_bearings (0/1), near (m), cooldown (decision steps), cone (deg), turn sign
    (+1 as printed, −1 away)].
    """
    if turn not in ("as_printed", "away"):
        raise ValueError(f"fixed-rule turn must be 'as_printed' or 'away', not {turn!r}")
    return np.array(
        [
            float(relative_bearings),
            near,
            float(cooldown),
            cone,
            1.0 if turn == "as_printed" else -1.0,
        ]
    )


NO_FIXED_RULE = fixed_rule_params()  # a placeholder for policies that do not read it


@njit(cache=True)
def choose_action(
    policy_id: int,
    learning: bool,
    epsilon: float,
    obs: np.ndarray,
    q: np.ndarray,
    since_attack: int,
    fixed_rule: np.ndarray,
    rng: np.random.Generator,
) -> tuple[int, int]:
    """The one policy dispatch: the action for ``obs``; returns (action, new ``since_attack``).

    Every path calls it: the compiled fast loop directly, Python code through the policy
    classes below and :class:`agent.episode.EpisodeAgent`. ``q`` holds Q(obs, ·) when the
    policy is learned or ``learning`` (ε-greedy; else not read). ``since_attack`` counts
    decision steps since the last attack (``NEVER_ATTACKED`` at an episode's start); it is
    advanced here and reset to 0 when the action is ATTACK. ``fixed_rule``:
    :func:`fixed_rule_params`.
    """
    since_attack += 1
    if learning:
        a = epsilon_greedy(q, epsilon, rng)
    elif policy_id == P_RANDOM:
        a = random_action(rng)
    elif policy_id == P_TO_GOAL:
        a = TO_GOAL
    elif policy_id == P_FIXED_RULE:
        a = fixed_rule_action(
            obs,
            since_attack,
            fixed_rule[0] > 0.5,
            fixed_rule[1],
            int(fixed_rule[2]),
            fixed_rule[3],
            fixed_rule[4],
        )
    else:  # P_LEARNED: greedy over Q, random ties
        a = argmax_random_tie(q, rng)
    if a == ATTACK:
        since_attack = 0
    return a, since_attack


class Policy(Protocol):
    """What every decision module offers."""

    name: str

    def reset(self) -> None:
        """Start a new episode."""
        ...

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """The action (0..5) for the 8 state variables ``obs``."""
        ...


class RandomPolicy:
    """Uniform over the 6 actions."""

    name = "random"

    def reset(self) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """One uniform draw."""
        return int(choose_action(P_RANDOM, False, 0.0, _NO_OBS, _NO_Q, 0, NO_FIXED_RULE, rng)[0])


class ToGoalPolicy:
    """Always a0: fly straight at the goal at the desired speed (a control)."""

    name = "to-goal"

    def reset(self) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """Always TO_GOAL."""
        return int(choose_action(P_TO_GOAL, False, 0.0, _NO_OBS, _NO_Q, 0, NO_FIXED_RULE, rng)[0])


class FixedRulePolicy:
    """Algorithm 2 (see the module docstring)."""

    name = "fixed-rule"

    def __init__(
        self,
        *,
        relative_bearings: bool = False,
        near: float = 100.0,
        cooldown: int = 10,
        cone: float = 2.5,
        turn: str = "as_printed",
    ) -> None:
        self.params = fixed_rule_params(
            relative_bearings=relative_bearings, near=near, cooldown=cooldown, cone=cone, turn=turn
        )
        self.steps_since_attack = NEVER_ATTACKED

    def reset(self) -> None:
        """No attack made yet."""
        self.steps_since_attack = NEVER_ATTACKED

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """Algorithm 2; counts decision steps since the last attack."""
        a, self.steps_since_attack = choose_action(
            P_FIXED_RULE,
            False,
            0.0,
            np.asarray(obs, dtype=np.float64),
            _NO_Q,
            self.steps_since_attack,
            self.params,
            rng,
        )
        return int(a)


class LearnedPolicy:
    """Greedy over Q (random ties), no learning."""

    name = "learned"

    def __init__(self, learner: Learner) -> None:
        self.learner = learner
        self._q = np.empty(learner.n_actions)

    def reset(self) -> None:
        """Nothing to reset."""

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """argmax_a Q(obs, a)."""
        idx = self.learner.encode(obs)
        q_values_into(self.learner.w, idx, idx.shape[0], self._q)
        return int(choose_action(P_LEARNED, False, 0.0, _NO_OBS, self._q, 0, NO_FIXED_RULE, rng)[0])
