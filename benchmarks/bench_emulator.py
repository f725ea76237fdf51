"""Benchmark: the fastest speed factor K at which two emulated vehicles keep up.

Two variants, each over ascending K with two vehicles running in-process:

* ``sends`` — nobody consumes the telemetry. K passes if simulation time advanced K·wall
  within 2 %, the largest lag stayed under 0.1 simulated s per K, and every stream of every
  link sent its configured count for the simulated window within 5 % (± 1 message of phase).
* ``mavsdk`` — a MAVSDK client per vehicle (one ``Mavsdk`` instance each, in a separate
  process, as a ground station is) connected to the vehicle's offboard-API link, subscribed to
  position and attitude (Euler). K passes if, besides the same simulation-time criteria, every
  client-side received rate stays within 10 % of the intended rate × K. Intended rates: MAVSDK
  4.1 fills ``position`` from GLOBAL_POSITION_INT and ``attitude_euler`` from ATTITUDE (at K = 1
  it delivers 50 Hz and 100 Hz, the onboard link's rates of those two; ATTITUDE_QUATERNION does
  not add to the Euler stream).

``python benchmarks/bench_emulator.py [sends|mavsdk]`` prints the JSON; ``run()`` returns both.
"""

from __future__ import annotations

import asyncio
import json
import os
import sys
import time
from pathlib import Path

from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from sim_bridge.px4emu.telemetry import STREAMS

FACTORS = (1.0, 5.0, 10.0, 20.0, 40.0, 60.0, 80.0)
CLIENT_FACTORS = (1.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0)
WINDOW_S = 3.0
CLIENT_WINDOW_S = 5.0
WARMUP_S = 0.5
CLIENT_TIMEOUT_S = 30.0
"""Wall seconds the client process may take to connect to both vehicles."""
CLIENT_RATE_TOLERANCE = 0.10
#: MAVSDK subscription → the onboard-link stream it is filled from
CLIENT_SOURCES = {"position": "GLOBAL_POSITION_INT", "attitude_euler": "ATTITUDE"}
ROOT = Path(__file__).resolve().parents[1]


def _sim_ok(ratios: list[float], lags: list[float], k: float) -> bool:
    return all(abs(r - 1) <= 0.02 for r in ratios) and max(lags) <= 0.1 * k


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
        ok = _sim_ok(ratios, lags, k) and worst_stream <= 0.05
        return {
            "k": k,
            "sim_over_k_wall": [round(r, 4) for r in ratios],
            "max_lag_s": round(max(lags), 3),
            "worst_stream_rate_error": round(worst_stream, 4),
            "ok": ok,
        }


