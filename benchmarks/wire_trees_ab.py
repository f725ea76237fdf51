"""The wire's CPU in two trees of this repository, alternately (a cut's effect on the wire).

``python -m benchmarks.wire_trees_ab BEFORE_DIR AFTER_DIR [--ks 100] [--reps 3] [--episodes 6]
[--truth] [--path wire|px4-sih|px4-jsbsim] --json PATH``

``--path px4-sih`` / ``px4-jsbsim``: the same on real PX4 SITL (the bench's px4 rows: v1.16, the
simulator named; no ``--truth``, real PX4 has no emulator truth).

Each repetition runs, for each K, :func:`benchmarks.bench_cpu.fly_row` (``wire``: the fixed
rule, the config's seed) in the tree at ``BEFORE_DIR`` and then in the tree at ``AFTER_DIR``
(each in a child ``python`` with that tree as its working directory, so each runs its own
code), the order swapped on odd repetitions. Every row names its tree (``before (<commit>)`` /
``after (<commit>)``, from ``git rev-parse``) and carries the host probe
(:mod:`benchmarks.host_speed`, run in the same child). A tree made with ``git worktree add DIR
COMMIT`` needs the project's virtual environment (``ln -s $PWD/.venv DIR/.venv``).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.results_file import write_results

CHILD = (
    "import json, sys\n"
    "from benchmarks.bench_cpu import fly_row\n"
    "from benchmarks.host_speed import probe_ms\n"
    "probe = probe_ms()\n"
    "path = sys.argv[3]\n"
    "sim = path.split('-', 1)[1] if path.startswith('px4-') else 'jsbsim'\n"
    "row = fly_row('px4' if path.startswith('px4-') else path, float(sys.argv[1]),\n"
    "              int(sys.argv[2]), sim)\n"
    "row.setdefault('host_probe_ms', probe)\n"
    "print('ROW ' + json.dumps(row))\n"
)

CHILD_TRUTH = (
    "import asyncio, json, os, sys, tempfile\n"
    "from pathlib import Path\n"
    "import harness.flight.fly as flight\n"
    "from benchmarks.bench_cpu import fly_row\n"
    "from benchmarks.host_speed import probe_ms\n"
    "from harness.flight.truth import judge, tracks\n"
    "from sim_bridge.px4emu.state_log import ENV\n"
    "got = []\n"
    "_fly = flight.fly\n"
    "async def fly(cfg, **kw):\n"
    "    res = await _fly(cfg, **kw)\n"
    "    got.append((cfg, res))\n"
    "    return res\n"
    "flight.fly = fly\n"
    "probe = probe_ms()\n"
    "with tempfile.TemporaryDirectory() as d:\n"
    "    os.environ[ENV] = str(Path(d) / 'truth')\n"
    "    row = fly_row('wire', float(sys.argv[1]), int(sys.argv[2]))\n"
    "    if got:\n"
    "        cfg, res = got[-1]\n"
    "        f, e = tracks(Path(d) / 'truth')\n"
    "        vs = judge(res.episodes, f, e, cfg.scenario_tuple(),\n"
    "                   entry_tolerance=cfg.link.entry_tolerance)\n"
    "        row['wrongly_counted'] = sum(1 for v in vs if v.counted and v.wrong)\n"
    "        row['wrong'] = [v.wrong for v in vs if v.counted and v.wrong]\n"
    "        row['abort_reasons'] = [v.reason for v in vs if not v.counted]\n"
    "        row['endings'] = [v.ending.lower() for v in vs]\n"
    "        row['go_arounds'] = [sum('go-around' in t.detail for t in ep.transitions)\n"
    "                             for ep in res.episodes]\n"
    "row.setdefault('host_probe_ms', probe)\n"
    "print('ROW ' + json.dumps(row))\n"
)
"""The child with the truth (``--truth``): the emulator's state log (sim_bridge/px4emu/
state_log.py) judged by :mod:`harness.flight.truth` — wrongly counted episodes and the abort
reasons beside the row, and each episode's go-arounds (a missed matched entry flown again,
groundstation/station.py ``_approach``). The log costs the emulator CPU in both trees alike."""


def _commit(tree: Path) -> str:
    out = subprocess.run(["git", "-C", str(tree), "rev-parse", "--short", "HEAD"],
                         capture_output=True, text=True, check=True)  # fmt: skip
    return out.stdout.strip()


def _row(
    tree: Path, k: float, episodes: int, truth: bool = False, path: str = "wire"
) -> dict[str, Any]:
    child = CHILD_TRUTH if truth else CHILD
    proc = subprocess.run([sys.executable, "-c", child, str(k), str(episodes), path], cwd=tree,
                          capture_output=True, text=True, timeout=1800)  # fmt: skip
    for line in proc.stdout.splitlines():
        if line.startswith("ROW "):
            return json.loads(line[4:])
    tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
    return {"path": path, "k_asked": k, "episodes": episodes, "error": tail[:200]}


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.wire_trees_ab", description=__doc__)
    p.add_argument("before", type=Path)
    p.add_argument("after", type=Path)
    p.add_argument("--ks", type=float, nargs="+", default=[100.0])
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--json", type=Path, required=True)
    p.add_argument(
        "--truth",
        action="store_true",
        help="judge every episode against the emulator's truth (CHILD_TRUTH)",
    )
    p.add_argument("--path", choices=("wire", "px4-sih", "px4-jsbsim"), default="wire")
    a = p.parse_args(argv)
    if a.truth and a.path != "wire":
        p.error("--truth is the emulator's: --path wire only")
    trees = {"before": a.before.resolve(), "after": a.after.resolve()}
    for name, tree in trees.items():
        if not (tree / "benchmarks" / "bench_cpu.py").exists():
            print(f"error: {name} tree {tree} has no benchmarks/bench_cpu.py", file=sys.stderr)
            return 2
    label = {name: f"{name} ({_commit(tree)})" for name, tree in trees.items()}
    rows = []
    for rep in range(a.reps):
        for k in a.ks:
            order = ("before", "after") if rep % 2 == 0 else ("after", "before")
            for name in order:
                at = time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())
                row = {**_row(trees[name], k, a.episodes, a.truth, a.path), "tree": label[name],
                       "rep": rep, "measured": at}  # fmt: skip
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    command = (f"python -m benchmarks.wire_trees_ab BEFORE AFTER --ks "
               f"{' '.join(f'{k:g}' for k in a.ks)} --reps {a.reps} --episodes {a.episodes}"
               f"{' --truth' if a.truth else ''}"
               f"{f' --path {a.path}' if a.path != 'wire' else ''}, "
               f"BEFORE at {label['before']}, AFTER at {label['after']}")  # fmt: skip
    write_results(a.json, command, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
