"""Learned vs the baselines on every scenario variant (issue 28, docs/scenarios.md).

Design, per variant of :data:`VARIANTS` (the paper's scenario, pursuit, two enemies, both):
the k-th tuning seed of ``configs/protocol.yaml`` (0–4) is paired with its k-th test seed
(100–104). A Sarsa learner is trained from zero weights on the tuning seed's training streams
(``spawn_streams(tuning, TRAIN)``, :func:`harness.experiments.compare.train`); then the learned
policy and the three baselines (random, fixed-rule, to-goal) are tested greedily on the *test*
seed's evaluation entries (``spawn_streams(test, EVALUATE)``,
:func:`harness.experiments.compare.evaluate`). So every policy meets the same entries (paired),
and no entry was seen by a choice of the configuration (held out). Each variant's config is its
file (``configs/pursuit.yaml``, ``configs/two_enemies.yaml``) over the embedded defaults.

Statistics are the headline's (:mod:`harness.report.stats`): the learned policy over seeds
(t-interval), the baselines pooled (Wilson), and every learned-vs-baseline pair on the same
entries (Newcombe's paired interval, McNemar exact and mid-p, the per-seed t-interval).

The JSON (``docs/results/scenarios.json``) holds each variant's per-seed metrics and every test
episode's ending (one letter an episode), so :func:`scenario_tables` and :func:`scenario_figure`
regenerate the docs table and the figure from it (``evade report --all-docs``).
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import EvadeConfig, load_config, parse_config, with_overrides
from harness.config.protocol import load_protocol
from harness.experiments.backends import PoolBackend
from harness.experiments.compare import evaluate, train, warm_up
from harness.inprocess.components import POLICIES
from harness.report.stats import BASELINES, paired_comparisons, per_seed_metrics, summarise
from harness.report.tables import md_table, paired_rows, table_rows

ROOT = Path(__file__).resolve().parents[2]
VARIANTS: dict[str, tuple[str | None, dict[str, Any]]] = {
    "paper": (None, {}),
    "pursuit": ("configs/pursuit.yaml", {}),
    "two_enemies": ("configs/two_enemies.yaml", {}),
    "pursuit_two": ("configs/pursuit.yaml", {"scenario.n_enemies": 2}),
}
"""Variant name → (config file relative to the repository, or None for the embedded defaults;
overrides on top)."""
PAIRS = tuple(("learned", b) for b in BASELINES)
CHAR = {"none": "n", "collision": "c", "goal": "g", "attack": "a", "out": "o", "timeout": "t"}
CHAR |= {"link_lost": "l", "abort": "x"}
Progress = Callable[[str, int], None]


def variant_config(name: str) -> EvadeConfig:
    """The config of variant ``name`` (:data:`VARIANTS`)."""
    if name not in VARIANTS:
        raise ValueError(f"unknown variant {name!r}; choose from {', '.join(VARIANTS)}")
    path, over = VARIANTS[name]
    cfg = load_config(ROOT / path if path else None)
    return with_overrides(cfg, over) if over else cfg


def _job(
    cfg_data: dict[str, Any],
    variant: str,
    policy: str | None,
    train_seed: int,
    test_seed: int,
    n_train: int,
    n_eval: int,
    sink: Any,
) -> dict[str, Any]:
    """One job: ``policy`` None trains on ``train_seed`` and tests the learned policy, else it
    tests the baseline ``policy``; both on ``test_seed``'s evaluation entries."""
    cfg = parse_config(cfg_data, f"<{variant}>")
    warm_up(cfg)
    label = f"{variant} {train_seed}->{test_seed}"

    def progress(what: str, n: int) -> None:
        sink.put((f"{label} {what}", n))

    learner = None
    train_eps = 0.0
    if policy is None:
        learner, tr = train(cfg, train_seed, episodes=n_train, progress=progress)
        train_eps = len(tr) / max(tr.wall, 1e-9)
    name = policy or "learned"
    res = evaluate(cfg, test_seed, name, episodes=n_eval, learner=learner, progress=progress)
    return {
        "variant": variant,
        "policy": name,
        "test_seed": test_seed,
        "metrics": per_seed_metrics(res.ending, res.steps),
        "endings": "".join(CHAR[ENDING_NAMES[int(c)]] for c in res.ending),
        "train_eps": train_eps,
    }


