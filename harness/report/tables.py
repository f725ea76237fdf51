"""The report's tables as header and rows of text cells (one renderer for the terminal, the
Markdown and HTML report, and the tables in README and docs), and their Markdown form."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.report.stats import DEFAULT_MARGIN, ONE_SEED, wilson


def diff_text(c: dict[str, Any]) -> str:
    """A paired comparison in a sentence: difference [95 % interval], McNemar's b/c and p."""
    lo, hi = c["ci95"]
    return (
        f"diff {c['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}], McNemar b/c {c['b']}/{c['c']} "
        f"p {'' if c['p_exact'] <= 0 else '= '}{p_text(c['p_exact'])}"
    )


def p_text(p: float) -> str:
    """A p-value for text: three significant digits, scientific below 0.001."""
    if p <= 0.0:
        return "< 1e-300"
    return f"{p:.2g}" if p < 1e-3 else f"{p:.3f}"


def fmt_cell(m: dict[str, Any], k: str) -> str:
    """``value [lo, hi]``, or ``value (one seed)`` when there is no interval."""
    f = "{:.1f}" if k == "mean_steps" else "{:.3f}"
    ci = m["ci95"][k]
    if isinstance(ci, str):
        return f"{f.format(m[k])} ({ci})"
    return f"{f.format(m[k])} [{f.format(ci[0])}, {f.format(ci[1])}]"


