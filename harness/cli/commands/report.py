"""``evade report``: a reproduce run's report again, from the store alone; ``--docs NAME`` also
rewrites the tables of README and docs. For a ``fly`` run: its flown tracks drawn from the
autopilots' ULogs in the run folder (:mod:`harness.flight.flight_logs`).

    evade report RUN [--store PATH] [--docs NAME]
    evade report --snapshot docs/results/NAME.json --docs NAME

``--docs NAME`` writes the run's snapshot to ``docs/results/NAME.json`` and rewrites every
table between ``<!-- evade:table NAME-… -->`` markers in README.md and docs/*.md from it;
``tests/test_reproduce.py`` fails when a committed table differs from what this prints.
"""

from __future__ import annotations

import argparse
import re
from typing import Any

from rich.console import Console
from rich.table import Table

from harness.cli.commands.common import CliError, Subparsers, add_command, add_store, open_store

out = Console(width=max(Console().width, 140))  # the results table: one line a row
err = Console(stderr=True)

EXAMPLES = """examples:
  .venv/bin/evade report RUN                         # runs/RUN/report.md and report.html again
  .venv/bin/evade report RUN --docs quick            # also README's quick-* tables
  .venv/bin/evade report --snapshot docs/results/quick.json --docs quick"""


def register(sub: Subparsers) -> None:
    """Add ``report``."""
    hide = argparse.SUPPRESS
    p = add_command(
        sub,
        "report",
        run,
        examples=EXAMPLES,
        help="redraw a reproduce run's report from the store (a fly run: its "
        "flown tracks from the ULogs)",
    )
    p.add_argument("run", nargs="?", help="run id (from `evade reproduce` or `evade fly`)")
    add_store(p)
    p.add_argument("--docs", metavar="NAME", help="regenerate the NAME-* tables of README/docs")
    p.add_argument("--snapshot", help="a committed docs/results/NAME.json instead of a run")
    p.add_argument("--root", default=".", help=hide)


def run(args: argparse.Namespace) -> int:
    """evade report RUN."""
    from pathlib import Path

    from harness.report import write_report

    if args.snapshot:
        if not args.docs:
            raise CliError("--snapshot needs --docs NAME")
        import json

        from harness.report import from_snapshot

        try:
            snap = json.loads(Path(args.snapshot).read_text())
        except (OSError, ValueError) as exc:
            raise CliError(f"{args.snapshot}: {exc}") from None
        write_docs(from_snapshot(snap), snap, args.docs, Path(args.root), write_snapshot=False)
        return 0
    if not args.run:
        raise CliError("report needs a RUN (or --snapshot FILE --docs NAME)")
    if not Path(args.store).exists():
        raise CliError(f"no store at {args.store}")
    with open_store(args) as store:
        try:
            info = store.run(args.run)
        except KeyError as exc:
            raise CliError(str(exc.args[0])) from None
        if (
            info.kind == "fly"
        ):  # the flown tracks from the run's ULogs (harness/flight/flight_logs.py)
            from harness.flight.flight_logs import FlightLogError, write_fly_report

            try:
                print(f"report: {write_fly_report(store, args.run)}")
            except FlightLogError as exc:
                raise CliError(str(exc)) from None
            return 0
        if info.kind != "reproduce":
            raise CliError(
                f"run {args.run} is a {info.kind} run; reports are for reproduce and fly runs"
            )
        path = write_report(store, args.run)
        if args.docs:
            from harness.report import load_run, snapshot

            data = load_run(store, args.run)
            write_docs(data, snapshot(data), args.docs, Path(args.root), write_snapshot=True)
    print_summary(args.run, args.store, str(path))
    return 0


def doc_files(root: Any) -> list[Any]:
    """README.md and every docs/*.md under ``root``: the files whose marked blocks
    ``--docs`` rewrites."""
    return [root / "README.md", *sorted((root / "docs").glob("*.md"))]


def write_docs(
    data: Any, snap: dict[str, Any], name: str, root: Any, *, write_snapshot: bool
) -> None:
    """Write ``docs/results/NAME.json`` (optionally) and rewrite the NAME-* marked tables."""
    import json

    from harness.report import doc_tables, replace_tables

    if write_snapshot:
        path = root / "docs" / "results" / f"{name}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps(snap, separators=(",", ":")) + "\n")
        err.print(f"snapshot: {path}", markup=False, highlight=False)
    tables = doc_tables(data, name)
    for f in doc_files(root):
        if not f.exists():
            continue
        text, done = replace_tables(f.read_text(), tables)
        if done:
            f.write_text(text)
            rel = f.relative_to(root)
            err.print(f"{rel}: rewrote {', '.join(sorted(set(done)))}", markup=False)


def print_summary(run_id: str, store_path: str, report: str) -> None:
    """One screen: the results table, the wire check, the claims, where the report is."""
    from harness.report import claims, load_run, results, table_rows, wire_comparison
    from harness.runs.store import RunStore

    with RunStore(store_path) as store:
        data = load_run(store, run_id)
    table = results(data)
    s = data.summary
    header, rows = table_rows(table)
    t = Table(
        title=f"run {run_id}: {len(s.get('seeds', []))} seeds × "
        f"{s.get('train_episodes')} learning episodes, {s.get('eval_episodes')} test "
        f"episodes per policy ({s.get('dynamics')}); baselines pooled (Wilson), learned over "
        "seeds (t)"
    )
    for h in header:
        t.add_column(h, justify="left" if h == "policy" else "right")
    for r in rows:  # compact cells: ".278 [.275,.279]"
        t.add_row(*(re.sub(r"(?<![\d.])0\.", ".", c).replace(", ", ",") for c in r))
    out.print(t)
    wc = wire_comparison(data)
    if wc:
        from harness.report import wire_text

        out.print(wire_text(wc), markup=False, highlight=False)
    from harness.report import fidelity_rows, paired, paired_rows

    pair = paired(data)
    if pair:
        header, rows = paired_rows(pair)
        t = Table(title="paired comparisons on the same entries (goal fraction A − B)")
        for h in header:
            t.add_column(h, justify="left" if h == "A vs B" else "right")
        for r in rows:
            t.add_row(*r)
        out.print(t)
    if wc and wc.get("fidelity"):
        header, rows = fidelity_rows(wc)
        t = Table(title=f"wire check ({wc.get('role')}): equivalence test")
        for h in header:
            t.add_column(h)
        for r in rows:
            t.add_row(*r)
        out.print(t)
    for claim, ok, evidence in claims(data, table):
        mark = {True: "yes", False: "NO ", None: "?? "}[ok]  # ??: the intervals do not decide
        out.print(f"[{mark}] {claim}: {evidence}", markup=False, highlight=False)
    wall = s.get("wall_s") or {}
    if wall:
        out.print("wall time: " + ", ".join(f"{k} {v:.0f} s" for k, v in wall.items()))
    out.print(f"report: {report} (and report.html beside it)", markup=False, highlight=False)
