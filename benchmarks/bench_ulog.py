"""Benchmark: what the emulator's flight log costs per physics step.

One emulated vehicle (kinematic, loitering after a takeoff) is stepped directly, without
sockets (its links are not opened, so telemetry is built but not sent), for ``STEPS`` steps of
dt = 0.01 s, alternately without a log directory and with one (a ULog written, buffered), over
``ROUNDS`` rounds; reported: CPU µs per step (process time, so other load on the machine does
not count) of each (best and median of the rounds), the
difference, and the ULog's bytes per simulated second.

``python -m benchmarks ulog`` prints the JSON; ``run()`` returns it.
"""

from __future__ import annotations

import json
import statistics
import tempfile
import time
from pathlib import Path

from common.px4_modes import FlightMode
from sim_bridge.px4emu.vehicle_config import VehicleConfig
from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

STEPS = 6_000
"""Steps per measurement (60 s of simulation time)."""
ROUNDS = 5


def _airborne(log_dir: str | None) -> EmulatedVehicle:
    v = EmulatedVehicle(VehicleConfig(log_dir=log_dir))
    v.commander.try_arm()
    v.commander.try_set_mode(FlightMode.AUTO_TAKEOFF)
    for _ in range(1_000):  # climb-out, then loiter
        v._step(v.clock.dt)
    return v


def _per_step_us(log_dir: str | None) -> tuple[float, int]:
    v = _airborne(log_dir)
    dt = v.clock.dt
    t0 = time.process_time()  # CPU time: the machine is shared
    for _ in range(STEPS):
        v._step(dt)
    elapsed = time.process_time() - t0
    size = 0
    logger = v.recorder.logger
    if logger is not None:
        path = logger.path
        v.recorder.stop()
        size = path.stat().st_size if path is not None else 0
    return elapsed / STEPS * 1e6, size


def run() -> dict:
    """The numbers (see the module docstring)."""
    off, on, sizes = [], [], []
    with tempfile.TemporaryDirectory() as d:
        for k in range(ROUNDS):
            off.append(_per_step_us(None)[0])
            us, size = _per_step_us(str(Path(d) / str(k)))
            on.append(us)
            sizes.append(size)
    sim_s = (STEPS + 1_000) * 0.01
    return {
        "steps": STEPS, "rounds": ROUNDS,
        "us_per_step_without_log": {"best": round(min(off), 2),
                                    "median": round(statistics.median(off), 2)},
        "us_per_step_with_log": {"best": round(min(on), 2),
                                 "median": round(statistics.median(on), 2)},
        "log_cost_us_per_step_best": round(min(on) - min(off), 2),
        "ulog_bytes_per_sim_s": round(statistics.median(sizes) / sim_s),
    }  # fmt: skip


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
