"""``evade sweep``: a grid of config overrides × seeds, each grid point a ``compare`` run.

    evade sweep --grid 'episode.decision_period=0.5,1.0' [--grid 'sarsa.gamma=0.9,0.99']
                --seeds 3 [--episodes N] [--eval-episodes N] [--config C] [--store PATH]
                [--workers K] [--backend pool|ray] [--ray-address ADDR] [--json]

Several ``--grid`` options make their cartesian product. Values are YAML scalars
(``0.5``, ``true``, ``relative``), comma-separated; every point is validated as a config before
any job starts. Every point's jobs (training per seed, then the baselines) go to the backend in
one map, so a Ray cluster stays busy across points. Each point is a run of kind ``sweep`` in
the store (its config, its episodes, its weights, the compare summary with the point's
overrides and the sweep's id); the table at the end has one row per point.
"""

from __future__ import annotations

import argparse
import itertools
import json
import uuid
from typing import Any

import yaml
from rich.console import Console
from rich.table import Table

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_store,
    count,
    open_store,
    positive,
)
from harness.experiments.backends import add_backend_args
from harness.report.terminal import phase_bars

out = Console(width=max(Console().width, 180))  # one line a row
err = Console(stderr=True)


def parse_grid(specs: list[str]) -> dict[str, list[Any]]:
    """``["a.b=1,2", "c=x"]`` → ``{"a.b": [1, 2], "c": ["x"]}`` (values as YAML scalars)."""
    grid: dict[str, list[Any]] = {}
    for spec in specs:
        key, sep, values = spec.partition("=")
        key = key.strip()
        if not sep or not key or not values.strip():
            raise CliError(f"--grid {spec!r}: expected KEY=V1[,V2...], e.g. sarsa.gamma=0.9,0.99")
        if key in grid:
            raise CliError(f"--grid: {key} given twice")
        try:
            grid[key] = [yaml.safe_load(v.strip()) for v in values.split(",")]
        except yaml.YAMLError as exc:
            raise CliError(f"--grid {spec!r}: {exc}") from None
    return grid


def grid_points(grid: dict[str, list[Any]]) -> list[dict[str, Any]]:
    """Every combination of the grid's values, as dotted-key overrides, in the grid's order."""
    keys = list(grid)
    return [dict(zip(keys, combo, strict=True)) for combo in itertools.product(*grid.values())]


def point_label(over: dict[str, Any]) -> str:
    """``"episode.decision_period=0.5, sarsa.gamma=0.9"``."""
    return ", ".join(f"{k}={v}" for k, v in over.items())


EXAMPLES = """examples:
  .venv/bin/evade sweep --grid 'episode.decision_period=0.5,1.0' --seeds 3
  .venv/bin/evade sweep --grid 'sarsa.gamma=0.9,0.99' --grid 'tiles.n_tilings=8,16' --json"""


def register(sub: Subparsers) -> None:
    """Add ``sweep``."""
    p = add_command(
        sub,
        "sweep",
        run,
        examples=EXAMPLES,
        help="a grid of config overrides × seeds, one compare per point",
    )
    p.add_argument(
        "--grid",
        action="append",
        required=True,
        metavar="KEY=V1,V2",
        help="config key and its values (repeatable: the product of all)",
    )
    p.add_argument("--config", help="YAML config (default: the embedded defaults)")
    p.add_argument("--seeds", type=positive, default=3, help="seeds per point (default 3)")
    p.add_argument("--seed", type=count, help="first seed (default: the config's)")
    p.add_argument("--episodes", type=positive, help="learning episodes per seed")
    p.add_argument("--eval-episodes", type=positive, help="test episodes per policy and seed")
    add_store(p)
    p.add_argument(
        "--workers", type=positive, default=2, help="pool processes / local Ray CPUs (default 2)"
    )
    add_backend_args(p)
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")