# -- the MAVSDK consumer (child process) ---------------------------------------------------
async def _consume(base: int, vehicles: int, window: float) -> dict:
    """Connect one MAVSDK per vehicle, subscribe, count for ``window`` wall s (the child)."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    sdks, tels, systems = [], [], []
    counts = [dict.fromkeys(CLIENT_SOURCES, 0) for _ in range(vehicles)]
    counting = asyncio.Event()
    try:
        for i in range(vehicles):
            sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
            sdks.append(sdk)
            await sdk.add_any_connection(f"udpin://127.0.0.1:{base + i}")
            system = await sdk.first_autopilot(timeout_s=CLIENT_TIMEOUT_S)
            if system is None:
                raise RuntimeError(f"no autopilot on udpin://127.0.0.1:{base + i}")
            systems.append(system)
            tels.append(TelemetryAsync(system))

        async def count(i: int, name: str) -> None:
            gen = getattr(tels[i], f"subscribe_{name}")()
            async for _ in gen:
                if counting.is_set():
                    counts[i][name] += 1

        tasks = [
            asyncio.create_task(count(i, name)) for i in range(vehicles) for name in CLIENT_SOURCES
        ]
        await asyncio.sleep(WARMUP_S)
        print("counting", flush=True)
        counting.set()
        t0 = time.monotonic()
        await asyncio.sleep(window)
        counting.clear()
        wall = time.monotonic() - t0
        print(json.dumps({"wall": wall, "counts": counts}), flush=True)  # before the teardown
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
        return {"wall": wall, "counts": counts}
    finally:
        for tel in tels:  # plugins before the Mavsdk object, or the process can abort
            tel.destroy()
        for sdk in sdks:
            sdk.destroy()


async def _measure_with_clients(k: float, base: int) -> dict:
    cfg = with_ports(EmulatorConfig(vehicles=2, speed_factor=k), base)
    async with run_vehicles(cfg) as swarm:
        vs = swarm.vehicles
        child = await asyncio.create_subprocess_exec(
            sys.executable, "-m", "benchmarks.bench_emulator", "--consume", str(base), "2",
            str(CLIENT_WINDOW_S), cwd=ROOT, stdout=asyncio.subprocess.PIPE,
            stderr=asyncio.subprocess.DEVNULL, env=dict(os.environ, PYTHONUNBUFFERED="1"),
        )  # fmt: skip
        assert child.stdout is not None
        try:
            line = await asyncio.wait_for(child.stdout.readline(), CLIENT_TIMEOUT_S)
            if line.strip() != b"counting":
                raise RuntimeError(f"client process said {line!r}")
            sim0 = [v.clock.sim_time for v in vs]
            for v in vs:
                v.clock.max_lag = 0.0
            t0 = time.monotonic()
            out = await asyncio.wait_for(child.stdout.readline(), CLIENT_WINDOW_S + 20.0)
            wall = time.monotonic() - t0
            sim = [v.clock.sim_time - s for v, s in zip(vs, sim0, strict=True)]
            lags = [v.clock.max_lag for v in vs]
        finally:
            if child.returncode is None:
                try:
                    await asyncio.wait_for(child.communicate(), 10.0)
                except TimeoutError:
                    child.kill()
                    await child.wait()
        result = json.loads(out)
    ratios = [s / wall / k for s in sim]
    rates, worst = [], 0.0
    for counts in result["counts"]:
        row = {}
        for name, stream in CLIENT_SOURCES.items():
            intended = STREAMS[stream][1] * k
            got = counts[name] / result["wall"]
            row[name] = round(got, 1)
            worst = max(worst, abs(got - intended) / intended)
        rates.append(row)
    ok = _sim_ok(ratios, lags, k) and worst <= CLIENT_RATE_TOLERANCE
    return {
        "k": k,
        "sim_over_k_wall": [round(r, 4) for r in ratios],
        "max_lag_s": round(max(lags), 3),
        "intended_hz": {n: STREAMS[s][1] * k for n, s in CLIENT_SOURCES.items()},
        "received_hz": rates,
        "worst_received_rate_error": round(worst, 4),
        "ok": ok,
    }


def run(variants: tuple[str, ...] = ("sends", "mavsdk")) -> dict:
    """Measure every K per variant; ``fastest_k`` is the largest K that passed (and all below)."""

    async def sweep(measure, factors, base0: int) -> dict:
        rows, fastest = [], None
        for i, k in enumerate(factors):
            row = await measure(k, base0 + 100 * i)
            rows.append(row)
            if not row["ok"]:
                break
            fastest = k
        load = [round(x, 2) for x in os.getloadavg()]
        return {"fastest_k": fastest, "vehicles": 2, "load_avg_1_5_15": load, "rows": rows}

    async def main() -> dict:
        out = {}
        if "sends" in variants:
            out["sends"] = await sweep(_measure, FACTORS, 35000)
            out["sends"]["window_s"] = WINDOW_S
        if "mavsdk" in variants:
            out["mavsdk"] = await sweep(_measure_with_clients, CLIENT_FACTORS, 36000)
            out["mavsdk"]["window_s"] = CLIENT_WINDOW_S
        return out

    return asyncio.run(main())


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--consume":
        asyncio.run(_consume(int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])))
    else:
        print(json.dumps(run(tuple(sys.argv[1:]) or ("sends", "mavsdk")), indent=2))
