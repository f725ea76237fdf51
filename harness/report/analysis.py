"""The report's numbers: learning-curve facts, the results table's fractions with intervals,
paired comparisons on the same entries, and the wire check against in-process
(:mod:`harness.report.stats` does the statistics)."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.report.data import ENDINGS, RunData
from harness.report.stats import (
    BASELINES,
    DEFAULT_MARGIN,
    REPORTED,
    fidelity_verdict,
    paired_comparisons,
    per_seed_metrics,
    summarise,
    wilson,
)


def moving_mean(x: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over the last ``window`` entries along the last axis (fewer at the start);
    NaNs are skipped."""
    x = np.asarray(x, dtype=float)
    ok = ~np.isnan(x)
    c = np.cumsum(np.where(ok, x, 0.0), axis=-1)
    k = np.cumsum(ok, axis=-1).astype(float)
    c_lag = np.zeros_like(c)
    k_lag = np.zeros_like(k)
    c_lag[..., window:] = c[..., :-window]
    k_lag[..., window:] = k[..., :-window]
    with np.errstate(invalid="ignore", divide="ignore"):
        return (c - c_lag) / (k - k_lag)


def settled_at(curve: np.ndarray, tol: float, start: int = 0) -> int | None:
    """First index from which ``curve`` stays within ``tol`` of its last value, or None."""
    final = curve[-1]
    if np.isnan(final):
        return None
    out = np.abs(curve - final) > tol
    out[:start] = True
    bad = np.nonzero(out)[0]
    return int(bad[-1] + 1) if bad.size else 0


def curve_metrics(ending: np.ndarray, mean_q: np.ndarray, window: int = 1000) -> dict[str, Any]:
    """Learning-curve facts of one seed (episodes are 0-based indices into the training run).

    ``q_settled``: first episode after which the windowed Q stays within 5 % of its final value;
    ``goal_settled``: after which the windowed goal fraction stays within 0.02 of its final
    value; ``attack_peak``/``attack_peak_at``: the highest windowed attack-ending fraction and
    where it is; ``attack_final``: the last window's; ``goal_final``: the last window's goal
    fraction; ``attack_bump``: the peak is ≥ 0.05 above the final fraction and lies inside
    the run, not at its start.
    """
    names = np.asarray(ending, dtype=object)
    n = names.shape[0]
    w = max(1, min(window, n // 4 or 1))
    goal = moving_mean((names == "goal").astype(float), w)
    attack = moving_mean((names == "attack").astype(float), w)
    q = moving_mean(mean_q, w)
    q_final = q[-1]
    peak_at = int(np.argmax(attack[w:])) + w if n > w else int(np.argmax(attack))
    return {
        "window": w,
        "q_settled": settled_at(q, 0.05 * abs(q_final), w) if not np.isnan(q_final) else None,
        "goal_settled": settled_at(goal, 0.02, w),
        "goal_final": float(goal[-1]),
        "attack_peak": float(attack[peak_at]),
        "attack_peak_at": peak_at,
        "attack_final": float(attack[-1]),
        "attack_bump": bool(attack[peak_at] >= attack[-1] + 0.05 and w < peak_at < n - w),
    }


def results(data: RunData) -> dict[str, dict[str, Any]]:
    """Per policy: ending fractions and mean steps with 95 % intervals (baselines pooled over
    seeds with Wilson intervals; learned: mean over seeds, t-interval, min/max seed)."""
    from agent.mdp import ENDING_NAMES

    out = {}
    for policy in ("random", "fixed-rule", "to-goal", "learned"):
        c = data.test.get(policy)
        if c is None:
            continue
        codes = np.vectorize(ENDING_NAMES.index)(c.ending) if c.episodes else c.ending
        out[policy] = summarise(
            [per_seed_metrics(codes[i], c.steps[i]) for i in range(len(c.seeds))],
            pooled=policy in BASELINES,
        )
    return out


def paired(data: RunData) -> dict[str, dict[str, Any]]:
    """Paired comparisons of the policies' goal fractions on the same test entries (episode i
    of every policy on a seed is the same entry)."""
    return paired_comparisons({p: list(c.ending == "goal") for p, c in data.test.items()})


def wire_comparison(data: RunData) -> dict[str, Any] | None:
    """Goal fractions of the learned policy in-process and through MAVLink, Wilson 95 % CIs."""
    wire = data.summary.get("wire") or {}
    if not wire:
        return None
    keys = (
        "seed",
        "speed_factor",
        "status",
        "error",
        "realtime_factor",
        "decision_lateness_s",
        "not_counted",
    )
    out: dict[str, Any] = {k: wire.get(k) for k in keys}
    counted = [r for r in data.wire if r["ending"] in REPORTED]
    n_w = len(counted)
    g_w = sum(r["ending"] == "goal" for r in counted) / max(n_w, 1)
    out["mavlink"] = {
        "episodes": n_w,
        "aborted": len(data.wire) - n_w,
        "goal": g_w,
        "ci95": list(wilson(g_w, n_w)),
        "mean_steps": float(np.mean([r["steps"] for r in counted])) if counted else float("nan"),
        "endings": {e: sum(r["ending"] == e for r in data.wire) for e in ENDINGS},
    }
    c = data.test.get("learned")
    if c is not None and wire.get("seed") in c.seeds:
        i = c.seeds.index(wire["seed"])
        names = c.ending[i]
        keep = np.isin(names, REPORTED)
        n_i = int(keep.sum())
        g_i = float(np.sum(names[keep] == "goal")) / max(n_i, 1)
        out["inprocess"] = {
            "episodes": n_i,
            "goal": g_i,
            "ci95": list(wilson(g_i, n_i)),
            "mean_steps": float(c.steps[i][keep].mean()) if n_i else float("nan"),
        }
        a, b = out["inprocess"]["ci95"], out["mavlink"]["ci95"]
        out["cis_overlap"] = bool(n_w > 0 and a[0] <= b[1] and b[0] <= a[1])
        margin = float(wire.get("margin") or DEFAULT_MARGIN)
        goals_i = int(round(g_i * n_i))
        out["fidelity"] = fidelity_verdict([r["ending"] for r in data.wire], goals_i, n_i, margin)
    needed = (out.get("fidelity") or {}).get("needed_for_80")
    role = wire.get("role")
    if role is None:  # runs from before roles: a check too small for its margin is a smoke check
        role = "fidelity" if needed is not None and len(data.wire) >= needed else "smoke"
    out["role"] = role
    return out
