"""docs/performance.md's block on full garbage collections on the wire (issue 29 item 2), from
``docs/results/wire_gc_pauses.json`` (``python -m benchmarks.wire_gc_pauses``)."""

from __future__ import annotations

import statistics
from typing import Any

PROCESSES = ("ground station", "emulator", "link router")


def _runs(rows: list[dict[str, Any]], frozen: bool) -> dict[int, dict[str, Any]]:
    """rep → the ground station's row of that run (it carries the run's counted and K)."""
    return {r["rep"]: r for r in rows if r["frozen"] is frozen and r["process"] == PROCESSES[0]}


def gc_pauses_block(snap: dict[str, Any]) -> str:
    """Per heap (frozen or not) and process: the full collections while episodes were flown,
    the longest pause, the median sum per run; then each arm's counted episodes and K."""
    rows = snap["rows"]
    lines = [
        f"From `docs/results/wire_gc_pauses.json` (`{snap['command']}`, {snap['date']}; wall "
        "ms of each full collection while the episodes were flown, every Python process of "
        "each run probed):",
        "",
        "| heap | process | runs | full collections | longest pause ms | median sum per run ms |",
        "|---|---|---|---|---|---|",
    ]
    for frozen in (False, True):
        for proc in PROCESSES:
            mine = [r for r in rows if r["frozen"] is frozen and r["process"] == proc]
            if not mine:
                continue
            longest = max(r["longest_ms"] for r in mine)
            med = statistics.median(r["sum_ms"] for r in mine)
            lines.append(
                f"| {'frozen' if frozen else 'as before'} | {proc} | {len(mine)} | "
                f"{sum(r['full_collections'] for r in mine)} | {longest:.1f} | {med:.1f} |"
            )
    parts = []
    for frozen in (False, True):
        runs = _runs(rows, frozen)
        if not runs:
            continue
        counted = sum(r["counted"] or 0 for r in runs.values())
        asked = sum(r["episodes"] for r in runs.values())
        ks = [r["k_achieved"] for r in runs.values() if r["k_achieved"]]
        k = f", median K achieved {statistics.median(ks):.1f}×" if ks else ""
        parts.append(
            f"{'frozen' if frozen else 'as before'}: counted {counted} of {asked} in "
            f"{len(runs)} runs{k}"
        )
    lines += ["", "Episodes counted, " + "; ".join(parts) + "."]
    return "\n".join(lines)
