"""Summaries with honest uncertainty: ending fractions, bootstrap CIs over seeds, IQM.

With two or more seeds the 95 % interval is a percentile bootstrap of the mean over seeds
(each seed's learner is one sample); with one seed it is the Wilson score interval over that
seed's episodes (for fractions) or a normal interval (for mean steps).
"""

from __future__ import annotations

import math

import numpy as np

from agent.mdp import ENDING_NAMES

REPORTED = ("goal", "collision", "attack", "out", "timeout")
_CODES = {name: ENDING_NAMES.index(name) for name in REPORTED}
_COUNTED = [ENDING_NAMES.index(n) for n in REPORTED]  # link_lost / abort are not counted


def per_seed_metrics(ending: np.ndarray, steps: np.ndarray) -> dict[str, float]:
    """Fractions of each ending and mean steps over the counted episodes of one seed."""
    keep = np.isin(ending, _COUNTED)
    n = max(int(keep.sum()), 1)
    out = {name: float(np.sum(ending[keep] == code)) / n for name, code in _CODES.items()}
    out["mean_steps"] = float(steps[keep].mean()) if keep.any() else float("nan")
    out["episodes"] = float(keep.sum())
    return out


def wilson(p: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial fraction ``p`` over ``n`` trials."""
    if n == 0:
        return (0.0, 1.0)
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def bootstrap_ci(
    values: np.ndarray, rng: np.random.Generator, n_boot: int = 10_000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values``."""
    values = np.asarray(values, dtype=float)
    means = rng.choice(values, size=(n_boot, values.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def iqm(values: np.ndarray) -> float:
    """Interquartile mean (mean of the middle 50 %), as in Agarwal et al. 2021."""
    v = np.sort(np.asarray(values, dtype=float))
    k = len(v) // 4
    return float(v[k : len(v) - k].mean()) if len(v) - 2 * k > 0 else float(v.mean())


def summarise(per_seed: list[dict[str, float]], seed: int = 0) -> dict[str, object]:
    """Mean over seeds of every metric, with ``ci95`` (and ``iqm`` when there are ≥ 5 seeds)."""
    keys = (*REPORTED, "mean_steps")
    out: dict[str, object] = {}
    cis: dict[str, list[float]] = {}
    rng = np.random.default_rng(seed)
    for k in keys:
        vals = np.array([m[k] for m in per_seed])
        out[k] = float(vals.mean())
        if len(vals) >= 2:
            cis[k] = list(bootstrap_ci(vals, rng))
        elif k == "mean_steps":
            cis[k] = [float(vals[0]), float(vals[0])]
        else:
            cis[k] = list(wilson(float(vals[0]), int(per_seed[0]["episodes"])))
    out["ci95"] = cis
    if len(per_seed) >= 5:
        out["iqm"] = {k: iqm(np.array([m[k] for m in per_seed])) for k in keys}
    out["seeds"] = len(per_seed)
    return out
