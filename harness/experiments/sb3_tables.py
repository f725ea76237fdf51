"""The SB3 baselines' tables: goal fractions with 95 % intervals, paired against Sarsa of the
same seeds on the same entries, and the learning curves (``evade sb3 collect`` / ``table``)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import EvadeConfig
from harness.config.protocol import load_protocol, seed_role
from harness.experiments.sb3_baselines import CHAR, TUNING_SEED

LABELS = {"ppo": "PPO", "dqn": "DQN"}


def sarsa_snapshot(seeds: list[int]) -> str:
    """The committed run snapshot (docs/results/NAME) whose Sarsa and baselines the SB3 runs of
    ``seeds`` are paired with: ``heldout.json`` (``evade reproduce --profile heldout``) for the
    held-out test seeds of configs/protocol.yaml, else ``quick.json`` (``--profile quick``)."""
    return "heldout.json" if seed_role(seeds) == "test" else "quick.json"


def snapshot(results: list[dict[str, Any]], sarsa: dict[str, Any] | None = None) -> dict[str, Any]:
    """docs/results/sb3.json from the per-seed JSONs of :func:`run_seed`: ``{"sb3": {"<algo>
    <preset>": [seed results, by seed]}, "sarsa_curve": {seed: curve}, "sarsa_snapshot":
    NAME}`` (the curves of :func:`sarsa_curve`, when given; NAME from :func:`sarsa_snapshot`)."""
    runs: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(results, key=lambda r: (r["algo"], r["preset"], r["seed"])):
        runs.setdefault(f"{r['algo']} {r['preset']}", []).append(r)
    seeds = sorted({int(r["seed"]) for r in results})
    return {"sb3": runs, "sarsa_curve": sarsa or {}, "sarsa_snapshot": sarsa_snapshot(seeds)}


def curve_table(
    snap: dict[str, Any],
    milestones: tuple[int, ...] = (25_000, 50_000, 75_000, 100_000, 150_000, 200_000, 300_000),
) -> str:
    """Goal fraction on the tuning entries (200 evaluation entries of :data:`TUNING_SEED`) by
    env steps of training: per arm the mean over seeds of the last curve point at or before
    each milestone, over the seeds whose run got that far (how many in brackets; blank: none)."""
    from harness.report.tables import md_table as _md_table

    arms: dict[str, list[list[dict[str, Any]]]] = {}
    if snap.get("sarsa_curve"):
        arms["Sarsa (evade train)"] = list(snap["sarsa_curve"].values())
    for key, rs in snap["sb3"].items():
        algo, preset = key.split()
        arms[f"{LABELS[algo]} ({preset})"] = [r.get("curve", []) for r in rs]
    rows = []
    for name, curves in arms.items():
        cells = []
        for m in milestones:
            got = []
            for cv in curves:  # a run that stopped before m says nothing about m
                before = [c["goal"] for c in cv if c["timesteps"] <= m]
                if before and max(c["timesteps"] for c in cv) >= m:
                    got.append(before[-1])
            cells.append(f"{np.mean(got):.3f} ({len(got)})" if got else "")
        rows.append([name, *cells])
    return _md_table(["env steps ≤", *(f"{m:,}" for m in milestones)], rows)


def _codes(letters: str) -> np.ndarray:
    names = {v: k for k, v in CHAR.items()}
    return np.array([ENDING_NAMES.index(names[ch]) for ch in letters], dtype=np.int8)


def _fmt_ci(x: float, ci: Any, digits: int = 3) -> str:
    if isinstance(ci, str):
        return f"{x:.{digits}f} ({ci})"
    return f"{x:.{digits}f} [{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]"


def _p(p: float) -> str:
    return "< 1e-300" if p < 1e-300 else (f"{p:.3f}" if p >= 0.001 else f"{p:.1e}")


def sb3_tables(snap: dict[str, Any], quick: dict[str, Any]) -> dict[str, str]:
    """The docs/rl_libraries.md tables ``sb3-results``, ``sb3-paired`` and ``sb3-curves`` from
    the SB3 snapshot and the run snapshot with Sarsa's and the baselines' endings of the same
    seeds (``quick``: docs/results/quick.json or heldout.json, :func:`sarsa_snapshot`),
    restricted to the seeds the SB3 runs have and to the first n entries of each seed (n = the
    shortest test of any row): the same evaluation entries for every row. On the held-out test
    seeds the tables are ``sb3-heldout-results``, ``-paired`` and ``-verdicts``
    (:func:`seed_verdicts`: the seed-level test at configs/protocol.yaml's ``ppo_vs_sarsa``)."""
    from harness.report.stats import (
        BASELINES,
        REPORTED,
        paired_comparison,
        per_seed_metrics,
        summarise,
    )
    from harness.report.tables import md_table as _md_table

    runs = snap["sb3"]
    seeds = sorted({r["seed"] for rs in runs.values() for r in rs})
    test = quick["test"]
    n_train = quick["summary"]["train_episodes"]

    def quick_rows(policy: str) -> list[tuple[np.ndarray, np.ndarray]]:
        t = test[policy]
        by = dict(zip(t["seeds"], zip(t["endings"], t["steps"], strict=True), strict=True))
        missing = [s for s in seeds if s not in by]
        if missing:
            raise ValueError(f"quick.json has no {policy} test of seeds {missing}")
        return [(_codes(by[s][0]), np.asarray(by[s][1])) for s in seeds]

    arms: dict[str, tuple[list[tuple[np.ndarray, np.ndarray]], bool, str]] = {}
    for p in BASELINES:
        arms[p] = (quick_rows(p), True, "—")
    arms["Sarsa (evade train)"] = (quick_rows("learned"), False, f"{n_train:,} episodes")
    for key, rs in runs.items():
        algo, preset = key.split()
        by = {r["seed"]: r for r in rs}
        if sorted(by) != seeds:
            continue  # a partial arm is not paired on the same entries: left out
        steps = sorted({r["timesteps"] for r in rs})
        arms[f"{LABELS[algo]} ({preset})"] = (
            [(_codes(by[s]["endings"]), np.asarray(by[s]["steps"])) for s in seeds],
            False,
            "/".join(f"{t:,}" for t in steps) + " env steps",
        )
    # every row on the same entries: the first n of each seed, n = the shortest test
    n = min(len(e) for per, _p, _t in arms.values() for e, _s in per)
    arms = {k: ([(e[:n], st[:n]) for e, st in per], p, t) for k, (per, p, t) in arms.items()}
    head = ["policy", "training", *REPORTED, "mean steps", "goal per seed", "interval"]
    rows = []
    for name, (per, pooled, training) in arms.items():
        m = summarise([per_seed_metrics(e, st) for e, st in per], pooled=pooled)
        cells = [_fmt_ci(m[k], m["ci95"][k]) for k in REPORTED]
        goals = " / ".join(f"{np.mean(e == ENDING_NAMES.index('goal')):.3f}" for e, _ in per)
        how = f"Wilson, {m['episodes']:,} pooled episodes" if pooled else f"t, {len(per)} seeds"
        rows.append(
            [
                name,
                training,
                *cells,
                _fmt_ci(m["mean_steps"], m["ci95"]["mean_steps"], 1),
                goals,
                how,
            ]
        )
    goal = ENDING_NAMES.index("goal")
    ga = {name: [e == goal for e, _ in per] for name, (per, _p2, _t) in arms.items()}
    learners = [n for n in arms if n not in BASELINES and not n.startswith("Sarsa")]
    pairs = [(n, "Sarsa (evade train)") for n in learners] + [(n, "to-goal") for n in learners]
    pairs += [(a, b) for i, a in enumerate(learners) for b in learners[i + 1 :]]
    prow = []
    for a, b in pairs:
        c = paired_comparison(ga[a], ga[b], over_seeds=True)
        lo, hi = c["ci95"]
        t = c["ci95_over_seeds"]
        t_cell = f"[{t[0]:+.4f}, {t[1]:+.4f}]" if not isinstance(t, str) else t
        prow.append(
            [
                f"{a} vs {b}",
                f"{c['entries']:,}",
                f"{c['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]",
                f"{c['b']} / {c['c']}",
                _p(c["p_exact"]),
                t_cell,
            ]
        )
    phead = [
        "A vs B",
        "entries",
        "goal A − B [95 % Newcombe paired]",
        "only A / only B",
        "McNemar exact p",
        "per-seed diffs, t 95 %",
    ]
    if seed_role(seeds) == "test":
        return {
            "sb3-heldout-results": _md_table(head, rows),
            "sb3-heldout-paired": _md_table(phead, prow),
            "sb3-heldout-verdicts": seed_verdicts(ga, learners),
        }
    return {
        "sb3-results": _md_table(head, rows),
        "sb3-paired": _md_table(phead, prow),
        "sb3-curves": curve_table(snap),
    }


SARSA = "Sarsa (evade train)"


def seed_verdicts(goals: dict[str, list[np.ndarray]], learners: list[str]) -> str:
    """Each SB3 learner against Sarsa at the seed level (the seed is the unit: one learner of
    each kind per seed, both tested on that seed's entries), at the margin declared before the
    run (configs/protocol.yaml ``ppo_vs_sarsa``): the per-seed goal differences A − Sarsa, their
    95 % t interval ("below" / "above" Sarsa when it excludes 0) and the TOST at ±δ (its 90 %
    t interval; "within ±δ" when the TOST p < α). ``goals``: per policy the per-seed boolean
    goal arrays over the same entries."""
    from harness.report.stats import seed_paired, t_interval
    from harness.report.tables import md_table as _md_table
    from harness.report.tables import p_text

    m = load_protocol().margins
    rows = []
    for name in learners:
        d = np.array([a.mean() - b.mean() for a, b in zip(goals[name], goals[SARSA], strict=True)])
        r = seed_paired(d, m.ppo_vs_sarsa)
        lo, hi = t_interval(d, 0.95)
        lo90, hi90 = t_interval(d, 1 - 2 * m.alpha)
        words = ["below Sarsa"] if hi < 0 else (["above Sarsa"] if lo > 0 else [])
        if r["p_tost"] < m.alpha:
            words.append(f"within ±{m.ppo_vs_sarsa:g}")
        rows.append(
            [
                f"{name} vs {SARSA}",
                str(d.size),
                f"{r['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]",
                f"[{lo90:+.4f}, {hi90:+.4f}]",
                p_text(r["p_tost"]),
                f"{m.ppo_vs_sarsa:g}",
                ", ".join(words) or "unresolved",
            ]
        )
    head = [
        "A vs B",
        "seeds",
        "mean per-seed goal A − B [95 % t]",
        f"{1 - 2 * m.alpha:.0%} t (TOST)".replace("%", " %"),
        "TOST p",
        "δ (configs/protocol.yaml)",
        "verdict",
    ]
    return _md_table(head, rows)


def sarsa_curve(
    seed: int,
    episodes: int | None = None,
    every: int = 1000,
    curve_entries: int = 200,
    cfg: EvadeConfig | None = None,
) -> list[dict[str, Any]]:
    """Sarsa's learning curve by env steps, measured as the SB3 curves are: ``evade train``'s
    learner of ``seed`` (the config's episodes, default 14,362) and, after every ``every``
    episodes, its greedy policy on ``curve_entries`` evaluation entries of :data:`TUNING_SEED`.
    Training is bit-identical to ``evade train --seed`` (the same streams, chunk by chunk)."""
    from harness.config import load_config
    from harness.experiments.compare import evaluate
    from harness.inprocess.batch import run_episodes
    from harness.inprocess.components import make_learner
    from harness.inprocess.world import TRAIN, spawn_streams

    cfg = cfg or load_config(None)
    n = episodes or cfg.train.episodes
    learner = make_learner(cfg)
    streams = spawn_streams(seed, TRAIN)
    done = steps = 0
    curve = []
    while done < n:
        k = min(every, n - done)
        part = run_episodes(
            cfg, n=k, policy="learned", streams=streams, learner=learner, learning=True
        )
        done += k
        steps += int(part.steps.sum())
        res = evaluate(cfg, TUNING_SEED, "learned", episodes=curve_entries, learner=learner)
        goal = float(np.mean(res.ending == ENDING_NAMES.index("goal")))
        curve.append({"episodes": done, "timesteps": steps, "goal": goal})
    return curve
