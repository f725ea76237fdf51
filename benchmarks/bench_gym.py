"""Gymnasium env speed: env steps per CPU second and per wall second, one env, random actions.

``compiled``: the default (both UAVs kinematic: a decision period is one compiled call,
:func:`harness.inprocess.fastloop.fly_period`); ``python``: the same env through the Python world
loop (:meth:`harness.inprocess.world.World.fly`). CPU seconds are the process's own, so they say
little about the machine's load; wall seconds say what a training run waits for. JIT excluded
(warm-up). With stable-baselines3 installed, also PPO / DQN training steps per CPU second (tuned
presets).
"""

from __future__ import annotations

import os
import time
from typing import Any

import numpy as np


def _env_rate(compiled: bool, cpu_seconds: float = 3.0) -> dict[str, float]:
    import harness.rl.gym_env as ge

    saved = ge._compiled_fly
    if not compiled:
        ge._compiled_fly = lambda w: None
    try:
        env = ge.EvadeEnv()
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        for _ in range(300):  # warm-up (JIT, caches)
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            if term or trunc:
                env.reset()
        n = 0
        t0, c0 = time.perf_counter(), time.process_time()
        while time.process_time() - c0 < cpu_seconds:
            _, _, term, trunc, _ = env.step(int(rng.integers(6)))
            n += 1
            if term or trunc:
                env.reset()
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    finally:
        ge._compiled_fly = saved
    return {"steps_per_cpu_s": n / cpu, "steps_per_wall_s": n / wall}


def _sb3_rate(algo: str, steps: int = 4096) -> float:
    from harness.experiments.sb3_baselines import train_model

    train_model(algo, "tuned", 0, 256)  # imports and JIT outside the timing
    c0 = time.process_time()
    train_model(algo, "tuned", 0, steps)
    return steps / (time.process_time() - c0)


def run() -> dict[str, Any]:
    """Measure and return the env speeds (and SB3's, when installed)."""
    out: dict[str, Any] = {"loadavg_1min": os.getloadavg()[0]}
    out["compiled"] = _env_rate(True)
    out["python"] = _env_rate(False)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        return out
    out["sb3_steps_per_cpu_s"] = {a: _sb3_rate(a) for a in ("ppo", "dqn")}
    return out
