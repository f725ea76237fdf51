"""The paper's test-phase claims judged at every decision period of
:func:`harness.experiments.compare.period_ablation` (rendered by :func:`.tables.period_tables`)."""

from __future__ import annotations

from typing import Any


def _sig_greater(pair: dict[str, Any]) -> bool:
    return bool(pair["diff"] > 0 and pair["p_exact"] < 0.05)


def period_claims(result: dict[str, Any]) -> list[tuple[str, dict[str, tuple[bool, str]]]]:
    """The paper's test-phase claims judged at every period of
    :func:`harness.experiments.compare.period_ablation`: per claim, period → (holds?, the numbers).
    Goal and attack orderings use the paired McNemar test on the same entries (p < 0.05); steps
    orderings need the 95 % intervals apart."""
    rows: dict[str, dict[str, tuple[bool, str]]] = {}
    for key, res in result["periods"].items():
        pol, pair = res["policies"], res["paired"]
        r, f, lrn = pol["random"], pol["fixed-rule"], pol["learned"]
        fr_r = pair["fixed-rule vs random"]
        att = res["paired_attack"]["fixed-rule vs random"]
        c = rows.setdefault
        ok = all(r["goal"] < pol[p]["goal"] for p in ("fixed-rule", "to-goal", "learned"))
        ok = ok and r["goal"] < min(r["collision"], r["attack"])
        c("random: mostly collisions and attacks, fewest goals (Figs. 11–12)", {})[key] = (
            ok,
            f"goal {r['goal']:.3f}, collision {r['collision']:.3f}, attack {r['attack']:.3f}",
        )
        c("fixed-rule: goals ≈ collisions, within 0.1 (Figs. 13–14)", {})[key] = (
            abs(f["goal"] - f["collision"]) <= 0.1,
            f"goal {f['goal']:.3f}, collision {f['collision']:.3f}",
        )
        c("fixed-rule: fewer attack endings than random (paired; Figs. 12, 14)", {})[key] = (
            bool(att["diff"] < 0 and att["p_exact"] < 0.05),
            f"{f['attack']:.3f} vs {r['attack']:.3f}, p = {att['p_exact']:.2g}",
        )
        c("fixed-rule reaches the goal more often than random", {})[key] = (
            _sig_greater(fr_r),
            f"{f['goal']:.3f} vs {r['goal']:.3f}, diff {fr_r['diff']:+.4f}, p = "
            f"{fr_r['p_exact']:.2g}",
        )
        c("learned: almost all goals (≥ 0.95; Figs. 15–16)", {})[key] = (
            lrn["goal"] >= 0.95,
            f"{lrn['goal']:.3f} (seeds {lrn['min']['goal']:.3f}–{lrn['max']['goal']:.3f})",
        )
        ok = _sig_greater(pair["learned vs fixed-rule"]) and _sig_greater(fr_r)
        c("ranking learned > fixed-rule > random (goals, paired)", {})[key] = (
            ok,
            f"{lrn['goal']:.3f} > {f['goal']:.3f} > {r['goal']:.3f}",
        )
        ci = {p: pol[p]["ci95"]["mean_steps"] for p in ("random", "fixed-rule", "learned")}
        apart = [
            not isinstance(ci[a], str) and not isinstance(ci[b], str) and ci[a][1] < ci[b][0]
            for a, b in (("random", "fixed-rule"), ("fixed-rule", "learned"))
        ]
        c("steps random < fixed-rule < learned (Fig. 10; intervals apart)", {})[key] = (
            all(apart),
            f"{r['mean_steps']:.1f} / {f['mean_steps']:.1f} / {lrn['mean_steps']:.1f}",
        )
    return list(rows.items())
