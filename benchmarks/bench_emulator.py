"""Benchmark: the fastest speed factor K at which two emulated vehicles keep up.

For each K (ascending), two vehicles run in-process for ``WINDOW_S`` wall seconds. K passes
if simulation time advanced K·wall within 2 %, the largest lag stayed under 0.1 simulated s
per K, and every stream of every link sent its configured count for the simulated window
within 5 %. Returns the fastest passing K and the per-K measurements. Run:
``python benchmarks/bench_emulator.py``.
"""

from __future__ import annotations

import asyncio
import json
import time

from sim_bridge.px4emu.runner import EmulatorConfig, run_vehicles, with_ports

FACTORS = (1.0, 5.0, 10.0, 20.0, 40.0, 60.0, 80.0)
WINDOW_S = 3.0
WARMUP_S = 0.5


async def _measure(k: float, base: int) -> dict:
    cfg = with_ports(EmulatorConfig(vehicles=2, speed_factor=k), base)
    async with run_vehicles(cfg) as swarm:
        await asyncio.sleep(WARMUP_S)
        vs = swarm.vehicles
        sim0 = [v.clock.sim_time for v in vs]
        sent0 = [{n: dict(s.sent) for n, s in v.streams.items()} for v in vs]
        for v in vs:
            v.clock.max_lag = 0.0
        t0 = time.monotonic()
        await asyncio.sleep(WINDOW_S)
        wall = time.monotonic() - t0
        ratios, worst_stream, lags = [], 0.0, []
        for v, s0, c0 in zip(vs, sim0, sent0, strict=True):
            sim = v.clock.sim_time - s0
            ratios.append(sim / wall / k)
            lags.append(v.clock.max_lag)
            for name, sched in v.streams.items():
                for stream, iv in sched.interval.items():
                    if iv <= 0:
                        continue
                    expected = sim / iv
                    got = sched.sent[stream] - c0[name][stream]
                    if expected >= 5:
                        # ±1 message is phase quantisation, not a missed send
                        err = max(0.0, abs(got - expected) - 1.0) / expected
                        worst_stream = max(worst_stream, err)
        ok = (
            all(abs(r - 1) <= 0.02 for r in ratios)
            and max(lags) <= 0.1 * k
            and worst_stream <= 0.05
        )
        return {
            "k": k,
            "sim_over_k_wall": [round(r, 4) for r in ratios],
            "max_lag_s": round(max(lags), 3),
            "worst_stream_rate_error": round(worst_stream, 4),
            "ok": ok,
        }


def run() -> dict:
    """Measure every K; ``fastest_k`` is the largest K that passed (all smaller ones too)."""

    async def main() -> dict:
        rows, fastest = [], None
        for i, k in enumerate(FACTORS):
            row = await _measure(k, 35000 + 100 * i)
            rows.append(row)
            if not row["ok"]:
                break
            fastest = k
        return {"fastest_k": fastest, "window_s": WINDOW_S, "vehicles": 2, "rows": rows}

    return asyncio.run(main())


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
