"""Generated blocks of small benchmark results, rendered from committed JSON (``evade report
--all-docs`` through :func:`harness.report.px4_pages.page_blocks`; ``tests/test_reproduce.py``
compares):

* ``docs/results/ulog_cost.json`` (``python -m benchmarks ulog``, the emulator's flight log
  cost per physics step, CPU time) → ``ulog-cost`` in docs/flight_logs.md;
* ``docs/results/live_view_process.json`` (``python -m benchmarks view``, the live view in its
  own process at K = 25) → ``live-view-cost`` in docs/live_view.md: decision lateness of each
  arm minus the arm without a view (Welch 95 % over per-episode means, autopilot s), the view
  process's CPU, the hook's share of the event loop's wall time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from harness.report.tables import md_table


def ulog_cost_block(snap: dict[str, Any]) -> str:
    """One sentence: CPU µs per physics step without and with the ULog (best of the rounds,
    then the median), the difference, and the ULog's bytes per simulated second."""
    r = snap["result"]
    off, on = r["us_per_step_without_log"], r["us_per_step_with_log"]
    cost = r["log_cost_us_per_step_best"]
    load = snap.get("load_1min") or []
    text = (
        f"Cost per physics step (CPU time, so other load on the machine counts little; best of "
        f"{r['rounds']} rounds of {r['steps']:,} steps, median in brackets): {off['best']:.0f} µs "
        f"({off['median']:.0f}) without the log, {on['best']:.0f} µs ({on['median']:.0f}) with "
        f"it — **{cost:+.1f} µs per step ({100 * cost / off['best']:.0f} %)**; "
        f"{r['ulog_bytes_per_sim_s'] / 1000:.1f} kB of ULog per simulated second per vehicle. "
        f"Measured {snap.get('date', '?')}, `{snap.get('command', '?')}`"
    )
    if load:
        text += f", 1-min load {min(load):.1f}–{max(load):.1f}"
    return text + "."


_ARMS = (
    ("view", "view, no page open"),
    ("view+stream", "view + `curl` on `/events`"),
    ("view+browser", "view + headless Chromium"),
    ("browser-only", "Chromium on about:blank, no view"),
)


def live_view_block(snap: dict[str, Any]) -> str:
    """The lateness table (arm minus no view) and the view's costs, from the benchmark's JSON."""
    vs = snap["vs_without"]
    arms = snap["arms"]

    def cell(key: str) -> str:
        d = vs.get(key)
        if not d:
            return "—"
        lo, hi = d["welch_95ci_s"]
        return f"{d['mean_lateness_minus_without_s']:+.3f} [{lo:+.3f}, {hi:+.3f}]"

    head = [label for _, label in _ARMS]
    table = md_table(head, [[cell(k) for k, _ in _ARMS]])
    episodes = sorted({a["episodes"] for a in arms.values()})
    lb, la = snap.get("loadavg_before", [0])[0], snap.get("loadavg_after", [0])[0]
    eps = f"{episodes[0]}–{episodes[-1]}" if len(episodes) > 1 else str(episodes[0])
    lines = [
        f"Measured in its own process on {snap.get('date', '?')} with "
        f"`{snap.get('command', '?')}`: "
        f"{snap.get('rounds')} rounds of the five arms at K = {snap.get('speed_factor', 0):g}, "
        f"{eps} episodes per arm; 1-min load {lb:.1f} before, {la:.1f} after. Decision lateness "
        "minus the arm without a view, in autopilot s (Welch 95 %, per-episode means):",
        "",
        table,
        "",
        f"* The view process used {snap['view_process_cpu_ms_per_autopilot_s']:.1f} ms of CPU per "
        f"autopilot second; {snap['dropped_samples']} samples dropped, "
        f"{snap['hook_errors']} hook calls failed.",
        f"* The hook took {snap['hook_us_per_call'] / 1000:.2f} ms of the event loop's wall time "
        f"per call on average, {snap['hook_calls_per_wall_s']:.0f} calls a wall second: "
        f"{100 * snap['hook_share_of_wall']:.1f} % of the wall.",
    ]
    return "\n".join(lines)


def bench_page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    out: dict[str, str] = {}
    ulog = results / "ulog_cost.json"
    if ulog.exists():
        out["ulog-cost"] = ulog_cost_block(json.loads(ulog.read_text()))
    view = results / "live_view_process.json"
    if view.exists():
        out["live-view-cost"] = live_view_block(json.loads(view.read_text()))
    return out
