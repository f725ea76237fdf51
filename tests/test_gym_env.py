"""The Gymnasium wrapper passes the env checker and is deterministic by seed."""

import numpy as np
from gymnasium.utils.env_checker import check_env

from harness.gym_env import EvadeEnv


def test_env_checker():
    check_env(EvadeEnv(), skip_render_check=True)


def rollout(seed, n_steps=400):
    env = EvadeEnv()
    obs, _ = env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    out = [obs]
    endings = []
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(int(rng.integers(6)))
        out.append(np.append(obs, r))
        if term or trunc:
            endings.append(info["ending"])
            obs, _ = env.reset()
    return np.concatenate(out), endings


def test_same_seed_same_rollout():
    a, ea = rollout(11)
    b, eb = rollout(11)
    c, _ = rollout(12)
    assert np.array_equal(a, b) and ea == eb and len(ea) > 3
    assert not np.array_equal(a[: len(c)], c[: len(a)])
    assert set(ea) <= {"collision", "goal", "attack", "out", "timeout"}
