"""``evade train``: Sarsa learning in-process, checkpointed; ``--resume RUN`` continues a killed
or interrupted run and ends bit-identical to an uninterrupted one (``tests/test_resume.py``)."""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import TYPE_CHECKING

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_run_options,
    config_from_args,
    open_store,
)
from harness.config import EvadeConfig, with_overrides
from harness.inprocess.components import weights_meta
from harness.report.stats import REPORTED, per_seed_metrics
from harness.report.terminal import out, phase_bars
from harness.runs.store import RunStore

if TYPE_CHECKING:
    from harness.inprocess.checkpoint import TrainCheckpoint

EXAMPLES = """examples:
  .venv/bin/evade train --config configs/default.yaml --seed 0
  .venv/bin/evade train --episodes 2000 --dynamics jsbsim --out runs/w.npz"""


def register(sub: Subparsers) -> None:
    """Add ``train``."""
    p = add_command(sub, "train", run, help="Sarsa learning in-process", examples=EXAMPLES)
    add_run_options(p)
    p.add_argument("--out", help="weights file (default: runs/<run-id>/weights.npz)")
    p.add_argument(
        "--resume",
        metavar="RUN",
        help="continue the killed or interrupted training run RUN from its last checkpoint "
        "(its own config, seed and episode count); ends as an uninterrupted run would",
    )
    p.set_defaults(sigterm=True)


def run(args: argparse.Namespace) -> int:
    """evade train (``--resume RUN``: continue a killed or interrupted run)."""
    if args.resume:
        given = [
            f"--{k}"
            for k in ("config", "seed", "episodes", "dynamics")
            if getattr(args, k) is not None
        ]
        if given:
            raise CliError(f"--resume continues the run's own config; drop {', '.join(given)}")
        if not Path(args.store).exists():
            raise CliError(f"no store at {args.store}")
        with open_store(args) as store:
            cfg, n, ckpt, out_path = _resume_plan(store, args.resume, args.out)
            return _train_run(store, args.resume, cfg, n, out_path, ckpt)
    cfg = config_from_args(args)
    n = args.episodes or cfg.train.episodes
    if n != cfg.train.episodes:  # the stored config holds the episode count a resume runs to
        cfg = with_overrides(cfg, {"train.episodes": n})
    with open_store(args) as store:
        run_id = store.start_run("train", cfg.model_dump(), cfg.seed)
        return _train_run(store, run_id, cfg, n, args.out, None)


def _resume_plan(
    store: RunStore, run_id: str, out_arg: str | None
) -> tuple[EvadeConfig, int, TrainCheckpoint | None, str | None]:
    """What ``--resume run_id`` continues: (config, episodes, checkpoint or None, --out).

    Refuses a run that is not a training run, is done, or is still running; removes the
    episodes past the checkpoint and every checkpoint file but the committed one.
    """
    from harness.config import parse_config
    from harness.inprocess.checkpoint import prune, read_checkpoint

    try:
        info = store.run(run_id)
    except KeyError:
        raise CliError(f"no run {run_id!r} in {store.path}") from None
    if info.kind != "train":
        raise CliError(f"run {run_id} is a {info.kind} run; --resume continues training runs")
    if info.status == "done":
        raise CliError(f"run {run_id} is done; nothing to resume")
    if info.status == "running":
        pid = (info.owner or {}).get("pid")
        raise CliError(f"run {run_id} is still running (pid {pid}); stop it first")
    cfg = parse_config(info.config, f"<config of run {run_id}>")
    if not store.claim_run(run_id):
        raise CliError(f"run {run_id} was just claimed by another process")
    try:
        folder = store.artefact_dir(run_id)
        ckpt = None
        keep = (info.checkpoint or {}).get("file")
        if keep:
            ckpt = read_checkpoint(folder / keep)
            if ckpt.episodes != info.checkpoint.get("episodes"):
                raise CliError(
                    f"{folder / keep}: holds {ckpt.episodes} episodes, the store "
                    f"says {info.checkpoint.get('episodes')}"
                )
        prune(folder, keep)  # checkpoints written for chunks that never committed
        store.truncate_episodes(run_id, "train", ckpt.episodes if ckpt else 0)
    except BaseException:
        store.finish_run(run_id, "interrupted")  # as it was: resumable once the cause is fixed
        raise
    out_path = out_arg or (ckpt.meta.get("out") if ckpt else None)
    return cfg, cfg.train.episodes, ckpt, out_path


def _train_run(
    store: RunStore,
    run_id: str,
    cfg: EvadeConfig,
    n: int,
    out_arg: str | None,
    ckpt: TrainCheckpoint | None,
) -> int:
    """Train ``run_id`` to ``n`` episodes (from ``ckpt`` if given), save weights, finish it."""
    import numpy as np

    from agent.mdp import ENDING_NAMES
    from harness.experiments.compare import train, warm_up

    start = ckpt.episodes if ckpt is not None else 0
    try:
        warm_up(cfg)
        with phase_bars({"train": n}) as cb:
            if start:
                cb("train", start)
            learner, res = train(
                cfg,
                cfg.seed,
                episodes=n,
                store=store,
                run_id=run_id,
                progress=cb,
                checkpoint_dir=store.artefact_dir(run_id),
                resume=ckpt,
                checkpoint_meta={"out": out_arg},
            )
    except KeyboardInterrupt:
        store.finish_run(run_id, "interrupted")
        raise
    path = learner.save(out_arg or store.artefact_dir(run_id) / "weights.npz", weights_meta(cfg))
    ending, steps = res.ending, res.steps
    if start:  # the whole run's last 1000 episodes, as stored
        rows = store.episodes(run_id, phase="train")[-1000:]
        ending = np.array([ENDING_NAMES.index(r["ending"]) for r in rows], dtype=np.int64)
        steps = np.array([r["steps"] for r in rows], dtype=np.int64)
    tail = per_seed_metrics(ending[-1000:], steps[-1000:])
    summary = {
        "last_1000": tail,
        "episodes_per_second": len(res) / max(res.wall, 1e-9),
        "weights": str(path),
        "resumed_from": start or None,
    }
    store.finish_run(run_id, "done", summary)
    verb = f"resumed at episode {start}, " if start else ""
    out.print(
        f"run {run_id}: {verb}{n} episodes at {summary['episodes_per_second']:.0f} episodes/s"
    )
    shown = min(1000, len(ending))  # a short run has fewer than 1000 to show
    out.print(f"last {shown} episodes: " + ", ".join(f"{k} {tail[k]:.3f}" for k in REPORTED))
    out.print(f"weights: {path}")
    return 0
