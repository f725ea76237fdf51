"""Policies played through the Gymnasium env on the evaluation entries end exactly as
``experiments.evaluate`` ends them (the compiled loop): the pairing the SB3 table relies on."""

import numpy as np
import pytest

from harness.config import load_config
from harness.experiments.compare import evaluate, train
from harness.inprocess.components import make_policy
from harness.rl.env_eval import run_on_entries
from harness.rl.gym_env import EvadeEnv


@pytest.mark.parametrize("policy", ["to-goal", "fixed-rule", "random", "learned"])
def test_env_on_evaluation_entries_equals_evaluate(policy):
    cfg = load_config(None)
    seed, n = 3, 40
    learner = None
    if policy == "learned":
        learner, _ = train(cfg, seed, episodes=150)
    ref = evaluate(cfg, seed, policy, episodes=n, learner=learner)
    env = EvadeEnv(cfg, normalize=False)  # the baselines read the raw variables
    pol = make_policy(policy, cfg, learner.with_coder_copy() if learner else None)

    def act(obs):  # the agent's generator for the policy is the env's policy stream
        return pol.act(obs, env._world.streams.policy)

    ending, steps = run_on_entries(act, seed, n, env=env, on_start=lambda _env: pol.reset())
    assert ending.tolist() == ref.ending.tolist()
    assert steps.tolist() == ref.steps.tolist()
    assert len(set(ending.tolist())) >= 2 or policy == "learned"  # endings differ by entry


def test_evaluation_entries_differ_from_training_entries():
    env = EvadeEnv()
    a, _ = env.reset(seed=4, options={"purpose": "evaluate"})
    b, _ = env.reset(seed=4)
    c, _ = env.reset(seed=4, options={"purpose": "evaluate"})
    assert not np.array_equal(a, b) and np.array_equal(a, c)
    with pytest.raises(ValueError, match="purpose"):
        env.reset(seed=4, options={"purpose": "test"})
