"""One MDP for every path: the compiled loop and the Python world loop give the same episodes."""

import numpy as np
import pytest

from harness.config import load_config, with_overrides
from harness.inprocess.batch import WorldRunner, _fast_batch
from harness.inprocess.components import make_learner
from harness.inprocess.world import spawn_streams

CFG = load_config(None)


def _both(cfg, policy, n, learning=False, seed=7):
    learner_a = make_learner(cfg)
    learner_b = make_learner(cfg)
    if policy == "learned" and not learning:  # some structure in the weights
        rng = np.random.default_rng(5)
        learner_a.w[:] = rng.normal(size=learner_a.w.shape)
        learner_b.w[:] = learner_a.w
    use = policy == "learned"
    fast = _fast_batch(
        cfg,
        n,
        policy,
        spawn_streams(seed),
        learner_a if use else None,
        learning,
    )
    slow = WorldRunner(cfg, spawn_streams(seed)).batch(
        n, policy, learner_b if use else None, learning
    )
    return fast, slow, learner_a, learner_b


@pytest.mark.parametrize("policy", ["random", "fixed-rule", "to-goal", "learned"])
def test_compiled_and_python_loops_agree_bit_for_bit(policy):
    fast, slow, _, _ = _both(CFG, policy, 15)
    assert fast.ending.tolist() == slow.ending.tolist()
    assert fast.steps.tolist() == slow.steps.tolist()
    assert fast.ret.tolist() == slow.ret.tolist()
    assert fast.sim_time.tolist() == slow.sim_time.tolist()
    np.testing.assert_array_equal(fast.mean_q, slow.mean_q)


def test_learning_agrees_bit_for_bit_including_the_weights():
    cfg = with_overrides(CFG, {"tiles.joint": [["d_fe", "om_e"]], "sarsa.epsilon": 0.2})
    fast, slow, la, lb = _both(cfg, "learned", 12, learning=True)
    assert fast.ending.tolist() == slow.ending.tolist()
    assert fast.ret.tolist() == slow.ret.tolist()
    assert np.array_equal(la.w, lb.w)
    assert np.abs(la.w).sum() > 0


def test_traces_agree_too():
    cfg = with_overrides(CFG, {"sarsa.lam": 0.8})
    fast, slow, la, lb = _both(cfg, "learned", 5, learning=True)
    assert fast.ret.tolist() == slow.ret.tolist()
    assert np.array_equal(la.w, lb.w)


def test_same_seed_same_episodes_other_seed_other_episodes():
    a = _fast_batch(CFG, 50, "random", spawn_streams(3), None, False)
    b = _fast_batch(CFG, 50, "random", spawn_streams(3), None, False)
    c = _fast_batch(CFG, 50, "random", spawn_streams(4), None, False)
    assert a.ret.tolist() == b.ret.tolist() and a.sim_time.tolist() == b.sim_time.tolist()
    assert a.ret.tolist() != c.ret.tolist()


def test_step_cap_truncates():
    cfg = with_overrides(CFG, {"episode.max_steps": 3})
    r = _fast_batch(cfg, 20, "to-goal", spawn_streams(1), None, False)
    assert (r.steps <= 3).all()
    assert (r.ending == 5).sum() > 0  # timeout
