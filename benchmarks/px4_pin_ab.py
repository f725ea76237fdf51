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
import sys


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    from benchmarks.px4_config_ab import fly_alternately, parse_ab, write_ab

    p = argparse.ArgumentParser(prog="python -m benchmarks.px4_pin_ab", description=__doc__)
    a = parse_ab(p, argv, ["jsbsim", "sih"])
    rows = fly_alternately("link.px4_pin_cores", ("off", "all"), a.simulators, a.ks, a.reps,
                           a.episodes, tag=lambda value: {"pinned": value == "all"})  # fmt: skip
    write_ab(a.json, "python -m benchmarks.px4_pin_ab", argv, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
