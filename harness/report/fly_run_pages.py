"""Generated blocks of a few hand-run ``evade fly --json`` runs, committed together in one
results file (``"format": "evade-fly-runs/1"``), rendered by ``evade report --all-docs``
through :func:`harness.report.px4_pages.page_blocks`; ``tests/test_reproduce.py`` compares:

* ``docs/results/scenarios_fly.json`` → ``scenarios-fly`` in docs/scenarios.md: the scenario
  variants flown through the wire (one row a run: vehicles, episodes flown and counted, the
  endings, the real-time factor achieved against the K asked, wall time), beside the same
  policy's in-process fractions of that variant from ``docs/results/scenarios.json``.

A file holds ``date``, ``machine``, and ``runs``: per run its ``name``, ``variant`` (a key of
scenarios.json), ``policy``, ``speed_factor`` (K asked), ``vehicles``, ``command``,
``load_1min`` (the 1-min load average before and after) and ``fly`` (the run's ``evade fly
--json`` output without its file lists).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from harness.report.tables import md_table

FLY_RUNS_FORMAT = "evade-fly-runs/1"


def _in_process(scenarios: dict[str, Any] | None, variant: str, policy: str) -> str:
    """The policy's pooled in-process goal and collision fractions on ``variant`` (all seeds'
    test entries, weighted by episodes), or ``—`` when scenarios.json does not have it."""
    rows = ((scenarios or {}).get("scenarios", {}).get(variant, {}).get("per_seed", {})).get(policy)
    if not rows:
        return "—"
    n = sum(r["episodes"] for r in rows)
    goal = sum(r["goal"] * r["episodes"] for r in rows) / n
    coll = sum(r["collision"] * r["episodes"] for r in rows) / n
    return f"goal {goal:.3f}, collision {coll:.3f} ({n:,.0f} entries)"


def _minutes(wall_s: float) -> str:
    m, s = divmod(round(wall_s), 60)
    return f"{m} min {s:02d} s" if m else f"{s} s"


def fly_runs_block(snap: dict[str, Any], scenarios: dict[str, Any] | None) -> str:
    """The runs of a fly-runs file as a table, then when and at what load they ran."""
    head = ["run", "autopilot", "vehicles", "episodes", "endings", "real time (K asked)",
            "wall", "in-process, same policy (scenarios.json)"]  # fmt: skip
    body = []
    loads: list[float] = []
    for r in snap["runs"]:
        fly = r["fly"]
        ap = fly.get("autopilot", {})
        ends = ", ".join(f"{k} {v}" for k, v in sorted(fly["endings"].items()))
        body.append([
            f"{r['name']} (`{r['variant']}`, {r['policy']})",
            f"{ap.get('kind', '?')} PX4 {ap.get('version', '?')}, {ap.get('dynamics', '?')}",
            str(r["vehicles"]),
            f"{fly['episodes']}, {fly['counted']} counted",
            ends,
            f"{fly['realtime_factor']:.1f}× ({r['speed_factor']:g})",
            _minutes(fly["wall_s"]),
            _in_process(scenarios, r["variant"], r["policy"]),
        ])  # fmt: skip
        loads += list(r.get("load_1min") or [])
    when = f"Measured {snap.get('date', '?')} on {snap.get('machine', '?')}"
    if loads:
        when += f", 1-min load {min(loads):.1f}–{max(loads):.1f}"
    return f"{md_table(head, body)}\n\n{when}."


def fly_run_blocks(results: Path) -> dict[str, str]:
    """Every fly-runs file of ``results`` (``docs/results``) rendered, by marker name: the
    file's stem with ``_`` as ``-`` (``scenarios_fly.json`` → ``scenarios-fly``)."""
    out: dict[str, str] = {}
    scen_path = results / "scenarios.json"
    scenarios = json.loads(scen_path.read_text()) if scen_path.exists() else None
    for path in sorted(results.glob("*_fly.json")):
        snap = json.loads(path.read_text())
        if snap.get("format") == FLY_RUNS_FORMAT:
            out[path.stem.replace("_", "-")] = fly_runs_block(snap, scenarios)
    return out
