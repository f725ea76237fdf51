"""Generated blocks of docs/faults.md, rendered from committed JSON (``evade report --all-docs``
through :func:`harness.report.px4_pages.page_blocks`; ``tests/test_reproduce.py`` compares):

* ``docs/results/faults.json`` (``python -m benchmarks.bench_faults --k 5 25 --episodes 6
  --json …``, the thread-based proxy of earlier versions) → ``faults-summary`` (the headline
  sentence), ``faults-table`` (one row a fault level and speed factor K), ``faults-total`` (the
  episodes summed, the exact upper bound of the wrongly-counted rate) and ``faults-run`` (wall
  time per K, the machine's load, the proxy's CPU);
* ``docs/results/faults_radio.json`` (``… --levels "none" "radio 57600 bps"``, through the link
  router) → ``faults-radio`` (its table) and ``faults-radio-queue`` (the radio's queues and what
  overflowed, and the wrongly-counted bound of that table).

The wrongly-counted bound is Clopper–Pearson's exact one-sided 95 % upper limit of k wrong in n
counted (``scipy.stats.beta``); with k = 0 it is 1 − 0.05^(1/n).
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

from scipy.stats import beta

from harness.report.tables import md_table


def upper_bound(wrong: int, counted: int, level: float = 0.95) -> float:
    """Clopper–Pearson's exact one-sided upper limit (a fraction) of ``wrong`` in ``counted``."""
    if counted <= 0:
        return 1.0
    if wrong >= counted:
        return 1.0
    return float(beta.ppf(level, wrong + 1, counted - wrong))


def short_reason(reason: str) -> str:
    """An abort reason as a short class, to group them (as ``benchmarks.bench_faults``)."""
    if "have a hole" in reason:
        return "a hole in a track"
    if "the ending cannot be told" in reason:
        near = [k for k, w in (("collision", "collision radius"), ("goal", "goal radius"),
                               ("edge", "region edge")) if w in reason]  # fmt: skip
        return "stale picture near " + "/".join(near)
    for words, label in (("no telemetry for", "link lost"), ("left OFFBOARD", "failsafe"),
                         ("not done after", "phase timeout"), ("failed after", "command failed"),
                         ("rebooted", "reboot"), ("impossible state", "impossible state"),
                         ("from the drawn entry", "off the drawn entry")):  # fmt: skip
        if words in reason:
            return label
    return reason[:40]


def _why(row: dict[str, Any]) -> str:
    reasons = Counter(short_reason(x) for x in row["abort_reasons"])
    why = ", ".join(f"{n} {k}" for k, n in reasons.most_common())
    return f"{row['aborted']}{': ' + why if why else ''}"


def _stopped(row: dict[str, Any]) -> str:
    return short_reason(row["run_stopped"]) if row.get("run_stopped") else "—"


def _policies(rows: list[dict[str, Any]]) -> list[str]:
    """The policies the rows flew, in order of appearance (rows of older runs, which flew the
    fixed-rule policy only, have no ``policy``)."""
    return list(dict.fromkeys(str(r.get("policy", "fixed-rule")) for r in rows))


def cell_table(rows: list[dict[str, Any]]) -> str:
    """The fault table: per level, K (and policy, when the run flew more than one) the episodes
    flown, counted, aborted (their reasons grouped), wrongly counted and why the run stopped;
    then the cost: the proxy's CPU µs per datagram for runs through the thread-based proxy,
    else the decisions' lateness (autopilot s, mean / p95) and the router process's CPU s."""
    by_policy = len(_policies(rows)) > 1
    proxy = any("proxy_cpu_us_per_datagram" in r for r in rows)
    head = ["faults", "K", *(["policy"] if by_policy else []), "flown", "counted",
            "aborted: reasons", "**wrongly counted**", "run stopped"]  # fmt: skip
    head += (["proxy CPU µs / datagram"] if proxy
             else ["lateness mean / p95 (autopilot s)", "router CPU s"])  # fmt: skip
    body = []
    for r in rows:
        row = [r["level"], f"{r['k']:g}", *([str(r.get("policy", "fixed-rule"))] if by_policy
               else []), str(r["flown"]), str(r["counted"]), _why(r),
               f"**{r['wrongly_counted']}**", _stopped(r)]  # fmt: skip
        if proxy:
            us = r.get("proxy_cpu_us_per_datagram")
            row.append("—" if us is None else f"{us:.0f}")
        else:
            late, cpu = r.get("lateness_s"), r.get("router_cpu_s")
            row.append(f"{late['mean']:.3f} / {late['p95']:.3f}" if late else "—")
            row.append("—" if cpu is None else f"{cpu:.2f}")
        body.append(row)
    return md_table(head, body)


def _totals(rows: list[dict[str, Any]]) -> tuple[int, int, int, int]:
    flown = sum(r["flown"] for r in rows)
    counted = sum(r["counted"] for r in rows)
    return flown, counted, sum(r["aborted"] for r in rows), sum(r["wrongly_counted"] for r in rows)


def _bound_text(wrong: int, counted: int) -> str:
    bound = 100 * upper_bound(wrong, counted)
    return f"{wrong} of {counted}, exact one-sided 95 % upper bound {bound:.1f} %"


