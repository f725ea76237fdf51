"""harness.report.stats against published examples, exact rational arithmetic (McNemar), SciPy as an
independent reference (Wilson) and small seeded coverage and power simulations."""

from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest
from scipy import stats as sps

from harness.report.stats import (
    ONE_SEED,
    bootstrap_ci,
    fidelity_verdict,
    mcnemar,
    newcombe_paired,
    newcombe_unpaired,
    paired_comparison,
    summarise,
    t_interval,
    t_quantile,
    tost,
    tost_power,
    tost_sample_size,
    wilson,
)


def test_wilson_known_value():
    lo, hi = wilson(1668 / 6000, 6000)  # random's pooled goals over 5 seeds × 1,200
    assert (round(lo, 3), round(hi, 3)) == (0.267, 0.289)
    assert wilson(0.0, 20)[0] == 0.0 and wilson(1.0, 20) == pytest.approx((0.8389, 1.0), abs=1e-4)
    # Newcombe 1998a's single-proportion examples (method 3, Wilson score): 15/148, 0/20, 1/29
    examples = {(15, 148): (0.0624, 0.1605), (0, 20): (0.0, 0.1611), (1, 29): (0.0061, 0.1718)}
    for (x, n), want in examples.items():
        assert tuple(round(v, 4) for v in wilson(x / n, n)) == want


@pytest.mark.parametrize(
    ("x", "n"), [(0, 7), (1, 29), (15, 148), (280, 1000), (1185, 1200), (50, 50)]
)
def test_wilson_matches_scipy(x, n):
    ci = sps.binomtest(x, n).proportion_ci(0.95, method="wilson")
    assert wilson(x / n, n, z=float(sps.norm.ppf(0.975))) == pytest.approx(
        (ci.low, ci.high), abs=1e-12
    )


def test_t_quantiles_match_tables():
    assert t_quantile(0.975, 1) == pytest.approx(12.7062, abs=1e-3)
    assert t_quantile(0.975, 4) == pytest.approx(2.7764, abs=1e-4)
    assert t_quantile(0.975, 39) == pytest.approx(2.0227, abs=1e-4)
    assert t_quantile(0.025, 4) == pytest.approx(-2.7764, abs=1e-4)


def test_t_interval_by_hand():
    v = np.array([0.98, 0.99, 1.0, 0.97, 0.99])
    half = 2.7764451 * v.std(ddof=1) / math.sqrt(5)
    assert t_interval(v) == pytest.approx((v.mean() - half, v.mean() + half), abs=1e-6)
    with pytest.raises(ValueError):
        t_interval(np.array([0.5]))


def _exact_mcnemar(b: int, c: int) -> tuple[Fraction, Fraction]:
    """Exact and mid-p two-sided McNemar p as fractions (integer binomial coefficients)."""
    n, k = b + c, min(b, c)
    below = sum(math.comb(n, i) for i in range(k))  # P(X < k) · 2^n
    at = math.comb(n, k)
    exact = min(Fraction(2 * (below + at), 2**n), Fraction(1))
    return exact, min(Fraction(2 * below + at, 2**n), Fraction(1))


def test_mcnemar_against_a_hand_computation():
    # b = 3, c = 12: P(X ≤ 3 | n = 15, ½) = (1 + 15 + 105 + 455) / 2^15
    r = mcnemar(3, 12)
    assert r["p_exact"] == pytest.approx(2 * 576 / 32768, rel=1e-12)
    assert r["p_midp"] == pytest.approx(2 * 576 / 32768 - 455 / 32768, rel=1e-12)
    assert mcnemar(12, 3) == {**r, "b": 12, "c": 3}  # symmetric
    assert mcnemar(0, 10)["p_exact"] == pytest.approx(2 / 1024, rel=1e-12)


def test_mcnemar_published_example():
    # Fagerland, Lydersen & Laake 2013 (BMC Med Res Methodol 13:91), airway hyper-responsiveness
    # (Bentur et al. 2009), b = 1, c = 7: exact conditional p = 0.070, mid-p = 0.039
    r = mcnemar(1, 7)
    assert (round(r["p_exact"], 3), round(r["p_midp"], 3)) == (0.070, 0.039)
    assert r["p_exact"] == pytest.approx(18 / 256, rel=1e-12)
    assert r["p_midp"] == pytest.approx(10 / 256, rel=1e-12)