def run(args: argparse.Namespace) -> int:
    """evade sweep."""
    from harness.config import load_config, with_overrides
    from harness.experiments.backends import backend_from_args
    from harness.experiments.compare import compare_many
    from harness.inprocess.components import POLICIES

    cfg = load_config(args.config)
    if args.seed is not None:
        cfg = with_overrides(cfg, {"seed": args.seed})
    points = grid_points(parse_grid(args.grid))
    cfgs = [with_overrides(cfg, over) for over in points]  # a bad key or value fails here
    seeds = [cfg.seed + i for i in range(args.seeds)]
    sweep_id = uuid.uuid4().hex[:8]
    n_train = sum(args.episodes or c.train.episodes for c in cfgs) * len(seeds)
    n_test = sum(args.eval_episodes or c.evaluate.episodes for c in cfgs) * len(seeds)
    backend = backend_from_args(args, workers=args.workers)
    with open_store(args) as store, backend:
        run_ids = [store.start_run("sweep", c.model_dump(), c.seed) for c in cfgs]
        try:
            with phase_bars({"train": n_train, "test": n_test * len(POLICIES)}, args.json) as cb:
                results = compare_many(
                    cfgs,
                    seeds,
                    train_episodes=args.episodes,
                    eval_episodes=args.eval_episodes,
                    store_path=args.store,
                    run_ids=run_ids,
                    backend=backend,
                    progress=cb,
                )
            where = backend.describe()
        except BaseException:
            for run_id in run_ids:
                store.finish_run(run_id, "interrupted")
            raise
        for run_id, over, res in zip(run_ids, points, results, strict=True):
            res.update(run_id=run_id, sweep={"id": sweep_id, "overrides": over}, backend=where)
            store.finish_run(run_id, "done", res)
    if args.json:
        rows = [{"overrides": o, **r} for o, r in zip(points, results, strict=True)]
        print(json.dumps({"sweep": sweep_id, "seeds": seeds, "points": rows}, indent=2))
        return 0
    out.print(summary_table(sweep_id, points, results, seeds, where))
    for over, run_id in zip(points, run_ids, strict=True):
        out.print(f"{point_label(over)}: run {run_id}", markup=False, highlight=False)
    return 0


def summary_table(
    sweep_id: str,
    points: list[dict[str, Any]],
    results: list[dict[str, Any]],
    seeds: list[int],
    where: str,
) -> Table:
    """One row per grid point: goal fraction of every policy with its 95 % interval (baselines
    pooled, Wilson; learned over seeds, t, with its worst–best seed) and the paired difference
    of the learned policy to the best baseline on the same entries."""
    from harness.report.stats import BASELINES

    t = Table(title=f"sweep {sweep_id}: {len(points)} points × {len(seeds)} seeds ({where})")
    t.add_column("point", no_wrap=True)
    for p in (*BASELINES, "learned"):
        t.add_column(f"{p} goal", justify="right", no_wrap=True)
    t.add_column("learned seeds", justify="right")
    t.add_column("learned − best baseline [95 %]", justify="right", no_wrap=True)
    t.add_column("McNemar p", justify="right")
    for over, res in zip(points, results, strict=True):
        pol = res["policies"]
        cells = []
        for p in (*BASELINES, "learned"):
            ci = pol[p]["ci95"]["goal"]  # "one seed" (a string) for a learned policy of one seed
            ci_text = f"({ci})" if isinstance(ci, str) else f"[{ci[0]:.3f}, {ci[1]:.3f}]"
            cells.append(f"{pol[p]['goal']:.3f} {ci_text}")
        lrn = pol["learned"]
        best = max(BASELINES, key=lambda b: pol[b]["goal"])
        pair = res["paired"].get(f"learned vs {best}", {})
        diff = p_text = ""
        if pair:
            lo, hi = pair["ci95"]
            diff, p_text = f"{pair['diff']:+.3f} [{lo:+.3f}, {hi:+.3f}] ({best})", _p(pair)
        seeds_text = f"{lrn['min']['goal']:.3f}–{lrn['max']['goal']:.3f}" if "min" in lrn else ""
        t.add_row(point_label(over), *cells, seeds_text, diff, p_text)
    return t


def _p(pair: dict[str, Any]) -> str:
    p = pair["p_exact"]
    return "< 1e-300" if p < 1e-300 else f"{p:.2g}"
