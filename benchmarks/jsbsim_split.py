"""Where the JSBSim world loop's CPU goes, per FDM step: the FDM, the resets, the rest.

:func:`split` runs the world loop (:class:`harness.inprocess.batch.WorldRunner`, two JSBSim
UAVs, the to-goal policy, as :func:`benchmarks.bench_jsbsim.world_steps_per_s`) once while
recording every reset's arguments and every control step's attitude setpoint, then replays
exactly those into fresh vehicles, three ways (the world loop's own CPU is that of the same
episodes flown again, not recorded, interleaved with their replays episode by episode):

* the FDM alone: the three setpoint writes and the frames' ``fdm.run()`` calls, no reset
  timed (what the FDM with its FCS inner loops costs on the world's own trajectories);
* plus the envelope check and state read (:meth:`JSBSimVehicle._check`) after every step;
* plus every episode's reset (new ``FGFDMExec``, model load, RunIC).

The differences are the parts' costs, in µs of CPU per FDM step (``time.process_time``); the
world loop's total minus the replay with resets and check is everything else in Python (the
guidance law, the world loop, endings, the decisions, the policy). A replay's frames are the
world's (its setpoints give the same flights: a fresh vehicle, the same seed stream state).
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from sim_bridge.dynamics import JSBSimVehicle

_DEG = np.pi / 180.0


def _record(episodes: int, seed: int) -> tuple[list[tuple[dict[str, Any], list]], float, int]:
    """One world run with its resets and setpoints recorded; (log, CPU s, FDM frames)."""
    from harness.config import load_config, with_overrides
    from harness.inprocess.batch import WorldRunner
    from harness.inprocess.world import spawn_streams

    cfg = with_overrides(load_config(None), {"dynamics.model": "jsbsim"})
    runner = WorldRunner(cfg, spawn_streams(seed, 1))
    log: list[tuple[dict[str, Any], list]] = []
    for v in [runner.world.f, *runner.world.enemies]:
        reset, hold = v.reset, v._hold  # type: ignore[attr-defined]
        mine: list[list] = [[]]  # this vehicle's current episode's setpoints

        def rec_reset(*, _reset=reset, _mine=mine, **kw: Any) -> None:
            state = kw["rng"].bit_generator.state
            _reset(**kw)
            _mine[0] = []
            log.append(({**{k: kw[k] for k in kw if k != "rng"}, "rng_state": state}, _mine[0]))

        def rec_hold(roll, pitch, thrust, sp, dt, _hold=hold, _mine=mine) -> None:
            _mine[0].append((roll, pitch, thrust, dt))
            _hold(roll, pitch, thrust, sp, dt)

        v.reset, v._hold = rec_reset, rec_hold  # type: ignore[method-assign,attr-defined]
    t0 = time.process_time()
    res = runner.batch(episodes, "to-goal", None, False)
    cpu = time.process_time() - t0
    frames = round(2.0 * float(res.sim_time.sum()) * cfg.dynamics.jsbsim.fdm_rate)
    return log, cpu, frames


def _replay(log: list, *, resets: bool, check: bool) -> tuple[float, int]:
    """CPU s and FDM frames of the recorded setpoints flown again."""
    v = JSBSimVehicle()
    cpu, frames = 0.0, 0
    for kw, sps in log:
        rng = np.random.default_rng()
        rng.bit_generator.state = kw["rng_state"]
        args = {k: kw[k] for k in ("x", "y", "height", "speed", "heading")}
        t0 = time.process_time()
        v.reset(**args, rng=rng)
        if not resets:
            cpu -= time.process_time() - t0
        set_roll, set_pitch, set_thrust = v._sp
        run, chk = v._run, v._check
        for roll, pitch, thrust, dt in sps:
            set_roll(roll * _DEG)
            set_pitch(pitch * _DEG)
            set_thrust(thrust)
            n = round(dt * v.fdm_rate_hz)
            for _ in range(n):
                run()
            frames += n
            if check:
                chk()
        cpu += time.process_time() - t0
    return cpu, frames


def split(episodes: int = 5, seed: int = 0) -> dict[str, float]:
    """µs of CPU per FDM step of the world loop, by part (module docstring).

    Interleaved episode by episode (a machine's load moves CPU time per unit of work by up to
    2x within a minute): world episode k, then its recorded vehicles replayed the three ways.
    """
    from harness.config import load_config, with_overrides
    from harness.inprocess.batch import WorldRunner
    from harness.inprocess.world import spawn_streams

    log, _, recorded_frames = _record(episodes, seed)
    per_episode = len(log) // episodes  # f and every enemy reset at each episode's start
    cfg = with_overrides(load_config(None), {"dynamics.model": "jsbsim"})
    runner = WorldRunner(cfg, spawn_streams(seed, 1))
    world_cpu = fdm_cpu = chk_cpu = all_cpu = 0.0
    frames = sim = 0
    for k in range(episodes):
        t0 = time.process_time()
        res = runner.batch(1, "to-goal", None, False)  # the streams go on: the same episodes
        world_cpu += time.process_time() - t0
        sim += float(res.sim_time.sum())
        part = log[k * per_episode : (k + 1) * per_episode]
        cpu, n = _replay(part, resets=False, check=False)
        fdm_cpu, frames = fdm_cpu + cpu, frames + n
        chk_cpu += _replay(part, resets=False, check=True)[0]
        all_cpu += _replay(part, resets=True, check=True)[0]
    assert frames == recorded_frames == round(2.0 * sim * cfg.dynamics.jsbsim.fdm_rate)
    us = 1e6 / frames
    return {
        "frames": frames,
        "world_frames": recorded_frames,
        "world_us_per_fdm_step": round(world_cpu * us, 3),
        "fdm_us_per_fdm_step": round(fdm_cpu * us, 3),
        "check_us_per_fdm_step": round((chk_cpu - fdm_cpu) * us, 3),
        "reset_us_per_fdm_step": round((all_cpu - chk_cpu) * us, 3),
        "rest_python_us_per_fdm_step": round((world_cpu - all_cpu) * us, 3),
    }
