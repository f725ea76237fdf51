"""Measure the JSBSim model's tables of docs/dynamics.md into one JSON (deterministic: calm air,
fixed seeds; no wall-clock number):

* ``thrust``: level-flight thrust 0..1 per airspeed m/s (``benchmarks/bench_jsbsim.py:
  thrust_table``, the guidance's trim feed-forward);
* ``settling``: settling times s and peak height errors m of the issue-3 steps under
  HoldController, per inner loops (``jsbsim``, ``python``) and FDM rate Hz
  (``bench_jsbsim.step_responses``);
* ``trajectories``: largest deviations (deg, m/s, m) of the four step manoeuvres of
  :mod:`sim_bridge.rate_check` between two FDM rates;
* ``margin``: per FDM rate, envelope errors and the largest |roll| deg in severe Dryden
  turbulence (seeded), and the roll overshoot deg with doubled rate-loop P gains
  (``bench_jsbsim.margin_check``).

``evade report --all-docs`` renders the dynamics-* blocks from it
(:mod:`harness.report.dynamics_pages`). Usage::

    nice -n 19 .venv/bin/python -m scripts.dynamics_tables --out docs/results/dynamics_model.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

COMMAND = "python -m scripts.dynamics_tables --out docs/results/dynamics_model.json"
PAIRS: dict[str, tuple[tuple[float, float], ...]] = {
    "roll": ((50, 100), (60, 100), (120, 100), (100, 1000), (50, 1000)),
    "pitch": ((50, 100), (100, 1000)),
    "speed": ((50, 100), (100, 1000)),
    "heading": ((50, 100), (100, 1000)),
}
"""Per manoeuvre, the (rate, against rate) pairs compared, Hz."""


def measure() -> dict:
    """All three tables (see the module docstring), with progress on stderr."""
    from benchmarks.bench_jsbsim import margin_check, step_responses, thrust_table
    from sim_bridge.rate_check import deviation, step_trajectory

    print("thrust table …", file=sys.stderr, flush=True)
    thrust = {f"{k:g}": v for k, v in thrust_table().items()}
    settling = []
    for loops in ("jsbsim", "python"):
        for rate in (50.0, 100.0):
            print(f"step responses {loops} {rate:g} Hz …", file=sys.stderr, flush=True)
            settling.append({"inner_loops": loops, "rate_hz": rate, **step_responses(loops, rate)})
    trajectories = []
    for m, pairs in PAIRS.items():
        runs = {r: step_trajectory(m, r) for r in sorted({r for p in pairs for r in p})}
        print(f"trajectories {m}: {sorted(runs)} Hz", file=sys.stderr, flush=True)
        for a, b in pairs:
            trajectories.append({"manoeuvre": m, "rate_hz": a, "against_hz": b,
                                 **deviation(runs[a], runs[b])})  # fmt: skip
    print("margin (severe turbulence, doubled gains) …", file=sys.stderr, flush=True)
    margin = margin_check()
    return {
        "dynamics_model": {
            "command": COMMAND,
            "thrust": thrust,
            "settling": settling,
            "trajectories": trajectories,
            "margin": margin,
        }
    }


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(prog="python -m scripts.dynamics_tables", description=__doc__)
    ap.add_argument("--out", type=Path, required=True, help="the JSON to write")
    a = ap.parse_args(argv)
    result = measure()
    a.out.write_text(json.dumps(result, indent=1) + "\n")
    print(f"wrote {a.out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