def table_rows(table: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the results table: fraction [95 % interval] of every ending and mean
    steps; ``seeds`` gives the learned policy's worst and best seed; ``interval`` the method."""
    keys = ("goal", "collision", "attack", "out", "timeout", "mean_steps")
    header = ["policy", *(k.replace("_", " ") for k in keys), "goal min–max seed", "interval"]
    rows = []
    for p, m in table.items():
        row = [p, *(fmt_cell(m, k) for k in keys)]
        if "min" in m and m["seeds"] >= 2:
            row.append(f"{m['min']['goal']:.3f}–{m['max']['goal']:.3f}")
        else:
            row.append("")
        row.append(method_text(m))
        rows.append(row)
    return header, rows


def method_text(m: dict[str, Any]) -> str:
    """How a row's intervals were made: Wilson over pooled episodes, t over seeds, one seed."""
    if m.get("method") == ONE_SEED:
        return ONE_SEED
    if str(m.get("method", "")).startswith("pooled"):
        return f"Wilson, {m['episodes']:,} pooled episodes"
    return f"t, {m['seeds']} seeds"


def paired_rows(pair: dict[str, dict[str, Any]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the paired comparisons (goal fraction A − B on the same entries)."""
    header = [
        "A vs B",
        "entries",
        "goal A − B [95 % Newcombe paired]",
        "only A / only B",
        "McNemar exact p",
        "mid-p",
        "per-seed diffs, t 95 %",
    ]
    rows = []
    for k, c in pair.items():
        lo, hi = c["ci95"]
        over = c.get("ci95_over_seeds")
        if over is None:
            seeds = "(pooled: no learner)"
        elif isinstance(over, str):
            seeds = over
        else:
            seeds = f"[{over[0]:+.4f}, {over[1]:+.4f}]"
        rows.append(
            [
                k,
                f"{c['entries']:,}",
                f"{c['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]",
                f"{c['b']} / {c['c']}",
                p_text(c["p_exact"]),
                p_text(c["p_midp"]),
                seeds,
            ]
        )
    return header, rows


def fidelity_rows(wc: dict[str, Any]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of the wire check's equivalence test (aborts excluded / as failures)."""
    fid = wc.get("fidelity") or {}
    tost_head = f"TOST at δ = {fid.get('margin', DEFAULT_MARGIN):g}"
    header = [
        "aborted episodes",
        "wire goal",
        "in-process goal",
        "diff [90 % Newcombe]",
        tost_head,
        "power at equal rates",
    ]
    rows = []
    if not fid:
        return header, rows
    xi, ni = fid["ref"]
    for name, label in (("excluded", "excluded"), ("as_failures", "counted as failures")):
        t = fid[name]
        x, n = t["test"]
        lo, hi = t["ci90"]
        rows.append(
            [
                f"{fid['aborted']} {label}",
                f"{x}/{n} = {x / max(n, 1):.3f}",
                f"{xi}/{ni} = {xi / max(ni, 1):.3f}",
                f"{t['diff']:+.3f} [{lo:+.3f}, {hi:+.3f}]",
                "equivalent" if t["equivalent"] else "not shown equivalent",
                f"{t['power']:.2f}",
            ]
        )
    return header, rows


def md_table(header: list[str], rows: list[list[str]]) -> str:
    """A GitHub-flavoured Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def period_tables(result: dict[str, Any], prefix: str = "period") -> dict[str, str]:
    """Tables of :func:`harness.experiments.period.period_ablation`: every policy's endings and
    steps per decision period, the paired fixed-rule − random differences, and the claims per
    period."""
    from harness.report.period_claims import period_claims

    keys = ("goal", "collision", "attack", "out", "timeout", "mean_steps")
    head = ["period", "policy", *(k.replace("_", " ") for k in keys), "interval"]
    rows = []
    for period, res in result["periods"].items():
        for p, m in res["policies"].items():
            rows.append([f"{period} s", p, *(fmt_cell(m, k) for k in keys), method_text(m)])
    out = {f"{prefix}-endings": md_table(head, rows)}
    head = [
        "period",
        "fixed-rule − random: goal [95 % paired]",
        "McNemar p",
        "attack [95 % paired]",
        "McNemar p",
        "learned − fixed-rule goal",
    ]
    rows = []
    for period, res in result["periods"].items():
        g, a = res["paired"]["fixed-rule vs random"], res["paired_attack"]["fixed-rule vs random"]
        lf = res["paired"]["learned vs fixed-rule"]
        rows.append(
            [
                f"{period} s",
                diff_cell(g),
                p_text(g["p_exact"]),
                diff_cell(a),
                p_text(a["p_exact"]),
                diff_cell(lf),
            ]
        )
    out[f"{prefix}-paired"] = md_table(head, rows)
    claims_ = period_claims(result)
    periods = list(result["periods"])
    head = ["claim (paper)", *(f"{p} s" for p in periods)]
    rows = []
    for claim, per in claims_:
        cells = [f"{per[p][0]} ({per[p][1]})" if p in per else "" for p in periods]
        rows.append([claim, *cells])
    out[f"{prefix}-claims"] = md_table(head, rows)
    if "wall_s" in result:
        seeds = result.get("run_seeds") or []
        out[f"{prefix}-timing"] = (
            f"{len(periods)} periods × {len(seeds)} seeds × {result['train_episodes']:,} learning "
            f"episodes and {result['eval_episodes']:,} test episodes per policy and seed: "
            f"{result['wall_s']:.0f} s of wall time (`{result.get('command', '')}`)."
        )
    return out


def diff_cell(c: dict[str, Any]) -> str:
    """``+0.0123 [+0.0010, +0.0236]``: a paired difference and its 95 % interval."""
    lo, hi = c["ci95"]
    return f"{c['diff']:+.4f} [{lo:+.4f}, {hi:+.4f}]"


def ablation_arms(
    results: dict[str, Any],
) -> tuple[dict[str, list[dict[str, Any]]], dict[str, str]]:
    """The arms (label → per-seed results, in order) and their groups (label → group) of
    ``evade ablate``'s JSON: ``{"arms": ..., "groups": ..., "seeds": split, ...}``, or the
    older plain ``label → per-seed`` mapping (no groups)."""
    if "arms" in results:
        return results["arms"], dict(results.get("groups") or {})
    return results, {}


def ablation_table(results: dict[str, Any]) -> str:
    """The Markdown table of ``evade ablate``'s arms (:mod:`harness.experiments.ablations`;
    :func:`ablation_arms`): the learned policy over seeds (mean [95 % t-interval], worst seed),
    the fixed-rule policy pooled over seeds [Wilson]."""
    from harness.report.stats import t_interval

    arms, _ = ablation_arms(results)
    head = (
        "| arm | learned goal [t 95 %] | collision | attack | out | steps | min seed goal "
        "| Q settles at | attack bump | fixed-rule goal [Wilson] |"
    )
    lines = [head, "|" + "---|" * 10]
    for label, per in arms.items():
        if not per:
            continue
        lm = [p["learned"] for p in per]
        goals = np.array([m["goal"] for m in lm])
        if len(goals) >= 2:
            lo, hi = t_interval(goals)
            cell = f"{goals.mean():.3f} [{max(lo, 0.0):.3f}, {min(hi, 1.0):.3f}]"
        else:
            cell = f"{goals.mean():.3f} ({ONE_SEED})"
        fr = [p["fixed-rule"] for p in per]
        n = sum(m["episodes"] for m in fr)
        g = sum(m["goal"] * m["episodes"] for m in fr) / max(n, 1)
        wl, wh = wilson(g, int(n))
        qs = [p["curve"]["q_settled"] for p in per if p["curve"]["q_settled"] is not None]
        bumps = sum(p["curve"]["attack_bump"] for p in per)
        lines.append(
            f"| {label} | {cell} | {np.mean([m['collision'] for m in lm]):.3f} "
            f"| {np.mean([m['attack'] for m in lm]):.3f} | {np.mean([m['out'] for m in lm]):.3f} "
            f"| {np.mean([m['mean_steps'] for m in lm]):.1f} | {goals.min():.3f} "
            f"| {int(np.median(qs)) if qs else '—'} | {bumps}/{len(per)} "
            f"| {g:.3f} [{wl:.3f}, {wh:.3f}] |"
        )
    return "\n".join(lines)


def verdict_rows(verdicts: list[tuple[str, str, str, str]]) -> tuple[list[str], list[list[str]]]:
    """Header and rows of :func:`harness.report.claims.headline_verdicts`."""
    header = ["claim", "δ (configs/protocol.yaml)", "evidence", "verdict"]
    return header, [list(v) for v in verdicts]


FIXED_RULE_GROUP = "fixed_rule"  # arms that change only the fixed-rule policy: judged on it


def ablation_verdicts(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Every arm against the first (the default), one family with Holm's correction over the
    arms (:func:`harness.report.stats.holm_verdicts`) at the margin and α of
    ``configs/protocol.yaml``: per seed the difference arm − default of the goal fraction the
    arm changes (the learned policy's; the fixed-rule policy's for the ``fixed_rule`` group),
    the seed being the unit (an arm and the default share each seed's streams)."""
    from harness.config.protocol import load_protocol
    from harness.report.stats import holm_verdicts

    arms, groups = ablation_arms(results)
    labels = [k for k, per in arms.items() if per]
    ref, rest = labels[0], labels[1:]
    by_seed = {p["seed"]: p for p in arms[ref]}
    diffs, what = {}, {}
    for label in rest:
        policy = "fixed-rule" if groups.get(label) == FIXED_RULE_GROUP else "learned"
        per = [p for p in arms[label] if p["seed"] in by_seed]
        diffs[label] = np.array(
            [p[policy]["goal"] - by_seed[p["seed"]][policy]["goal"] for p in per]
        )
        what[label] = policy
    m = load_protocol().margins
    out = holm_verdicts(diffs, m.ablation_equivalence, m.alpha)
    for label, r in out.items():
        r["policy"] = what[label]
    return out


def ablation_verdict_table(results: dict[str, Any]) -> str:
    """The Markdown table of :func:`ablation_verdicts`: per arm the goal difference to the
    default [t-interval at the arm's Holm level], Holm-adjusted p of "no difference" and of
    "not within ±δ", and the verdict."""
    from harness.config.protocol import load_protocol

    v = ablation_verdicts(results)
    m = load_protocol().margins
    head = [
        "arm",
        "judged on",
        "goal − default [t, Holm level]",
        "Holm level",
        "Holm p: ≠ 0",
        f"Holm p: within ±{m.ablation_equivalence:g}",
        f"verdict ({len(v)} arms, family-wise α = {m.alpha:g})",
    ]
    rows = []
    for label, r in v.items():
        lo, hi = r["ci_holm"]
        rows.append(
            [
                label,
                f"{r['policy']}, {r['seeds']} seeds",
                f"{r['diff']:+.3f} [{lo:+.3f}, {hi:+.3f}]",
                f"{1 - r['holm_level']:.4g}",
                p_text(r["p_diff_holm"]),
                p_text(r["p_tost_holm"]),
                r["verdict"],
            ]
        )
    return md_table(head, rows)


def learning_table(results: dict[str, Any]) -> str:
    """The learning-curve claims of the paper (Figs. 7 and 9) on the arms of ``evade ablate``'s
    JSON (:func:`ablation_arms`): the default's and the printed parameters' (``configs/paper.yaml``)
    per-seed curve facts (:func:`harness.report.analysis.curve_metrics`). "Settles" needs the
    median seed to settle before the last 15 % of the run, as the report's claims do."""
    arms, _ = ablation_arms(results)
    head = [
        "arm",
        "Q settles (±5 %) at, median (range)",
        "goal fraction settles (±0.02) at",
        "of episodes",
        "learning settles (Fig. 7)",
        "attack bump (Fig. 9)",
        "windowed attack fraction: peak, final",
    ]
    rows = []
    for label in list(arms)[:2]:
        per = arms[label]
        if not per:
            continue
        n = int(results["train_episodes"])
        qs = [p["curve"]["q_settled"] for p in per if p["curve"]["q_settled"] is not None]
        gs = [p["curve"]["goal_settled"] for p in per if p["curve"]["goal_settled"] is not None]
        ok = bool(qs and gs) and np.median(qs) <= 0.85 * n and np.median(gs) <= 0.85 * n
        bumps = sum(p["curve"]["attack_bump"] for p in per)
        peak = np.mean([p["curve"]["attack_peak"] for p in per])
        final = np.mean([p["curve"]["attack_final"] for p in per])
        rows.append(
            [
                label,
                _median_range(qs, len(per)),
                _median_range(gs, len(per)),
                f"{n:,}",
                "yes" if ok else "no",
                f"{bumps}/{len(per)} seeds",
                f"{peak:.3f}, {final:.3f}",
            ]
        )
    return md_table(head, rows)


def _median_range(values: list[int], seeds: int) -> str:
    if not values:
        return "never"
    v = np.array(values)
    text = f"{int(np.median(v)):,} ({int(v.min()):,}–{int(v.max()):,})"
    return text if len(values) == seeds else f"{text}, {seeds - len(values)} seeds never"


def fidelity_block(result: dict[str, Any]) -> str:
    """The TOST table of an ``evade fidelity`` JSON (``tost``: :func:`harness.report.stats.
    fidelity_verdict`), aborts excluded and counted as failures, with the wire's endings."""
    header, rows = fidelity_rows({"fidelity": result["tost"]})
    header = [*header, "wire endings", "needed for 80 %"]
    ends = result["mavlink"].get("endings", {})
    ending_text = ", ".join(f"{v} {k}" for k, v in sorted(ends.items(), key=lambda kv: -kv[1]))
    needed = result["tost"].get("needed_for_80")
    for r in rows:
        r += [ending_text, "—" if needed is None else str(needed)]
    return md_table(header, rows)


def transcribed_block(entry: dict[str, Any]) -> str:
    """A measurement whose run is not on this machine, as committed in
    ``docs/results/transcribed.json``: its table, then where it came from (``source``) and how
    to measure it again (``command``)."""
    text = md_table(list(entry["header"]), [list(map(str, r)) for r in entry["rows"]])
    return (
        f"{text}\n\n*Transcribed, not regenerated:* {entry['source']} Again: `{entry['command']}`."
    )


def router_block(result: dict[str, Any]) -> str:
    """The link router (signing on where the autopilot signs) against MAVSDK's own UDP socket,
    paired on the same entries (``python -m benchmarks.bench_router --json``): aborts per arm,
    their paired difference (router − direct, Newcombe's paired 95 % interval), decision
    lateness (autopilot s) and the router process's CPU."""
    a, late, cpu = result["abort_rate"], result["lateness_s"], result["router_cpu"]
    n = result["episodes"]
    lo, hi = a["ci95"]

    def lateness(arm: str) -> str:
        x = late[arm]
        return f"{x['mean']:.3f} / {x['p99']:.2f} / {x['max']:.2f}"

    header = [
        "autopilot",
        "K asked",
        "entries",
        "aborted: router / direct",
        "router − direct [95 %]",
        "lateness mean / p99 / max (router)",
        "lateness mean / p99 / max (direct)",
        "router CPU: µs a datagram, ms an autopilot s",
    ]
    row = [
        result.get("autopilot", "emulated"),
        f"{result['k']:g}",
        str(n),
        f"{round(a['router'] * n)} / {round(a['direct'] * n)}",
        f"{a['diff_router_minus_direct']:+.3f} [{lo:+.3f}, {hi:+.3f}]",
        lateness("router"),
        lateness("direct"),
        f"{cpu['us_per_datagram']:.0f}, {cpu['ms_per_autopilot_s']:.1f}",
    ]
    return md_table(header, [row])