@pytest.mark.parametrize("n", [0, 1, 2, 5, 50, 300, 3000])
def test_mcnemar_b_equals_c_is_one(n):
    """b = c: P(X < k) = P(X > k), so 2 P(X < k) + P(X = k) = 1 — mid-p 1, not 1 − P(X = k)."""
    assert mcnemar(n, n)["p_exact"] == 1.0 and mcnemar(n, n)["p_midp"] == 1.0
    exact, mid = _exact_mcnemar(n, n)
    assert exact == mid == 1


@pytest.mark.parametrize(
    ("b", "c"),
    [(1, 20), (10, 40), (30, 100), (536, 282), (640, 1969), (1406, 302), (0, 600), (1, 999),
     (29, 672), (1018, 121), (37, 1097)],
)  # fmt: skip
def test_mcnemar_tails_below_1e_3_match_exact_arithmetic(b, c):
    """Down to 1e-298 (the period ablation's tables among them): no underflow to 0, no
    cancellation; both p-values to 1e-9 relative of the exact fraction. 37 vs 1097
    (docs/results/sb3.json, 3.7e-272) is one that SciPy's binom.cdf and binomtest give as 0."""
    exact, mid = _exact_mcnemar(b, c)
    r = mcnemar(b, c)
    assert 0.0 < r["p_exact"] < 1e-3 and 0.0 < r["p_midp"] < r["p_exact"]
    assert r["p_exact"] == pytest.approx(float(exact), rel=1e-9)
    assert r["p_midp"] == pytest.approx(float(mid), rel=1e-9)


def test_mcnemar_b0_c600_and_the_true_zero():
    r = mcnemar(0, 600)
    assert r["p_exact"] == pytest.approx(2.0**-599, rel=1e-12)  # 4.8e-181
    assert r["p_midp"] == pytest.approx(2.0**-600, rel=1e-12)
    # only a p below the smallest double is 0.0: 4672 vs 21 has log10 p ≈ −1,361
    exact, _ = _exact_mcnemar(21, 4672)
    assert math.log10(exact.numerator) - math.log10(exact.denominator) < -324
    assert mcnemar(4672, 21)["p_exact"] == 0.0


def test_newcombe_intervals_reproduce_the_papers_examples():
    # Newcombe 1998a (unpaired, Stat Med 17:873), example 56/70 vs 48/80: 0.0524 to 0.3339
    d, lo, hi = newcombe_unpaired(56, 70, 48, 80)
    assert (round(d, 4), round(lo, 4), round(hi, 4)) == (0.2, 0.0524, 0.3339)
    # ibid. example (d), 5/56 vs 0/29 (a zero cell): −0.0381 to 0.1926
    _, lo, hi = newcombe_unpaired(5, 56, 0, 29)
    assert (round(lo, 4), round(hi, 4)) == (-0.0381, 0.1926)


@pytest.mark.parametrize(
    ("table", "want", "digits"),
    [
        # Newcombe 1998b (paired, Stat Med 17:2635), Table II example (a) 36, 12, 2, 0
        ((36, 12, 2, 0), (0.0569, 0.3404), 4),
        # Newcombe 1998b's paired example 20, 12, 2, 16, method 10 (as ratesci's tests quote it)
        ((20, 12, 2, 16), (0.0562, 0.3292), 4),
        # Fagerland, Lydersen & Laake 2014 (Stat Med 33:2850), Bentur et al. 2009: 1, 1, 7, 12
        ((1, 1, 7, 12), (-0.507, -0.026), 3),
        # Tang, Ling & Tian 2010 paired example 8, 3, 1, 2 (method 10)
        ((8, 3, 1, 2), (-0.1574, 0.4136), 4),
    ],
)
def test_newcombe_paired_published_examples(table, want, digits):
    a, b, c, d = table
    diff, lo, hi = newcombe_paired(a, b, c, d)
    assert diff == pytest.approx((b - c) / sum(table))
    assert (round(lo, digits), round(hi, digits)) == want


