"""Fixed-rule decisions (Algorithm 2) on hand-built geometries, and the other policies."""

import numpy as np

from agent.mdp import ATTACK, LEFT, RIGHT, TO_GOAL, Scenario, observe
from agent.policies import FixedRulePolicy, RandomPolicy, ToGoalPolicy
from common.types import VehicleState

S = Scenario()
RNG = np.random.default_rng(0)


def obs(f_heading, ex, ey, fx=225.0, fy=100.0, relative=False):
    s = S._replace(relative_bearings=relative)
    return observe(
        VehicleState(fx, fy, 100.0, 15.0, f_heading), VehicleState(ex, ey, 100.0, 15.0, 270.0), s
    )


def test_enemy_dead_ahead_but_slightly_right_turns_right_as_printed():
    p = FixedRulePolicy()
    # f heads East (90°); enemy 300 m ahead, 1° to the right (South of the track)
    o = obs(90.0, 225.0 - 300 * np.tan(np.radians(1.0)), 400.0)
    assert p.act(o, RNG) == RIGHT
    assert FixedRulePolicy(turn="away").act(o, RNG) == LEFT


def test_enemy_slightly_left_turns_left_as_printed():
    o = obs(90.0, 225.0 + 300 * np.tan(np.radians(2.0)), 400.0)
    assert FixedRulePolicy().act(o, RNG) == LEFT
    assert FixedRulePolicy(turn="away").act(o, RNG) == RIGHT


def test_enemy_outside_the_cone_means_fly_to_goal():
    o = obs(90.0, 225.0 + 300 * np.tan(np.radians(5.0)), 400.0)
    assert FixedRulePolicy().act(o, RNG) == TO_GOAL


def test_same_decisions_with_relative_bearings():
    o = obs(90.0, 225.0 - 300 * np.tan(np.radians(1.0)), 400.0, relative=True)
    assert FixedRulePolicy(relative_bearings=True).act(o, RNG) == RIGHT


def test_near_enemy_attack_then_cooldown_of_ten_steps():
    p = FixedRulePolicy()
    near = obs(90.0, 225.0, 180.0)  # 80 m ahead
    actions = [p.act(near, RNG) for _ in range(13)]
    assert actions[0] == ATTACK
    assert actions[1:11] == [TO_GOAL] * 10  # 10 decision steps must pass
    assert actions[11] == ATTACK  # "more than 10 steps since the last attack"
    p.reset()
    assert p.act(near, RNG) == ATTACK


def test_wraparound_of_the_cone_across_north():
    p = FixedRulePolicy()
    # f heads 359°, the enemy 300 m away at bearing 0.5°: 1.5° to the right
    o = obs(359.0, 225.0 + 300 * np.cos(np.radians(0.5)), 100.0 + 300 * np.sin(np.radians(0.5)))
    assert p.act(o, RNG) == RIGHT


def test_random_is_uniform_and_to_goal_constant():
    rng = np.random.default_rng(1)
    counts = np.bincount([RandomPolicy().act(None, rng) for _ in range(6000)], minlength=6)
    assert all(900 < c < 1100 for c in counts)
    assert {ToGoalPolicy().act(None, rng) for _ in range(10)} == {TO_GOAL}
