"""Benchmark: wall-clock timing accuracy, the numbers tests no longer assert.

A test suite that must pass on a machine whose cores are busy cannot ask "within 2 % of K";
these are measured here and reported, on whatever machine runs ``make bench``:

* ``speed_factor`` — the emulator's simulated/wall ratio at K = 1, 5, 20 over a 30 s window,
  read with TIMESYNC (three single-vehicle emulators side by side; the error is against K, the
  target a quiet machine holds is 2 %).
* ``hil_pacing`` — evade's HIL simulator (``sim_bridge.px4sim``) against a lockstep fake PX4 at
  K = 0.5, 1, 4 over 30 s (error of simulated/wall against K; target 2 %).
* ``lockstep_timeout`` — steps per wall second when PX4 never answers (lockstep timeout 0.2 s:
  one step per timeout, 5 per second).

``python -m benchmarks timing`` prints the JSON.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import time

WINDOW_S = 30.0
"""Wall seconds of each accuracy window."""


def _speed_factor() -> dict:
    from tests.conformance.test_speed_factor import start_speed_runs, stop_speed_runs, timesync

    factors = (1.0, 5.0, 20.0)
    runs = start_speed_runs(factors)
    out = {}
    try:
        time.sleep(max(0.0, max(r.wall0 for r in runs.values()) + WINDOW_S - time.monotonic()))
        for k, run in runs.items():
            sim1, send, recv = timesync(run)
            wall = (send + recv) / 2 - run.wall0
            ratio = (sim1 - run.sim0_ns) * 1e-9 / wall
            out[f"K={k:g}"] = {"sim_per_wall": round(ratio, 5), "error": round(ratio / k - 1, 5),
                               "wall_s": round(wall, 2)}  # fmt: skip
    finally:
        stop_speed_runs(runs)
    return out


def _hil_pacing() -> dict:
    from tests.test_px4sim import _pacing_run

    ks = (0.5, 1.0, 4.0)
    ctx = multiprocessing.get_context("spawn")
    with concurrent.futures.ProcessPoolExecutor(max_workers=3, mp_context=ctx) as pool:
        results = list(pool.map(_pacing_run, ks, [WINDOW_S] * 3, timeout=120))
    return {f"K={r['k']:g}": {"sim_s": round(r["sim_s"], 3), "wall_s": round(r["wall_s"], 3),
                              "error": round(r["error"], 5)} for r in results}  # fmt: skip


def _lockstep_timeout() -> dict:
    from tests.test_px4sim import lockstep_timeout_run

    steps, elapsed = lockstep_timeout_run(timeout_s=0.2, seconds=5.0)
    return {"timeout_s": 0.2, "steps": steps, "wall_s": round(elapsed, 3),
            "steps_per_timeout": round(steps / (elapsed / 0.2), 3)}  # fmt: skip


def run() -> dict:
    """All three, with the machine's load average at the start (the numbers depend on it)."""
    import os

    return {
        "load_average": [round(x, 2) for x in os.getloadavg()],
        "speed_factor": _speed_factor(),
        "hil_pacing": _hil_pacing(),
        "lockstep_timeout": _lockstep_timeout(),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=2))