def test_paired_comparison_pools_tables_and_keeps_per_seed_diffs():
    a = [np.array([1, 1, 0, 0, 1], bool), np.array([1, 0, 0, 1, 1], bool)]
    b = [np.array([1, 0, 0, 0, 0], bool), np.array([0, 0, 0, 1, 1], bool)]
    r = paired_comparison(a, b, over_seeds=True)
    assert r["table"] == [3, 3, 0, 4] and r["entries"] == 10
    assert r["diff"] == pytest.approx(0.3) and r["per_seed_diff"] == [0.4, 0.2]
    assert r["ci95"][0] < 0.3 < r["ci95"][1] and len(r["ci95_over_seeds"]) == 2
    with pytest.raises(ValueError):
        paired_comparison([np.ones(3, bool)], [np.ones(4, bool)], over_seeds=False)


def _seed_metrics(goal: float, n: int = 100, steps: float = 20.0) -> dict[str, float]:
    return {"goal": goal, "collision": 1 - goal, "attack": 0.0, "out": 0.0, "timeout": 0.0,
            "mean_steps": steps, "steps_var": 4.0, "episodes": float(n)}  # fmt: skip


def test_summarise_pooled_baselines_learned_over_seeds_and_one_seed():
    per = [_seed_metrics(0.25), _seed_metrics(0.30), _seed_metrics(0.29)]
    pooled = summarise(per, pooled=True)
    assert pooled["goal"] == pytest.approx(0.28) and pooled["episodes"] == 300
    assert pooled["ci95"]["goal"] == pytest.approx(list(wilson(0.28, 300)))
    learned = summarise(per, pooled=False)
    assert learned["ci95"]["goal"] == pytest.approx(list(t_interval(np.array([0.25, 0.3, 0.29]))))
    assert learned["min"]["goal"] == 0.25 and learned["max"]["goal"] == 0.30
    one = summarise([_seed_metrics(0.98)], pooled=False)
    assert one["ci95"]["goal"] == ONE_SEED and one["method"] == ONE_SEED


def test_coverage_by_simulation_t_vs_bootstrap_at_five_seeds():
    """Five seeds' goal fractions (between-seed SD 0.012): the t-interval covers ≈ 95 %, the
    percentile bootstrap clearly less (why the headline intervals changed)."""
    rng = np.random.default_rng(0)
    reps, true = 400, 0.988
    hit_t = hit_b = 0
    for _ in range(reps):
        v = rng.normal(true, 0.012, size=5)
        lo, hi = t_interval(v)
        hit_t += lo <= true <= hi
        lo, hi = bootstrap_ci(v, rng, n_boot=500)
        hit_b += lo <= true <= hi
    assert 0.91 <= hit_t / reps <= 0.99
    assert hit_b / reps < 0.90


def test_coverage_by_simulation_wilson_and_newcombe_paired():
    rng = np.random.default_rng(1)
    reps, n = 400, 300
    hit_w = hit_p = 0
    for _ in range(reps):
        x = rng.random(n) < 0.28
        hit_w += wilson(x.mean(), n)[0] <= 0.28 <= wilson(x.mean(), n)[1]
        u = rng.random(n)  # correlated pair: A succeeds below 0.30, B below 0.26 (same u)
        a, b = u < 0.30, (u < 0.26) ^ (rng.random(n) < 0.02)
        true = 0.30 - (0.26 * 0.98 + 0.74 * 0.02)
        _, lo, hi = newcombe_paired(
            int(np.sum(a & b)), int(np.sum(a & ~b)), int(np.sum(~a & b)), int(np.sum(~a & ~b))
        )
        hit_p += lo <= true <= hi
    assert hit_w / reps >= 0.92 and hit_p / reps >= 0.92


def test_tost_verdicts_and_power():
    # docs/wire.md's re-run (Fidelity): 286 of 300 wire episodes (7 aborted counted as failures) vs
    # 296/300
    assert not tost(286, 300, 296, 300)["equivalent"]
    assert tost(1180, 1200, 1183, 1200)["equivalent"]  # large, close samples
    r = tost(290, 300, 1185, 1200)
    assert r["ci90"][0] < r["diff"] < r["ci90"][1]
    p_small, p_big = tost_power(0.987, 1200, 50), tost_power(0.987, 1200, 600)
    assert p_small < 0.5 < 0.8 < p_big
    assert tost_power(0.987, 1200, 600, p_test=0.90) < 0.01  # a worse wire is not "equivalent"


