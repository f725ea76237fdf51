"""``evade ladder``: the same policy on the same entries on every rung, in-process to real PX4
(:mod:`harness.experiments.ladder`; docs/ladder.md).

    evade ladder --policy P [--weights W] [--entries N] [--rungs kinematic,jsbsim,wire,px4,sih]
                 [--seed S] [--k K] [--px4-k K] [--margin δ] [--json PATH] [--resume]
    evade ladder --resume --json PATH --rungs px4-v1.17 [--entries N]   # add a rung
    evade ladder --render [--json PATH] [--doc docs/ladder.md] [--plot PNG]
    evade ladder --graft OTHER.json:RUNG[=AS] --json PATH [--store OTHER.sqlite]
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from pathlib import Path

from harness.cli.commands.common import (
    POLICY_HELP,
    CliError,
    Subparsers,
    Terminated,
    add_command,
    add_store,
    count,
    open_store,
    positive,
    px4_places,
    user_policy_arg,
)
from harness.experiments.ladder_versions import PX4_RUNGS
from harness.report.stats import DEFAULT_MARGIN
from harness.report.terminal import err, out

DEFAULT_RUNGS = "kinematic,jsbsim,wire,px4,sih"

EXAMPLES = """examples:
  .venv/bin/evade ladder --policy learned --weights W --seed 100 --entries 300 \\
      --rungs kinematic,jsbsim,wire --k 25 --json runs/ladder.json
  .venv/bin/evade ladder --policy my_policy.py:act --entries 20 --rungs jsbsim,wire,px4
  .venv/bin/evade ladder --policy learned --weights W --seed 100 --json runs/ladder.json --resume
  .venv/bin/evade ladder --resume --json runs/ladder.json --rungs px4-v1.17 --entries 300
  .venv/bin/evade ladder --render --json docs/results/ladder.json --doc docs/ladder.md
  .venv/bin/evade ladder --graft runs/v117/ladder.json:px4=px4-v1.17 --json runs/ladder.json \
      --store runs/v117/ladder.sqlite

