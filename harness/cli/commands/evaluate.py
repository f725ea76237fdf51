"""``evade evaluate``: test policies in-process (no learning), one table or ``--json``."""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.table import Table

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_run_options,
    config_from_args,
    load_learner,
)
from harness.inprocess.components import POLICIES
from harness.report.stats import REPORTED, per_seed_metrics, summarise
from harness.report.terminal import out, phase_bars
from harness.runs.store import RunStore

EXAMPLES = """examples:
  .venv/bin/evade evaluate --weights runs/<run-id>/weights.npz
  .venv/bin/evade evaluate --policy random --policy to-goal --episodes 500 --json"""


def register(sub: Subparsers) -> None:
    """Add ``evaluate``."""
    p = add_command(
        sub, "evaluate", run, help="test policies in-process (no learning)", examples=EXAMPLES
    )
    add_run_options(p)
    p.add_argument("--weights", help="weights of the learned policy (.npz)")
    p.add_argument(
        "--policy",
        action="append",
        choices=POLICIES,
        help="policy to test (repeatable; default: all that are available)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """evade evaluate."""
    from harness.experiments.compare import evaluate, warm_up

    cfg = config_from_args(args)
    coder = learner = None
    if args.weights:
        coder, learner = load_learner(cfg, args.weights)
    policies = args.policy or [p for p in POLICIES if p != "learned" or learner is not None]
    if "learned" in policies and learner is None:
        raise CliError("--policy learned needs --weights W (from `evade train`)")
    n = args.episodes or cfg.evaluate.episodes
    results: dict[str, Any] = {}
    with RunStore(args.store) as store:
        run_id = store.start_run("evaluate", cfg.model_dump(), cfg.seed)
        warm_up(cfg)
        with phase_bars({"test": n * len(policies)}, args.json) as cb:
            for p in policies:
                res = evaluate(
                    cfg,
                    cfg.seed,
                    p,
                    episodes=n,
                    coder=coder,
                    learner=learner,
                    store=store,
                    run_id=run_id,
                    progress=cb,
                )
                results[p] = summarise([per_seed_metrics(res.ending, res.steps)])
        store.finish_run(run_id, "done", {"policies": results})
    if args.json:
        print(json.dumps({"policies": results}, indent=2))
    else:
        out.print(_table(f"evaluate run {run_id} ({n} episodes each)", results))
    return 0


def _table(title: str, policies: dict[str, dict[str, Any]]) -> Table:
    t = Table(title=title)
    t.add_column("policy")
    for k in (*REPORTED, "mean_steps"):
        t.add_column(k, justify="right")
    for name, m in policies.items():
        cells = []
        for k in (*REPORTED, "mean_steps"):
            lo, hi = m["ci95"][k]
            fmt = "{:.1f}" if k == "mean_steps" else "{:.3f}"
            cells.append(f"{fmt.format(m[k])} [{fmt.format(lo)}, {fmt.format(hi)}]")
        t.add_row(name, *cells)
    return t
