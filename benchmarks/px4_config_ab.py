"""Real PX4 with one config key set two ways, alternately (a setting's effect on real PX4).

Each repetition flies :func:`benchmarks.bench_cpu.fly_row` on real PX4 (v1.16 SITL, the fixed
rule) for each simulator and K, once with ``KEY: A`` and once with ``KEY: B``, the order swapped
on odd repetitions so both see the same machine: every process's CPU per autopilot second, the
K achieved, the PX4-only limit (``cores / Σ PX4``), evade's share beside PX4's (issue 29
item 3). Rendered by ``evade report --all-docs`` (:mod:`harness.report.px4_pin_pages`).

``python -m benchmarks.px4_config_ab --key link.hil_processes --values one instance
[--simulators jsbsim] [--ks 20 10] [--reps 2] [--episodes 3] --json PATH``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def _scalar(value: str) -> bool | int | float | str:
    """A config value from the command line: ``true``/``false`` a bool, an int or a float if
    it reads as one (not YAML's rules, where ``off`` would be false), else the string."""
    if value in ("true", "false"):
        return value == "true"
    for kind in (int, float):
        try:
            return kind(value)
        except ValueError:
            pass
    return value


def fly_alternately(
    key: str,
    values: tuple[str, str],
    simulators: list[str],
    ks: list[float],
    reps: int,
    episodes: int,
    tag: Callable[[str], dict[str, Any]] | None = None,
) -> list[dict[str, Any]]:
    """Each repetition: for each simulator and K, :func:`benchmarks.bench_cpu.fly_row` with
    ``key`` set to each of ``values`` (swapped on odd repetitions; ``5`` is an int, ``0.5`` a
    float, anything else a string: :func:`_scalar`); the rows, printed as they come, each with
    ``key``, ``value``, ``rep``, ``measured`` and ``tag(value)``."""
    from benchmarks.bench_cpu import fly_row

    rows: list[dict[str, Any]] = []
    for rep in range(reps):
        for sim in simulators:
            for k in ks:
                for value in values if rep % 2 == 0 else values[::-1]:
                    row = fly_row("px4", k, episodes, sim, {key: _scalar(value)})
                    at = time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())
                    row |= {"key": key, "value": value, "rep": rep, "measured": at}
                    row |= tag(value) if tag is not None else {}
                    print(json.dumps(row), flush=True)
                    rows.append(row)
    return rows


def write_ab(
    path: Path, prog: str, argv: list[str] | None, rows: list[dict[str, Any]], **extra: Any
) -> None:
    """The A/B's JSON: its command, the date, ``extra`` and the rows."""
    out = {
        "command": f"{prog} " + " ".join(argv or sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        **extra,
        "rows": rows,
    }
    path.write_text(json.dumps(out, indent=2) + "\n")
    print(f"wrote {path}", file=sys.stderr)


def parse_ab(
    p: argparse.ArgumentParser, argv: list[str] | None, simulators: list[str]
) -> argparse.Namespace:
    """The runs' options (simulators, K, repetitions, episodes, the JSON), parsed and checked."""
    p.add_argument("--simulators", nargs="+", choices=("jsbsim", "sih"), default=simulators)
    p.add_argument("--ks", type=float, nargs="+", default=[20.0])
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--json", type=Path, required=True)
    a = p.parse_args(argv)
    if a.reps < 1 or a.episodes < 2 or min(a.ks) <= 0:
        p.error("--reps >= 1, --episodes >= 2 (the first is setup), --ks > 0")
    return a


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.px4_config_ab", description=__doc__)
    p.add_argument("--key", required=True, help="a dotted config key, e.g. link.hil_processes")
    p.add_argument("--values", nargs=2, required=True, metavar=("A", "B"))
    a = parse_ab(p, argv, ["jsbsim"])
    rows = fly_alternately(a.key, tuple(a.values), a.simulators, a.ks, a.reps, a.episodes)
    write_ab(a.json, "python -m benchmarks.px4_config_ab", argv, rows, key=a.key,
             values=list(a.values))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