def run_scenarios(
    variants: list[str],
    *,
    train_episodes: int,
    eval_episodes: int,
    n_seeds: int = 5,
    workers: int = 1,
    progress: Progress | None = None,
) -> dict[str, Any]:
    """Train and test every variant (module docstring); the JSON-ready result."""
    seeds = load_protocol().seeds
    tuning, test = list(seeds.tuning)[:n_seeds], list(seeds.test)[:n_seeds]
    if len(tuning) < n_seeds or len(test) < n_seeds:
        raise ValueError(f"configs/protocol.yaml has fewer than {n_seeds} tuning or test seeds")
    jobs: list[tuple[Any, ...]] = []
    for policy in (None, *BASELINES):  # the trainings first: the longest jobs
        for v in variants:
            data = variant_config(v).model_dump()
            for a, b in zip(tuning, test, strict=True):
                jobs.append((data, v, policy, a, b, train_episodes, eval_episodes))
    load0, cpu0, t0 = os.getloadavg()[0], _cpu(), time.perf_counter()
    done = PoolBackend(workers).map(_job, jobs, lambda m: progress and progress(*m))
    out: dict[str, Any] = {
        "scenarios": {},
        "train_seeds": tuning,
        "test_seeds": test,
        "train_episodes": train_episodes,
        "eval_episodes": eval_episodes,
        "workers": workers,
        "wall_s": round(time.perf_counter() - t0, 1),
        "cpu_s": round(_cpu() - cpu0, 1),
        "load_1min": [round(load0, 2), round(os.getloadavg()[0], 2)],
    }
    for v in variants:
        path, over = VARIANTS[v]
        rows = [d for d in done if d["variant"] == v]
        by = {p: sorted((d for d in rows if d["policy"] == p), key=lambda d: d["test_seed"])
              for p in POLICIES}  # fmt: skip
        out["scenarios"][v] = {
            "config": path or "configs/default.yaml",
            "overrides": over,
            "per_seed": {p: [d["metrics"] for d in by[p]] for p in POLICIES},
            "endings": {p: [d["endings"] for d in by[p]] for p in POLICIES},
            "train_episodes_per_second": float(np.mean([d["train_eps"] for d in by["learned"]])),
        }
    return out


def _cpu() -> float:
    """CPU seconds of this process and its finished children (the pool's workers)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def summaries(v: dict[str, Any]) -> tuple[dict[str, Any], dict[str, Any]]:
    """One variant of the JSON: (policy → :func:`summarise`, pair → paired comparison)."""
    table = {p: summarise(v["per_seed"][p], pooled=p != "learned") for p in POLICIES}
    goal = CHAR["goal"]
    goals = {
        p: [np.frombuffer(e.encode(), dtype=np.uint8) == ord(goal) for e in v["endings"][p]]
        for p in POLICIES
    }
    return table, paired_comparisons(goals, PAIRS)


def scenario_tables(snap: dict[str, Any]) -> dict[str, str]:
    """The docs blocks ``scenarios-results`` and ``scenarios-paired`` of the JSON."""
    res_rows: list[list[str]] = []
    pair_rows: list[list[str]] = []
    res_head: list[str] = []
    pair_head: list[str] = []
    for name, v in snap["scenarios"].items():
        table, pairs = summaries(v)
        res_head, rows = table_rows(table)
        res_rows += [[name, *r] for r in rows]
        pair_head, rows = paired_rows(pairs)
        pair_rows += [[name, *r] for r in rows]
    note = (
        f"{len(snap['train_seeds'])} learners per variant, each trained "
        f"{snap['train_episodes']:,} episodes on a tuning seed ({_seeds(snap['train_seeds'])}) "
        f"and tested with every baseline on {snap['eval_episodes']:,} entries of a test seed "
        f"({_seeds(snap['test_seeds'])}); {snap['workers']} workers, "
        f"{snap['wall_s'] / 60:.1f} min wall, {snap['cpu_s'] / 60:.1f} min CPU, "
        f"1-min load {snap['load_1min'][0]} → {snap['load_1min'][1]}."
    )
    return {
        "scenarios-results": md_table(["variant", *res_head], res_rows) + "\n\n" + note,
        "scenarios-paired": md_table(["variant", *pair_head], pair_rows),
    }


def _seeds(seeds: list[int]) -> str:
    return f"{seeds[0]}–{seeds[-1]}" if len(seeds) > 1 else str(seeds[0])


def scenario_figure(snap: dict[str, Any], path: Path) -> Path:
    """Goal and collision fractions per variant and policy with their 95 % intervals (PNG)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    names = list(snap["scenarios"])
    fig = Figure(figsize=(8.0, 3.4), dpi=110)
    FigureCanvasAgg(fig)
    colours = {"learned": "tab:blue", "random": "0.6", "fixed-rule": "tab:orange"}
    colours["to-goal"] = "tab:green"
    width = 0.8 / len(POLICIES)
    for i, key in enumerate(("goal", "collision")):
        ax = fig.add_subplot(1, 2, i + 1)
        for j, p in enumerate(POLICIES):
            vals, lo, hi = [], [], []
            for n in names:
                m = summaries(snap["scenarios"][n])[0][p]
                ci = m["ci95"][key]
                vals.append(m[key])
                lo.append(m[key] - ci[0] if isinstance(ci, list) else 0.0)
                hi.append(ci[1] - m[key] if isinstance(ci, list) else 0.0)
            x = np.arange(len(names)) + (j - (len(POLICIES) - 1) / 2) * width
            ax.bar(x, vals, width, yerr=[lo, hi], color=colours[p], label=p, capsize=2)
        ax.set_xticks(np.arange(len(names)), [n.replace("_", "\n") for n in names], fontsize=7)
        ax.set_ylim(0, 1)
        ax.set_ylabel(f"{key} fraction (95 % interval)", fontsize=8)
        ax.tick_params(labelsize=7)
        if i == 0:
            ax.legend(fontsize=7, frameon=False, loc="upper right")
    fig.suptitle("Scenario variants: held-out test entries, paired", fontsize=9)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    return path
