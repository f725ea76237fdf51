"""The paper's claims, each judged on a run: (claim, reproduced?, the evidence in numbers)."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.report.analysis import curve_metrics, paired
from harness.report.data import RunData
from harness.report.stats import BASELINES
from harness.report.tables import diff_text


def claims(data: RunData, table: dict[str, dict[str, Any]]) -> list[tuple[str, bool | None, str]]:
    """The paper's claims, each (claim, reproduced?, evidence with numbers): True / False when
    the 95 % intervals resolve the claim either way, None when they do not (unresolved)."""
    out: list[tuple[str, bool | None, str]] = []
    if data.train is not None and data.train.episodes >= 100:
        per = [
            curve_metrics(data.train.ending[i], data.train.mean_q[i])
            for i in range(len(data.train.seeds))
        ]
        qs = [m["q_settled"] for m in per if m["q_settled"] is not None]
        gs = [m["goal_settled"] for m in per if m["goal_settled"] is not None]
        n = data.train.episodes
        text = (
            f"Q settles (±5 % of final, {per[0]['window']}-episode window) at episode "
            f"{_spread(qs)}; goal fraction settles (±0.02) at {_spread(gs)} of {n}"
        )
        ok = (
            bool(qs)
            and bool(gs)
            and float(np.median(qs)) <= 0.85 * n
            and float(np.median(gs)) <= 0.85 * n
        )
        out.append(("learning settles before the end (paper: after ~10,000 episodes)", ok, text))
        bumps = sum(m["attack_bump"] for m in per)
        peak = np.mean([m["attack_peak"] for m in per])
        text = (
            f"{bumps} of {len(per)} seeds: windowed attack fraction peaks at {peak:.3f} "
            f"(episode {_spread([m['attack_peak_at'] for m in per])}), ends at "
            f"{np.mean([m['attack_final'] for m in per]):.3f}"
        )
        out.append(("attack endings rise, then fall during learning", bumps > len(per) / 2, text))
    if {"random", "fixed-rule", "learned"} <= set(table):
        pair = paired(data)
        g = {p: table[p]["goal"] for p in ("random", "fixed-rule", "learned")}
        vs = [pair[f"learned vs {b}"] for b in BASELINES if f"learned vs {b}" in pair]
        text = (
            ", ".join(f"{p} {v:.3f}" for p, v in g.items())
            + "; paired: "
            + "; ".join(f"{k} {diff_text(c)}" for k, c in pair.items() if k.startswith("learned"))
        )
        verdict = _tri([interval_verdict(*_unit_ci(c), 0.0) for c in vs]) if vs else None
        out.append(("learned reaches the goal most (paired 95 % intervals above 0)", verdict, text))
        fr = pair["fixed-rule vs random"]
        text = f"fixed-rule {g['fixed-rule']:.3f} vs random {g['random']:.3f}: {diff_text(fr)}"
        lo, hi = fr["ci95"]
        verdict = _tri([interval_verdict(lo, hi, 0.0)])
        out.append(("fixed-rule reaches the goal more often than random (paired)", verdict, text))
        s = {p: table[p]["mean_steps"] for p in ("random", "fixed-rule", "learned")}
        ci = {p: table[p]["ci95"]["mean_steps"] for p in s}
        if any(isinstance(v, str) for v in ci.values()):
            strict: bool | None = None
        elif ci["random"][1] < ci["fixed-rule"][0] and ci["fixed-rule"][1] < ci["learned"][0]:
            strict = True
        elif ci["fixed-rule"][1] < ci["random"][0] or ci["learned"][1] < ci["fixed-rule"][0]:
            strict = False
        else:
            strict = None
        text = ", ".join(f"{p} {v:.1f} [{ci[p][0]:.1f}, {ci[p][1]:.1f}]" for p, v in s.items())
        out.append(("mean steps random < fixed-rule < learned (CIs apart)", strict, text))
    return out


def _unit_ci(c: dict[str, Any]) -> tuple[float, float]:
    """The interval of a paired comparison at its unit: the per-seed t-interval when a learner
    is involved and there are ≥ 2 seeds, else the entries' Newcombe interval."""
    over = c.get("ci95_over_seeds")
    lo, hi = over if isinstance(over, list) else c["ci95"]
    return float(lo), float(hi)


def _tri(verdicts: list[str]) -> bool | None:
    """Parts' verdicts as a claim's: True when all are yes, False when any is no, None
    (unresolved) otherwise."""
    if "no" in verdicts:
        return False
    return True if all(v == "yes" for v in verdicts) else None


def _spread(values: list[int]) -> str:
    if not values:
        return "never"
    v = np.array(values)
    return f"median {int(np.median(v)):,} (range {int(v.min()):,}–{int(v.max()):,})"


def interval_verdict(lo: float, hi: float, threshold: float) -> str:
    """``"yes"`` when the interval [lo, hi] lies above ``threshold``, ``"no"`` when below it,
    else ``"unresolved"`` — verdicts from intervals, never from point estimates."""
    if lo > threshold:
        return "yes"
    if hi < threshold:
        return "no"
    return "unresolved"


def headline_verdicts(data: RunData) -> list[tuple[str, str, str, str]]:
    """The headline's claims with the margins of ``configs/protocol.yaml``, each (claim,
    margin, evidence, verdict): the learned policy beats every baseline by more than δ (the
    seed-level 95 % t-interval of the per-seed paired differences above δ), and reaches the
    goal almost always (its 95 % t-interval over seeds at or above the threshold)."""
    from harness.config.protocol import load_protocol
    from harness.report.analysis import results

    m = load_protocol().margins
    pair, table = paired(data), results(data)
    out: list[tuple[str, str, str, str]] = []
    for b in BASELINES:
        c = pair.get(f"learned vs {b}")
        over = c.get("ci95_over_seeds") if c else None
        if c is None or not isinstance(over, list):
            continue
        evidence = (
            f"{c['diff']:+.3f}, per-seed t 95 % [{over[0]:+.3f}, {over[1]:+.3f}] "
            f"({len(c['per_seed_diff'])} seeds, {c['entries']:,} paired entries)"
        )
        verdict = interval_verdict(over[0], over[1], m.learned_vs_baseline)
        out.append((f"learned − {b} goal > δ", f"{m.learned_vs_baseline:g}", evidence, verdict))
    lrn = table.get("learned")
    if lrn is not None and isinstance(lrn["ci95"]["goal"], list):
        lo, hi = lrn["ci95"]["goal"]
        thr = m.almost_all_goals
        # "yes" needs the whole interval at or above the threshold
        verdict = "yes" if lo >= thr else ("no" if hi < thr else "unresolved")
        evidence = (
            f"{lrn['goal']:.3f} [{lo:.3f}, {hi:.3f}] (t, {lrn['seeds']} seeds; seeds "
            f"{lrn['min']['goal']:.3f}–{lrn['max']['goal']:.3f})"
        )
        out.append(("learned: almost all goals (Figs. 15–16)", f"≥ {thr:g}", evidence, verdict))
    return out
