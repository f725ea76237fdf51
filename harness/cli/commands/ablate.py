"""``evade ablate``: the paper's open choices as config arms over several seeds, or
(``--period``) the decision period.

    nice -n 10 .venv/bin/evade ablate --seeds 5 --workers 2 --out runs/ablations.json
    nice -n 10 .venv/bin/evade ablate --period --seeds 5 --workers 2 \\
        --out docs/results/period.json --docs docs/reproduction.md

Every (arm, seed) is a job of :mod:`harness.experiments.backends`: ``--backend ray [--ray-address
ADDR]`` spreads them over a Ray cluster (docs/ray.md), the default is a pool of ``--workers``.

Arms (:data:`harness.experiments.ablations.ARMS`, kinematic, in-process): per arm and seed, Sarsa
learning for 14,362 episodes from ``configs/default.yaml`` with the arm's overrides, then 1,200
greedy test episodes of the learned and the fixed-rule policy on the seed's evaluation streams.
Prints two Markdown tables — ``ablations`` (mean over seeds [95 % t-interval over seeds];
fixed-rule pooled over seeds [Wilson]) and ``ablations-verdicts`` (every arm against the default
on the same seeds, Holm-corrected over the arms at the margin of ``configs/protocol.yaml``) —
and writes the per-seed numbers as JSON (with the declared seed split); ``--docs FILE`` rewrites
FILE's tables from them, ``--from JSON`` renders them without a run.

``--period``: every policy (random, fixed-rule, to-goal, learned) at 0.2, 0.5, 1 and 2 s
(:func:`harness.experiments.period.period_ablation`), all endings and steps, paired tests, the
paper's claims per period; ``--docs`` rewrites the ``period-*`` tables of that file from the
JSON (``--from JSON`` re-renders without running).
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time
from pathlib import Path
from typing import Any

from harness.cli.commands.common import CliError, Subparsers, add_command, positive
from harness.experiments.backends import add_backend_args
from harness.report.terminal import err

EXAMPLES = """examples:
  nice -n 10 .venv/bin/evade ablate --seeds 5 --workers 2 --out runs/ablations.json
  nice -n 10 .venv/bin/evade ablate --only gamma --seeds 3 --episodes 5000
  nice -n 10 .venv/bin/evade ablate --period --seeds 5 --out docs/results/period.json \\
      --docs docs/reproduction.md
  .venv/bin/evade ablate --from docs/results/ablations.json --docs docs/reproduction.md
  .venv/bin/evade ablate --period --from docs/results/period.json   # the tables, no run"""


def register(sub: Subparsers) -> None:
    """Add ``ablate``."""
    p = add_command(
        sub,
        "ablate",
        run,
        help="the paper's open choices as config arms over seeds (or --period)",
        examples=EXAMPLES,
    )
    p.add_argument("--seeds", type=positive, default=5, help="seeds per arm (default 5)")
    p.add_argument("--workers", type=positive, default=2, help="pool processes (default 2)")
    add_backend_args(p)
    p.add_argument(
        "--episodes",
        type=positive,
        default=14362,
        help="learning episodes per seed (default 14362)",
    )
    p.add_argument(
        "--eval-episodes",
        type=positive,
        default=1200,
        help="test episodes per policy and seed (default 1200)",
    )
    p.add_argument("--only", metavar="GROUP", help="run only arms of this group (e.g. gamma)")
    p.add_argument("--out", help="write the results as JSON here")
    p.add_argument("--period", action="store_true", help="the decision-period ablation")
    p.add_argument(
        "--docs", help="rewrite this file's ablations (or with --period period-*) tables"
    )
    p.add_argument("--scale-gamma", action="store_true", help="with --period: γ^(period/1 s)")
    p.add_argument("--name", default="period", help="with --period: table name prefix")
    p.add_argument("--from", dest="from_json", help="render the tables of this JSON, no run")


def _command() -> str:
    return "evade " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""


