"""``evade scenarios``: learned vs the baselines on every scenario variant (issue 28).

    nice -n 10 .venv/bin/evade scenarios --json docs/results/scenarios.json \\
        --figure docs/img/scenarios.png --docs docs/scenarios.md

Per variant (the paper's scenario, ``configs/pursuit.yaml``, ``configs/two_enemies.yaml``, both
combined) and pair of seeds — the k-th tuning seed of ``configs/protocol.yaml`` trains a learner,
every policy is tested on the k-th test seed's evaluation entries (paired, held out) — with the
headline's statistics (:mod:`harness.experiments.scenarios`). ``--from JSON`` re-renders the
tables (and ``--figure``) from a committed JSON without a run.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
from pathlib import Path

from harness.cli.commands.common import CliError, Subparsers, add_command, positive
from harness.report.terminal import err, out

EXAMPLES = """examples:
  nice -n 10 .venv/bin/evade scenarios --json docs/results/scenarios.json \\
      --figure docs/img/scenarios.png --docs docs/scenarios.md
  .venv/bin/evade scenarios --only pursuit --episodes 2000 --eval-episodes 200 --seeds 2
  .venv/bin/evade scenarios --from docs/results/scenarios.json   # the tables, no run"""


def register(sub: Subparsers) -> None:
    """Add ``scenarios``."""
    p = add_command(
        sub,
        "scenarios",
        run,
        help="learned vs the baselines on each scenario variant (pursuit, two enemies)",
        examples=EXAMPLES,
    )
    p.add_argument("--seeds", type=positive, default=5, help="seed pairs per variant (default 5)")
    p.add_argument("--workers", type=positive, default=2, help="pool processes (default 2)")
    p.add_argument(
        "--episodes",
        type=positive,
        default=14362,
        help="learning episodes per seed (default 14362, the paper's)",
    )
    p.add_argument(
        "--eval-episodes",
        type=positive,
        default=1200,
        help="test episodes per policy and seed (default 1200, the headline's)",
    )
    p.add_argument("--only", action="append", metavar="VARIANT", help="only this variant")
    p.add_argument("--json", help="write the results as JSON here")
    p.add_argument("--from", dest="from_json", metavar="JSON", help="render this JSON, no run")
    p.add_argument("--figure", help="write the figure (PNG) here")
    p.add_argument("--docs", help="rewrite this file's scenarios-* tables")


def run(args: argparse.Namespace) -> int:
    """evade scenarios."""
    from harness.experiments.scenarios import (
        VARIANTS,
        run_scenarios,
        scenario_figure,
        scenario_tables,
    )
    from harness.report import replace_tables
    from harness.report.terminal import phase_bars

    variants = args.only or list(VARIANTS)
    unknown = [v for v in variants if v not in VARIANTS]
    if unknown:
        raise CliError(f"unknown variant {unknown[0]!r}; choose from {', '.join(VARIANTS)}")
    if args.from_json:
        try:
            snap = json.loads(Path(args.from_json).read_text())
        except (OSError, ValueError) as exc:
            raise CliError(f"{args.from_json}: cannot read the results ({exc})") from None
        if "scenarios" not in snap:
            raise CliError(f"{args.from_json}: not an `evade scenarios` result")
    else:
        n = args.seeds * len(variants)
        totals = {"train": n * args.episodes, "test": 4 * n * args.eval_episodes}
        with phase_bars(totals) as advance:
            snap = run_scenarios(
                variants,
                train_episodes=args.episodes,
                eval_episodes=args.eval_episodes,
                n_seeds=args.seeds,
                workers=args.workers,
                progress=advance,
            )
        snap["command"] = "evade " + shlex.join(sys.argv[1:])
        if args.json:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(json.dumps(snap, indent=1) + "\n")
            err.print(f"results: {args.json}", markup=False, highlight=False)
    tables = scenario_tables(snap)
    for name, text in tables.items():
        out.print(f"{name}\n{text}\n", markup=False, highlight=False)
    if args.figure:
        err.print(f"figure: {scenario_figure(snap, Path(args.figure))}", markup=False)
    if args.docs:
        doc = Path(args.docs)
        try:
            new, done = replace_tables(doc.read_text(), tables)
        except OSError as exc:
            raise CliError(f"{doc}: cannot read ({exc.strerror})") from None
        doc.write_text(new)
        err.print(f"{doc}: rewrote {', '.join(sorted(set(done))) or 'nothing'}", markup=False)
    return 0
