"""Summaries with honest uncertainty, fitted to the design of the experiments.

Design (``harness.experiments.compare.compare``): per seed, one learner is trained; then every
policy is tested greedily on the *same* evaluation entries of that seed (``spawn_streams(seed,
EVALUATE)``: a dedicated entry stream with exactly four draws per episode, so entry i is the same
for every policy). What this module makes of it:

* **Baselines** (random, fixed-rule, to-goal) have no learner: a seed only picks other entries,
  so their episodes are pooled over seeds and a fraction gets a **Wilson** score interval
  (mean steps: a normal interval over the pooled episodes).
* **The learned policy's** unit is the seed (each seed is one learner): the mean over seeds
  with a **t-interval** (n − 1 degrees of freedom) and the minimum and maximum seed. A one-seed
  run says ``"one seed"`` instead of a zero-width interval.
* **Paired comparisons**: two policies on the same entries form a 2 × 2 table of goal / no goal;
  **McNemar**'s exact and mid-p tests on the discordant pairs and **Newcombe**'s paired interval
  (his method 10, hybrid score with the φ correction) for the difference of goal fractions.
* **Fidelity** (in-process vs through the wire) is an **equivalence** question: TOST at a
  margin δ declared before the run (default 0.03) on Newcombe's unpaired interval (method 10)
  at level 1 − 2α; power and the sample size for 80 % power by exact enumeration of both
  binomials.

The distributions (t and normal quantiles, the binomial) come from :mod:`scipy.stats`; this
module keeps only what SciPy lacks: Newcombe's intervals, TOST and its power, the summaries.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy import stats as sps
from scipy.special import logsumexp

from agent.mdp import ENDING_NAMES, Ending
from harness.config.protocol import load_protocol

_COUNTED = [int(e) for e in Ending if e.counted]  # agent.mdp.is_counted: not link_lost / abort
REPORTED = ("goal", "collision", "attack", "out", "timeout")  # the counted endings, table order
_CODES = {name: ENDING_NAMES.index(name) for name in REPORTED}
assert sorted(_CODES.values()) == _COUNTED, "REPORTED must list exactly the counted endings"
BASELINES = ("random", "fixed-rule", "to-goal")
ONE_SEED = "one seed"
DEFAULT_MARGIN = load_protocol().margins.wire_fidelity  # δ of the fidelity TOST, declared
# before any run in configs/protocol.yaml (0.03)


def per_seed_metrics(ending: np.ndarray, steps: np.ndarray) -> dict[str, float]:
    """Fractions of each ending, mean and variance of steps over the counted episodes of one
    seed (``episodes``: how many were counted)."""
    ending = np.asarray(ending)
    keep = np.isin(ending, _COUNTED)
    n = max(int(keep.sum()), 1)
    out = {name: float(np.sum(ending[keep] == code)) / n for name, code in _CODES.items()}
    s = np.asarray(steps, dtype=float)[keep]
    out["mean_steps"] = float(s.mean()) if keep.any() else float("nan")
    out["steps_var"] = float(s.var(ddof=1)) if s.size > 1 else 0.0
    out["episodes"] = float(keep.sum())
    return out


# -- quantiles ----------------------------------------------------------------------------------


def z_quantile(q: float) -> float:
    """Standard normal quantile (:data:`scipy.stats.norm`)."""
    return float(sps.norm.ppf(q))


def t_quantile(q: float, df: float) -> float:
    """Quantile of Student's t with ``df`` degrees of freedom (:data:`scipy.stats.t`)."""
    return float(sps.t.ppf(q, df))


# -- one sample ---------------------------------------------------------------------------------


def wilson(p: float, n: int, z: float = 1.959964) -> tuple[float, float]:
    """Wilson score interval of a binomial fraction ``p`` over ``n`` trials."""
    if n == 0:
        return (0.0, 1.0)
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * math.sqrt(max(p * (1 - p), 0.0) / n + z * z / (4 * n * n)) / d
    return (max(0.0, c - h), min(1.0, c + h))


