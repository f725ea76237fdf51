"""Ablations of the paper's open choices: each arm is config overrides over
``configs/default.yaml`` (or ``configs/paper.yaml``), run over several seeds (``evade ablate``).

Per arm and seed (:func:`arm_job`, a job of :mod:`harness.experiments.backends`): Sarsa learning
(:func:`harness.experiments.compare.train`), the learning curve's facts
(:func:`harness.report.analysis.curve_metrics`), then greedy test episodes of the learned and
the fixed-rule policy on the seed's evaluation streams
(:func:`harness.experiments.compare.evaluate`). :func:`run_arms` maps every (arm, seed) over a
backend; :func:`harness.report.tables. ablation_table` renders them. The decision period, the one
open choice that changes the baselines too, is :func:`harness.experiments.period.period_ablation`.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import load_config, parse_config, with_overrides
from harness.config.shipped import shipped_config
from harness.experiments.backends import Backend
from harness.experiments.compare import evaluate, train, warm_up
from harness.report.analysis import curve_metrics
from harness.report.stats import per_seed_metrics

PAPER_CONFIG = shipped_config("paper.yaml")
"""The paper's printed values (the ``@paper`` arm starts from it)."""

# "32 tiles across each variable's range": one tiling, width = range / 32 (angles 360/32)
_RANGE32 = {
    "v_f": 10 / 32,
    "psi_f": 11.25,
    "d_fg": 750 / 32,
    "om_g": 11.25,
    "v_e": 10 / 32,
    "psi_e": 11.25,
    "d_fe": 750 / 32,
    "om_e": 11.25,
}
_W = load_config(None).tiles.widths

# (group, arm label, overrides over configs/default.yaml)
ARMS: list[tuple[str, str, dict[str, Any]]] = [
    ("baseline", "default (γ 0.99, α 0.2/256, relative, q_init 400)", {}),
    ("baseline", "configs/paper.yaml as printed", {"@paper": True}),
    ("gamma", "sarsa.gamma = 0 (printed)", {"sarsa.gamma": 0.0}),
    ("gamma", "sarsa.gamma = 0.9", {"sarsa.gamma": 0.9}),
    (
        "alpha",
        "α_w = 0.2/32 per weight (alpha_per_active false)",
        {"sarsa.alpha_per_active": False, "sarsa.alpha": 0.2 / 32},
    ),
    (
        "alpha",
        "α_w = 0.1 per weight: the printed 0.1 read per weight",
        {"sarsa.alpha_per_active": False, "sarsa.alpha": 0.1},
    ),
    ("alpha", "α_Q = 0.1: the printed 0.1 read per Q step (as paper.yaml)", {"sarsa.alpha": 0.1}),
    ("tiles", "tiles.n_tilings = 8", {"tiles.n_tilings": 8}),
    ("tiles", "1 tiling of 32 tiles per range", {"tiles.n_tilings": 1, "tiles.widths": _RANGE32}),
    ("tiles", "tiles.widths × 0.5", {"tiles.widths": {k: v / 2 for k, v in _W.items()}}),
    ("tiles", "tiles.widths × 2", {"tiles.widths": {k: v * 2 for k, v in _W.items()}}),
    (
        "bearings",
        "scenario.relative_bearings = false (printed)",
        {"scenario.relative_bearings": False},
    ),
    ("period", "episode.decision_period = 0.5 s", {"episode.decision_period": 0.5}),
    ("period", "episode.decision_period = 2 s", {"episode.decision_period": 2.0}),
    (
        "entry",
        "no entry randomisation (lateral 0, lead 0)",
        {
            "scenario.entry_lateral_f": 0.0,
            "scenario.entry_lateral_e": 0.0,
            "scenario.entry_lead": 0.0,
        },
    ),
    (
        "entry",
        "wide entries (lateral 150 m, lead 300 m)",
        {
            "scenario.entry_lateral_f": 150.0,
            "scenario.entry_lateral_e": 150.0,
            "scenario.entry_lead": 300.0,
        },
    ),
    ("q_init", "sarsa.q_init = 0", {"sarsa.q_init": 0.0}),
    ("fixed_rule", "fixed_rule.turn = away", {"fixed_rule.turn": "away"}),
    ("fixed_rule", "fixed_rule.cone = 0 (the turn branch never fires)", {"fixed_rule.cone": 0.0}),
    (
        "reward",
        "eq. 5 not additive: a successful attack scores +1, not −19",
        {"scenario.reward_attack_success": 22.0},
    ),
    (
        "enemy",
        "enemy heading wanders: dynamics.e.heading_noise 10 °/s (default 1)",
        {"dynamics.e.heading_noise": 10.0},
    ),
]


def arm_config(overrides: dict[str, Any]) -> dict[str, Any]:
    """The arm's whole config as plain data (``@paper``: start from configs/paper.yaml)."""
    over = dict(overrides)
    base = load_config(PAPER_CONFIG if over.pop("@paper", False) else None)
    return with_overrides(base, over).model_dump()


def arm_job(cfg_data: dict[str, Any], seed: int, n_train: int, n_eval: int) -> dict[str, Any]:
    """One arm and seed: learning-curve facts and test metrics of learned and fixed-rule."""
    cfg = parse_config(cfg_data, "<arm>")
    warm_up(cfg)
    t0 = time.perf_counter()
    learner, tr = train(cfg, seed, episodes=n_train)
    curve = curve_metrics(np.array(ENDING_NAMES, dtype=object)[tr.ending], tr.mean_q)
    out: dict[str, Any] = {"seed": seed, "curve": curve}
    for policy in ("learned", "fixed-rule"):
        res = evaluate(cfg, seed, policy, episodes=n_eval, learner=learner)
        out[policy] = per_seed_metrics(res.ending, res.steps)
    out["wall_s"] = time.perf_counter() - t0
    return out


def backend_job(
    label: str, cfg_data: dict[str, Any], seed: int, n_train: int, n_eval: int, sink: Any
) -> dict[str, Any]:
    """:func:`arm_job` as a job of a :mod:`harness.experiments.backends` backend (says when it is
    done)."""
    out = arm_job(cfg_data, seed, n_train, n_eval)
    sink.put(f"{label}: seed {seed} done")
    return out


def run_arms(
    arms: list[tuple[str, str, dict[str, Any]]],
    seeds: list[int],
    *,
    train_episodes: int,
    eval_episodes: int,
    backend: Backend,
    on_message: Callable[[Any], None] = lambda msg: None,
) -> dict[str, list[dict[str, Any]]]:
    """Every (arm, seed) of ``arms`` (group, label, overrides) as one map of ``backend``:
    label → per-seed results of :func:`arm_job`, in seed order."""
    results: dict[str, list[dict[str, Any]]] = {label: [] for _, label, _ in arms}
    jobs = [
        (label, arm_config(over), seed, train_episodes, eval_episodes)
        for _, label, over in arms
        for seed in seeds
    ]
    done = backend.map(backend_job, jobs, on_message)
    for (label, *_), res in zip(jobs, done, strict=True):
        results[label].append(res)
    for per in results.values():
        per.sort(key=lambda p: p["seed"])
    return results
