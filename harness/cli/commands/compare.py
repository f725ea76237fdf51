"""``evade compare``: train per seed, test every policy; intervals and paired tests."""

from __future__ import annotations

import argparse
import json
import os

from rich.table import Table

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_run_options,
    config_from_args,
    open_store,
    positive,
    user_policy_arg,
)
from harness.experiments.backends import add_backend_args, backend_from_args
from harness.inprocess.components import POLICIES
from harness.inprocess.user_policy import PolicyStoppedError, is_builtin
from harness.report.terminal import out, phase_bars

EXAMPLES = """examples:
  .venv/bin/evade compare --config configs/default.yaml --seeds 5 --workers 2
  .venv/bin/evade compare --seeds 3 --episodes 2000 --json > compare.json
  .venv/bin/evade compare --seeds 3 --policy examples/my_policy.py:act

--policy adds a user policy (docs/policies.md) to the built-ins, tested on the same entries
(pooled over seeds like the baselines, paired with each built-in). An episode it fails ends
ABORT, not counted (one line on stderr); more than link.max_aborts in a row stop the run."""


def register(sub: Subparsers) -> None:
    """Add ``compare``."""
    p = add_command(
        sub,
        "compare",
        run,
        help="train per seed, test every policy; intervals and paired tests",
        examples=EXAMPLES,
    )
    add_run_options(p)
    p.add_argument("--seeds", type=positive, default=5, help="number of seeds (default 5)")
    p.add_argument("--eval-episodes", type=positive, help="test episodes per policy")
    p.add_argument(
        "--workers",
        type=positive,
        default=min(5, os.cpu_count() or 1),
        help="processes for the seeds (default: cores)",
    )
    p.add_argument(
        "--policy",
        action="append",
        default=[],
        metavar="POLICY",
        help="also test this user policy (repeatable): PATH.py:NAME, package.module:NAME, "
        "POLICY.npz (evade export), sb3:MODEL.zip (docs/policies.md)",
    )
    add_backend_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """evade compare."""
    from harness.experiments.compare import compare

    cfg = config_from_args(args)
    user = [p for p in args.policy if not is_builtin(p)]  # the built-ins are always tested
    for p in user:
        user_policy_arg(p, cfg)  # checked here: a bad spec is one line before any job starts
    seeds = [cfg.seed + i for i in range(args.seeds)]
    n_train = args.episodes or cfg.train.episodes
    n_eval = args.eval_episodes or cfg.evaluate.episodes
    backend = backend_from_args(args, workers=min(args.workers, len(seeds)))
    with open_store(args) as store, backend:
        run_id = store.start_run("compare", cfg.model_dump(), cfg.seed)
        try:
            n_pol = len(POLICIES) + len(user)
            totals = {"train": n_train * len(seeds), "test": n_eval * n_pol * len(seeds)}
            with phase_bars(totals, args.json) as cb:
                result = compare(
                    cfg,
                    seeds,
                    train_episodes=n_train,
                    eval_episodes=n_eval,
                    store_path=args.store,
                    run_id=run_id,
                    backend=backend,
                    progress=cb,
                    user=user,
                )
            result["backend"] = backend.describe()
        except KeyboardInterrupt:
            store.finish_run(run_id, "interrupted")
            raise
        except PolicyStoppedError as exc:
            store.finish_run(run_id, "failed", {"stopped": str(exc)})
            raise CliError(str(exc)) from None
        store.finish_run(run_id, "done", result)
    result["run_id"] = run_id
    if args.json:
        print(json.dumps(result, indent=2))
    else:
        from harness.report import paired_rows, table_rows

        title = (
            f"compare run {run_id}: {len(seeds)} seeds × {n_train} training episodes, {n_eval} "
            "test episodes per policy; baselines pooled (Wilson), learned over seeds (t)"
        )
        for head, rows in (table_rows(result["policies"]), paired_rows(result["paired"])):
            t = Table(title=title)
            for h in head:
                t.add_column(h, justify="left" if h in ("policy", "A vs B") else "right")
            for r in rows:
                t.add_row(*r)
            out.print(t)
            title = "paired comparisons on the same entries (goal fraction A − B)"
        for p, k in result.get("aborted", {}).items():
            out.print(f"{p}: {k} episodes aborted (not counted)", markup=False)
        eps = result["episodes_per_second"]
        out.print(
            f"episodes/s per process: train {eps['train']:.0f}, evaluate {eps['evaluate']:.0f}"
        )
    return 0
