"""Sarsa: convergence on a tiny MDP with a known answer, ε-greedy, persistence."""

import numpy as np
import pytest

from agent.sarsa import (
    ConfigMismatchError,
    SarsaConfig,
    SarsaLearner,
    argmax_random_tie,
    epsilon_greedy,
)


def chain_learner(gamma, alpha=0.5, epsilon=0.1, lam=0.0):
    # 4-state chain, tabular features (one active index per state); action 1 moves right,
    # action 0 stays; reaching state 3 ends with +1, every step costs 0.
    return SarsaLearner(
        SarsaConfig(
            q_init=0.0, alpha=alpha, gamma=gamma, epsilon=epsilon, lam=lam, alpha_per_active=True
        ),
        n_actions=2,
        n_features=4,
        n_active=1,
    )


def run_chain(learner, episodes, rng):
    for _ in range(episodes):
        learner.start_episode()
        s = 0
        idx = np.array([s])
        a = learner.act(idx, rng)
        for _ in range(100):
            s2 = min(s + 1, 3) if a == 1 else s
            if s2 == 3:
                learner.update(idx, a, 1.0, None, -1, terminated=True)
                break
            idx2 = np.array([s2])
            a2 = learner.act(idx2, rng)
            learner.update(idx, a, 0.0, idx2, a2, terminated=False)
            s, idx, a = s2, idx2, a2


@pytest.mark.parametrize("lam", [0.0, 0.7])
def test_sarsa_converges_to_the_known_values(lam):
    rng = np.random.default_rng(0)
    learner = chain_learner(gamma=0.9, lam=lam)
    run_chain(learner, 2000, rng)
    learner.config = SarsaConfig(q_init=0.0, alpha=0.05, gamma=0.9, epsilon=0.0, lam=lam)
    run_chain(learner, 500, rng)  # settle greedily with a small step
    # greedy values: Q(s, right) = 0.9^(2 - s) for s = 0, 1, 2
    np.testing.assert_allclose(learner.w[:3, 1], [0.81, 0.9, 1.0], atol=0.03)
    assert (learner.w[:3, 1] > learner.w[:3, 0]).all()


def test_gamma_zero_learns_only_the_immediate_reward():
    rng = np.random.default_rng(1)
    learner = chain_learner(gamma=0.0)
    run_chain(learner, 500, rng)
    assert learner.w[2, 1] == pytest.approx(1.0, abs=0.01)
    assert abs(learner.w[0, 1]) < 1e-9 and abs(learner.w[1, 1]) < 1e-9


def test_alpha_normalised_by_active_tiles():
    a = SarsaLearner(SarsaConfig(q_init=0.0, alpha=0.3, alpha_per_active=True), 2, 100, 30)
    b = SarsaLearner(SarsaConfig(q_init=0.0, alpha=0.3, alpha_per_active=False), 2, 100, 30)
    assert a.alpha_eff == pytest.approx(0.01) and b.alpha_eff == pytest.approx(0.3)
    idx = np.arange(30)
    a.update(idx, 0, 1.0, None, -1, terminated=True)
    assert a.q_values(idx)[0] == pytest.approx(0.3)  # one update moves Q by α·δ


def test_truncation_bootstraps_termination_does_not():
    for terminated, expected in ((True, 0.5), (False, 0.5 + 0.5 * 0.9 * 2.0)):
        learner = SarsaLearner(SarsaConfig(q_init=0.0, alpha=0.5, gamma=0.9), 2, 4, 1)
        learner.w[1, 1] = 2.0
        learner.update(np.array([0]), 0, 1.0, np.array([1]), 1, terminated=terminated)
        assert learner.w[0, 0] == pytest.approx(expected)


def test_ties_are_broken_uniformly():
    rng = np.random.default_rng(2)
    q = np.array([1.0, 3.0, 3.0, 0.0, 3.0, 2.0])
    picks = np.bincount([argmax_random_tie(q, rng) for _ in range(3000)], minlength=6)
    assert picks[[0, 3, 5]].sum() == 0
    assert all(900 < picks[i] < 1100 for i in (1, 2, 4))


def test_epsilon_greedy_explores_at_rate_epsilon():
    rng = np.random.default_rng(3)
    q = np.array([0.0, 0.0, 5.0, 0.0, 0.0, 0.0])
    picks = np.array([epsilon_greedy(q, 0.3, rng) for _ in range(6000)])
    assert (picks != 2).mean() == pytest.approx(0.3 * 5 / 6, abs=0.03)


def test_save_load_round_trip_and_mismatch(tmp_path):
    meta = {"tiles": {"n_tilings": 32, "widths": (2.0, 30.0)}, "n_actions": 2}
    a = SarsaLearner(SarsaConfig(q_init=0.0, gamma=0.9), 2, 10, 2)
    a.w[:] = np.random.default_rng(4).normal(size=a.w.shape)
    path = a.save(tmp_path / "w.npz", meta)
    b = SarsaLearner(SarsaConfig(q_init=0.0, gamma=0.9, alpha=0.5), 2, 10, 2)
    b.load(path, meta)
    assert np.array_equal(a.w, b.w)
    with pytest.raises(ConfigMismatchError, match=r"tiles\.n_tilings"):
        b.load(path, {**meta, "tiles": {"n_tilings": 16, "widths": (2.0, 30.0)}})
    with pytest.raises(ConfigMismatchError, match=r"sarsa\.gamma"):
        SarsaLearner(SarsaConfig(q_init=0.0, gamma=0.5), 2, 10, 2).load(path, meta)
    (tmp_path / "junk.npz").write_bytes(b"not a file")
    with pytest.raises(ConfigMismatchError, match="not an evade weights file"):
        b.load(tmp_path / "junk.npz", meta)


def test_out_of_range_config_is_refused():
    with pytest.raises(ValueError, match="gamma"):
        SarsaConfig(q_init=0.0, gamma=1.5)


def _learner_for(coder):
    """A fresh two-action learner (Q = 0 everywhere) sized for ``coder``."""
    return SarsaLearner(SarsaConfig(q_init=0.0), 2, coder.n_features, coder.n_active)


def test_joint_tiling_weights_keep_their_hash_table(tmp_path):
    from agent.tiles import TileCoder, TileCoderConfig

    cfg = TileCoderConfig(
        lows=(0.0, 0.0),
        highs=(100.0, 100.0),
        widths=(10.0, 10.0),
        wrap=(False, False),
        n_tilings=2,
        joint=((0, 1),),
        joint_tilings=4,
    )
    rng = np.random.default_rng(5)
    states = rng.uniform(0, 100, size=(200, 2))
    coder = TileCoder(cfg)
    learner = _learner_for(coder)
    for x in states:
        learner.update(coder.encode(x), 0, rng.normal(), None, -1, terminated=True)
    path = learner.save(tmp_path / "w.npz", {"n": 1}, coder)
    fresh = TileCoder(cfg)
    twin = _learner_for(fresh)
    twin.load(path, {"n": 1}, fresh)
    for x in states[::-1]:  # a different order of first appearance would renumber the IHT
        assert twin.q_values(fresh.encode(x)).tolist() == learner.q_values(coder.encode(x)).tolist()
    with pytest.raises(ConfigMismatchError, match="no index hash table"):
        twin.load(
            _learner_for(fresh).save(tmp_path / "v.npz", {"n": 1}),
            {"n": 1},
            TileCoder(cfg),
        )
