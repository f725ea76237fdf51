"""What the ground station's telemetry intake alone costs: MAVSDK links to two emulated vehicles
loitering at K, no episode, no setpoints, no link router (issue 29 item 2).

``python -m benchmarks.gs_telemetry_cost [--ks 1 10 100] [--reps 2] [--seconds 6] [--json PATH]``

For each K: one emulator process with f and e airborne (``python -m sim_bridge``, the GCS link at
wall rates), this process opens two :class:`groundstation.vehicle_link.VehicleLink` (MAVSDK
straight on the vehicles' UDP ports), sets the picture's rates as an episode does
(``set_rates(10)``: the streams of the wire, PX4's rates per autopilot s) and, after 2 wall s,
measures its own CPU (``time.process_time``: every thread, MAVSDK's native ones included) over
``seconds`` wall s, with the telemetry updates the links' inboxes ran and the loop wake-ups that
took. Per wall s, per autopilot s and per update. The host probe (:mod:`benchmarks.host_speed`)
and the load are beside each row.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

from benchmarks.results_file import write_results

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "docs" / "results" / "gs_telemetry_cost.json"


async def _measure(base: int, k: float, seconds: float) -> dict[str, Any]:
    from common.geodesy import GeoOrigin
    from groundstation.link_types import LinkSettings
    from groundstation.vehicle_link import VehicleLink

    links = [
        VehicleLink(
            LinkSettings(name=n, url=f"udpin://127.0.0.1:{base + i}", sysid=i + 1), GeoOrigin()
        )
        for i, n in enumerate(("f", "e"))
    ]
    try:
        for link in links:
            await link.connect()
            await link.set_rates(10.0)
        await asyncio.sleep(2.0)
        u0 = sum(link._inbox.updates for link in links)
        k0 = sum(link._inbox.wakeups for link in links)
        c0, w0 = time.process_time(), time.monotonic()
        await asyncio.sleep(seconds)
        cpu, wall = time.process_time() - c0, time.monotonic() - w0
        updates = sum(link._inbox.updates for link in links) - u0
        wakeups = sum(link._inbox.wakeups for link in links) - k0
    finally:
        for link in links:
            await link.close()
    return {
        "k": k,
        "cpu_ms_per_wall_s": round(1e3 * cpu / wall, 1),
        "cpu_ms_per_autopilot_s": round(1e3 * cpu / (wall * k), 2),
        "updates_per_autopilot_s": round(updates / (wall * k), 1),
        "updates_per_wakeup": round(updates / wakeups, 2) if wakeups else None,
        "cpu_us_per_update": round(1e6 * cpu / updates, 1) if updates else None,
    }


def row(k: float, seconds: float) -> dict[str, Any]:
    """One measurement at K = ``k``."""
    from benchmarks.host_speed import probe_ms
    from common.ports import free_port_base
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.emulator import with_ports

    probe, load0 = probe_ms(), round(os.getloadavg()[0], 2)
    base = free_port_base()
    emu = EmulatorConfig(vehicles=2, speed_factor=k, airborne=True, gcs_streams="wall")
    with EmulatorProcess(with_ports(emu, base), timeout=60.0):
        out = asyncio.run(_measure(base, k, seconds))
    return {**out, "host_probe_ms": probe, "load": [load0, round(os.getloadavg()[0], 2)],
            "measured": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.gs_telemetry_cost", description=__doc__)
    p.add_argument("--ks", type=float, nargs="+", default=[1.0, 10.0, 100.0])
    p.add_argument("--reps", type=int, default=2)
    p.add_argument("--seconds", type=float, default=6.0)
    p.add_argument("--json", type=Path, default=RESULTS)
    a = p.parse_args(argv)
    if a.reps < 1 or a.seconds <= 0 or any(not k > 0 for k in a.ks):
        print("error: --reps >= 1, --seconds > 0, every K > 0", file=sys.stderr)
        return 2
    rows = []
    for _ in range(a.reps):
        for k in a.ks:
            rows.append(row(k, a.seconds))
            print(json.dumps(rows[-1]), flush=True)
    command = (f"python -m benchmarks.gs_telemetry_cost --ks {' '.join(f'{k:g}' for k in a.ks)} "
               f"--reps {a.reps} --seconds {a.seconds:g}")  # fmt: skip
    write_results(a.json, command, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
