"""Core speeds on one core: tile encodes/s, Sarsa learning steps/s, kinematic episodes/s.

Targets (issue 2): kinematic learning ≥ 5,000 episodes/s on one core. JIT compilation is
excluded (every kernel runs once before timing).
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit

from agent.sarsa import sarsa_update
from agent.tiles import encode_into
from harness.config import load_config
from harness.experiments.compare import warm_up
from harness.inprocess.batch import run_episodes
from harness.inprocess.components import make_learner
from harness.inprocess.world import spawn_streams


@njit(cache=True)
def _encode_many(xs, tiles, out):
    total = 0
    for i in range(xs.shape[0]):
        total += encode_into(xs[i], *tiles, out)
    return total


@njit(cache=True)
def _learn_many(xs, w, z, tiles, idx, alpha):
    for i in range(xs.shape[0]):
        n = encode_into(xs[i], *tiles, idx)
        q = 0.0
        a = i % w.shape[1]
        for j in range(n):
            q += w[idx[j], a]
        sarsa_update(w, z, idx, n, a, 1.0 - q, alpha, 0.0, False)


def _states(n: int) -> np.ndarray:
    rng = np.random.default_rng(0)
    lo = np.array([10, 0, 0, 0, 10, 0, 0, 0], dtype=float)
    hi = np.array([20, 360, 750, 360, 20, 360, 750, 360], dtype=float)
    return rng.uniform(lo, hi, size=(n, 8))


def run() -> dict[str, float]:
    """Measure and return the core speeds."""
    cfg = load_config(None)
    learner = make_learner(cfg)
    args = learner.coder.kernel_args()
    xs = _states(200_000)
    out = np.empty(learner.coder.n_active, dtype=np.int64)
    _encode_many(xs[:10], args, out)
    t = time.perf_counter()
    _encode_many(xs, args, out)
    enc = len(xs) / (time.perf_counter() - t)
    _learn_many(xs[:10], learner.w, learner.z, args, out, learner.alpha_eff)
    t = time.perf_counter()
    _learn_many(xs, learner.w, learner.z, args, out, learner.alpha_eff)
    learn = len(xs) / (time.perf_counter() - t)

    warm_up(cfg)
    learner = make_learner(cfg)
    tr = run_episodes(
        cfg,
        n=cfg.train.episodes,
        policy="learned",
        streams=spawn_streams(0),
        learner=learner,
        learning=True,
    )
    ev = run_episodes(
        cfg,
        n=cfg.evaluate.episodes,
        policy="learned",
        streams=spawn_streams(0, 1),
        learner=learner,
    )
    return {
        "tile_encodes_per_s": enc,
        "sarsa_learning_steps_per_s": learn,
        "kinematic_learning_episodes_per_s": len(tr) / tr.wall,
        "kinematic_learning_decisions_per_s": float(tr.steps.sum()) / tr.wall,
        "kinematic_test_episodes_per_s": len(ev) / ev.wall,
        "paper_training_run_s": tr.wall,
    }
