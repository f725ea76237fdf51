"""The decision step, written once: every path calls these compiled functions.

One decision step of the MDP (:mod:`agent.mdp`) is cut in two around the flight, because the
flight is the one thing the paths do differently (a compiled kinematic loop, vehicle models in
Python, two autopilots over MAVLink, a Gymnasium ``step``):

1. :func:`choose_action` (defined in :mod:`agent.policies`, the one policy dispatch) — the
   policy's action a from the 8 state variables s (ε-greedy when learning), with the fixed
   rule's attack cooldown counter.
2. :func:`begin_decision` — at the decision: the desired attitude after a
   (:func:`agent.mdp.apply_action` at f's position) and, when a is ATTACK, the one draw that
   decides the attack (eq. 4, P(d_fe)); a success ends the step before anything moves.
   Then, if the step goes on, :func:`enemy_decision` for each enemy in turn (a pursuing
   enemy's new desired attitude; an attacking enemy's draw, whose success ends the step);
3. the caller flies one decision period, checking :func:`agent.mdp.check_ending` as it goes
   (COLLISION > OUT > GOAL), unless :func:`begin_decision` already ended the step;
4. :func:`end_decision` — after the flight: the step's reward (eq. 5), the step cap (TIMEOUT),
   and whether the ending is *terminated* (an MDP ending: Q(s', ·) = 0) or *truncated*
   (Sarsa bootstraps from Q(s', a')).

Who calls them: ``harness.inprocess.fastloop.run_batch`` (inside numba),
:class:`agent.episode.EpisodeAgent` (the Python world loop ``harness.inprocess.world.World`` and the
ground station ``groundstation.station.Station``), and ``harness.rl.gym_env.EvadeEnv.step`` (the
action comes from outside, so it uses 2–4 only).

Random draws: only :func:`choose_action` (the policy's or ε-greedy draws) and
:func:`begin_decision` (the attack) draw, both from the policy Generator, in that order; the same
seed therefore gives the same episode on every in-process path, bit for bit.

Counting: :func:`is_terminated` and :func:`is_counted` (defined in :mod:`agent.mdp` beside the
endings, re-exported here) are the one definition of which endings are MDP endings and which
episodes count in results (LINK_LOST and ABORT are stored, never counted: the wire could not
fly them).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from agent.mdp import (
    ATTACK,
    E_ATTACK,
    E_COLLISION,
    E_NONE,
    E_TIMEOUT,
    ENEMY_PURSUIT,
    Scenario,
    apply_action,
    attack_probability,
    is_counted,
    is_terminated,
    pursue,
    step_reward,
)
from agent.policies import NEVER_ATTACKED, NO_FIXED_RULE, P_LEARNED, choose_action

__all__ = [
    "NEVER_ATTACKED",
    "begin_decision",
    "choose_action",
    "choose_and_begin",
    "end_decision",
    "enemy_decision",
    "is_counted",
    "is_terminated",
]


@njit(cache=True)
def begin_decision(
    action: int,
    obs: np.ndarray,
    desired_speed: float,
    desired_heading: float,
    fx: float,
    fy: float,
    s: Scenario,
    rng: np.random.Generator,
) -> tuple[float, float, int]:
    """At the decision: (desired speed m/s, desired heading deg, ending) after ``action``.

    ``obs`` is the state the action was chosen from (its d_fe, ``obs[6]``, sets the attack's
    success probability); ``fx``, ``fy`` f's position (m, X North, Y East). The ending is
    E_ATTACK when an attack succeeds (one draw from ``rng``, only when the action is ATTACK),
    else E_NONE: then the caller flies the period.
    """
    speed, heading = apply_action(action, desired_speed, desired_heading, fx, fy, s)
    ending = E_NONE
    if action == ATTACK and rng.random() < attack_probability(obs[6], s.attack_scale):
        ending = E_ATTACK
    return speed, heading, ending


@njit(cache=True)
def enemy_decision(
    ex: float,
    ey: float,
    desired_speed: float,
    desired_heading: float,
    fx: float,
    fy: float,
    s: Scenario,
    rng: np.random.Generator,
) -> tuple[float, float, int]:
    """One enemy's decision, after f's (:func:`begin_decision`) left the step going on:
    (its desired speed m/s, desired heading deg, ending).

    ``ex``, ``ey``: the enemy's position, ``fx``, ``fy`` f's (m, X North, Y East). With
    ``s.enemy_attack`` an enemy closer to f than ``s.enemy_attack_range`` attacks: one draw
    from ``rng`` (the policy stream, after f's draws), success with eq. 4's
    P = min(1, exp(1 − d / 30)); a success ends the step as E_COLLISION (f is lost, counted and
    rewarded as a collision: docs/scenarios.md). With ``s.enemy_mode`` pursuit the desired
    attitude turns toward f (:func:`agent.mdp.pursue`); straight keeps it. The paper's
    scenario (straight, no attack) changes nothing and draws nothing.
    """
    ending = E_NONE
    if s.enemy_attack:
        d = math.hypot(fx - ex, fy - ey)
        if d < s.enemy_attack_range and rng.random() < attack_probability(d, s.attack_scale):
            ending = E_COLLISION
    if s.enemy_mode == ENEMY_PURSUIT:
        desired_speed, desired_heading = pursue(desired_speed, desired_heading, ex, ey, fx, fy, s)
    return desired_speed, desired_heading, ending


@njit(cache=True)
def choose_and_begin(
    epsilon: float,
    obs: np.ndarray,
    q: np.ndarray,
    desired_speed: float,
    desired_heading: float,
    fx: float,
    fy: float,
    s: Scenario,
    rng: np.random.Generator,
) -> tuple[int, float, float, int]:
    """Learning: :func:`choose_action` (ε-greedy on ``q``) then :func:`begin_decision` for the
    action chosen, in one call: (action, desired speed m/s, desired heading deg, ending).

    The same draws in the same order as the two calls; one crossing into numba instead of two
    (each pays ~10 µs to unbox the Generator, ~1 % of a JSBSim learning episode).
    """
    a, _ = choose_action(P_LEARNED, True, epsilon, obs, q, 0, NO_FIXED_RULE, rng)
    speed, heading, ending = begin_decision(a, obs, desired_speed, desired_heading, fx, fy, s, rng)
    return a, speed, heading, ending


@njit(cache=True)
def end_decision(
    action: int, ending: int, steps: int, max_steps: int, s: Scenario
) -> tuple[float, int, bool]:
    """After the flight: (reward, final ending, terminated) of the step that took ``action``.

    ``ending`` is what the step saw (E_NONE if the episode goes on); ``steps`` counts the
    decision steps taken, this one included. At the step cap an unfinished episode ends as
    E_TIMEOUT, which is truncated (not terminated). The reward is eq. 5 of the ending seen.
    """
    r = step_reward(action, ending, s)
    if ending == E_NONE and steps >= max_steps:
        ending = E_TIMEOUT
    return r, ending, is_terminated(ending)
