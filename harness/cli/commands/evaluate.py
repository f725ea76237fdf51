"""``evade evaluate``: test policies in-process (no learning), one table or ``--json``."""

from __future__ import annotations

import argparse
import json
from typing import Any

from rich.table import Table

from agent.user_policy import timing_text
from harness.cli.commands.common import (
    POLICY_HELP,
    CliError,
    Subparsers,
    add_command,
    add_run_options,
    config_from_args,
    count,
    fault_line,
    load_learner,
    open_store,
    user_policy_arg,
)
from harness.inprocess.components import POLICIES
from harness.report.stats import REPORTED, per_seed_metrics, summarise
from harness.report.terminal import err, out, phase_bars

EXAMPLES = """examples:
  .venv/bin/evade evaluate --weights runs/<run-id>/weights.npz
  .venv/bin/evade evaluate --policy random --policy to-goal --episodes 500 --json
  .venv/bin/evade evaluate --policy examples/my_policy.py:act --policy fixed-rule --episodes 200

A user policy (docs/policies.md) runs through the Python world loop; an episode it fails (it
raised, answered no action 0..5, or took longer than the decision period / link.speed_factor
of wall time) ends ABORT, is not counted and gets one line on stderr; more than link.max_aborts
such episodes in a row stop the run (exit status 2). Exit status 1 when more than --tolerate
episodes were aborted."""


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
        metavar="POLICY",
        help=f"policy to test (repeatable; default: the built-ins available): {POLICY_HELP}",
    )
    p.add_argument(
        "--tolerate",
        type=count,
        default=0,
        metavar="N",
        help="exit 0 with up to N episodes aborted by user policies (default 0)",
    )
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """evade evaluate."""
    from harness.experiments.compare import evaluate, warm_up
    from harness.inprocess.user_policy import PolicyStoppedError, is_builtin

    cfg = config_from_args(args)
    learner = None
    if args.weights:
        learner = load_learner(cfg, args.weights)
    policies = args.policy or [p for p in POLICIES if p != "learned" or learner is not None]
    if "learned" in policies and learner is None:
        raise CliError("--policy learned needs --weights W (from `evade train`)")
    # every user policy loaded (and checked) before the run starts
    loaded = {p: p if is_builtin(p) else user_policy_arg(p, cfg) for p in policies}
    n = args.episodes or cfg.evaluate.episodes
    results: dict[str, Any] = {}
    aborted = 0

    def on_fault(episode: int, message: str) -> None:
        err.print(fault_line("evaluate", episode, message), markup=False, highlight=False)

    with open_store(args) as store:
        run_id = store.start_run("evaluate", cfg.model_dump(), cfg.seed)
        warm_up(cfg)
        with phase_bars({"test": n * len(policies)}, args.json) as cb:
            for p, pol in loaded.items():
                try:
                    res = evaluate(
                        cfg,
                        cfg.seed,
                        pol,
                        episodes=n,
                        learner=learner,
                        store=store,
                        run_id=run_id,
                        progress=cb,
                        on_fault=on_fault,
                    )
                except PolicyStoppedError as exc:
                    store.finish_run(run_id, "failed", {"policies": results, "stopped": str(exc)})
                    raise CliError(str(exc)) from None
                results[p] = summarise([per_seed_metrics(res.ending, res.steps)])
                if not is_builtin(p):
                    results[p]["aborted"] = len(res) - results[p]["episodes"]
                    results[p]["decision_wall_ms"] = pol.timing.summary()
                    aborted += results[p]["aborted"]
        store.finish_run(run_id, "done", {"policies": results})
    if args.json:
        print(json.dumps({"policies": results}, indent=2))
    else:
        out.print(_table(f"evaluate run {run_id} ({n} episodes each)", results))
    say = err.print if args.json else out.print
    for p, m in results.items():
        if "decision_wall_ms" in m:
            say(
                f"{p}: {timing_text(m['decision_wall_ms'])}; {m['aborted']} of {n} episodes "
                "aborted",
                markup=False,
                highlight=False,
                soft_wrap=True,  # one line, however long the policy's path
            )
    if aborted > args.tolerate:
        err.print(
            f"evade evaluate: {aborted} episodes aborted by user policies (tolerated: "
            f"{args.tolerate}); exit status 1",
            markup=False,
            highlight=False,
        )
        return 1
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
