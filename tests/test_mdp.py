"""The MDP: rewards, endings and their precedence, attack probability, actions, entry."""

import itertools
import math

import numpy as np
import pytest

from agent.mdp import (
    ATTACK,
    E_ATTACK,
    E_COLLISION,
    E_GOAL,
    E_NONE,
    E_OUT,
    FASTER,
    LEFT,
    RIGHT,
    SLOWER,
    TO_GOAL,
    Ending,
    Scenario,
    attack_probability,
    bearing,
    check_ending,
    ending_of,
    next_desired,
    observe,
    sample_entry,
    step_reward,
)
from common.types import DesiredAttitude, VehicleState

S = Scenario(relative_bearings=False)  # the paper's angles from North


def vs(x, y, speed=15.0, heading=90.0):
    return VehicleState(x, y, 100.0, speed, heading)


@pytest.mark.parametrize(
    ("d", "p"),
    [(0.0, 1.0), (30.0, 1.0), (40.0, math.exp(-1 / 3)), (60.0, math.exp(-1)), (90.0, math.exp(-2))],
)
def test_attack_probability_eq4_capped_at_one(d, p):
    assert attack_probability(d, 30.0) == pytest.approx(p)
    assert attack_probability(d, 30.0) <= 1.0


def test_attack_probability_decreases_with_distance():
    ps = [attack_probability(d, 30.0) for d in np.linspace(30, 300, 50)]
    assert all(a > b for a, b in itertools.pairwise(ps))


def test_bearing_from_north_clockwise():
    assert bearing(0, 0, 10, 0) == pytest.approx(0.0)
    assert bearing(0, 0, 0, 10) == pytest.approx(90.0)
    assert bearing(0, 0, -10, 0) == pytest.approx(180.0)
    assert bearing(0, 0, 0, -10) == pytest.approx(270.0)


def test_observation_of_a_hand_built_state():
    f, e = vs(225.0, 100.0, 14.0, 80.0), vs(325.0, 200.0, 16.0, 270.0)
    o = observe(f, e, S)
    assert o[0] == 14.0 and o[1] == 80.0 and o[4] == 16.0 and o[5] == 270.0
    assert o[2] == pytest.approx(350.0)  # G_f = (225, 450)
    assert o[3] == pytest.approx(90.0)
    assert o[6] == pytest.approx(math.hypot(100, 100))
    assert o[7] == pytest.approx(45.0)


def test_relative_bearings_are_taken_from_own_heading():
    f, e = vs(225.0, 100.0, 14.0, 80.0), vs(325.0, 200.0, 16.0, 270.0)
    o = observe(f, e, S._replace(relative_bearings=True))
    assert o[3] == pytest.approx(10.0)
    assert o[7] == pytest.approx(325.0)
    assert o[5] == pytest.approx(190.0)


@pytest.mark.parametrize(
    ("f", "e", "ending"),
    [
        ((225, 300), (225, 330), E_COLLISION),  # 30 m < 40 m
        ((225, 300), (225, 345), E_NONE),  # 45 m, far from goal
        ((225, 360), (0, 0), E_GOAL),  # 90 m from G_f
        ((-1, 300), (225, 0), E_OUT),
        ((225, 601), (225, 0), E_OUT),
        ((451, 100), (225, 500), E_OUT),
        # collision beats out of region and goal
        ((-1, 300), (10, 300), E_COLLISION),
        ((225, 400), (225, 420), E_COLLISION),
    ],
)
def test_endings_and_precedence(f, e, ending):
    assert check_ending(f[0], f[1], e[0], e[1], S) == ending


def test_out_beats_goal_when_the_goal_circle_leaves_the_region():
    s = S._replace(goal_f_y=560.0)  # goal circle pokes out of the East edge
    assert check_ending(225.0, 605.0, 0.0, 0.0, s) == E_OUT


@pytest.mark.parametrize(
    ("action", "ending", "reward"),
    [
        (TO_GOAL, E_NONE, -1.0),
        (ATTACK, E_NONE, -21.0),
        (ATTACK, E_ATTACK, -19.0),
        (RIGHT, E_COLLISION, -101.0),
        (LEFT, E_OUT, -101.0),
        (FASTER, E_GOAL, 499.0),
        (ATTACK, E_COLLISION, -121.0),
    ],
)
def test_reward_eq5(action, ending, reward):
    assert step_reward(action, ending, S) == reward


def test_actions_change_the_desired_attitude():
    f = vs(225.0, 100.0)
    d = DesiredAttitude(15.0, 100.0, 100.0)
    assert next_desired(FASTER, d, f, S) == DesiredAttitude(16.0, 100.0, 100.0)
    assert next_desired(SLOWER, d, f, S) == DesiredAttitude(14.0, 100.0, 100.0)
    assert next_desired(RIGHT, d, f, S) == DesiredAttitude(15.0, 105.0, 100.0)
    assert next_desired(LEFT, d, f, S) == DesiredAttitude(15.0, 95.0, 100.0)
    assert next_desired(TO_GOAL, d, f, S).heading == pytest.approx(90.0)
    assert next_desired(ATTACK, d, f, S).heading == pytest.approx(90.0)
    # limits: speed stays in [10, 20], heading wraps
    assert next_desired(FASTER, d._replace(speed=20.0), f, S).speed == 20.0
    assert next_desired(SLOWER, d._replace(speed=10.0), f, S).speed == 10.0
    assert next_desired(RIGHT, d._replace(heading=357.0), f, S).heading == pytest.approx(2.0)
    assert next_desired(LEFT, d._replace(heading=2.0), f, S).heading == pytest.approx(357.0)


def test_ending_flags():
    for e in (Ending.COLLISION, Ending.GOAL, Ending.ATTACK, Ending.OUT):
        assert e.terminated and not e.truncated
    for e in (Ending.TIMEOUT, Ending.LINK_LOST, Ending.ABORT):
        assert e.truncated and not e.terminated
    assert ending_of(vs(225, 300), vs(225, 310), S) is Ending.COLLISION


def test_entry_is_inside_the_region_and_heads_for_the_goals():
    rng = np.random.default_rng(3)
    for _ in range(500):
        fx, fy, fpsi, ex, ey, epsi, ev = sample_entry(rng, S)
        assert 0 <= fx <= S.width and 0 <= fy <= S.length and 0 <= ex <= S.width
        assert 0 <= ey <= S.length
        assert abs(fx - 225) <= S.entry_lateral_f and abs(ex - 225) <= S.entry_lateral_e
        assert fy < 1.0 or ey > S.length - 1.0  # one of them is at its edge
        assert fpsi == pytest.approx(bearing(fx, fy, S.goal_f_x, S.goal_f_y))
        assert epsi == pytest.approx(bearing(ex, ey, S.goal_e_x, S.goal_e_y))
        assert S.enemy_speed_min <= ev <= S.enemy_speed_max


def test_entry_is_deterministic_by_seed():
    a = [sample_entry(np.random.default_rng(9), S) for _ in range(3)]
    assert a[0] == a[1] == a[2]
    assert sample_entry(np.random.default_rng(10), S) != a[0]