Entry i of every rung is the same drawn start. The margin δ is written into the JSON before any
episode is flown; --resume goes on with a killed ladder (entries flown are not flown again) and
keeps its declared margin; it may add rungs (the record says when and by which command). On a
resume, --policy, --weights, --seed, --k, --px4-k, --margin, --config, --px4-dir and
--link-timeout not given are the record's. px4 and sih fly the PX4 build `fly --start-px4`
picks (v1.16 unless EVADE_PX4_VERSION); px4-v1.16, px4-v1.17, sih-v1.16, sih-v1.17 fly that
release line's build, and are paired with the other version's rung of their family. A rung
without a PX4 build gets one line and is marked unavailable."""


def register(sub: Subparsers) -> None:
    """Add ``ladder``."""
    p = add_command(
        sub,
        "ladder",
        run,
        examples=EXAMPLES,
        help="one policy on the same entries in-process, on the wire and through real PX4",
    )
    p.add_argument("--policy", metavar="POLICY", help=f"the policy flown: {POLICY_HELP}")
    p.add_argument("--weights", help="weights for --policy learned (from `evade train`)")
    p.add_argument("--entries", type=positive, default=300, help="entries per rung (default 300)")
    p.add_argument(
        "--rungs",
        default=DEFAULT_RUNGS,
        help=f"comma-separated rungs, of kinematic, jsbsim, wire, {', '.join(PX4_RUNGS)} "
        f"(default {DEFAULT_RUNGS}; px4-v1.17 and the like: that PX4 release line's build)",
    )
    p.add_argument("--seed", type=count, help="seed of the entries (default: the config's)")
    p.add_argument("--k", type=float, help="K of the wire rung's emulated PX4s (default 25)")
    p.add_argument(
        "--px4-k", type=float, help="K of the PX4 rungs (PX4_SIM_SPEED_FACTOR, default 5)"
    )
    p.add_argument(
        "--margin",
        type=float,
        help=f"δ of the TOST, declared before the run (default {DEFAULT_MARGIN:g})",
    )
    p.add_argument(
        "--config", help="base YAML config (default configs/emulated.yaml; PX4 rungs take "
        "configs/px4_sitl.yaml's link section)",
    )  # fmt: skip
    p.add_argument(
        "--px4-dir",
        metavar="DIR",
        help="PX4 SITL build of the px4 and sih rungs (default: as fly's); the versioned rungs "
        "(px4-v1.17, …) ignore it and take their release line's build",
    )
    p.add_argument(
        "--link-timeout",
        type=float,
        metavar="S",
        help="wall s of silence before a wire rung's link is lost (default: the config's)",
    )
    p.add_argument(
        "--json", default="runs/ladder.json", help="the record (default runs/ladder.json)"
    )
    p.add_argument("--resume", action="store_true", help="go on with the record at --json")
    p.add_argument("--plot", help="the PNG (default: --json with .png)")
    p.add_argument(
        "--render", action="store_true", help="fly nothing: the table and plot of --json"
    )
    p.add_argument("--doc", help="--render: rewrite this Markdown file's ladder block")
    p.add_argument(
        "--graft",
        metavar="OTHER.json:RUNG[=AS]",
        help="fly nothing: copy rung RUNG of another record of the same plan and declared test "
        "into --json as rung AS (e.g. px4=px4-v1.17); --store: the other record's run store, "
        "for the PX4 version its runs flew",
    )
    p.add_argument(
        "--replace",
        action="store_true",
        help="--graft: replace a rung flown already in --json (the old rung is kept in the "
        "record's `replaced` list)",
    )
    add_store(p)
    p.set_defaults(sigterm=True)


def _rungs(text: str) -> tuple[str, ...]:
    from harness.experiments.ladder_record import RUNGS

    names = [r.strip() for r in text.split(",") if r.strip()]
    bad = [r for r in names if r not in RUNGS]
    if bad or not names:
        raise CliError(f"--rungs: unknown rung {', '.join(bad) or '(none)'}; of {', '.join(RUNGS)}")
    if len(set(names)) != len(names):
        raise CliError("--rungs: a rung is named twice")
    return tuple(r for r in RUNGS if r in names)  # always simulation first, real PX4 last


def _positive_float(name: str, v: float | None, default: float) -> float:
    if v is None:
        return default
    if not (math.isfinite(v) and v > 0):
        raise CliError(f"{name} must be a number > 0, got {v:g}")
    return v


def run(args: argparse.Namespace) -> int:
    """evade ladder."""
    path = Path(args.json)
    plot_path = Path(args.plot) if args.plot else path.with_suffix(".png")
    if args.render:
        return _render(args, path, plot_path)
    if args.graft:
        return _graft(args, path)
    if args.doc:
        raise CliError("--doc goes with --render")
    if args.resume and path.exists():
        _from_record(args, path)
    if not args.policy:
        raise CliError("--policy is required (or --render to draw an existing record)")
    from harness.config import load_config, with_overrides
    from harness.config.shipped import shipped_config
    from harness.experiments.ladder import LadderError, LadderPlan, LadderTerminated, run_ladder
    from harness.experiments.ladder_report import plot
    from harness.inprocess.user_policy import is_builtin

    rungs = _rungs(args.rungs)
    margin = _positive_float("--margin", args.margin, DEFAULT_MARGIN)
    if margin >= 1:
        raise CliError(f"--margin is a goal-fraction difference, below 1, got {margin:g}")
    config = args.config or str(shipped_config("emulated.yaml"))
    cfg = load_config(config)  # ConfigError: one line, exit 2
    seed = cfg.seed if args.seed is None else args.seed
    if args.policy == "learned" and not args.weights:
        raise CliError("--policy learned needs --weights W (from `evade train`)")
    if args.weights and args.policy != "learned":
        raise CliError("--weights goes with --policy learned")
    if args.weights and not Path(args.weights).is_file():
        raise CliError(f"--weights {args.weights}: no such file")
    if not is_builtin(args.policy):
        user_policy_arg(args.policy, with_overrides(cfg, {"seed": seed}))  # checked up front
    plan = LadderPlan(
        policy=args.policy,
        entries=args.entries,
        rungs=rungs,
        seed=seed,
        margin=margin,
        k=_positive_float("--k", args.k, 25.0),
        px4_k=_positive_float("--px4-k", args.px4_k, 5.0),
        config=args.config,
        weights=args.weights,
        px4_dir=args.px4_dir,
        link_timeout=None
        if args.link_timeout is None
        else _positive_float("--link-timeout", args.link_timeout, 0.0),
    )
    if args.weights:
        from harness.cli.commands.common import load_learner

        load_learner(cfg, args.weights)  # a mismatch: one line before anything is flown

    def say(line: str) -> None:
        err.print(line, markup=False, highlight=False, soft_wrap=True)

    command = "evade " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        with open_store(args) as store:
            record = run_ladder(
                plan, path, store, resume=args.resume, command=command, say=say,
                places=px4_places(args),
            )  # fmt: skip
    except LadderError as exc:
        raise CliError(str(exc)) from None
    except KeyboardInterrupt as exc:
        say(f"ladder interrupted; every episode flown is in {path}: --resume goes on")
        if isinstance(exc, LadderTerminated):
            raise Terminated() from None
        raise
    plot(record, plot_path)
    from harness.experiments.ladder_report import markdown

    out.print(markdown(record), markup=False, highlight=False, soft_wrap=True)
    say(f"record {path}, plot {plot_path}")
    return 0


_FROM_RECORD = ("policy", "weights", "seed", "k", "px4_k", "margin", "config", "px4_dir",
                "link_timeout")  # fmt: skip


def _from_record(args: argparse.Namespace, path: Path) -> None:
    """``--resume``: each of :data:`_FROM_RECORD` not given on the command line is the
    record's (its plan; the margin its declared one); an unreadable record is left to
    :func:`harness.experiments.ladder_record.open_record` to refuse with one line."""
    import json

    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        plan, margin = dict(record["plan"]), record["declared"]["margin"]
    except (OSError, ValueError, KeyError, TypeError):
        return
    plan["margin"] = margin
    for key in _FROM_RECORD:
        if getattr(args, key, None) is None and plan.get(key) is not None:
            setattr(args, key, plan[key])


def _graft(args: argparse.Namespace, path: Path) -> int:
    """``--graft``: one rung of another record into ``path`` (harness/experiments/ladder_graft.py),
    then the table."""
    from harness.experiments.ladder_graft import graft, parse_graft
    from harness.experiments.ladder_record import LadderError
    from harness.experiments.ladder_report import markdown

    if args.resume or args.policy or args.doc:
        raise CliError("--graft flies nothing: no --policy, --resume or --doc")
    command = "evade " + " ".join(shlex.quote(a) for a in sys.argv[1:])
    try:
        source, rung, new = parse_graft(args.graft)
        if Path(args.store).is_file():
            with open_store(args) as store:
                record = graft(
                    path, source, rung, new, command=command, store=store, replace=args.replace
                )
        else:
            record = graft(path, source, rung, new, command=command, replace=args.replace)
    except LadderError as exc:
        raise CliError(str(exc)) from None
    out.print(markdown(record), markup=False, highlight=False, soft_wrap=True)
    err.print(f"{path}: rung {rung} of {source} grafted as {new}", markup=False)
    return 0


def _render(args: argparse.Namespace, path: Path, plot_path: Path) -> int:
    """``--render``: the table (stdout) and the plot of an existing record; ``--doc``'s block."""
    import json

    from harness.experiments.ladder_record import results
    from harness.experiments.ladder_report import markdown, plot, write_doc

    if args.resume or args.policy or args.graft:
        raise CliError("--render flies nothing: no --policy, --resume or --graft")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        record["results"] = results(record)
    except FileNotFoundError:
        raise CliError(f"no ladder record at {path}") from None
    except (ValueError, KeyError, TypeError) as exc:
        raise CliError(f"{path}: not a ladder record ({exc})") from None
    out.print(markdown(record), markup=False, highlight=False, soft_wrap=True)
    plot(record, plot_path)
    if args.doc:
        try:
            changed = write_doc(Path(args.doc), record)
        except (OSError, ValueError) as exc:
            raise CliError(str(exc)) from None
        err.print(f"{args.doc}: {'rewritten' if changed else 'unchanged'}", markup=False)
    return 0