def test_tost_sample_size_reaches_the_power_and_is_not_far_above_it():
    n = tost_sample_size(0.987, 1200)
    assert n is not None and 100 <= n <= 400
    assert all(tost_power(0.987, 1200, m) >= 0.8 for m in range(n, n + 10))
    assert tost_power(0.987, 1200, n - 25) < 0.8
    assert tost_sample_size(0.5, 50, margin=0.01, n_max=300) is None


def test_fidelity_verdict_counts_aborts_both_ways():
    endings = ["goal"] * 286 + ["collision"] * 7 + ["abort"] * 7
    v = fidelity_verdict(endings, 1185, 1200)
    assert v["counted"] == 293 and v["aborted"] == 7
    assert v["excluded"]["test"] == [286, 293] and v["as_failures"]["test"] == [286, 300]
    assert v["as_failures"]["diff"] < v["excluded"]["diff"]
    assert 0 < v["excluded"]["power"] < 1 and v["needed_for_80"] > 0


def test_tost_power_matches_a_simulation_of_the_test():
    """Exact enumeration against 2,000 seeded replications of :func:`tost` (3 SE)."""
    rng = np.random.default_rng(7)
    p_ref, n_ref, n_test, reps = 0.95, 400, 300, 2000
    xr, xt = rng.binomial(n_ref, p_ref, reps), rng.binomial(n_test, p_ref, reps)
    hits = np.mean(
        [tost(int(t), n_test, int(r), n_ref)["equivalent"] for t, r in zip(xt, xr, strict=True)]
    )
    want = tost_power(p_ref, n_ref, n_test)
    assert abs(hits - want) < 3 * math.sqrt(want * (1 - want) / reps)


def test_holm_adjusted_p_values_by_hand_and_in_the_given_order():
    from harness.report.stats import holm

    # step-down: 0.01·5, max(0.05, 0.02·4), max(0.08, 0.03·3), max(0.09, 0.04·2), …
    assert holm([0.01, 0.02, 0.03, 0.04, 0.05]) == pytest.approx([0.05, 0.08, 0.09, 0.09, 0.09])
    assert holm([0.04, 0.01, 0.03, 0.005]) == pytest.approx([0.06, 0.03, 0.06, 0.02])
    assert holm([0.6, 0.9]) == [1.0, 1.0]


def test_seed_paired_matches_scipys_one_sample_t_tests():
    from scipy import stats as sps

    from harness.report.stats import seed_paired

    d = np.array([-0.03, -0.01, -0.02, 0.005, -0.04])
    r = seed_paired(d, 0.05)
    assert r["p_diff"] == pytest.approx(sps.ttest_1samp(d, 0.0).pvalue)
    lower = sps.ttest_1samp(d, -0.05, alternative="greater").pvalue
    upper = sps.ttest_1samp(d, 0.05, alternative="less").pvalue
    assert r["p_tost"] == pytest.approx(max(lower, upper))
    same = seed_paired(np.zeros(5), 0.02)  # an arm that does not touch the quantity
    assert same["p_diff"] == 1.0 and same["p_tost"] == 0.0
    assert seed_paired(np.array([0.1]), 0.02)["p_tost"] == 1.0  # one seed decides nothing


def test_holm_verdicts_intervals_agree_with_the_adjusted_p_values():
    from harness.report.stats import holm_verdicts

    rng = np.random.default_rng(5)
    diffs = {f"arm {i}": rng.normal(mu, 0.01, 5) for i, mu in enumerate([-0.2, -0.03, 0.0, 0.001])}
    v = holm_verdicts(diffs, 0.02)
    for r in v.values():
        lo, hi = r["ci_holm"]
        assert (r["p_diff_holm"] < 0.05) == (hi < 0 or lo > 0)
    assert v["arm 0"]["verdict"] == "worse" and v["arm 3"]["verdict"] == "within ±0.02"
