"""The decision step is written once (agent.decision); its ending rules are pinned here.

A changed rule — a timeout made terminal, an abort counted — fails these tests on every path
that calls the shared step: the compiled fast loop, the Python world loop (and so the ground
station, which runs the same EpisodeAgent) and the Gymnasium env.
"""

import numpy as np
import pytest

from agent.decision import begin_decision, end_decision, is_counted, is_terminated
from agent.mdp import ATTACK, E_ATTACK, E_NONE, E_TIMEOUT, TO_GOAL, Ending, Scenario
from harness.config import load_config, with_overrides
from harness.inprocess.batch import WorldRunner, _fast_batch
from harness.inprocess.components import make_learner
from harness.inprocess.world import spawn_streams

CFG = load_config(None)

TERMINATED = {Ending.COLLISION, Ending.GOAL, Ending.ATTACK, Ending.OUT}
COUNTED = TERMINATED | {Ending.TIMEOUT}


@pytest.mark.parametrize("ending", list(Ending))
def test_which_endings_are_terminated_and_counted(ending):
    assert bool(is_terminated(int(ending))) is (ending in TERMINATED)
    assert ending.terminated is (ending in TERMINATED)
    assert ending.truncated is (ending not in TERMINATED and ending != Ending.NONE)
    assert bool(is_counted(int(ending))) is (ending in COUNTED)
    assert ending.counted is (ending in COUNTED)


def test_end_decision_turns_the_step_cap_into_a_truncation():
    s = Scenario()
    r, end, terminated = end_decision(TO_GOAL, E_NONE, 5, 5, s)
    assert (r, end, terminated) == (s.reward_step, E_TIMEOUT, False)
    r, end, terminated = end_decision(TO_GOAL, E_NONE, 4, 5, s)
    assert (end, terminated) == (E_NONE, False)
    r, end, terminated = end_decision(ATTACK, int(Ending.GOAL), 5, 5, s)  # a goal beats the cap
    assert (r, end, terminated) == (s.reward_step + s.reward_attack + s.reward_goal, 2, True)


def test_begin_decision_draws_only_for_an_attack():
    s = Scenario()
    obs = np.array([15.0, 90.0, 300.0, 0.0, 15.0, 180.0, 20.0, 0.0])  # e 20 m away: P = 1
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    begin_decision(TO_GOAL, obs, 15.0, 90.0, 225.0, 10.0, s, rng)
    assert rng.bit_generator.state == state  # no draw
    assert begin_decision(ATTACK, obs, 15.0, 90.0, 225.0, 10.0, s, rng)[2] == E_ATTACK
    assert rng.bit_generator.state != state


def _one_learning_step(path: str, gamma: float, q_init: float):
    cfg = with_overrides(
        CFG,
        {
            "episode.max_steps": 1,
            "sarsa.gamma": gamma,
            "sarsa.q_init": q_init,
            "sarsa.epsilon": 0.0,
            "sarsa.lam": 0.0,
        },
    )
    learner = make_learner(cfg)
    before = learner.w.copy()
    if path == "fast":
        res = _fast_batch(cfg, 1, "learned", spawn_streams(3), learner, True)
    else:
        res = WorldRunner(cfg, spawn_streams(3)).batch(1, "learned", learner, True)
    change = learner.w - before
    moved = change[change != 0.0]
    return res, moved / learner.alpha_eff


@pytest.mark.parametrize("path", ["fast", "world"])
def test_a_timeout_bootstraps_from_q_of_the_next_state_on_every_path(path):
    gamma, q_init = 0.9, 100.0
    res, deltas = _one_learning_step(path, gamma, q_init)
    assert int(res.ending[0]) == E_TIMEOUT  # one step, nothing else happened
    assert deltas.size > 0 and np.allclose(deltas, deltas[0])
    # truncated: δ = r + γ Q(s', a') − Q(s, a); a terminal rule would give r − Q(s, a)
    assert deltas[0] == pytest.approx(res.ret[0] + gamma * q_init - q_init, rel=1e-9)


def test_the_gym_env_truncates_at_the_step_cap():
    import gymnasium as gym

    import harness.rl.registration  # noqa: F401  (registers the ids)

    env = gym.make(
        "evade/EnemyAvoidance-v0",
        config=with_overrides(CFG, {"episode.max_steps": 2}),
        disable_env_checker=True,
    )
    env.reset(seed=1)
    out = [env.step(TO_GOAL) for _ in range(2)]
    assert [o[2] for o in out] == [False, False]  # never terminated
    assert [o[3] for o in out] == [False, True]  # truncated at the cap
    assert out[-1][4]["ending"] == "timeout"
    env.close()


def test_scenario_fields_fall_in_exactly_one_group():
    from agent.mdp import ENTRY_FIELDS, FIELD_FIELDS, MDP_FIELDS, VARIANT_FIELDS

    groups = MDP_FIELDS + ENTRY_FIELDS + FIELD_FIELDS + VARIANT_FIELDS
    assert sorted(groups) == sorted(Scenario._fields) and len(set(groups)) == len(groups)


def test_weights_survive_a_moved_loiter_circle_and_a_wider_entry_but_not_a_new_mdp(tmp_path):
    from agent.sarsa import ConfigMismatchError
    from harness.inprocess.components import weights_meta

    learner = make_learner(CFG)
    path = learner.save(tmp_path / "w.npz", weights_meta(CFG))
    field = with_overrides(CFG, {"scenario.loiter_f_y": -150.0, "scenario.entry_lead": 100.0})
    l2 = make_learner(field)
    l2.load(path, weights_meta(field))  # no error: not part of what Q means
    other = with_overrides(CFG, {"scenario.goal_radius": 80.0})
    l3 = make_learner(other)
    with pytest.raises(ConfigMismatchError, match="goal_radius"):
        l3.load(path, weights_meta(other))
