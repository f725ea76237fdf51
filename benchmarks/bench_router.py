"""Benchmark: the link router (signing on) against MAVSDK's own UDP socket, paired.

The same seed gives both arms the same entries (episode k starts from the k-th draw of the run's
entry stream, ``harness.fly.draw_entries``), so each entry is flown once through the router and
once directly. Reported: the abort rate of each arm and their paired difference (router −
direct, Newcombe's paired 95 % interval), mean and p99 decision lateness in autopilot seconds,
and the router process's CPU seconds per datagram and per autopilot second.

``python -m benchmarks.bench_router [--episodes N] [--k K] [--json PATH]``; ``run()`` is
``make bench``'s short version (20 episodes an arm).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def _arm(router: bool, episodes: int, k: float, seed: int) -> dict[str, Any]:
    from harness.config import with_overrides
    from harness.fly import emulated_vehicles, fly, summary
    from harness.store import RunStore
    from tests.emulated_config import emulated_evade_config

    cfg = emulated_evade_config(speed_factor=k, connect_timeout=30.0, router=router,
                                max_aborts=1000)  # fmt: skip
    cfg = with_overrides(cfg, {"seed": seed})
    with tempfile.TemporaryDirectory() as tmp, RunStore(Path(tmp) / "s.sqlite") as store:
        t0 = time.monotonic()
        res = asyncio.run(fly(
            cfg, policy="fixed-rule", episodes=episodes, store=store,
            autopilots=lambda d: emulated_vehicles(cfg, run_dir=d, sign=router),
        ))  # fmt: skip
        wall = time.monotonic() - t0
        s = summary(res)
    late = np.array([x for ep in res.episodes for x in ep.decision_lateness])
    out: dict[str, Any] = {
        "router": router,
        "signing": s["autopilot"].get("signing", False),
        "endings": [ep.stats.ending.name for ep in res.episodes],
        "aborted": [not ep.stats.ending.counted for ep in res.episodes],
        "lateness_s": {
            "mean": float(late.mean()),
            "p99": float(np.percentile(late, 99)),
            "max": float(late.max()),
            "decisions": int(late.size),
        },
        "autopilot_s": res.autopilot_s,
        "wall_s": wall,
        "realtime_factor": res.realtime_factor,
        "load_average": list(os.getloadavg()),
    }
    if res.router:
        grams = sum(v["datagrams from the vehicle side"] for n, v in res.router.items()
                    if n != "cpu_s")  # fmt: skip
        cpu = res.router.get("cpu_s") or 0.0
        out["router_stats"] = res.router
        out["router_cpu"] = {
            "cpu_s": cpu, "datagrams": grams, "us_per_datagram": 1e6 * cpu / max(grams, 1),
            "ms_per_autopilot_s": 1e3 * cpu / max(res.autopilot_s, 1e-9),
        }  # fmt: skip
    return out


def compare(episodes: int, k: float, seed: int = 0) -> dict[str, Any]:
    """Both arms on the same entries and their paired abort comparison."""
    from harness.stats import newcombe_paired, paired_table

    arms = {"router": _arm(True, episodes, k, seed), "direct": _arm(False, episodes, k, seed)}
    ra, da = np.array(arms["router"]["aborted"]), np.array(arms["direct"]["aborted"])
    a, b, c, d = paired_table(ra, da)
    diff, lo, hi = newcombe_paired(a, b, c, d)
    return {
        "episodes": episodes,
        "k": k,
        "seed": seed,
        "policy": "fixed-rule",
        "abort_rate": {
            "router": float(ra.mean()),
            "direct": float(da.mean()),
            "diff_router_minus_direct": diff,
            "ci95": [lo, hi],
            "table": [a, b, c, d],
        },
        "arms": arms,
    }


def run() -> dict[str, Any]:
    """``make bench``: 20 episodes an arm at K = 25."""
    return compare(20, 25.0)


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--k", type=float, default=25.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)
    out = compare(args.episodes, args.k, args.seed)
    text = json.dumps(out, indent=1)
    if args.json:
        args.json.write_text(text)
    print(json.dumps({k: v for k, v in out.items() if k != "arms"}, indent=1))
    for name, arm in out["arms"].items():
        print(name, arm["lateness_s"], arm.get("router_cpu"), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
