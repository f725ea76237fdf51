"""``evade report``: a reproduce run's report again, from the store alone; ``--docs NAME`` also
rewrites the tables of README and docs. For a ``fly`` run: its flown tracks drawn from the
autopilots' ULogs in the run folder (:mod:`harness.flight.flight_logs`).

    evade report RUN [--store PATH] [--docs NAME]
    evade report --snapshot docs/results/NAME.json --docs NAME
    evade report --all-docs [--check]

``--all-docs`` rewrites every generated block of README.md and docs/*.md from the committed
``docs/results/*.json`` (:func:`committed_blocks` says which JSON renders which block);
``--check`` changes nothing and exits 1 naming each block that differs.

``--docs NAME`` writes the run's snapshot to ``docs/results/NAME.json`` and rewrites every
table between ``<!-- evade:table NAME-… -->`` markers in README.md and docs/*.md from it;
``tests/test_reproduce.py`` fails when a committed table differs from what this prints.
"""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from harness.cli.commands.common import CliError, Subparsers, add_command, add_store, open_store

out = Console(width=max(Console().width, 140))  # the results table: one line a row
err = Console(stderr=True)

EXAMPLES = """examples:
  .venv/bin/evade report RUN                         # runs/RUN/report.md and report.html again
  .venv/bin/evade report RUN --docs quick            # also README's quick-* tables
  .venv/bin/evade report --snapshot docs/results/quick.json --docs quick
  .venv/bin/evade report --all-docs --check           # every block against its JSON"""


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
    p.add_argument(
        "--all-docs",
        action="store_true",
        help="rewrite every generated block of README.md and docs/*.md from docs/results/*.json",
    )
    p.add_argument(
        "--check",
        action="store_true",
        help="with --all-docs: change nothing, exit 1 when a block differs from its JSON",
    )
    p.add_argument("--root", default=".", help=hide)


def run(args: argparse.Namespace) -> int:
    """evade report RUN."""
    from pathlib import Path

    from harness.report import write_report

    if args.all_docs:
        problems = check_docs(Path(args.root), write=not args.check)
        for line in problems:
            err.print(line, markup=False, highlight=False)
        return 1 if problems else 0
    if args.check:
        raise CliError("--check goes with --all-docs")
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