def _rewrite(path: str, tables: dict[str, str]) -> None:
    from harness.report import replace_tables

    try:
        text, done = replace_tables(Path(path).read_text(), tables)
        Path(path).write_text(text)
    except OSError as exc:
        raise CliError(f"{path}: {exc.strerror}") from None
    err.print(f"{path}: rewrote {', '.join(done) or 'nothing'}", markup=False, highlight=False)


def _write_json(path: str, data: Any, **kwargs: Any) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(data, **kwargs) + ("\n" if "separators" in kwargs else ""))


def run(args: argparse.Namespace) -> int:
    """evade ablate."""
    if args.period:
        return _period(args)
    if args.scale_gamma:
        raise CliError("--scale-gamma goes with --period")
    from harness.report import ablation_table, ablation_verdict_table

    if args.from_json:
        if args.only:
            raise CliError("--from renders every arm of the JSON; --only is for a run")
        result = _read_json(args.from_json)
    else:
        result = _run_arms(args)
        if args.out:
            _write_json(args.out, result, indent=1)
    table = ablation_table(result)
    tables = {"ablations": table}
    if not args.only:  # the verdicts judge every arm against the default, the first arm
        tables["ablations-verdicts"] = ablation_verdict_table(result)
    for name, md in tables.items():
        print(f"<!-- evade:table {name} -->\n{md}\n<!-- /evade:table -->\n")
    if args.docs and not args.only:
        _rewrite(args.docs, tables)
    return 0


def _run_arms(args: argparse.Namespace) -> dict[str, Any]:
    """Run the arms of ``--only`` (default: all) over ``--seeds`` tuning seeds; the JSON that
    ``--out`` writes: the declared split, the seeds run, the arms' groups and results."""
    from harness.config.protocol import load_protocol, seed_role
    from harness.experiments.ablations import ARMS, run_arms
    from harness.experiments.backends import backend_from_args

    arms = [arm for arm in ARMS if args.only in (None, arm[0])]
    if not arms:
        groups = ", ".join(sorted({a[0] for a in ARMS}))
        raise CliError(f"--only {args.only}: no such group (groups: {groups})")
    seeds = list(range(args.seeds))
    t0 = time.perf_counter()
    with backend_from_args(args, workers=args.workers) as backend:
        results = run_arms(
            arms,
            seeds,
            train_episodes=args.episodes,
            eval_episodes=args.eval_episodes,
            backend=backend,
            on_message=lambda msg: err.print(msg, markup=False),
        )
    wall = time.perf_counter() - t0
    err.print(f"\n{len(arms) * args.seeds} jobs in {wall:.0f} s", markup=False)
    return {
        "seeds": load_protocol().seeds.as_dict(),
        "measured_on": seed_role(seeds),
        "run_seeds": seeds,
        "command": _command() or "evade ablate",
        "wall_s": wall,
        "train_episodes": args.episodes,
        "eval_episodes": args.eval_episodes,
        "groups": {label: group for group, label, _ in arms},
        "arms": results,
    }


def _read_json(path: str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError) as exc:
        raise CliError(f"{path}: {exc}") from None


def _period(args: argparse.Namespace) -> int:
    """``--period``: run (or load) the decision-period ablation, print and write its tables."""
    from harness.report import period_tables

    if args.from_json:
        result = _read_json(args.from_json)
    else:
        from harness.config import load_config
        from harness.experiments.backends import backend_from_args
        from harness.experiments.period import period_ablation

        t0 = time.perf_counter()
        with backend_from_args(args, workers=args.workers) as backend:
            result = period_ablation(
                load_config(None),
                list(range(args.seeds)),
                train_episodes=args.episodes,
                eval_episodes=args.eval_episodes,
                scale_gamma=args.scale_gamma,
                backend=backend,
            )
        result["wall_s"] = time.perf_counter() - t0
        result["command"] = _command() or "evade ablate --period"
        err.print(f"{result['wall_s']:.0f} s", markup=False)
        if args.out:
            _write_json(args.out, result, indent=None, separators=(",", ":"))
    tables = period_tables(result, args.name)
    for name, md in tables.items():
        print(f"<!-- evade:table {name} -->\n{md}\n<!-- /evade:table -->\n")
    if args.docs:
        _rewrite(args.docs, tables)
    return 0
