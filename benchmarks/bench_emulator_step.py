"""The emulator's CPU per autopilot second of its physics steps, unpaced (issue 29 item 2).

``python -m benchmarks.bench_emulator_step [--steps 3000] [--blocks 4] [--json PATH]``
``python -m benchmarks.bench_emulator_step --paced K [--seconds 5] [--blocks 4]``
``python -m benchmarks.bench_emulator_step --wakeups N`` (one bare event-loop wake-up's CPU)

Two emulated vehicles in this process (one ``run_vehicles``, as ``python -m sim_bridge`` runs a
pair): f with the calm kinematic model, e with heading and speed noise, both airborne
(loitering), MAVLink 2 signing on, ULogs kept, the GCS link's streams at ``wall`` rates and the
API link's as the ground station sets them (``groundstation.vehicle_link.VehicleLink.set_rates``
at 10 Hz: ATTITUDE and GLOBAL_POSITION_INT 10 Hz, VFR_HUD 5 Hz, EXTENDED_SYS_STATE 1 Hz,
ATTITUDE_QUATERNION, LOCAL_POSITION_NED, ALTITUDE and GPS_RAW_INT off). After start, each
block calls both vehicles' physics step ``steps`` times in a tight loop (no pacing, no event
loop between steps: the per-step work alone, not the wake-ups of a paced run) and reports this
process's CPU (``time.process_time``: user + system) per simulated second of the pair, ms. The
smallest block is the least disturbed by other work on the machine; the 1-minute load is
beside it. Datagrams go to loopback ports nobody reads.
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

from pymavlink.dialects.v20 import common as mavlink

M = mavlink
API_RATES_US = {
    M.MAVLINK_MSG_ID_ATTITUDE: 1e5,
    M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 1e5,
    M.MAVLINK_MSG_ID_VFR_HUD: 2e5,
    M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 1e6,
    M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: -1,
    M.MAVLINK_MSG_ID_LOCAL_POSITION_NED: -1,
    M.MAVLINK_MSG_ID_ALTITUDE: -1,
    M.MAVLINK_MSG_ID_GPS_RAW_INT: -1,
}
"""SET_MESSAGE_INTERVAL µs per message id on the API link (-1 off), as the ground station asks."""


async def measure(steps: int, blocks: int, speed_factor: float = 25.0) -> dict[str, Any]:
    """Run the blocks (see the module docstring); ms of CPU per autopilot s of each."""
    from common.ports import free_port_base
    from common.signing import SigningKey
    from sim_bridge.kinematic import KinematicParams
    from sim_bridge.model_spec import ModelSpec
    from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports

    noisy = ModelSpec(kinematic=KinematicParams(heading_noise=1.0, speed_noise=0.3))
    with tempfile.TemporaryDirectory() as d:
        cfg = EmulatorConfig(vehicles=2, speed_factor=speed_factor, gcs_streams="wall",
                             airborne=True, start_height=80.0, log_dir=d,
                             signing_key=SigningKey(bytes(range(32))),
                             models=(ModelSpec(), noisy))  # fmt: skip
        async with run_vehicles(with_ports(cfg, free_port_base())) as swarm:
            await asyncio.sleep(0.5)
            vehicles = swarm.vehicles
            for v in vehicles:
                for msg_id, us in API_RATES_US.items():
                    v.telemetry.set_message_interval(v.links["api"], msg_id, us)
            dt = vehicles[0].clock.dt
            ms = []
            for _ in range(blocks):
                c0 = time.process_time()
                for _ in range(steps):
                    for v in vehicles:
                        v._step(dt)
                ms.append(round((time.process_time() - c0) / (steps * dt) * 1e3, 2))
            frames = sum(lk.stats.tx_frames for v in vehicles for lk in v.links.values())
    from benchmarks.host_speed import probe_ms

    return {"steps_per_block": steps, "ms_per_autopilot_s": ms, "min_ms": min(ms),
            "frames_sent": frames, "load": round(os.getloadavg()[0], 2),
            "host_probe_ms": probe_ms()}  # fmt: skip


async def measure_paced(
    speed_factor: float, seconds: float, blocks: int, vehicles: int = 2
) -> dict[str, Any]:
    """The same vehicles flying paced at K = ``speed_factor`` (their own physics loops, as in
    ``python -m sim_bridge``), ``blocks`` windows of ``seconds`` wall s: this process's CPU per
    simulated s of one vehicle (the pair's per autopilot s), the K each window achieved, and the
    physics loops' wake-ups per simulated s (summed over the vehicles)."""
    from common.ports import free_port_base
    from common.signing import SigningKey
    from sim_bridge.kinematic import KinematicParams
    from sim_bridge.model_spec import ModelSpec
    from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports

    noisy = ModelSpec(kinematic=KinematicParams(heading_noise=1.0, speed_noise=0.3))
    models = (ModelSpec(), noisy, *(ModelSpec(),) * (vehicles - 2))[:vehicles]
    with tempfile.TemporaryDirectory() as d:
        cfg = EmulatorConfig(vehicles=vehicles, speed_factor=speed_factor, gcs_streams="wall",
                             airborne=True, start_height=80.0, log_dir=d,
                             signing_key=SigningKey(bytes(range(32))), models=models)  # fmt: skip
        async with run_vehicles(with_ports(cfg, free_port_base())) as swarm:
            vs = swarm.vehicles
            for v in vs:
                for msg_id, us in API_RATES_US.items():
                    v.telemetry.set_message_interval(v.links["api"], msg_id, us)
            await asyncio.sleep(1.0)
            ms, ks = [], []
            for _ in range(blocks):
                c0, w0, s0 = time.process_time(), time.monotonic(), vs[0].clock.steps
                await asyncio.sleep(seconds)
                sim = (vs[0].clock.steps - s0) * vs[0].clock.dt
                ms.append(round((time.process_time() - c0) / sim * 1e3, 2) if sim else None)
                ks.append(round(sim / (time.monotonic() - w0), 1))
    return {"paced_k": speed_factor, "seconds_per_block": seconds, "ms_per_autopilot_s": ms,
            "k_achieved": ks, "load": round(os.getloadavg()[0], 2)}  # fmt: skip


async def measure_wakeups(n: int, delay_s: float = 1e-4) -> dict[str, Any]:
    """What one wake-up of a physics loop costs by itself: ``n`` times ``asyncio.sleep(delay_s)``
    on a loop with four bound UDP sockets (two vehicles' links), nothing else to do; CPU µs
    (``time.process_time``) and wall µs per wake-up."""
    loop = asyncio.get_running_loop()
    endpoint = loop.create_datagram_endpoint
    local = ("127.0.0.1", 0)
    transports = [(await endpoint(asyncio.DatagramProtocol, local_addr=local))[0] for _ in range(4)]
    try:
        c0, w0 = time.process_time(), time.monotonic()
        for _ in range(n):
            await asyncio.sleep(delay_s)
        cpu, wall = time.process_time() - c0, time.monotonic() - w0
    finally:
        for t in transports:
            t.close()
    return {
        "wakeups": n,
        "delay_s": delay_s,
        "cpu_us_per_wakeup": round(cpu / n * 1e6, 1),
        "wall_us_per_wakeup": round(wall / n * 1e6, 1),
        "load": round(os.getloadavg()[0], 2),
    }


def main(argv: list[str] | None = None) -> int:
    """The command line: measure, print the JSON line, optionally append it to ``--json``."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.bench_emulator_step", description=__doc__
    )
    p.add_argument("--steps", type=int, default=3000, help="physics steps per block (each vehicle)")
    p.add_argument("--blocks", type=int, default=4)
    p.add_argument("--label", default="", help="a name for the tree measured (kept in the JSON)")
    p.add_argument("--json", type=Path, default=None, help="append the result to this JSON list")
    p.add_argument(
        "--paced",
        type=float,
        default=None,
        metavar="K",
        help="fly paced at K instead (the physics loops' own pacing and wake-ups)",
    )
    p.add_argument("--seconds", type=float, default=5.0, help="wall s per block with --paced")
    p.add_argument(
        "--wakeups",
        type=int,
        default=None,
        metavar="N",
        help="instead: the CPU of N bare wake-ups of an event loop (asyncio.sleep)",
    )
    a = p.parse_args(argv)
    if a.steps < 1 or a.blocks < 1 or a.seconds <= 0 or (a.paced is not None and a.paced <= 0):
        print("error: --steps, --blocks, --seconds and --paced must be positive", file=sys.stderr)
        return 2
    if a.wakeups is not None and a.wakeups < 1:
        print("error: --wakeups must be at least 1", file=sys.stderr)
        return 2
    result = (measure_wakeups(a.wakeups) if a.wakeups is not None
              else measure(a.steps, a.blocks) if a.paced is None
              else measure_paced(a.paced, a.seconds, a.blocks))  # fmt: skip
    row = {"label": a.label, "measured": time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime()),
           **asyncio.run(result)}  # fmt: skip
    print(json.dumps(row))
    if a.json is not None:
        rows = json.loads(a.json.read_text()) if a.json.exists() else []
        a.json.write_text(json.dumps([*rows, row], indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
