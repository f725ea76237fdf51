"""The JSBSim FDM rate at the seed level: the same learned policies flown at 50 and at 100 Hz.

The aircraft question of docs/dynamics.md ("FDM rate"), asked of more than one policy: each
held-out test seed's learned weights (``evade reproduce --profile heldout`` writes
``runs/<run-id>/weights_seed<S>.npz``: kinematic training, the headline's policies) flown
greedily in-process with both UAVs on JSBSim (``dynamics.model = jsbsim``) at each rate, on the
first ``episodes`` evaluation entries of that seed (``harness.experiments.compare.evaluate``:
``spawn_streams(S, EVALUATE)``, so entry i is the same at both rates). The seed is the unit: the
per-seed goal differences 50 − 100 Hz are judged by a t interval and a TOST at configs/
protocol.yaml's ``jsbsim_fdm_rate``; the entry-level McNemar over the pooled pairs is secondary.
It does not ask whether *learning* at 50 Hz reaches the same policies (that needs JSBSim
trainings at both rates, ~10–20 min a seed each on a quiet core).

    python -m harness.experiments.fdm_rate run --rate 50 --weights-dir runs/<heldout-run> \
        --episodes 80 --out runs/fdm-rate/rate50.json       # one process per rate
    python -m harness.experiments.fdm_rate merge runs/fdm-rate/rate50.json \
        runs/fdm-rate/rate100.json --out docs/results/fdm_rate_seeds.json
    evade report --all-docs                                 # the fdm-rate-seeds block
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES

GOAL = ENDING_NAMES.index("goal")


def fly_seed(weights: Path, seed: int, rate: float, episodes: int) -> dict[str, Any]:
    """The greedy policy of ``weights`` on seed ``seed``'s first ``episodes`` evaluation entries,
    both UAVs on JSBSim at ``rate`` Hz: endings (codes of ENDING_NAMES), decision steps, wall s."""
    from harness.config import load_config, with_overrides
    from harness.experiments.compare import evaluate
    from harness.inprocess.components import make_learner, weights_meta

    cfg = with_overrides(
        load_config(None), {"dynamics.model": "jsbsim", "dynamics.jsbsim.fdm_rate": rate}
    )
    learner = make_learner(cfg)
    learner.load(str(weights), weights_meta(cfg))
    t0 = time.perf_counter()
    res = evaluate(cfg, seed, "learned", episodes=episodes, learner=learner)
    return {
        "seed": seed,
        "ending": [int(e) for e in res.ending],
        "steps": [int(s) for s in res.steps],
        "wall_s": round(time.perf_counter() - t0, 1),
    }


def run_rate(
    rate: float, weights_dir: Path, seeds: list[int], episodes: int, out: Path
) -> dict[str, Any]:
    """Every seed at one rate, the JSON rewritten after each seed (a stopped run keeps the seeds
    it finished; a rerun skips them); progress on stderr with the 1-min load."""
    done: dict[str, Any] = json.loads(out.read_text()) if out.exists() else {}
    if done and (done.get("rate") != rate or done.get("episodes") != episodes):
        raise ValueError(f"{out} holds another rate or entry count")
    done.update(rate=rate, episodes=episodes, weights_dir=str(weights_dir))
    per = done.setdefault("seeds", {})
    for s in seeds:
        if str(s) in per:
            continue
        w = weights_dir / f"weights_seed{s}.npz"
        if not w.is_file():
            raise ValueError(f"no weights file {w}")
        load0 = os.getloadavg()[0]
        r = fly_seed(w, s, rate, episodes)
        r["load_1min"] = [round(load0, 2), round(os.getloadavg()[0], 2)]
        per[str(s)] = r
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(json.dumps(done))
        goal = np.mean(np.array(r["ending"]) == GOAL)
        print(
            f"{rate:g} Hz seed {s}: goal {goal:.3f} on {episodes} entries, {r['wall_s']:.0f} s, "
            f"load {r['load_1min'][0]:.1f}→{r['load_1min'][1]:.1f} ({len(per)}/{len(seeds)})",
            file=sys.stderr,
            flush=True,
        )
    return done


def merge(parts: list[dict[str, Any]]) -> dict[str, Any]:
    """docs/results/fdm_rate_seeds.json from the per-rate JSONs: ``{"fdm_rate_seeds": {rate:
    {seed: endings as letters}}, "steps": ..., "episodes", "load_1min", "wall_s"}``."""
    from harness.experiments.sb3_baselines import CHAR

    out: dict[str, Any] = {"fdm_rate_seeds": {}, "steps": {}, "load_1min": {}, "wall_s": {}}
    for p in parts:
        key = f"{p['rate']:g}"
        seeds = sorted(p["seeds"], key=int)
        out["fdm_rate_seeds"][key] = {
            s: "".join(CHAR[ENDING_NAMES[e]] for e in p["seeds"][s]["ending"]) for s in seeds
        }
        out["steps"][key] = {s: p["seeds"][s]["steps"] for s in seeds}
        out["load_1min"][key] = {s: p["seeds"][s]["load_1min"] for s in seeds}
        out["wall_s"][key] = {s: p["seeds"][s]["wall_s"] for s in seeds}
        out["episodes"] = p["episodes"]
    return out


def fdm_rate_table(snap: dict[str, Any]) -> str:
    """The ``fdm-rate-seeds`` block of docs/dynamics.md: goal fraction per rate (t interval over
    the seeds), the seed-level paired difference 50 − 100 Hz with its 95 % t interval and TOST at
    ``jsbsim_fdm_rate`` (90 % t interval), the pooled McNemar, and the verdict."""
    from harness.config.protocol import load_protocol
    from harness.report.stats import paired_comparison, seed_paired, t_interval
    from harness.report.tables import md_table, p_text

    m = load_protocol().margins
    runs = snap["fdm_rate_seeds"]
    seeds = sorted(set(runs["50"]) & set(runs["100"]), key=int)
    g = {r: [np.array([c == "g" for c in runs[r][s]]) for s in seeds] for r in ("50", "100")}
    d = np.array([a.mean() - b.mean() for a, b in zip(g["50"], g["100"], strict=True)])
    res = seed_paired(d, m.jsbsim_fdm_rate)
    lo, hi = t_interval(d, 0.95)
    lo90, hi90 = t_interval(d, 1 - 2 * m.alpha)
    c = paired_comparison(g["50"], g["100"], over_seeds=False)
    words = ["50 Hz lower"] if hi < 0 else (["50 Hz higher"] if lo > 0 else [])
    if res["p_tost"] < m.alpha:
        words.append(f"within ±{m.jsbsim_fdm_rate:g}")
    rows = []
    for r in ("100", "50"):
        per = [x.mean() for x in g[r]]
        a, b = t_interval(np.array(per), 0.95)
        rows.append(
            [
                f"{r} Hz",
                f"{np.mean(per):.4f} [{max(a, 0.0):.4f}, {min(b, 1.0):.4f}]",
                f"{min(per):.3f}–{max(per):.3f}",
                "",
                "",
                "",
            ]
        )
    rows.append(
        [
            "50 − 100 Hz",
            f"{res['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]",
            f"{min(d):+.3f}–{max(d):+.3f}",
            f"[{lo90:+.4f}, {hi90:+.4f}], p {p_text(res['p_tost'])} at ±{m.jsbsim_fdm_rate:g}",
            f"{c['b']} / {c['c']} of {c['entries']:,}, p {p_text(c['p_exact'])}",
            ", ".join(words) or "unresolved",
        ]
    )
    head = [
        f"{len(seeds)} seeds × {snap['episodes']:,} entries",
        "goal, mean over seeds [95 % t]",
        "per seed min–max",
        "TOST: 90 % t, p",
        "entries only 50 / only 100 Hz, McNemar",
        "verdict",
    ]
    return md_table(head, rows)


def main(argv: list[str] | None = None) -> int:
    """``run`` one rate over the seeds, or ``merge`` the per-rate JSONs into the snapshot."""
    p = argparse.ArgumentParser(prog="python -m harness.experiments.fdm_rate")
    sp = p.add_subparsers(dest="cmd", required=True)
    r = sp.add_parser("run")
    r.add_argument("--rate", type=float, required=True, help="JSBSim FDM rate, Hz")
    r.add_argument("--weights-dir", required=True, help="holds weights_seed<S>.npz")
    r.add_argument("--seed", type=int, action="append", help="default: the protocol's test seeds")
    r.add_argument("--episodes", type=int, default=200, help="evaluation entries per seed")
    r.add_argument("--out", required=True)
    g = sp.add_parser("merge")
    g.add_argument("parts", nargs="+")
    g.add_argument("--out", default="docs/results/fdm_rate_seeds.json")
    a = p.parse_args(argv)
    try:
        if a.cmd == "run":
            from harness.config.protocol import load_protocol

            seeds = a.seed or list(load_protocol().seeds.test)
            if a.episodes < 1:
                raise ValueError("--episodes must be ≥ 1")
            run_rate(a.rate, Path(a.weights_dir), seeds, a.episodes, Path(a.out))
        else:
            snap = merge([json.loads(Path(f).read_text()) for f in a.parts])
            Path(a.out).write_text(json.dumps(snap, separators=(",", ":")) + "\n")
            print(fdm_rate_table(snap))
    except (OSError, ValueError, KeyError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