def t_interval(values: np.ndarray, level: float = 0.95) -> tuple[float, float]:
    """t-interval of the mean of ``values`` (≥ 2 values; n − 1 degrees of freedom)."""
    v = np.asarray(values, dtype=float)
    if v.size < 2:
        raise ValueError("a t-interval needs at least two values")
    half = t_quantile(0.5 + level / 2, v.size - 1) * float(v.std(ddof=1)) / math.sqrt(v.size)
    return (float(v.mean() - half), float(v.mean() + half))


def bootstrap_ci(
    values: np.ndarray, rng: np.random.Generator, n_boot: int = 10_000, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap interval of the mean of ``values`` (kept for comparison: at n = 5
    its nominal 95 % covers far less, see ``tests/test_stats.py``)."""
    values = np.asarray(values, dtype=float)
    means = rng.choice(values, size=(n_boot, values.size), replace=True).mean(axis=1)
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return (float(lo), float(hi))


def iqm(values: np.ndarray) -> float:
    """Interquartile mean (mean of the middle 50 %), as in Agarwal et al. 2021."""
    v = np.sort(np.asarray(values, dtype=float))
    k = len(v) // 4
    return float(v[k : len(v) - k].mean()) if len(v) - 2 * k > 0 else float(v.mean())


def summarise(per_seed: list[dict[str, float]], *, pooled: bool = True) -> dict[str, Any]:
    """Every metric of one policy over seeds, with its interval in ``ci95``.

    ``pooled=True`` (baselines): episodes pooled over seeds, Wilson intervals for fractions and
    a normal interval for mean steps. ``pooled=False`` (learned): mean over seeds with a
    t-interval, ``min``/``max`` over seeds, and the IQM with ≥ 5 seeds; with one seed every
    interval is the string ``"one seed"``. ``method`` names the choice.
    """
    keys = (*REPORTED, "mean_steps")
    n_ep = np.array([m["episodes"] for m in per_seed])
    out: dict[str, Any] = {"seeds": len(per_seed), "episodes": int(n_ep.sum())}
    cis: dict[str, Any] = {}
    if pooled:
        total = max(float(n_ep.sum()), 1.0)
        for k in REPORTED:
            x = sum(m[k] * m["episodes"] for m in per_seed)
            out[k] = x / total
            cis[k] = list(wilson(out[k], int(total)))
        means = np.array([m["mean_steps"] for m in per_seed])
        mu = float(np.sum(means * n_ep) / total)
        ss = sum((m["episodes"] - 1) * m.get("steps_var", 0.0) for m in per_seed)
        ss += float(np.sum(n_ep * (means - mu) ** 2))
        se = math.sqrt(ss / max(total - 1, 1) / total)
        out["mean_steps"] = mu
        cis["mean_steps"] = [mu - 1.959964 * se, mu + 1.959964 * se]
        out["method"] = "pooled episodes, Wilson"
    else:
        for k in keys:
            vals = np.array([m[k] for m in per_seed])
            out[k] = float(vals.mean())
            if len(vals) >= 2:
                lo, hi = t_interval(vals)
                cis[k] = [max(lo, 0.0), min(hi, 1.0)] if k != "mean_steps" else [lo, hi]
            else:
                cis[k] = ONE_SEED
        goals = [m["goal"] for m in per_seed]
        out["min"], out["max"] = {"goal": min(goals)}, {"goal": max(goals)}
        out["method"] = "mean over seeds, t-interval" if len(per_seed) >= 2 else ONE_SEED
        if len(per_seed) >= 5:
            out["iqm"] = {k: iqm(np.array([m[k] for m in per_seed])) for k in keys}
    out["ci95"] = cis
    return out


# -- paired comparisons -------------------------------------------------------------------------


def mcnemar(b: int, c: int) -> dict[str, float]:
    """McNemar's test on the discordant pairs ``b`` (only the first succeeds) and ``c`` (only
    the second), X ~ Bin(b + c, ½), k = min(b, c): the two-sided exact p = min(1, 2 P(X ≤ k))
    and the mid-p = min(1, 2 P(X < k) + P(X = k)) (both 1 when b = c).

    The tail is summed in log space from :data:`scipy.stats.binom`'s log-pmf (≈ 1e-11
    relative): accurate down to the smallest double (≈ 1e-308), 0.0 only below it. SciPy's
    ``binom.cdf`` / ``binomtest`` are not: 2 P(X ≤ 37 | 1134, ½) = 3.7e-272 comes out 0.0.
    """
    n, k = b + c, min(b, c)
    if n == 0 or b == c:
        return {"b": b, "c": c, "p_exact": 1.0, "p_midp": 1.0}
    log_pmf = sps.binom.logpmf(np.arange(k + 1), n, 0.5)  # P(X = 0), ..., P(X = k)
    log_below = float(logsumexp(log_pmf[:-1])) if k > 0 else -math.inf  # log P(X < k)
    exact = 2.0 * math.exp(float(logsumexp(log_pmf)))
    mid = math.exp(float(np.logaddexp(math.log(2.0) + log_below, log_pmf[-1])))
    return {"b": b, "c": c, "p_exact": min(exact, 1.0), "p_midp": min(mid, 1.0)}


def newcombe_paired(
    a: int, b: int, c: int, d: int, z: float = 1.959964
) -> tuple[float, float, float]:
    """Difference p1 − p2 of paired fractions and Newcombe's (1998b) method-10 interval.

    The 2 × 2 table: ``a`` both succeed, ``b`` only the first, ``c`` only the second, ``d``
    neither; p1 = (a + b) / n, p2 = (a + c) / n. Wilson limits of each margin, combined with
    the φ correlation of the table (set to 0 when a margin is 0, as Newcombe does).
    """
    n = a + b + c + d
    if n == 0:
        return (0.0, -1.0, 1.0)
    p1, p2 = (a + b) / n, (a + c) / n
    l1, u1 = wilson(p1, n, z)
    l2, u2 = wilson(p2, n, z)
    denom = (a + b) * (c + d) * (a + c) * (b + d)
    if denom == 0:
        phi = 0.0
    else:
        num = float(a * d - b * c)
        if num > 0:  # continuity correction only for a positive numerator (Newcombe's φ̂)
            num = max(num - n / 2, 0.0)
        phi = num / math.sqrt(denom)
    diff = p1 - p2
    dl2 = (p1 - l1) ** 2 - 2 * phi * (p1 - l1) * (u2 - p2) + (u2 - p2) ** 2
    du2 = (u1 - p1) ** 2 - 2 * phi * (u1 - p1) * (p2 - l2) + (p2 - l2) ** 2
    return (diff, diff - math.sqrt(max(dl2, 0.0)), diff + math.sqrt(max(du2, 0.0)))


def paired_table(first: np.ndarray, second: np.ndarray) -> tuple[int, int, int, int]:
    """(a, b, c, d) of two boolean success arrays over the same entries."""
    x, y = np.asarray(first, dtype=bool), np.asarray(second, dtype=bool)
    if x.shape != y.shape:
        raise ValueError("paired arrays must cover the same entries")
    return (int(np.sum(x & y)), int(np.sum(x & ~y)), int(np.sum(~x & y)), int(np.sum(~x & ~y)))


def paired_comparison(
    first: list[np.ndarray], second: list[np.ndarray], *, over_seeds: bool
) -> dict[str, Any]:
    """Goal fractions of two policies on the same entries (one array per seed, episode i of
    both arrays is the same entry): the pooled 2 × 2 table, McNemar exact / mid-p, Newcombe's
    paired interval of the difference (first − second); with ``over_seeds`` (a learned policy
    is involved: the seed is the unit) also the t-interval of the per-seed differences."""
    tabs = [paired_table(x, y) for x, y in zip(first, second, strict=True)]
    a, b, c, d = (sum(t[i] for t in tabs) for i in range(4))
    diff, lo, hi = newcombe_paired(a, b, c, d)
    out: dict[str, Any] = {
        "table": [a, b, c, d],
        "entries": a + b + c + d,
        "diff": diff,
        "ci95": [lo, hi],
        **mcnemar(b, c),
    }
    if over_seeds:
        per = [(t[1] - t[2]) / max(sum(t), 1) for t in tabs]
        out["per_seed_diff"] = per
        if len(per) >= 2:
            lo, hi = t_interval(np.array(per))
            out["ci95_over_seeds"] = [max(lo, -1.0), min(hi, 1.0)]
        else:
            out["ci95_over_seeds"] = ONE_SEED
    return out


PAIRS = (
    ("learned", "random"),
    ("learned", "fixed-rule"),
    ("learned", "to-goal"),
    ("fixed-rule", "random"),
    ("to-goal", "random"),
    ("to-goal", "fixed-rule"),
)


def paired_comparisons(
    goals: dict[str, list[np.ndarray]], pairs: tuple[tuple[str, str], ...] = PAIRS
) -> dict[str, dict[str, Any]]:
    """:func:`paired_comparison` of every pair in ``pairs`` present in ``goals`` (policy →
    per-seed boolean success arrays over the same entries); keys ``"A vs B"`` (diff = A − B)."""
    out = {}
    for p, q in pairs:
        if p in goals and q in goals:
            n = min(min(len(x) for x in goals[p]), min(len(x) for x in goals[q]))
            out[f"{p} vs {q}"] = paired_comparison(
                [x[:n] for x in goals[p]], [x[:n] for x in goals[q]], over_seeds="learned" in (p, q)
            )
    return out


# -- equivalence (fidelity) ---------------------------------------------------------------------


def newcombe_unpaired(
    x1: int, n1: int, x2: int, n2: int, z: float = 1.959964
) -> tuple[float, float, float]:
    """p1 − p2 of two independent fractions and Newcombe's (1998a) method-10 interval."""
    p1, p2 = x1 / max(n1, 1), x2 / max(n2, 1)
    l1, u1 = wilson(p1, n1, z)
    l2, u2 = wilson(p2, n2, z)
    diff = p1 - p2
    return (
        diff,
        diff - math.sqrt((p1 - l1) ** 2 + (u2 - p2) ** 2),
        diff + math.sqrt((u1 - p1) ** 2 + (p2 - l2) ** 2),
    )


