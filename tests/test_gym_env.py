"""The Gymnasium environment: registered ids, the env checker (normalised and raw
observations, rendering), normalisation, rendering, vector envs, determinism by seed."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from harness.rl.gym_env import EvadeEnv, normalize_observation


@pytest.mark.parametrize("normalize", [True, False])
def test_env_checker(normalize):
    env = gym.make("evade/EnemyAvoidance-v0", normalize=normalize, render_mode="rgb_array")
    check_env(env.unwrapped)  # made by gym.make: the checker also tries render_mode=None


@pytest.mark.process
def test_registered_ids_after_importing_harness():
    code = (
        "import gymnasium as gym, harness\n"
        "env = gym.make('evade/EnemyAvoidance-v0')\n"
        "print(env.observation_space, env.spec.id)\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "Box(-1.0, 1.0, (8,), float32) evade/EnemyAvoidance-v0" in r.stdout
    env = gym.make("harness.rl.gym_env:evade/EnemyAvoidanceJSBSim-v0")  # module:id needs no import
    assert env.unwrapped.cfg.dynamics.model == "jsbsim"


def test_normalised_observations_are_the_raw_ones_scaled():
    norm = gym.make("evade/EnemyAvoidance-v0").unwrapped
    raw = gym.make("evade/EnemyAvoidance-v0", normalize=False).unwrapped
    s = raw.scenario
    o_n, _ = norm.reset(seed=5)
    o_r, _ = raw.reset(seed=5)
    rng = np.random.default_rng(5)
    seen = []
    for _ in range(300):
        assert o_n.dtype == np.float32 and np.all(np.abs(o_n) <= 1.0)
        np.testing.assert_allclose(o_n, normalize_observation(o_r, s), atol=1e-6)
        seen.append(o_n)
        a = int(rng.integers(6))
        o_n, _, term, trunc, _ = norm.step(a)
        o_r, _, term_r, trunc_r, _ = raw.step(a)
        assert (term, trunc) == (term_r, trunc_r)
        if term or trunc:
            o_n, _ = norm.reset()
            o_r, _ = raw.reset()
    seen = np.array(seen)
    assert np.ptp(seen, axis=0).min() > 0.1  # every variable moves
    # the scaling as documented: dead ahead is 0, behind is ±1; speeds' limits are ±1
    assert normalize_observation(np.array([10, 0, 0, 180, 20, 359, 750, 90.0]), s).tolist() == [
        -1.0, 0.0, -1.0, -1.0, 1.0, pytest.approx(-1 / 180), 1.0, 0.5,
    ]  # fmt: skip


def test_render_rgb_array_and_none():
    env = gym.make("evade/EnemyAvoidance-v0", render_mode="rgb_array")
    env.reset(seed=3)
    first = env.render()
    for _ in range(5):
        env.step(0)
    img = env.render()
    assert img.shape == (360, 480, 3) and img.dtype == np.uint8
    assert img.std() > 10 and not np.array_equal(first, img)  # a picture, and it moves
    quiet = gym.make("evade/EnemyAvoidance-v0")
    quiet.reset(seed=3)
    assert quiet.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        EvadeEnv(render_mode="human")


def _single_rollouts(seeds, actions):
    """Per seed, the observations a single env returns for ``actions`` (auto-reset as the
    vector envs do by default: the step after an ending returns the reset observation)."""
    out = []
    for seed in seeds:
        env = gym.make("evade/EnemyAvoidance-v0")
        obs, _ = env.reset(seed=seed)
        seen, done = [obs], False
        for a in actions:
            if done:
                obs, _ = env.reset()
                done = False
            else:
                obs, _, term, trunc, _ = env.step(int(a))
                done = term or trunc
            seen.append(obs)
        out.append(np.array(seen))
    return out


@pytest.mark.process
@pytest.mark.parametrize("mode", ["make_vec sync", "make_vec async", "SyncVectorEnv",
                                  "AsyncVectorEnv"])  # fmt: skip
def test_vector_envs_are_the_single_env_side_by_side(mode):
    make = lambda: gym.make("evade/EnemyAvoidance-v0")  # noqa: E731
    if mode.startswith("make_vec"):
        envs = gym.make_vec("evade/EnemyAvoidance-v0", num_envs=2,
                            vectorization_mode=mode.split()[1])  # fmt: skip
    elif mode == "SyncVectorEnv":
        envs = gym.vector.SyncVectorEnv([make, make])
    else:
        envs = gym.vector.AsyncVectorEnv([make, make])
    try:
        rng = np.random.default_rng(2)
        actions = rng.integers(6, size=(40, 2))
        obs, _ = envs.reset(seed=10)  # env i is reset with seed 10 + i
        seen = [obs]
        ended = 0
        for a in actions:
            obs, rew, term, trunc, _ = envs.step(a)
            assert obs.shape == (2, 8) and rew.shape == (2,) and np.all(np.abs(obs) <= 1.0)
            ended += int(np.sum(term | trunc))
            seen.append(obs)
        seen = np.array(seen)
        assert ended >= 2  # episodes ended and the envs reset themselves
        (ref0,) = _single_rollouts([10], actions[:, 0])
        (ref1,) = _single_rollouts([11], actions[:, 1])
        np.testing.assert_array_equal(seen[:, 0], ref0)
        np.testing.assert_array_equal(seen[:, 1], ref1)
    finally:
        envs.close()


def test_compiled_period_is_the_python_world_loop():
    """The env flies a decision period of two kinematic UAVs in one compiled call; the same
    episodes as :meth:`harness.inprocess.world.World.fly`, bit for bit."""
    import harness.rl.gym_env as ge

    fast = rollout(21, 300)
    saved = ge._compiled_fly
    ge._compiled_fly = lambda w: None
    try:
        slow = rollout(21, 300)
    finally:
        ge._compiled_fly = saved
    assert np.array_equal(fast[0], slow[0]) and fast[1] == slow[1]
    jsb = EvadeEnv(dynamics="jsbsim")
    jsb.reset(seed=0)
    assert ge._compiled_fly(jsb._world) is None  # JSBSim flies through World.fly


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
