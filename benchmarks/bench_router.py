"""Benchmark: the link router (signing on) against MAVSDK's own UDP socket, paired.

The same seed gives both arms the same entries (episode k starts from the k-th draw of the run's
entry stream, ``harness.flight.fly.draw_entries``), so each entry is flown once through the router
and once directly. Reported: the abort rate of each arm and their paired difference (router −
direct, Newcombe's paired 95 % interval), mean and p99 decision lateness in autopilot seconds,
and the router process's CPU seconds per datagram and per autopilot second.

``python -m benchmarks.bench_router [--episodes N] [--k K] [--json PATH] [--px4]``; ``run()`` is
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


def _px4_config(router: bool, k: float, seed: int) -> Any:
    """configs/px4_sitl.yaml on the first free PX4 instance pair (i, i + 1): offboard API on
    UDP 14540 + i, MAV_SYS_ID i + 1 (PX4's ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink and
    rcS), at K = ``k``, the router on or off. PX4 v1.16 has no MAVLink signing: the router arm is
    its partner latch and foreign-frame filter only."""
    from common.ports import API_PORT
    from harness.config import load_config, with_overrides
    from harness.experiments.ladder import free_px4_instances

    i = free_px4_instances()
    return with_overrides(load_config("configs/px4_sitl.yaml"), {
        "seed": seed, "link.router": router, "link.speed_factor": k, "link.max_aborts": 1000,
        "link.f.url": f"udpin://127.0.0.1:{API_PORT + i}", "link.f.sysid": i + 1,
        "link.e.url": f"udpin://127.0.0.1:{API_PORT + i + 1}", "link.e.sysid": i + 2,
    })  # fmt: skip


def _arm(router: bool, episodes: int, k: float, seed: int, px4: bool = False) -> dict[str, Any]:
    from harness.config import with_overrides
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles, px4_sitl_vehicles
    from harness.flight.result import summary
    from harness.runs.store import RunStore
    from tests.emulated_config import emulated_evade_config

    if px4:
        cfg = _px4_config(router, k, seed)
        autopilots: Any = px4_sitl_vehicles(cfg)
    else:
        cfg = emulated_evade_config(speed_factor=k, connect_timeout=30.0, router=router,
                                    max_aborts=1000)  # fmt: skip
        cfg = with_overrides(cfg, {"seed": seed})

        def autopilots(d: Path) -> Any:
            return emulated_vehicles(cfg, run_dir=d, sign=router)

    with tempfile.TemporaryDirectory() as tmp, RunStore(Path(tmp) / "s.sqlite") as store:
        t0 = time.monotonic()
        res = asyncio.run(fly(
            cfg, policy="fixed-rule", episodes=episodes, store=store, autopilots=autopilots,
        ))  # fmt: skip
        wall = time.monotonic() - t0
        s = summary(res)
    late = np.array([x for ep in res.episodes for x in ep.decision_lateness] or [0.0])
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
        "lateness_all": late.tolist(),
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


def compare(
    episodes: int, k: float, seed: int = 0, chunk: int = 10, px4: bool = False
) -> dict[str, Any]:
    """Both arms on the same entries and their paired abort comparison. The arms alternate
    chunk by chunk (chunk j: seed ``seed + j``, ``chunk`` episodes, router then direct), so a
    change of the machine's load during the run falls on both alike. ``px4``: two real PX4 SITL
    instances flying evade's JSBSim aircraft (``fly --start-px4``) instead of the emulator."""
    from harness.report.stats import newcombe_paired, paired_table

    chunks: list[dict[str, Any]] = []
    for j in range(max(1, episodes // chunk)):
        chunks.append({"seed": seed + j, "router": _arm(True, chunk, k, seed + j, px4),
                       "direct": _arm(False, chunk, k, seed + j, px4)})  # fmt: skip
        print(
            f"chunk {j}: router {sum(chunks[-1]['router']['aborted'])} aborted, direct "
            f"{sum(chunks[-1]['direct']['aborted'])} aborted",
            file=sys.stderr,
            flush=True,
        )
    ra = np.concatenate([c["router"]["aborted"] for c in chunks]).astype(bool)
    da = np.concatenate([c["direct"]["aborted"] for c in chunks]).astype(bool)
    a, b, c, d = paired_table(ra, da)
    diff, lo, hi = newcombe_paired(a, b, c, d)

    def lateness(arm: str) -> dict[str, float]:
        late = np.concatenate([c[arm]["lateness_all"] for c in chunks])
        return {"mean": float(late.mean()), "p99": float(np.percentile(late, 99)),
                "max": float(late.max()), "decisions": int(late.size)}  # fmt: skip

    cpu = sum(c["router"]["router_cpu"]["cpu_s"] for c in chunks)
    grams = sum(c["router"]["router_cpu"]["datagrams"] for c in chunks)
    ap = sum(c["router"]["autopilot_s"] for c in chunks)
    return {
        "episodes": len(ra), "k": k, "seeds": [c["seed"] for c in chunks], "policy": "fixed-rule",
        "autopilot": "px4_sitl v1.16 (JSBSim HIL)" if px4 else "emulated",
        "abort_rate": {"router": float(ra.mean()), "direct": float(da.mean()),
                       "diff_router_minus_direct": diff, "ci95": [lo, hi],
                       "table_aborted": [a, b, c, d]},
        "lateness_s": {"router": lateness("router"), "direct": lateness("direct")},
        "router_cpu": {"cpu_s": cpu, "datagrams": grams, "us_per_datagram": 1e6 * cpu / grams,
                       "ms_per_autopilot_s": 1e3 * cpu / ap},
        "chunks": chunks,
    }  # fmt: skip


def run() -> dict[str, Any]:
    """``make bench``: 20 episodes an arm at K = 25 (the chunks' details left out)."""
    out = compare(20, 25.0)
    out.pop("chunks")
    return out


def main(argv: list[str]) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--k", type=float, default=25.0)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", type=Path)
    p.add_argument("--chunk", type=int, default=10, help="episodes per arm and chunk")
    p.add_argument("--px4", action="store_true", help="real PX4 SITL (fly --start-px4)")
    args = p.parse_args(argv)
    out = compare(args.episodes, args.k, args.seed, args.chunk, args.px4)
    text = json.dumps(out, indent=1)
    if args.json:
        args.json.write_text(text)
    print(json.dumps({k: v for k, v in out.items() if k != "chunks"}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