def committed_blocks(root: Path) -> dict[str, str]:
    """Every generated block that the committed JSON of ``root/docs/results`` renders, by
    marker name — what ``evade report --all-docs`` writes and ``tests/test_reproduce.py``
    compares with README.md and docs/*.md:

    * a run snapshot (``"test"``: ``evade report RUN --docs NAME``): NAME-results, -paired,
      -verdicts, -summary, -timing, -wire (:func:`harness.report.doc_tables`);
    * ``ablations.json`` (``evade ablate``): ablations, ablations-verdicts, ablations-learning;
    * a period ablation (``"periods"``, ``evade ablate --period``): NAME-endings, -paired,
      -claims;
    * ``sb3.json`` / ``sb3_heldout.json`` (``evade sb3 table``, beside the Sarsa of quick.json /
      heldout.json that the snapshot names): the sb3-* / sb3-heldout-* tables;
    * ``fdm_rate_seeds.json`` (``python -m harness.experiments.fdm_rate merge``): fdm-rate-seeds;
    * a fidelity test (``"tost"``, ``evade fidelity --out``): NAME, its TOST table;
    * a scenarios result (``"scenarios"``, ``evade scenarios --json``): scenarios-results,
      scenarios-paired (:func:`harness.experiments.scenarios.scenario_tables`);
    * a router comparison (``"abort_rate"`` and ``"router_cpu"``, ``python -m
      benchmarks.bench_router --json``): NAME, its table;
    * a ladder record (``evade ladder --json``): NAME-summary, its tables without the notes;
    * ``conformance.json``, ``px4_learned_vs_*.json``: the conformance-* and px4-fidelity
      blocks of docs/conformance.md and docs/px4_sitl.md (:mod:`harness.report.px4_pages`);
    * ``faults.json`` / ``faults_radio.json`` (faults-*, :mod:`harness.report.fault_pages`),
      ``*_fly.json`` (scenarios-fly, :mod:`harness.report.fly_run_pages`), ``ulog_cost.json``
      / ``live_view_process.json`` (:mod:`harness.report.bench_pages`), ``sb3_heldout.json``
      (sb3-heldout-spread, :mod:`harness.report.sb3_pages`), through the same ``page_blocks``;
    * ``transcribed.json``: measurements whose runs are not on this machine, one block each
      (``transcribed-KEY``), every one saying so and how to measure it again.
    """
    import json

    from harness.report import (
        ablation_table,
        ablation_verdict_table,
        doc_tables,
        from_snapshot,
        period_tables,
    )
    from harness.report.tables import (
        fidelity_block,
        learning_table,
        router_block,
        transcribed_block,
    )

    out: dict[str, str] = {}
    results = root / "docs" / "results"
    for path in sorted(results.glob("*.json")):
        snap = json.loads(path.read_text())
        name = path.stem
        if name == "ablations":
            out["ablations"] = ablation_table(snap)
            out["ablations-verdicts"] = ablation_verdict_table(snap)
            out["ablations-learning"] = learning_table(snap)
        elif name == "transcribed":
            out |= {f"transcribed-{k}": transcribed_block(v) for k, v in snap.items()}
        elif "sb3" in snap:
            from harness.experiments.sb3_tables import sb3_tables

            sarsa = results / snap.get("sarsa_snapshot", "quick.json")
            out |= sb3_tables(snap, json.loads(sarsa.read_text()))
        elif "fdm_rate_seeds" in snap:  # 50 vs 100 Hz, seed level (docs/dynamics.md)
            from harness.experiments.fdm_rate import fdm_rate_table

            out["fdm-rate-seeds"] = fdm_rate_table(snap)
        elif "scenarios" in snap:  # `evade scenarios` (docs/scenarios.md)
            from harness.experiments.scenarios import scenario_tables

            out |= scenario_tables(snap)
        elif "periods" in snap:
            out |= period_tables(snap, name)
        elif "test" in snap:
            out |= doc_tables(from_snapshot(snap), name)
        elif "tost" in snap and "mavlink" in snap:
            out[name] = fidelity_block(snap)
        elif "abort_rate" in snap and "router_cpu" in snap:  # benchmarks.bench_router --json
            out[name] = router_block(snap)
        elif isinstance(snap, dict) and snap.get("format") == "evade-ladder/1":
            # `evade ladder --json` (docs/ladder.md)
            from harness.experiments.ladder_report import summary_block

            out[f"{name}-summary"] = summary_block(snap)
    from harness.report.px4_pages import page_blocks

    return out | page_blocks(results)  # conformance-*, px4-fidelity, dynamics-*


def check_docs(root: Path, *, write: bool) -> list[str]:
    """Compare (``write``: rewrite) every marked block of README.md and docs/*.md with
    :func:`committed_blocks`; the problems, one line each (a block no JSON renders, a block
    that differs from what its JSON renders)."""
    from harness.report import marked_tables, replace_tables

    blocks = committed_blocks(root)
    problems = []
    for f in doc_files(root):
        if not f.exists():
            continue
        text = f.read_text()
        rel = f.relative_to(root)
        for name, block in marked_tables(text).items():
            if name not in blocks:
                problems.append(f"{rel}: block {name}: no docs/results JSON renders it")
            elif block != blocks[name] and not write:
                problems.append(f"{rel}: block {name} differs from what its JSON renders")
        if write:
            new, done = replace_tables(text, blocks)
            if new != text:
                f.write_text(new)
                err.print(f"{rel}: rewrote {', '.join(sorted(set(done)))}", markup=False)
    return problems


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
