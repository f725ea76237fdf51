"""The wire with both vehicles in one emulator process against one process per vehicle, paired.

``python -m benchmarks.wire_split_ab [--ks 50 100] [--reps 3] [--episodes 6] [--json PATH]``

Each repetition runs, for each K, the two ways back to back in alternating order (``wire``
first on even repetitions, ``wire-split`` first on odd ones): :func:`benchmarks.bench_cpu.
fly_row` for each, the same fixed-rule episodes of the same seed, the same rows as ``make
bench``'s (CPU ms per autopilot s per process, K achieved, counted, decision lateness), each
with the host probe (:mod:`benchmarks.host_speed`) and the load beside it. A virtual machine's
speed drifts with its neighbours, so only rows run side by side are compared: the pairs are
(repetition, K). Written to ``docs/results/wire_split_ab.json`` by default; docs/performance.md
renders it (``perf-wire-split``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.bench_cpu import fly_row

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "wire_split_ab.json"
WAYS = ("wire", "wire-split")


def run(ks: list[float], reps: int, episodes: int) -> dict[str, Any]:
    """Every row, printed to stderr as it comes."""
    rows = []
    for rep in range(reps):
        for k in ks:
            order = WAYS if rep % 2 == 0 else WAYS[::-1]
            for way in order:
                row = {**fly_row(way, k, episodes), "rep": rep,
                       "measured": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())}  # fmt: skip
                rows.append(row)
                print(json.dumps(row), file=sys.stderr, flush=True)
    command = "python -m benchmarks.wire_split_ab --ks " + " ".join(f"{k:g}" for k in ks)
    command += f" --reps {reps} --episodes {episodes}"
    return {"command": command, "date": time.strftime("%Y-%m-%d", time.gmtime()), "rows": rows}


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.wire_split_ab", description=__doc__)
    p.add_argument("--ks", type=float, nargs="+", default=[50.0, 100.0])
    p.add_argument("--reps", type=int, default=3)
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--json", type=Path, default=RESULTS)
    a = p.parse_args(argv)
    if a.reps < 1 or a.episodes < 2 or any(not k > 0 for k in a.ks):
        print("error: --reps >= 1, --episodes >= 2, every K > 0", file=sys.stderr)
        return 2
    data = run(a.ks, a.reps, a.episodes)
    a.json.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    print(f"wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
