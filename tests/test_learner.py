"""The one Learner: the tile coder and the Sarsa learner as one object, same files, same draws."""

import numpy as np
import pytest

from agent.learner import Learner
from agent.sarsa import ConfigMismatchError, SarsaConfig, SarsaLearner
from agent.tiles import TileCoder, TileCoderConfig

TILES = TileCoderConfig(
    lows=(0.0, 0.0),
    highs=(10.0, 360.0),
    widths=(2.0, 90.0),
    wrap=(False, True),
    n_tilings=4,
    joint=((0, 1),),
    joint_tilings=2,
    hash_size=64,
)
META = {"tiles": "two variables", "n": 2}


def _pair_and_learner() -> tuple[TileCoder, SarsaLearner, Learner]:
    coder = TileCoder(TILES)
    sarsa = SarsaLearner(SarsaConfig(q_init=0.0), 3, coder.n_features, coder.n_active)
    return coder, sarsa, Learner.fresh(TILES, SarsaConfig(q_init=0.0), 3)


def _states(n: int) -> np.ndarray:
    return np.random.default_rng(4).uniform((0.0, 0.0), (10.0, 360.0), size=(n, 2))


def test_the_learner_learns_and_acts_as_the_pair_did_and_writes_the_same_file(tmp_path):
    coder, sarsa, learner = _pair_and_learner()
    ra, rb = np.random.default_rng(9), np.random.default_rng(9)
    for s, s2 in zip(_states(200), _states(201)[1:], strict=True):
        a_pair = sarsa.act(coder.encode(s), ra)
        a_one = learner.act(s, rb)
        assert a_pair == a_one
        d_pair = sarsa.update(coder.encode(s), a_pair, 1.0, coder.encode(s2), 0, terminated=False)
        d_one = learner.update(
            learner.encode(s), a_one, 1.0, learner.encode(s2), 0, terminated=False
        )
        assert d_pair == d_one
    assert learner.w.tobytes() == sarsa.w.tobytes()
    pair_file = sarsa.save(tmp_path / "pair.npz", META, coder)
    one_file = learner.save(tmp_path / "one.npz", META)
    with np.load(pair_file) as a, np.load(one_file) as b:
        assert sorted(a.files) == sorted(b.files) and "iht_keys" in a.files  # joint: the IHT too
        for name in a.files:
            assert a[name].tobytes() == b[name].tobytes()
    back = Learner.fresh(TILES, SarsaConfig(q_init=0.0), 3)
    back.load(pair_file, META)  # the pair's file loads into the one object, IHT and all
    for s in _states(50):
        assert back.q_values(s).tolist() == learner.q_values(s).tolist()
    with pytest.raises(ConfigMismatchError, match="another configuration"):
        back.load(one_file, {**META, "n": 3})


def test_a_coder_copy_shares_the_weights_but_grows_its_own_hash_table():
    learner = Learner.fresh(TILES, SarsaConfig(q_init=0.0), 3)
    twin = learner.with_coder_copy()
    assert twin.sarsa is learner.sarsa and twin.w is learner.w
    before = len(learner.coder.iht)
    for s in _states(30):
        twin.encode(s)
    assert len(twin.coder.iht) > before == len(learner.coder.iht)