def fault_blocks(snap: dict[str, Any]) -> dict[str, str]:
    """``faults-summary``, ``faults-table``, ``faults-total`` and ``faults-run`` of
    ``faults.json`` (``rows``: one a level and K; ``loadavg``: per K the 1/5/15-min load at the
    start and the end; ``proxy_alone``: the proxy's CPU per datagram with no vehicle)."""
    rows = snap["rows"]
    flown, counted, aborted, wrong = _totals(rows)
    per_cell = max(r["flown"] for r in rows)
    pols = _policies(rows)
    which = f"the {pols[0]} policy only" if len(pols) == 1 else "policies " + " and ".join(pols)
    summary = (
        f"Under the faults below, {flown} episodes through two emulated PX4s, {counted} of them "
        f'counted: **{wrong} wrongly counted** ("The fault table") — {_bound_text(wrong, counted)} '
        f"(at most {per_cell} episodes per cell, {which}): "
        + (
            "the wrongly-counted rate is below 1 % at 95 % confidence (issue 27 item 5's goal)."
            if upper_bound(wrong, counted) < 0.01
            else "evidence that the judging works under these faults, not a measured rate "
            "below 1 %."
        )
    )
    total = (
        f"All {flown} episodes: {counted} counted, {aborted} aborted with a reason, "
        f"**{wrong} wrongly counted** (`docs/results/faults.json`, every reason in full): "
        f"{_bound_text(wrong, counted)} (Clopper–Pearson)."
    )
    if len(pols) > 1:
        per = []
        for pol in pols:
            _, c, _, w = _totals([r for r in rows if r.get("policy", "fixed-rule") == pol])
            per.append(f"{pol} {_bound_text(w, c)}")
        total = total[:-1] + "; per policy: " + "; ".join(per) + "."
    ks = sorted({r["k"] for r in rows})
    walls = ", ".join(
        f"K = {k:g}: {sum(r['wall_s'] for r in rows if r['k'] == k) / 60:.0f} min" for k in ks
    )
    load = snap.get("loadavg")
    loads = [x[0] for pair in load.values() for x in pair] if isinstance(load, dict) else []
    loads += [snap[k][0] for k in ("loadavg_before", "loadavg_after") if snap.get(k)]
    loads += [r["loadavg"][0] for r in rows if r.get("loadavg")]
    run = f"Wall time of the cells summed: {walls}"
    if loads:
        run += (
            f"; 1-min load average {min(loads):.0f}–{max(loads):.0f} from other jobs while they "
            "ran (on an overloaded machine most aborts are the ground station starved)"
        )
    share = [r["proxy_cpu_share"] for r in rows if r.get("proxy_cpu_share") is not None]
    us = [r["proxy_cpu_us_per_datagram"] for r in rows if r.get("proxy_cpu_us_per_datagram")]
    alone = (snap.get("proxy_alone") or {}).get("cpu_us_per_datagram")
    cpu = [r["router_cpu_s"] for r in rows if r.get("router_cpu_s") is not None]
    if us and share and alone is not None:
        run += (
            f". The proxy's cost: {alone:.0f} µs of CPU per datagram alone, {min(us):.0f}–"
            f"{max(us):.0f} µs in the fly runs, {100 * min(share):.1f}–{100 * max(share):.1f} % "
            "of one core"
        )
    elif cpu:
        run += f". The router process's CPU per cell: {min(cpu):.2f}–{max(cpu):.2f} s"
    run += f". Command: `{snap.get('command', '?')}`."
    return {
        "faults-summary": summary,
        "faults-table": cell_table(rows),
        "faults-total": total,
        "faults-run": run,
    }


def radio_blocks(snap: dict[str, Any]) -> dict[str, str]:
    """``faults-radio`` and ``faults-radio-queue`` of ``faults_radio.json``: the table, and per
    K and link the fullest down queue (bytes) against the queue's bound and the datagrams that
    overflowed it (the router's ``faults_counters``)."""
    rows = snap["rows"]
    parts = []
    for r in rows:
        fc = r.get("faults_counters")
        if not fc:
            continue
        links = "; ".join(
            f"{link} {c['down']['queued_max_bytes']:,} bytes, {c['down']['overflow']} overflowed"
            for link, c in fc.items()
        )
        parts.append(f"K = {r['k']:g} ({r['level']}): {links}")
    _, counted, _, wrong = _totals(rows)
    lo, hi = snap.get("loadavg_before", [0])[0], snap.get("loadavg_after", [0])[0]
    queue = (
        "Fullest down queue (telemetry) per link and datagrams dropped as `overflow`: "
        + "; ".join(parts)
        + f". Wrongly counted: {_bound_text(wrong, counted)} (a small table, not a proof). "
        f"1-min load {lo:.1f} before, {hi:.1f} after."
    )
    return {"faults-radio": cell_table(rows), "faults-radio-queue": queue}


def faults_page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    out: dict[str, str] = {}
    if (results / "faults.json").exists():
        out |= fault_blocks(json.loads((results / "faults.json").read_text()))
    if (results / "faults_radio.json").exists():
        out |= radio_blocks(json.loads((results / "faults_radio.json").read_text()))
    if (results / "faults_gap_sweep.json").exists():
        out |= gap_sweep_blocks(json.loads((results / "faults_gap_sweep.json").read_text()))
    return out


def gap_sweep_blocks(snap: dict[str, Any]) -> dict[str, str]:
    """``faults-gap-sweep``: the fault table again in the tree with the gap sweep (issue 29:
    groundstation/gap_sweep.py), the same seed and so the same entries as ``faults.json``."""
    rows = snap["rows"]
    flown, counted, aborted, wrong = _totals(rows)
    return {
        "faults-gap-sweep": f"From `docs/results/faults_gap_sweep.json` (`{snap['command']}`):"
        + "\n\n"
        + cell_table(rows)
        + f"\n\nAll {flown} episodes: {counted} counted, {aborted} aborted with a reason, "
        f"**{wrong} wrongly counted** ({_bound_text(wrong, counted)})."
    }
