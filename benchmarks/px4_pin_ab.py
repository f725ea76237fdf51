"""Real PX4 with and without one core per lockstep pair (``link.px4_pin_cores``), alternately.

Each repetition flies :func:`benchmarks.bench_cpu.fly_row` on real PX4 (v1.16 SITL, the fixed
rule) for each simulator and K, once with ``link.px4_pin_cores: all`` and once ``off``, the
order swapped on odd repetitions so both see the same machine: every process's CPU per
autopilot second, the K achieved, the PX4-only limit (``cores / Σ PX4``), evade's share beside
PX4's (issue 29 item 3). Rendered by ``evade report --all-docs`` (block ``perf-px4-pin``).

``python -m benchmarks.px4_pin_ab [--simulators jsbsim sih] [--ks 20] [--reps 2]
[--episodes 3] --json docs/results/px4_pin_ab.json``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.px4_pin_ab", description=__doc__)
    p.add_argument("--simulators", nargs="+", choices=("jsbsim", "sih"), default=["jsbsim", "sih"])
    p.add_argument("--ks", type=float, nargs="+", default=[20.0])
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--json", type=Path, required=True)
    a = p.parse_args(argv)
    if a.reps < 1 or a.episodes < 2 or min(a.ks) <= 0:
        p.error("--reps >= 1, --episodes >= 2 (the first is setup), --ks > 0")
    from benchmarks.bench_cpu import fly_row

    rows: list[dict[str, Any]] = []
    for rep in range(a.reps):
        for sim in a.simulators:
            for k in a.ks:
                for pin in (True, False) if rep % 2 else (False, True):
                    row = fly_row(
                        "px4", k, a.episodes, sim, {"link.px4_pin_cores": "all" if pin else "off"}
                    )
                    at = time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())
                    row |= {"pinned": pin, "rep": rep, "measured": at}
                    print(json.dumps(row), flush=True)
                    rows.append(row)
    out = {
        "command": "python -m benchmarks.px4_pin_ab " + " ".join(argv or sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "rows": rows,
    }
    a.json.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {a.json}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
