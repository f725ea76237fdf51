"""``evade runs``: the store's runs, newest first (id, kind, status, created, autopilot, a
summary line); a ``running`` run whose process is gone shows as ``interrupted``."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.table import Table

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_store,
    open_store,
    positive,
)
from harness.report.terminal import out

EXAMPLES = """examples:
  .venv/bin/evade runs
  .venv/bin/evade runs --kind fly --limit 5 --store runs/evade.sqlite
  .venv/bin/evade runs --json"""


def register(sub: Subparsers) -> None:
    """Add ``runs``."""
    p = add_command(
        sub,
        "runs",
        run,
        help="list the runs of a store (id, kind, status, created, autopilot)",
        examples=EXAMPLES,
    )
    add_store(p)
    p.add_argument("--kind", help="only runs of this kind (train, fly, reproduce, …)")
    p.add_argument("--limit", type=positive, help="only the newest N runs")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run_summary_line(kind: str, s: dict[str, Any] | None) -> str:
    """One line of what a run's summary says (its results at a glance)."""
    if not s:
        return ""
    if "fractions" in s:  # fly
        return (
            f"{s.get('episodes', 0)} episodes ({s.get('counted', 0)} counted), goal "
            f"{s['fractions'].get('goal', 0.0):.3f}, "
            f"{s.get('realtime_factor', 0.0):.1f}× real time"
        )
    if "last_1000" in s:  # train
        t = s["last_1000"]
        return (
            f"last {t.get('episodes', 1000):,.0f} episodes: goal {t.get('goal', 0.0):.3f}, "
            f"{s.get('episodes_per_second', 0.0):,.0f} episodes/s"
        )
    pol = s.get("policies")
    if isinstance(pol, dict) and pol:
        head = f"{len(s['seeds'])} seeds, " if isinstance(s.get("seeds"), list) else ""
        goals = ", ".join(
            f"{name} {m['goal']:.3f}"
            for name, m in pol.items()
            if isinstance(m, dict) and isinstance(m.get("goal"), float)
        )
        wire = s.get("wire") or {}
        tail = f"; wire {wire['status']}" if isinstance(wire, dict) and "status" in wire else ""
        return f"{head}goal: {goals}{tail}"
    return ", ".join(f"{k} {v}" for k, v in s.items() if isinstance(v, (int, float, str)))[:120]


def run(args: argparse.Namespace) -> int:
    """evade runs: the store's runs, newest first."""
    if not Path(args.store).exists():
        raise CliError(f"no store at {args.store}")
    with open_store(args) as store:
        runs = [r for r in store.runs() if args.kind in (None, r.kind)][: args.limit]
    rows = []
    for r in runs:
        ap = r.autopilot or {}
        autopilot = " ".join(str(ap[k]) for k in ("kind", "version") if ap.get(k))
        line = run_summary_line(r.kind, r.summary)
        ckpt = r.checkpoint or {}
        if r.kind == "train" and r.status != "done" and ckpt.get("episodes"):
            line = f"checkpoint at episode {ckpt['episodes']:,}" + (
                f"; evade train --resume {r.run_id}" if r.status != "running" else ""
            )
        rows.append(
            {
                "run_id": r.run_id,
                "kind": r.kind,
                "status": r.status,
                "created": r.created[:19].replace("T", " "),
                "via": r.via,
                "autopilot": autopilot or "-",
                "summary": line,
                "pid": (r.owner or {}).get("pid"),
            }
        )
    if args.json:
        print(json.dumps(rows, indent=2))
        return 0
    t = Table(title=f"{len(rows)} runs in {args.store}", title_justify="left")
    for h in ("run id", "kind", "status", "created", "autopilot", "summary"):
        t.add_column(h, no_wrap=h != "summary")
    for row in rows:
        t.add_row(
            row["run_id"],
            row["kind"],
            row["status"],
            row["created"],
            row["autopilot"],
            row["summary"],
        )
    out.print(t)
    return 0
