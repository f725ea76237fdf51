"""How far the kinematic surrogate is from JSBSim for the same policies and seeds.

Two measurements (docs/dynamics.md shows and discusses the numbers):

* trajectories: for the same entries (``harness.inprocess.world.spawn_streams(seed, EVALUATE)``),
fly the
  deterministic policies (to-goal, fixed-rule) on both models through the same Python world
  loop (:class:`harness.inprocess.batch.WorldRunner`) and compare f's tracks sample by sample (every
  control period, 0.1 s): horizontal distance between the two f positions at equal times, over
  the time both episodes last; also whether the ending is the same and the difference in steps;
* success rates: ending fractions of random, fixed-rule and to-goal on both models, and of a
  learned policy trained on the kinematic model (``harness.experiments.compare.train``) and then
  evaluated on both (``harness.experiments.compare.evaluate``, the evaluation streams of each seed).

Usage::

    nice -n 19 .venv/bin/python -m scripts.compare_dynamics --seeds 0 1 --episodes 300 \\
        --track-episodes 100 --json docs/results/compare_dynamics.json
    .venv/bin/evade report --all-docs   # docs/dynamics.md's dynamics-compare-* blocks
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from agent.mdp import Ending
from harness.config import EvadeConfig, load_config, with_overrides
from harness.experiments.compare import evaluate, train, warm_up
from harness.inprocess.batch import WorldRunner
from harness.inprocess.world import EVALUATE, Track, spawn_streams

MODELS = ("kinematic", "jsbsim")
ENDINGS = ("collision", "goal", "attack", "out", "timeout")


def configs(path: str | None) -> dict[str, EvadeConfig]:
    """The same configuration on each model."""
    base = load_config(path)
    return {m: with_overrides(base, {"dynamics.model": m}) for m in MODELS}


def track_distances(
    cfgs: dict[str, EvadeConfig], seed: int, policy: str, n: int
) -> dict[str, float | list[float]]:
    """Fly ``n`` episodes of ``policy`` on both models from the same entries; compare f."""
    tracks: dict[str, list[Track]] = {}
    results = {}
    for m in MODELS:
        tracks[m] = []
        results[m] = WorldRunner(cfgs[m], spawn_streams(seed, EVALUATE)).batch(
            n, policy, None, False, tracks=tracks[m]
        )
    means, maxes, finals = [], [], []
    for a, b in zip(tracks["kinematic"], tracks["jsbsim"], strict=True):
        k = min(len(a.f), len(b.f))
        d = np.hypot(*(np.asarray(a.f[:k]) - np.asarray(b.f[:k])).T)
        means.append(float(d.mean()))
        maxes.append(float(d.max()))
        finals.append(float(d[-1]))
    ek, ej = results["kinematic"].ending, results["jsbsim"].ending
    dsteps = results["jsbsim"].steps - results["kinematic"].steps
    return {
        "episodes": n,
        "mean_distance_m": float(np.mean(means)),
        "median_of_episode_means_m": float(np.median(means)),
        "p90_of_episode_means_m": float(np.percentile(means, 90)),
        "max_distance_m": float(np.max(maxes)),
        "mean_of_episode_max_m": float(np.mean(maxes)),
        "same_ending_fraction": float(np.mean(ek == ej)),
        "mean_steps_difference_jsbsim_minus_kinematic": float(dsteps.mean()),
        "mean_abs_steps_difference": float(np.abs(dsteps).mean()),
        "endings_kinematic": _fractions(ek),
        "endings_jsbsim": _fractions(ej),
    }


def _fractions(ending: np.ndarray) -> dict[str, float]:
    return {name: float(np.mean(ending == int(Ending[name.upper()]))) for name in ENDINGS} | {
        "n": int(len(ending))
    }


def success_rates(
    cfgs: dict[str, EvadeConfig], seed: int, episodes: int
) -> dict[str, dict[str, dict[str, float]]]:
    """Ending fractions of every policy on both models; learned = trained on kinematic."""
    learner, tr = train(cfgs["kinematic"], seed)
    out: dict[str, dict[str, dict[str, float]]] = {}
    for policy in ("random", "fixed-rule", "to-goal", "learned"):
        out[policy] = {}
        for m in MODELS:
            learned = policy == "learned"
            res = evaluate(
                cfgs[m],
                seed,
                policy,
                episodes=episodes,
                learner=learner if learned else None,
            )
            out[policy][m] = _fractions(res.ending) | {
                "mean_steps": float(res.steps.mean()),
                "episodes_per_s": len(res) / max(res.wall, 1e-9),
            }
    out["_train"] = {"kinematic": {"episodes": float(len(tr)), "wall_s": tr.wall}}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None, help="YAML config (default: embedded defaults)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0])
    ap.add_argument("--episodes", type=int, default=300, help="evaluation episodes per policy")
    ap.add_argument("--track-episodes", type=int, default=100, help="paired episodes per policy")
    ap.add_argument("--json", default=None, help="write all numbers here")
    args = ap.parse_args(argv)
    cfgs = configs(args.config)
    warm_up(cfgs["kinematic"])
    t0 = time.perf_counter()
    report: dict = {"seeds": args.seeds, "episodes": args.episodes, "by_seed": {}}
    for seed in args.seeds:
        per = {
            "tracks": {
                p: track_distances(cfgs, seed, p, args.track_episodes)
                for p in ("to-goal", "fixed-rule")
            },
            "success": success_rates(cfgs, seed, args.episodes),
        }
        report["by_seed"][str(seed)] = per
        print(json.dumps({str(seed): per}, indent=1), flush=True)
    report["wall_s"] = time.perf_counter() - t0
    if args.json:
        Path(args.json).write_text(json.dumps(report, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
