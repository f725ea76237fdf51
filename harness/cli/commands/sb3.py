"""``evade sb3``: stable-baselines3 PPO and DQN on ``evade/EnemyAvoidance-v0``, beside Sarsa.

    evade sb3 run --algo ppo|dqn --seed 0 [--seed 1 ...] --steps N [--preset tuned|defaults]
                  [--episodes 1200] [--out runs/sb3]
    evade sb3 sarsa-curve --seed 0 [--seed 1 ...] [--out runs/sb3]
    evade sb3 collect runs/sb3 --out docs/results/sb3.json
    evade sb3 table [--snapshot docs/results/sb3.json] [--docs docs/rl_libraries.md]
                    [--quick docs/results/quick.json | docs/results/heldout.json]

``run`` trains one model per seed and tests it on that seed's evaluation entries (the entries
``evade reproduce`` tests every policy on; :mod:`harness.experiments.sb3_baselines`), writing one
JSON per seed (and the models) to ``--out``. ``collect`` merges them into a snapshot; ``table``
prints the tables of docs/rl_libraries.md (goal fractions with 95 % intervals; paired against Sarsa
of the same seeds on the same entries) from the snapshot and quick.json, and with ``--docs FILE``
rewrites them between the file's ``<!-- evade:table sb3-… -->`` markers. Needs the optional extra
``sb3``.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from harness.cli.commands.common import CliError, Subparsers, add_command, count, positive

EXAMPLES = """examples:
  evade sb3 run --algo ppo --seed 0 --seed 1 --seed 2 --steps 200000
  evade sb3 collect runs/sb3 --out docs/results/sb3.json
  evade sb3 table --docs docs/rl_libraries.md"""


def _no_subcommand(args: argparse.Namespace) -> int:
    raise CliError("choose one of: run, test, sarsa-curve, collect, table (evade sb3 --help)")


def register(sub: Subparsers) -> None:
    """Add ``sb3``."""
    p = add_command(
        sub,
        "sb3",
        _no_subcommand,
        examples=EXAMPLES,
        help="stable-baselines3 PPO / DQN beside Sarsa",
    )
    sp = p.add_subparsers(dest="sb3_command", required=True)
    r = sp.add_parser("run", help="train and test one model per seed")
    r.add_argument("--algo", choices=("ppo", "dqn"), required=True)
    r.add_argument(
        "--preset",
        choices=("tuned", "defaults"),
        default="tuned",
        help="hyper-parameters (harness/experiments/sb3_baselines.py PRESETS; default tuned)",
    )
    r.add_argument(
        "--seed",
        type=count,
        action="append",
        required=True,
        help="a seed (repeatable); tested on its evaluation entries",
    )
    r.add_argument("--steps", type=positive, required=True, help="env steps of training")
    r.add_argument(
        "--episodes",
        type=positive,
        default=1200,
        help="test episodes (default 1200, as reproduce)",
    )
    r.add_argument(
        "--curve-every",
        type=positive,
        default=25_000,
        help="env steps between learning-curve points (default 25000)",
    )
    r.add_argument("--out", default="runs/sb3", help="folder for the JSONs and models")
    r.set_defaults(func=cmd_run)
    e = sp.add_parser("test", help="test a saved model (a curve point's .zip) on a seed's entries")
    e.add_argument("model", help="a .zip written by run")
    e.add_argument("--algo", choices=("ppo", "dqn"), required=True)
    e.add_argument("--preset", choices=("tuned", "defaults"), default="tuned")
    e.add_argument("--seed", type=count, required=True)
    e.add_argument("--episodes", type=positive, default=1200)
    e.add_argument("--out", default="runs/sb3", help="folder for the JSON")
    e.set_defaults(func=cmd_test)
    k = sp.add_parser("sarsa-curve", help="Sarsa's learning curve by env steps (no SB3 needed)")
    k.add_argument("--seed", type=count, action="append", required=True)
    k.add_argument("--out", default="runs/sb3", help="folder for sarsa-curve.json")
    k.set_defaults(func=cmd_sarsa_curve)
    c = sp.add_parser("collect", help="merge the per-seed JSONs of a folder into a snapshot")
    c.add_argument("folder")
    c.add_argument("--out", default="docs/results/sb3.json")
    c.set_defaults(func=cmd_collect)
    t = sp.add_parser("table", help="print the tables beside Sarsa's (or rewrite them in a doc)")
    t.add_argument("--snapshot", default="docs/results/sb3.json")
    t.add_argument(
        "--quick",
        default=None,
        help="the reproduce snapshot with Sarsa's test endings (default: the one the snapshot "
        "names, docs/results/quick.json, or heldout.json for the held-out test seeds)",
    )
    t.add_argument("--docs", metavar="FILE", help="rewrite the marked tables in FILE")
    t.set_defaults(func=cmd_table)


def cmd_run(args: argparse.Namespace) -> int:
    """evade sb3 run."""
    from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

    from harness.experiments.sb3_baselines import MissingExtraError, _import_sb3, run_seed
    from harness.report.terminal import err, make_progress, out

    try:
        _import_sb3()
    except MissingExtraError as exc:
        raise CliError(str(exc)) from None
    bar = make_progress(
        TextColumn("{task.description:<20}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err,
    )
    with bar:
        tasks: dict[str, Any] = {}
        for s in args.seed:
            tasks[f"{args.algo} seed {s} train"] = bar.add_task(f"seed {s} train", total=args.steps)
            tasks[f"{args.algo} seed {s} test"] = bar.add_task(
                f"seed {s} test", total=args.episodes
            )

        def progress(label: str, n: int) -> None:
            if label in tasks:
                bar.advance(tasks[label], n)

        for s in args.seed:
            res = run_seed(
                args.algo,
                args.preset,
                s,
                args.steps,
                args.episodes,
                args.out,
                curve_every=args.curve_every,
                progress=progress,
            )
            out.print(
                f"{args.algo} {args.preset} seed {s}: goal {res['goal']:.3f} after "
                f"{res['timesteps']:,} steps ({res['train_wall_s']:.0f} s)",
                markup=False,
                highlight=False,
            )
    return 0


def cmd_test(args: argparse.Namespace) -> int:
    """evade sb3 test."""
    from harness.experiments.sb3_baselines import MissingExtraError, play_saved
    from harness.report.terminal import out

    if not Path(args.model).is_file():
        raise CliError(f"no model file {args.model}")
    try:
        res = play_saved(args.model, args.algo, args.preset, args.seed, args.episodes, args.out)
    except MissingExtraError as exc:
        raise CliError(str(exc)) from None
    out.print(
        f"{args.algo} {args.preset} seed {args.seed}: goal {res['goal']:.3f} after "
        f"{res['timesteps']:,} steps",
        markup=False,
        highlight=False,
    )
    return 0


def cmd_sarsa_curve(args: argparse.Namespace) -> int:
    """evade sb3 sarsa-curve."""
    from harness.experiments.sb3_tables import sarsa_curve

    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    curves = {str(s): sarsa_curve(s) for s in args.seed}
    (out / "sarsa-curve.json").write_text(json.dumps(curves, indent=1))
    for s, c in curves.items():
        print(f"seed {s}: " + ", ".join(f"{p['timesteps']:,}: {p['goal']:.3f}" for p in c[::3]))
    return 0


def cmd_collect(args: argparse.Namespace) -> int:
    """evade sb3 collect."""
    from harness.experiments.sb3_tables import snapshot

    files = sorted(Path(args.folder).glob("*-seed*[0-9].json"))
    if not files:
        raise CliError(f"no <algo>-<preset>-seed<N>.json in {args.folder}")
    sarsa_file = Path(args.folder) / "sarsa-curve.json"
    sarsa = json.loads(sarsa_file.read_text()) if sarsa_file.exists() else None
    snap = snapshot([json.loads(f.read_text()) for f in files], sarsa)
    Path(args.out).write_text(json.dumps(snap) + "\n")
    print(f"{len(files)} runs → {args.out}")
    return 0


def cmd_table(args: argparse.Namespace) -> int:
    """evade sb3 table."""
    from harness.experiments.sb3_tables import sb3_tables
    from harness.report import replace_tables

    try:
        snap = json.loads(Path(args.snapshot).read_text())
        name = snap.get("sarsa_snapshot", "quick.json")
        quick = json.loads(Path(args.quick or f"docs/results/{name}").read_text())
        tables = sb3_tables(snap, quick)
    except (OSError, ValueError, KeyError) as exc:
        raise CliError(f"cannot build the tables: {exc}") from None
    if args.docs:
        path = Path(args.docs)
        text, done = replace_tables(path.read_text(), tables)
        if not done:
            raise CliError(f"{path} has no <!-- evade:table sb3-… --> markers")
        path.write_text(text)
        print(f"{path}: rewrote {', '.join(done)}")
        return 0
    for name, table in tables.items():
        print(f"{name}:\n{table}\n")
    return 0
