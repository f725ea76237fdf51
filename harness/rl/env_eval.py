"""Test any policy of the Gymnasium env on the very entries every evade policy is tested on.

``evade compare`` / ``reproduce`` test random, fixed-rule, to-goal and the Sarsa policy of seed
``s`` on the evaluation streams ``spawn_streams(s, EVALUATE)``: one entry stream with four draws
per episode, so entry *i* is the same for every policy (:mod:`harness.report.stats` pairs on it).
:func:`run_on_entries` plays a policy of the env (a stable-baselines3 model, say) on those same
entries: :class:`harness.rl.gym_env.EvadeEnv` reset once with ``seed=s`` and
``options={"purpose": "evaluate"}``, then episode after episode without a seed. The endings it
returns pair, entry by entry, with ``harness.experiments.compare.evaluate(cfg, s, policy)``'s (a
test checks bit equality for the baselines played through the env).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import EvadeConfig
from harness.rl.gym_env import EvadeEnv

Act = Callable[[np.ndarray], int]  # observation (as the env returns it) → action 0..5


def run_on_entries(
    act: Act,
    seed: int,
    episodes: int,
    *,
    cfg: EvadeConfig | None = None,
    normalize: bool = True,
    env: EvadeEnv | None = None,
    on_start: Callable[[EvadeEnv], None] | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``episodes`` episodes of ``act`` on seed ``seed``'s evaluation entries.

    ``env``: the env to use (default a new ``EvadeEnv(cfg, normalize=normalize)``); it is reset
    with the evaluation streams of ``seed`` first. ``on_start(env)`` is called before each
    episode's first action (a stateful policy resets there); ``progress(1)`` after each episode.
    Returns (ending codes as indices of :data:`agent.mdp.ENDING_NAMES`, int8; decision steps).
    """
    env = env if env is not None else EvadeEnv(cfg, normalize=normalize)
    codes = {name: i for i, name in enumerate(ENDING_NAMES)}
    ending = np.empty(episodes, dtype=np.int8)
    steps = np.empty(episodes, dtype=np.int64)
    obs, _ = env.reset(seed=seed, options={"purpose": "evaluate"})
    for k in range(episodes):
        if k:
            obs, _ = env.reset()
        if on_start is not None:
            on_start(env)
        n = 0
        while True:
            obs, _r, term, trunc, info = env.step(int(act(obs)))
            n += 1
            if term or trunc:
                break
        ending[k], steps[k] = codes[info["ending"]], n
        if progress is not None:
            progress(1)
    return ending, steps
