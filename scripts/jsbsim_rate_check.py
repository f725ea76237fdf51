"""Does the learned policy still reach the goal as often at the new JSBSim FDM rate?

Three greedy evaluations of the learned policy on the same evaluation entries of one seed
(``harness.experiments.compare.evaluate``: ``spawn_streams(seed, EVALUATE)``, so episode i of every
run starts from the same entry), both UAVs on JSBSim:

* ``A``: weights trained at the reference rate, flown at the reference rate (before);
* ``B``: weights trained at the new rate, flown at the new rate (after: what a user now gets);
* ``C``: the reference weights flown at the new rate (the model change alone, same policy).

``B vs A`` and ``C vs A`` are paired comparisons of the goal indicator over the entries
(``harness.report.stats.paired_comparison``: the 2 x 2 table, McNemar exact and mid-p, Newcombe's
paired 95 % interval of the difference); each fraction also gets its Wilson interval.

Usage (the weights from ``evade train --dynamics jsbsim --seed 0`` at each rate, the reference
run with a ``--config`` that sets ``dynamics.jsbsim.fdm_rate: 100``; a training checkpoint
``runs/<run-id>/checkpoint_*.npz`` of each run at the same episode count works too)::

    nice -n 10 .venv/bin/python -m scripts.jsbsim_rate_check \\
        --reference-weights runs/<run-100hz>/weights.npz --weights runs/<run-50hz>/weights.npz \\
        --seed 0 --json /tmp/jsbsim_rate_check.json
"""

from __future__ import annotations

import argparse
import json
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

from agent.mdp import Ending
from harness.config import EvadeConfig, load_config, with_overrides
from harness.experiments.compare import evaluate
from harness.inprocess.batch import run_episodes
from harness.inprocess.checkpoint import (
    CheckpointError,
    capture,
    read_checkpoint,
    restore,
    write_checkpoint,
)
from harness.inprocess.components import make_learner, weights_meta
from harness.inprocess.world import TRAIN, spawn_streams
from harness.report.stats import paired_comparison, wilson
from sim_bridge.dynamics import FDM_RATE_HZ


def _config(base: str | None, rate: float) -> EvadeConfig:
    return with_overrides(
        load_config(base), {"dynamics.model": "jsbsim", "dynamics.jsbsim.fdm_rate": rate}
    )


def _evaluate(args: tuple[str | None, float, str, int, int]) -> dict:
    base, rate, weights, seed, episodes = args
    cfg = _config(base, rate)
    learner = make_learner(cfg)
    try:  # a training checkpoint (runs/<run-id>/checkpoint_*.npz) is accepted too
        restore(read_checkpoint(weights), learner, spawn_streams(seed))
    except CheckpointError:
        learner.load(weights, weights_meta(cfg))
    res = evaluate(cfg, seed, "learned", episodes=episodes, learner=learner)
    return {"ending": res.ending.tolist(), "steps": res.steps.tolist(), "wall": res.wall}


def continue_training(
    checkpoint: str, episodes: int, rate: float, out: str, base: str | None = None
) -> None:
    """Learn ``episodes`` more Sarsa episodes from a training checkpoint at ``rate`` Hz (its
    weights, traces, hash table and generator states: the entries a run resumed from it would
    meet) and write the result as a checkpoint ``out``."""
    cfg = _config(base, rate)
    ckpt = read_checkpoint(checkpoint)
    learner = make_learner(cfg)
    streams = spawn_streams(ckpt.seed, TRAIN)
    restore(ckpt, learner, streams)
    run_episodes(cfg, n=episodes, policy="learned", streams=streams,
                 learner=learner, learning=True)  # fmt: skip
    done = ckpt.episodes + episodes
    write_checkpoint(out, capture(learner, streams, episodes=done, total=ckpt.total,
                                  seed=ckpt.seed, meta=ckpt.meta))  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--reference-weights", help="trained at the reference rate")
    p.add_argument("--weights", help="trained at the new rate (without it: runs A and C only)")
    p.add_argument("--reference-rate", type=float, default=100.0, help="Hz (default 100)")
    p.add_argument("--rate", type=float, default=FDM_RATE_HZ, help="Hz (default: the default)")
    p.add_argument("--config", help="YAML config (default: the embedded defaults)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--episodes", type=int, help="evaluation entries (default: the config's)")
    p.add_argument("--workers", type=int, default=3, help="processes (one per evaluation)")
    p.add_argument("--runs", default="A,B,C", help="which of the runs A, B, C (default all)")
    p.add_argument("--json", help="write the result here too")
    p.add_argument("--continue", dest="cont", nargs=3, metavar=("CHECKPOINT", "EPISODES", "OUT"),
                   help="instead: learn EPISODES more from CHECKPOINT at --rate")  # fmt: skip
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    if a.cont:
        continue_training(a.cont[0], int(a.cont[1]), a.rate, a.cont[2], a.config)
        return 0
    if a.reference_weights is None:
        print("error: --reference-weights is required", file=sys.stderr)
        return 2
    for w in (a.reference_weights, a.weights):
        if w is not None and not Path(w).is_file():
            print(f"error: no weights file {w}", file=sys.stderr)
            return 2
    n = a.episodes or load_config(a.config).evaluate.episodes
    jobs = {
        "A": (a.config, a.reference_rate, a.reference_weights, a.seed, n),
        "B": (a.config, a.rate, a.weights, a.seed, n),
        "C": (a.config, a.rate, a.reference_weights, a.seed, n),
    }
    if a.weights is None:
        del jobs["B"]
    for k in [k for k in jobs if k not in a.runs.split(",")]:
        del jobs[k]
    with ProcessPoolExecutor(max_workers=max(1, a.workers)) as pool:
        runs = dict(zip(jobs, pool.map(_evaluate, jobs.values()), strict=True))
    goal = {k: np.asarray(r["ending"]) == int(Ending.GOAL) for k, r in runs.items()}
    label = {
        "A": f"reference weights at {a.reference_rate:g} Hz",
        "B": f"new weights at {a.rate:g} Hz",
        "C": f"reference weights at {a.rate:g} Hz",
    }
    out: dict = {"seed": a.seed, "entries": n, "runs": {}, "paired": {}}
    print(f"seed {a.seed}, {n} evaluation entries, learned policy, both UAVs on JSBSim\n")
    print("| run | goal [Wilson 95 %] | mean steps |")
    print("|---|---|---|")
    for k, g in goal.items():
        lo, hi = wilson(float(g.mean()), n)
        steps = float(np.mean(runs[k]["steps"]))
        out["runs"][k] = {"label": label[k], "goal": float(g.mean()), "wilson95": [lo, hi],
                          "mean_steps": steps}  # fmt: skip
        print(f"| {k}: {label[k]} | {g.mean():.3f} [{lo:.3f}, {hi:.3f}] | {steps:.1f} |")
    print("\n| pair | goal diff [Newcombe paired 95 %] | only first / only second "
          "| McNemar exact p | mid-p |")  # fmt: skip
    print("|---|---|---|---|---|")
    for first, second in (("B", "A"), ("C", "A")):
        if first not in goal or second not in goal:
            continue
        pc = paired_comparison([goal[first]], [goal[second]], over_seeds=False)
        out["paired"][f"{first} vs {second}"] = pc
        lo, hi = pc["ci95"]
        print(f"| {first} vs {second} | {pc['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}] | "
              f"{pc['b']} / {pc['c']} | {pc['p_exact']:.3g} | {pc['p_midp']:.3g} |")  # fmt: skip
    if a.json:
        Path(a.json).write_text(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
