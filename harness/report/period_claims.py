"""The paper's test-phase claims judged at every decision period of
:func:`harness.experiments.period.period_ablation` (rendered by :func:`.tables.period_tables`).

Every verdict comes from 95 % intervals, never from point estimates, and has three values:
``yes`` (the intervals resolve the claim's direction), ``no`` (they resolve the opposite) and
``unresolved`` (an interval straddles the boundary). Thresholds and margins are
``configs/protocol.yaml``'s.
"""

from __future__ import annotations

import math
from typing import Any

from harness.config.protocol import load_protocol
from harness.report.stats import wilson

YES, NO, UNRESOLVED = "yes", "no", "unresolved"
_Z = 1.959964


def _above(lo: float, hi: float, threshold: float = 0.0) -> str:
    """yes when [lo, hi] lies above ``threshold``, no when below, else unresolved."""
    return YES if lo > threshold else (NO if hi < threshold else UNRESOLVED)


def _all(verdicts: list[str]) -> str:
    """A claim made of parts: yes when every part is yes, no when any part is no."""
    if NO in verdicts:
        return NO
    return YES if all(v == YES for v in verdicts) else UNRESOLVED


def same_sample_diff(p1: float, p2: float, n: int, z: float = _Z) -> tuple[float, float, float]:
    """p1 − p2 of two endings of the *same* n episodes (one multinomial sample) with its Wald
    interval, var = (p1 + p2 − (p1 − p2)²) / n (the two fractions are negatively correlated)."""
    d = p1 - p2
    half = z * math.sqrt(max(p1 + p2 - d * d, 0.0) / max(n, 1))
    return d, d - half, d + half


def share_below_half(x: int, y: int) -> tuple[str, float, float]:
    """Is ending X rarer than ending Y in the same episodes? The Wilson interval of X's share of
    the X-or-Y endings, x / (x + y), against ½ (the conditional binomial test): yes when it lies
    below ½, no when above."""
    lo, hi = wilson(x / max(x + y, 1), x + y)
    return (YES if hi < 0.5 else (NO if lo > 0.5 else UNRESOLVED)), lo, hi


def period_claims(result: dict[str, Any]) -> list[tuple[str, dict[str, tuple[str, str]]]]:
    """The paper's test-phase claims judged at every period of
    :func:`harness.experiments.period.period_ablation`: per claim, period → (verdict, the
    numbers). Goal and attack orderings use the paired 95 % Newcombe interval on the same
    entries (for the learned policy the per-seed t-interval: the seed is the unit); endings of
    one policy against each other the interval of :func:`share_below_half` or
    :func:`same_sample_diff`; the learned goal fraction its t-interval over seeds; steps need
    the 95 % intervals apart."""
    m = load_protocol().margins
    rows: dict[str, dict[str, tuple[str, str]]] = {}
    for key, res in result["periods"].items():
        pol, pair = res["policies"], res["paired"]
        r, f, lrn = pol["random"], pol["fixed-rule"], pol["learned"]
        n_r = int(r["episodes"])
        c = rows.setdefault

        # random: its goals fewer than its collisions and its attacks (same episodes), and fewer
        # than every other policy's on the same entries
        x = {e: int(round(r[e] * n_r)) for e in ("goal", "collision", "attack")}
        own = [share_below_half(x["goal"], x[e]) for e in ("collision", "attack")]
        others = [pair[f"{p} vs random"] for p in ("fixed-rule", "to-goal", "learned")]
        parts = [v for v, _, _ in own] + [
            _above(*(o.get("ci95_over_seeds") if _seed_ci(o) else o["ci95"])) for o in others
        ]
        c("random: mostly collisions and attacks, fewest goals (Figs. 11–12)", {})[key] = (
            _all(parts),
            f"goal {r['goal']:.3f}, collision {r['collision']:.3f}, attack {r['attack']:.3f}; "
            f"goal share of goal-or-attack [{own[1][1]:.3f}, {own[1][2]:.3f}]",
        )

        # fixed-rule: goals ≈ collisions within δ: the 90 % interval inside ±δ (equivalence),
        # no when the 95 % interval lies outside it
        delta = m.goals_approx_collisions
        n_f = int(f["episodes"])
        d, lo90, hi90 = same_sample_diff(f["goal"], f["collision"], n_f, 1.644854)
        _, lo, hi = same_sample_diff(f["goal"], f["collision"], n_f)
        v = (
            YES
            if -delta < lo90 and hi90 < delta
            else (NO if lo > delta or hi < -delta else UNRESOLVED)
        )
        c(f"fixed-rule: goals ≈ collisions, within {delta:g} (Figs. 13–14)", {})[key] = (
            v,
            f"goal − collision {d:+.3f} [{lo:+.3f}, {hi:+.3f}]",
        )

        att = res["paired_attack"]["fixed-rule vs random"]
        lo, hi = att["ci95"]
        c("fixed-rule: fewer attack endings than random (paired; Figs. 12, 14)", {})[key] = (
            _above(-hi, -lo),
            f"{f['attack']:.3f} vs {r['attack']:.3f}, diff {att['diff']:+.4f} "
            f"[{lo:+.4f}, {hi:+.4f}]",
        )

        fr_r = pair["fixed-rule vs random"]
        lo, hi = fr_r["ci95"]
        c("fixed-rule reaches the goal more often than random (paired)", {})[key] = (
            _above(lo, hi),
            f"{f['goal']:.3f} vs {r['goal']:.3f}, diff {fr_r['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]",
        )

        thr = m.almost_all_goals
        ci = lrn["ci95"]["goal"]
        if isinstance(ci, list):
            lo, hi = ci
            v = YES if lo >= thr else (NO if hi < thr else UNRESOLVED)
            text = f"{lrn['goal']:.3f} [{lo:.3f}, {hi:.3f}] (seeds {lrn['min']['goal']:.3f}–"
            text += f"{lrn['max']['goal']:.3f})"
        else:
            v, text = UNRESOLVED, f"{lrn['goal']:.3f} ({ci})"
        c(f"learned: almost all goals (≥ {thr:g}; Figs. 15–16)", {})[key] = (v, text)

        lf = pair["learned vs fixed-rule"]
        lf_ci = lf["ci95_over_seeds"] if _seed_ci(lf) else lf["ci95"]
        parts = [_above(*lf_ci), _above(*fr_r["ci95"])]
        c("ranking learned > fixed-rule > random (goals, paired)", {})[key] = (
            _all(parts),
            f"{lrn['goal']:.3f} > {f['goal']:.3f} > {r['goal']:.3f}: {' / '.join(parts)}",
        )

        ci = {p: pol[p]["ci95"]["mean_steps"] for p in ("random", "fixed-rule", "learned")}
        order = []
        for a, b in (("random", "fixed-rule"), ("fixed-rule", "learned")):
            if isinstance(ci[a], str) or isinstance(ci[b], str):
                order.append(UNRESOLVED)
            else:
                order.append(
                    YES if ci[a][1] < ci[b][0] else (NO if ci[b][1] < ci[a][0] else UNRESOLVED)
                )
        c("steps random < fixed-rule < learned (Fig. 10; intervals apart)", {})[key] = (
            _all(order),
            f"{r['mean_steps']:.1f} / {f['mean_steps']:.1f} / {lrn['mean_steps']:.1f}",
        )
    return list(rows.items())


def _seed_ci(c: dict[str, Any]) -> bool:
    return isinstance(c.get("ci95_over_seeds"), list)
