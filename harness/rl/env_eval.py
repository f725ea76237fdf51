"""Test any policy of the Gymnasium env on the very entries every evade policy is tested on.

``evade compare`` / ``reproduce`` test random, fixed-rule, to-goal and the Sarsa policy of seed
``s`` on the evaluation streams ``spawn_streams(s, EVALUATE)``: one entry stream with four draws
per episode, so entry *i* is the same for every policy (:mod:`harness.report.stats` pairs on it).
:func:`run_on_entries` plays a policy of the env (a stable-baselines3 model, say) on those same
entries: :class:`harness.rl.gym_env.EvadeEnv` reset once with ``seed=s`` and
``options={"purpose": "evaluate"}``, then episode after episode without a seed. The endings it
returns pair, entry by entry, with ``harness.experiments.compare.evaluate(cfg, s, policy)``'s (a
test checks bit equality for the baselines played through the env).

:func:`run_policy_on_entries` does the same for any ``--policy`` (a built-in or a user policy,
:mod:`harness.inprocess.user_policy`): the env gives it the raw 8 state variables, as every other
path does; a user policy's fault ends that entry as ABORT (not counted).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from agent.mdp import E_ABORT, ENDING_NAMES
from agent.policies import Policy
from agent.user_policy import GuardedPolicy, PolicyFaultError
from harness.config import EvadeConfig, load_config
from harness.inprocess.user_policy import (
    PolicyStoppedError,
    is_builtin,
    load_user_policy,
    stop_message,
)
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


def run_policy_on_entries(
    policy: str | Policy,
    seed: int,
    episodes: int,
    *,
    cfg: EvadeConfig | None = None,
    progress: Callable[[int], None] | None = None,
    on_fault: Callable[[int, str], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """``episodes`` episodes of ``policy`` (a ``--policy`` text or a loaded policy) on seed
    ``seed``'s evaluation entries, through the env with raw observations.

    A built-in draws from the env's attack stream as it would in-process (the env's ``policy``
    Generator). A user policy's fault (:class:`agent.user_policy.PolicyFaultError`) ends the
    entry as ABORT (``on_fault(episode, message)``); more than ``link.max_aborts`` in a row
    raise :class:`harness.inprocess.user_policy.PolicyStoppedError`. Returns what
    :func:`run_on_entries` returns.
    """
    from harness.inprocess.components import make_policy

    cfg = cfg if cfg is not None else load_config(None)
    if isinstance(policy, str):
        policy = (
            make_policy(policy, cfg)
            if is_builtin(policy)
            else load_user_policy(policy, cfg, seed=seed)
        )
    pol = policy
    env = EvadeEnv(cfg, normalize=False)
    rng: list[np.random.Generator] = []

    def on_start(e: EvadeEnv) -> None:
        assert e._world is not None  # reset() made it
        rng[:] = [e._world.streams.policy]
        pol.reset()

    guarded = isinstance(pol, GuardedPolicy)
    ending = np.empty(episodes, dtype=np.int8)
    steps = np.empty(episodes, dtype=np.int64)
    codes = {name: i for i, name in enumerate(ENDING_NAMES)}
    in_a_row = 0
    obs, _ = env.reset(seed=seed, options={"purpose": "evaluate"})
    for k in range(episodes):
        if k:
            obs, _ = env.reset()
        on_start(env)
        n = 0
        try:
            while True:
                obs, _r, term, trunc, info = env.step(int(pol.act(obs, rng[0])))
                n += 1
                if term or trunc:
                    break
            ending[k], steps[k] = codes[info["ending"]], n
            in_a_row = 0
        except PolicyFaultError as exc:
            ending[k], steps[k] = E_ABORT, n
            in_a_row += 1
            if on_fault is not None:
                on_fault(k, str(exc))
            if guarded and in_a_row > cfg.link.max_aborts:
                raise PolicyStoppedError(stop_message(in_a_row, str(exc))) from None
        if progress is not None:
            progress(1)
    return ending, steps
