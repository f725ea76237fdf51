"""``evade fidelity``: is the wire as good as in-process (:mod:`harness.experiments.fidelity`)?

    evade fidelity [--config configs/emulated.yaml] [--seed 0] [--margin 0.03] [--episodes N]
                   [--inprocess-episodes 1200] [--speed-factor 25] [--port-base P] [--out F.json]
    evade fidelity --run RUN|latest [--weights W] [--dynamics kinematic|jsbsim] [--out F.json]

Trains Sarsa in-process (:func:`harness.experiments.compare.train`, the config's learning episodes),
tests the greedy policy on 1,200 in-process entries of the seed's evaluation streams
(:func:`harness.experiments.compare.evaluate`), then flies N episodes of it through MAVSDK against
two emulated PX4s (:func:`harness.experiments.reproduce.wire_check`, on a free UDP port block unless
``--port-base``). The margin δ is declared on the command line before the run (default 0.03);
without ``--episodes`` N is what 80 % power needs at the in-process goal rate, plus 5 % for
aborts (:func:`harness.experiments.reproduce.wire_budget`, computed and printed first). The verdict
is a TOST (two one-sided tests at α = 0.05: equivalent when the 90 % Newcombe interval of wire −
in-process lies inside ±δ; :func:`harness.report.stats.fidelity_verdict`), given twice: aborted
episodes excluded and counted as failures, with each one's power. Stored as a ``fidelity``
run (its training and test episodes, ``weights.npz`` in its folder) beside the wire check's
``fly`` run; the JSON goes to stdout (and ``--out``).

``--run RUN`` flies nothing: it pairs a finished ``fly`` run (``latest``: the newest in the
store; emulator, PX4 SITL or a Pixhawk) with the same policy in-process on the same entries —
McNemar's exact test and Newcombe's paired interval, aborts excluded and counted as failures
(:func:`harness.experiments.fidelity.paired_with_inprocess`).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_store,
    count,
    open_store,
    port,
    positive,
)
from harness.config.shipped import shipped_config
from harness.report.stats import DEFAULT_MARGIN
from harness.report.terminal import err, make_progress

EXAMPLES = """examples:
  .venv/bin/evade fidelity --margin 0.03 --speed-factor 25 --out runs/fidelity.json
  .venv/bin/evade fidelity --episodes 300 --port-base 31000
  .venv/bin/evade fidelity --run latest --weights runs/<train-run>/weights.npz --dynamics jsbsim"""


def register(sub: Subparsers) -> None:
    """Add ``fidelity``."""
    hide = argparse.SUPPRESS
    p = add_command(
        sub,
        "fidelity",
        run,
        examples=EXAMPLES,
        help="in-process vs through the wire: a TOST equivalence test",
    )
    p.add_argument(
        "--config",
        default=str(shipped_config("emulated.yaml")),
        metavar="C",
        help="YAML config (default configs/emulated.yaml; its link ports are replaced by the "
        "wire check's)",
    )
    p.add_argument("--seed", type=count, help="seed (default: the config's)")
    p.add_argument(
        "--episodes", type=positive, help="wire episodes (default: what 80 %% power needs)"
    )
    p.add_argument(
        "--inprocess-episodes",
        type=positive,
        help="in-process test episodes, the reference (default 1200)",
    )
    p.add_argument(
        "--margin", type=float, help=f"δ, declared up front (default {DEFAULT_MARGIN:g})"
    )
    p.add_argument("--speed-factor", type=float, help="K of the emulated PX4s (default 25)")
    p.add_argument(
        "--port-base",
        type=port,
        metavar="P",
        help="UDP port block of the emulated PX4s (f on P, e on P + 1; common/ports.py); "
        "default: a free block",
    )
    add_store(p)
    p.add_argument("--out", help="write the JSON here too")
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--train-episodes", type=positive, help=hide)  # tests: a tiny budget
    p.add_argument(
        "--run",
        metavar="RUN",
        help="fly nothing: pair the finished fly run RUN ('latest': the newest) with in-process",
    )
    p.add_argument("--weights", help="--run: the weights the run flew (learned policy)")
    p.add_argument(
        "--dynamics",
        choices=("kinematic", "jsbsim"),
        help="--run: the in-process vehicle model (default: the run's config)",
    )


FLY_ONLY = (
    "episodes",
    "inprocess_episodes",
    "margin",
    "speed_factor",
    "port_base",
    "train_episodes",
    "seed",
)
"""Options of a fresh wire check, which ``--run`` (a finished run) does not take."""


def run(args: argparse.Namespace) -> int:
    """evade fidelity."""
    if args.run is not None:
        given = [f"--{k.replace('_', '-')}" for k in FLY_ONLY if getattr(args, k) is not None]
        if given:
            raise CliError(f"--run compares a finished fly run; {', '.join(given)} do not apply")
        return _paired(args)
    if args.weights or args.dynamics:
        raise CliError("--weights and --dynamics go with --run (a fresh check trains its own)")
    return _fresh(args)


def _paired(args: argparse.Namespace) -> int:
    """``--run RUN``: the paired comparison of a finished fly run with in-process."""
    from harness.experiments.fidelity import FidelityError, paired_with_inprocess

    if not Path(args.store).exists():
        raise CliError(f"no store at {args.store}")
    try:
        res = paired_with_inprocess(
            args.store, None if args.run == "latest" else args.run, args.weights, args.dynamics
        )
    except FidelityError as exc:
        raise CliError(str(exc)) from None
    ap = res["autopilot"] or {}
    err.print(
        f"{res['run']}: {res['policy']}, {res['entries']} entries, {res['aborted']} "
        f"aborted; wire = {ap.get('kind', '?')} {ap.get('version', '')}, in-process "
        f"{res['inprocess_dynamics']}",
        markup=False,
        highlight=False,
    )
    for name in ("excluded", "as_failures"):
        r = res[name]
        err.print(
            f"aborts {name:>11}: wire {r['wire_goal']:.3f} vs in-process "
            f"{r['inprocess_goal']:.3f} over {r['pairs']} pairs; diff {r['diff']:+.3f} "
            f"95 % [{r['diff_ci95'][0]:+.3f}, {r['diff_ci95'][1]:+.3f}], McNemar "
            f"b={r['b']} c={r['c']} p={r['p_exact']:.3f}",
            markup=False,
            highlight=False,
        )
    _emit(res, args.out)
    return 0


def _emit(result: dict[str, Any], path: str | None) -> None:
    text = json.dumps(result, indent=2, default=str)
    print(text)
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(text)


def _fresh(args: argparse.Namespace) -> int:
    """A fresh wire check against the in-process test of the same weights (the TOST)."""
    from harness.config import load_config, wire_scenario_problem, with_overrides
    from harness.experiments.compare import evaluate, train, warm_up
    from harness.experiments.fidelity import verdict
    from harness.experiments.reproduce import Profile, budget_text, wire_budget, wire_check
    from harness.inprocess.components import weights_meta
    from harness.report.stats import per_seed_metrics

    speed_factor = 25.0 if args.speed_factor is None else args.speed_factor
    margin = DEFAULT_MARGIN if args.margin is None else args.margin
    n_in = args.inprocess_episodes or 1200
    if not speed_factor > 0:
        raise CliError("--speed-factor must be > 0")
    if not 0.0 < margin < 1.0:
        raise CliError(f"--margin must be between 0 and 1, got {margin:g}")
    cfg = load_config(args.config)
    if (why := wire_scenario_problem(cfg)) is not None:
        raise CliError(why)
    if args.seed is not None:
        cfg = with_overrides(cfg, {"seed": args.seed})
    seed = cfg.seed
    n_train = args.train_episodes or cfg.train.episodes
    profile = Profile(
        "fidelity",
        cfg.dynamics.model,
        seeds=1,
        wire_episodes=args.episodes,
        speed_factor=speed_factor,
        wire_role="fidelity",
        margin=margin,
    )
    bar = make_progress(
        TextColumn("{task.description:<7}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        console=err,
        disable=args.quiet,
    )
    with open_store(args) as store, bar:
        run_id = store.start_run("fidelity", cfg.model_dump(), seed)
        tasks = {
            "train": bar.add_task("train", total=n_train),
            "test": bar.add_task("test", total=n_in),
            "wire": bar.add_task("wire", total=0),
        }

        def advance(label: str, n: int) -> None:
            name = label if label in tasks else ("train" if label.endswith("train") else "test")
            bar.advance(tasks[name], n)

        try:
            warm_up(cfg)
            learner, _ = train(
                cfg, seed, episodes=n_train, store=store, run_id=run_id, progress=advance
            )
            res = evaluate(
                cfg,
                seed,
                "learned",
                episodes=n_in,
                learner=learner,
                store=store,
                run_id=run_id,
                progress=advance,
            )
            inproc = per_seed_metrics(res.ending, res.steps)
            weights = learner.save(store.artefact_dir(run_id) / "weights.npz", weights_meta(cfg))
            n_ref = int(inproc["episodes"])
            budget = wire_budget(profile, round(inproc["goal"] * n_ref), n_ref)
            bar.update(tasks["wire"], total=budget["episodes"])
            err.print(
                f"in-process {round(inproc['goal'] * n_ref)}/{n_ref}; "
                + budget_text(budget, n_ref),
                markup=False,
                highlight=False,
            )
            wire = wire_check(
                cfg,
                seed,
                learner,
                store,
                episodes=budget["episodes"],
                speed_factor=speed_factor,
                advance=advance,
                port_base=args.port_base,
                log_path=str(store.artefact_dir(run_id) / "wire_emulator.log"),
            )
            rows = store.episodes(wire["run_id"]) if wire.get("run_id") else []
            out = verdict(inproc, rows, margin, wire)
            out.update(run_id=run_id, seed=seed, margin=margin, budget=budget, weights=str(weights))
        except KeyboardInterrupt:
            store.finish_run(run_id, "interrupted")
            raise
        status = "done" if wire.get("status") == "done" else "failed"
        store.finish_run(run_id, status, out)
    for name in ("excluded", "as_failures"):
        t = out["tost"][name]
        err.print(
            f"aborts {name}: wire {t['test'][0]}/{t['test'][1]}, diff {t['diff']:+.4f} "
            f"90 % [{t['ci90'][0]:+.4f}, {t['ci90'][1]:+.4f}] → "
            f"{'EQUIVALENT' if t['equivalent'] else 'not shown equivalent'} at δ = "
            f"{margin:g} (power {t['power']:.2f})",
            markup=False,
            highlight=False,
        )
    if status != "done":
        err.print(f"wire check {wire.get('status')}: {wire.get('error')}", markup=False)
    _emit(out, args.out)
    return 0 if status == "done" else 1