def tost(
    x_test: int,
    n_test: int,
    x_ref: int,
    n_ref: int,
    margin: float = DEFAULT_MARGIN,
    alpha: float = 0.05,
) -> dict[str, Any]:
    """Two one-sided tests of |p_test − p_ref| < ``margin`` at level ``alpha`` each: equivalent
    when Newcombe's (1 − 2α) interval of the difference lies inside (−margin, +margin)."""
    z = z_quantile(1 - alpha)
    diff, lo, hi = newcombe_unpaired(x_test, n_test, x_ref, n_ref, z)
    return {
        "margin": margin,
        "alpha": alpha,
        "diff": diff,
        "ci90": [lo, hi],
        "equivalent": bool(-margin < lo and hi < margin),
        "test": [x_test, n_test],
        "ref": [x_ref, n_ref],
    }


def _wilson_vec(x: np.ndarray, n: int, z: float) -> tuple[np.ndarray, np.ndarray]:
    p = x / n
    d = 1 + z * z / n
    c = (p + z * z / (2 * n)) / d
    h = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / d
    return np.maximum(0.0, c - h), np.minimum(1.0, c + h)


def _support(n: int, p: float, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """The outcomes of Bin(n, p) with probability above ``tol``, and their probabilities."""
    k = np.arange(n + 1)
    pmf = sps.binom.pmf(k, n, p)
    keep = pmf > tol
    return k[keep], pmf[keep]


def tost_power(
    p_ref: float,
    n_ref: int,
    n_test: int,
    margin: float = DEFAULT_MARGIN,
    p_test: float | None = None,
    alpha: float = 0.05,
) -> float:
    """Probability that :func:`tost` declares equivalence when the true rates are ``p_test``
    (default: ``p_ref``, i.e. the wire is exactly as good) and ``p_ref``; exact enumeration of
    both binomials."""
    p_test = p_ref if p_test is None else p_test
    z = z_quantile(1 - alpha)
    kr, wr = _support(n_ref, p_ref)
    kt, wt = _support(n_test, p_test)
    lr, ur = _wilson_vec(kr.astype(float), n_ref, z)
    lt, ut = _wilson_vec(kt.astype(float), n_test, z)
    pr, pt = kr / n_ref, kt / n_test
    diff = pt[:, None] - pr[None, :]
    lo = diff - np.sqrt((pt - lt)[:, None] ** 2 + (ur - pr)[None, :] ** 2)
    hi = diff + np.sqrt((ut - pt)[:, None] ** 2 + (pr - lr)[None, :] ** 2)
    ok = (lo > -margin) & (hi < margin)
    return float(np.sum(wt[:, None] * wr[None, :] * ok))


def tost_sample_size(
    p_ref: float,
    n_ref: int,
    margin: float = DEFAULT_MARGIN,
    power: float = 0.8,
    alpha: float = 0.05,
    n_max: int = 5000,
) -> int | None:
    """Smallest number of test (wire) episodes with :func:`tost_power` ≥ ``power`` at equal
    true rates, or None below ``n_max``. Power is not monotone in n for binomials (saw-tooth):
    the answer is the first n from which a window of 10 larger n all reach the power too."""
    if tost_power(p_ref, n_ref, n_max, margin, alpha=alpha) < power:
        return None
    lo, hi = 1, n_max
    while lo < hi:  # coarse search on the smooth trend
        mid = (lo + hi) // 2
        if tost_power(p_ref, n_ref, mid, margin, alpha=alpha) >= power:
            hi = mid
        else:
            lo = mid + 1
    n = max(1, lo - 20)
    while n < n_max:
        if all(tost_power(p_ref, n_ref, m, margin, alpha=alpha) >= power for m in range(n, n + 10)):
            return n
        n += 1
    return n_max


def fidelity_verdict(
    wire_endings: list[str], ref_goals: int, ref_n: int, margin: float = DEFAULT_MARGIN
) -> dict[str, Any]:
    """The TOST verdict of a wire run against the in-process reference, twice: aborted /
    link-lost episodes excluded, and counted as failures; with the power of each at the
    reference rate and the wire episodes that rate needs for 80 % power."""
    goals = sum(e == "goal" for e in wire_endings)
    counted = sum(e in REPORTED for e in wire_endings)
    p_ref = ref_goals / max(ref_n, 1)
    out: dict[str, Any] = {
        "margin": margin,
        "wire_episodes": len(wire_endings),
        "counted": counted,
        "aborted": len(wire_endings) - counted,
        "ref": [ref_goals, ref_n],
    }
    for name, n in (("excluded", counted), ("as_failures", len(wire_endings))):
        res = tost(goals, n, ref_goals, ref_n, margin)
        res["power"] = tost_power(p_ref, ref_n, max(n, 1), margin) if n else 0.0
        out[name] = res
    out["needed_for_80"] = tost_sample_size(p_ref, ref_n, margin)
    return out


# -- seed-level paired differences and multiplicity (ablation arms) ------------------------------


def holm(pvalues: list[float]) -> list[float]:
    """Holm's (1979) step-down adjusted p-values, in the order given: the j-th smallest p
    becomes max over i ≤ j of min(1, (m − i + 1) p_(i)); reject where the adjusted p < α
    (controls the family-wise error rate at α for any dependence between the tests)."""
    m = len(pvalues)
    order = sorted(range(m), key=lambda i: pvalues[i])
    out = [1.0] * m
    running = 0.0
    for rank, i in enumerate(order):
        running = max(running, min(1.0, (m - rank) * pvalues[i]))
        out[i] = running
    return out


def seed_paired(diffs: np.ndarray, margin: float) -> dict[str, Any]:
    """Per-seed paired differences (arm − reference on the same seed's streams; the seed is the
    unit): mean, the two-sided one-sample t p-value of H0 "no difference", and the TOST p-value
    of H0 "|difference| ≥ margin" (the larger of the two one-sided t p-values). With < 2 seeds
    nothing is decided (both p = 1); with ≥ 2 seeds all equal (no spread: e.g. an arm that does
    not touch the quantity) the decisions are exact: p_diff = 0 unless the differences are 0,
    p_tost = 0 when they lie inside ±margin."""
    d = np.asarray(diffs, dtype=float)
    out: dict[str, Any] = {"diff": float(d.mean()), "seeds": int(d.size), "margin": margin}
    if d.size < 2:
        out.update(p_diff=1.0, p_tost=1.0, se=0.0, df=0)
        return out
    if float(d.std(ddof=1)) == 0.0:
        mean = out["diff"]
        p_tost = 0.0 if abs(mean) < margin else 1.0
        out.update(p_diff=1.0 if mean == 0.0 else 0.0, p_tost=p_tost, se=0.0, df=d.size - 1)
        return out
    se = float(d.std(ddof=1)) / math.sqrt(d.size)
    df = d.size - 1
    t0 = out["diff"] / se
    out["p_diff"] = float(2 * sps.t.sf(abs(t0), df))
    p_low = float(sps.t.sf((out["diff"] + margin) / se, df))  # H0: diff ≤ −margin
    p_high = float(sps.t.cdf((out["diff"] - margin) / se, df))  # H0: diff ≥ +margin
    out.update(p_tost=max(p_low, p_high), se=se, df=df)
    return out


def holm_verdicts(
    diffs: dict[str, np.ndarray], margin: float, alpha: float = 0.05
) -> dict[str, dict[str, Any]]:
    """Every arm's per-seed differences against the reference, judged as one family with Holm's
    correction (:func:`holm`) over the arms, twice: difference (≠ 0) and equivalence (TOST,
    within ±margin). Each arm's interval is the t-interval at the level of its Holm step
    (1 − α / (m − j + 1) for the j-th smallest p, the first failed step's level after it), so
    "the interval excludes 0" is the Holm decision. ``verdict``: "worse" / "better" (Holm
    rejects no difference), "within ±δ" (Holm rejects non-equivalence), both joined by ", "
    when both hold, else "unresolved"."""
    names = list(diffs)
    res = {k: seed_paired(diffs[k], margin) for k in names}
    m = len(names)
    adj_d = holm([res[k]["p_diff"] for k in names])
    adj_e = holm([res[k]["p_tost"] for k in names])
    order = sorted(names, key=lambda k: res[k]["p_diff"])
    level = alpha
    stopped = False
    for j, k in enumerate(order):
        if not stopped:
            level = alpha / (m - j)
            stopped = res[k]["p_diff"] > level
        r = res[k]
        half = float(sps.t.ppf(1 - level / 2, r["df"])) * r["se"] if r["df"] >= 1 else 0.0
        r["ci_holm"] = [r["diff"] - half, r["diff"] + half]
        r["holm_level"] = level
    for k, pd, pe in zip(names, adj_d, adj_e, strict=True):
        r = res[k]
        r.update(p_diff_holm=pd, p_tost_holm=pe)
        words = []
        if pd < alpha:
            words.append("better" if r["diff"] > 0 else "worse")
        if pe < alpha:
            words.append(f"within ±{margin:g}")
        r["verdict"] = ", ".join(words) or "unresolved"
    return res
