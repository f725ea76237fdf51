"""docs/ladder.md's account of the record run, rendered from ``docs/results/ladder.json``
(``evade ladder --json``; ``evade report --all-docs`` through
:func:`harness.report.px4_pages.page_blocks`, ``tests/test_reproduce.py`` compares):

* ``ladder-run``: every attempt of every rung (the record's ``facts``: when it started, its
  first entry, wall time, 1-minute load at its start and end), the rung flown before a
  ``--replace`` (the record's ``replaced``), and the aborted entries of each rung counted by the
  ground station's reason (the record's ``aborts``).

The ladder's own tables (``<!-- evade:ladder -->``) are :func:`harness.experiments.ladder_report.
markdown`'s, checked by ``tests/test_ladder.py``.
"""

from __future__ import annotations

import json
import re
from pathlib import Path
from typing import Any

from harness.report.tables import md_table

_BOUNDARIES = ("goal radius", "collision radius", "region edge")


def _kind(reason: str) -> str:
    """An abort's reason as a kind: the ground station's sentence without its numbers."""
    if re.search(r"telemetry .* old", reason):
        return "a picture too old to tell the ending"
    if "from the drawn entry" in reason:
        return "f entered off the drawn entry"
    if "left OFFBOARD" in reason:
        return "left offboard (a failsafe)"
    if "impossible state" in reason:
        return "the trust check's impossible state (a jump in position)"
    text = re.sub(r"\s*\([^)]*\)", "", reason)
    return re.sub(r"\d+(?:\.\d+)?", "…", text)


def abort_kinds(aborts: dict[str, str]) -> str:
    """The aborted entries counted by kind, and for the pictures too old the boundaries their
    reasons name (one abort may name two)."""
    kinds: dict[str, int] = {}
    near = dict.fromkeys(_BOUNDARIES, 0)
    for reason in aborts.values():
        kind = _kind(reason)
        kinds[kind] = kinds.get(kind, 0) + 1
        if kind.startswith("a picture"):
            for b in _BOUNDARIES:
                near[b] += b in reason
    parts = []
    for kind, n in sorted(kinds.items(), key=lambda kv: -kv[1]):
        text = f"{n} × {kind}"
        if kind.startswith("a picture"):
            named = ", ".join(f"{b} {k}" for b, k in near.items() if k)
            text += f" (boundaries named: {named})"
        parts.append(text)
    return "; ".join(parts) if parts else "none"


def _attempt_rows(label: str, rung: dict[str, Any]) -> list[list[str]]:
    rows = []
    for f in rung.get("facts") or []:
        if "started" not in f:
            continue
        load = f.get("load_1min") or [None, None]
        loads = " → ".join("—" if x is None else f"{x:.1f}" for x in load)
        wall = f.get("wall_s")
        rows.append(
            [
                label,
                f["started"].replace("T", " ").replace("Z", ""),
                str(f["first"]) if "first" in f else "—",
                "—" if wall is None else f"{wall / 60:.1f} min" if wall >= 60 else f"{wall:.1f} s",
                loads,
            ]
        )
    return rows


def ladder_run_block(rec: dict[str, Any]) -> str:
    """The record run's attempts and aborts, from the record alone."""
    rows: list[list[str]] = []
    for name, rung in rec["rungs"].items():
        rows += _attempt_rows(name, rung)
    for old in rec.get("replaced") or []:
        rows += _attempt_rows(f"{old['rung']} (flown before, in `replaced`)", old["old"])
    head = ["rung", "attempt started (UTC)", "first entry", "wall time", "1-min load start → end"]
    lines = [
        "From `docs/results/ladder.json`: each attempt of each rung (the record's `facts`; a "
        "resume starts at the rung's first unflown entry), and the aborted entries by the "
        "ground station's reason (its `aborts`).",
        "",
        md_table(head, rows),
        "",
    ]
    for name, rung in rec["rungs"].items():
        aborts = rung.get("aborts") or {}
        if aborts:
            flown = len(rung.get("endings") or [])
            lines.append(f"* {name}: {len(aborts)} of {flown} aborted — {abort_kinds(aborts)}.")
    for old in rec.get("replaced") or []:
        aborts = old["old"].get("aborts") or {}
        flown = len(old["old"].get("endings") or [])
        lines.append(
            f"* {old['rung']}, the flight replaced at {old['at']}: {len(aborts)} of {flown} "
            f"aborted — {abort_kinds(aborts)}."
        )
    return "\n".join(lines)


def ladder_page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    path = results / "ladder.json"
    if not path.exists():
        return {}
    return {"ladder-run": ladder_run_block(json.loads(path.read_text()))}
