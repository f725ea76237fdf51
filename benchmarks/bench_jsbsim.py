"""Benchmark of the JSBSim path: bare FDM steps/s, steps/s with the Python autopilot in the
loop, memory per vehicle, and the wall time of the paper's training run (14,362 episodes of
~30 s simulated flight) on ``--dynamics jsbsim``.

``run()`` returns the numbers as a dict and prints them; ``python -m benchmarks.bench_jsbsim``.
All timings are single-process, single-core wall time on whatever machine runs it.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np

from agent.interfaces import AttitudeSetpoint
from sim_bridge.dynamics import JSBSimVehicle, steady_thrust_for_speed
from sim_bridge.navigation import HoldController

EPISODES = 14_362
EPISODE_SECONDS = 30.0
DECISION_DT = 0.1


def _rss_kib() -> int:
    with open(f"/proc/{os.getpid()}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def bare_steps_per_s(seconds: float = 30.0, fdm_rate_hz: float = 100.0) -> float:
    """JSBSim ``run()`` alone, fixed controls, ``seconds`` of simulated flight."""
    v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz)
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    fdm = v._fdm
    fdm["fcs/throttle-cmd-norm"] = 0.5
    n = round(seconds * fdm_rate_hz)
    t0 = time.perf_counter()
    for _ in range(n):
        fdm.run()
    return n / (time.perf_counter() - t0)


def loop_steps_per_s(seconds: float = 30.0, fdm_rate_hz: float = 100.0) -> tuple[float, float]:
    """Full in-process loop: HoldController every 0.1 s, PX4-like autopilot every FDM step.

    Returns (FDM steps/s, wall seconds per episode of ``seconds`` incl. the reset).
    """
    v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz)
    hold = HoldController()
    t0 = time.perf_counter()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    hold.reset()
    for i in range(round(seconds / DECISION_DT)):
        heading = 30.0 * ((i // 50) % 2)  # a turn every 5 s, as an agent would command
        s = v.state()
        v.step(
            hold.update(s, speed=15.0, heading=heading, height=100.0, dt=DECISION_DT), DECISION_DT
        )
    wall = time.perf_counter() - t0
    return seconds * fdm_rate_hz / wall, wall


def reset_ms(n: int = 50) -> float:
    """Cost of one episode reset (new FGFDMExec, model load, run_ic), ms."""
    v = JSBSimVehicle()
    rng = np.random.default_rng(0)
    t0 = time.perf_counter()
    for _ in range(n):
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=rng)
    return (time.perf_counter() - t0) / n * 1000.0


def memory_per_vehicle_kib(n: int = 40) -> float:
    """RSS growth per live vehicle (FGFDMExec + Python wrapper), KiB."""
    before = _rss_kib()
    keep = []
    for _ in range(n):
        v = JSBSimVehicle()
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
        v.step(AttitudeSetpoint(0.0, 2.0, 0.0, 0.5), 0.1)
        keep.append(v)
    return (_rss_kib() - before) / n


def thrust_table(speeds: tuple[float, ...] = (10, 12, 14, 15, 16, 18, 20)) -> dict[float, float]:
    """Re-measure the level-flight thrust for each airspeed (30 s settle, 10 s mean)."""
    out = {}
    for speed in speeds:
        v = JSBSimVehicle()
        hold = HoldController()
        v.reset(x=0.0, y=0.0, height=100.0, speed=speed, heading=0.0, rng=np.random.default_rng(0))
        samples = []
        for i in range(400):
            s = v.state()
            v.step(hold.update(s, speed=speed, heading=0.0, height=100.0, dt=0.1), 0.1)
            if i >= 300:
                samples.append(v.full_state().throttle)
        out[float(speed)] = round(float(np.mean(samples)), 3)
    return out


def run(include_thrust_table: bool = False) -> dict:
    """Measure and print everything; returns a flat dict of numbers."""
    bare = bare_steps_per_s()
    loop, episode_wall = loop_steps_per_s()
    results: dict = {
        "fdm_rate_hz": 100.0,
        "bare_steps_per_s": round(bare),
        "loop_steps_per_s": round(loop),
        "loop_fraction_of_bare": round(loop / bare, 3),
        "python_autopilot_us_per_step": round(1e6 / loop - 1e6 / bare, 1),
        "reset_ms": round(reset_ms(), 2),
        "episode_30s_wall_s": round(episode_wall, 4),
        "training_14362_episodes_wall_min_1_core": round(EPISODES * episode_wall / 60.0, 1),
        "training_14362_episodes_wall_min_2_cores": round(EPISODES * episode_wall / 120.0, 1),
        "memory_per_vehicle_kib": round(memory_per_vehicle_kib(), 1),
        "steady_thrust_15mps": steady_thrust_for_speed(15.0),
    }
    if include_thrust_table:
        results["thrust_table"] = thrust_table()
    for key, value in results.items():
        print(f"{key:45s} {value}")
    return results


if __name__ == "__main__":
    run(include_thrust_table=True)
