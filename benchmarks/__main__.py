"""Run the benchmarks and print their numbers: ``python -m benchmarks [core jsbsim ...]``."""

from __future__ import annotations

import importlib
import json
import sys

ALL = (
    "core",
    "gym",
    "jsbsim",
    "emulator",
    "ulog",
    "wire",
    "px4",
    "hil_step",
    "backends",
    "view",
    "router",
    "faults",
    "timing",
    "cpu",
    "learning",
)


def main(argv: list[str]) -> int:
    names = argv or list(ALL)
    results = {}
    for name in names:
        try:
            mod = importlib.import_module(f"benchmarks.bench_{name}")
        except ModuleNotFoundError as exc:
            print(f"{name}: skipped ({exc})", file=sys.stderr)
            continue
        print(f"== {name}", file=sys.stderr, flush=True)
        results[name] = mod.run()
        print(json.dumps(results[name], indent=2, default=str), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
