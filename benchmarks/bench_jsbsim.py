"""Benchmark of the JSBSim path: bare FDM steps/s, full-loop steps/s with each inner-loop option
(PX4-like loops as JSBSim FCS components or in Python), memory per vehicle, and the wall time of
the paper's training run (14,362 episodes on ``--dynamics jsbsim``), measured on a shorter run
and extrapolated.

``run()`` returns the numbers as a dict and prints them; ``python -m benchmarks.bench_jsbsim``.
Timings are CPU seconds of this one process (``time.process_time``), so other jobs on a shared
machine inflate them less than wall time would; the training run also reports wall time.
"""

from __future__ import annotations

import os
import resource
import time

import numpy as np

from common.types import AttitudeSetpoint
from sim_bridge.dynamics import FDM_RATE_HZ, JSBSimVehicle, steady_thrust_for_speed
from sim_bridge.navigation import HoldController, wrap180

EPISODES = 14_362
DECISION_DT = 0.1
INNER_LOOPS = ("jsbsim", "python")


def _rss_kib() -> int:
    with open(f"/proc/{os.getpid()}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss


def _vehicle(inner_loops: str = "jsbsim", fdm_rate_hz: float = FDM_RATE_HZ) -> JSBSimVehicle:
    v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz, inner_loops=inner_loops)  # type: ignore[arg-type]
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    return v


def bare_steps_per_s(
    seconds: float = 30.0, fdm_rate_hz: float = FDM_RATE_HZ, *, fcs_inner_loops: bool = False
) -> float:
    """``fdm.run()`` alone, ``seconds`` of simulated flight, no Python in the loop.

    ``fcs_inner_loops=False``: the model alone, fixed trim surfaces and throttle (the FCS inner
    loops disengaged, so their channel does not run). ``True``: the FCS inner loops engaged on a
    fixed attitude setpoint, i.e. what one step of the ``"jsbsim"`` option costs in C++.
    """
    v = _vehicle("jsbsim" if fcs_inner_loops else "python", fdm_rate_hz)
    fdm = v._fdm
    if fcs_inner_loops:
        v.step(AttitudeSetpoint(0.0, 2.0, 0.0, steady_thrust_for_speed(15.0)), 1.0 / fdm_rate_hz)
    else:
        fdm["fcs/throttle-cmd-norm"] = steady_thrust_for_speed(15.0)
        fdm["fcs/elevator-cmd-norm"] = -0.18
    run = fdm.run
    n = round(seconds * fdm_rate_hz)
    t0 = time.process_time()
    for _ in range(n):
        run()
    return n / (time.process_time() - t0)


def loop_steps_per_s(
    inner_loops: str = "jsbsim", seconds: float = 30.0, fdm_rate_hz: float = FDM_RATE_HZ
) -> tuple[float, float]:
    """One vehicle, HoldController every 0.1 s, inner loops on every FDM step (a 30 s episode).

    Returns (FDM steps/s without the reset, CPU seconds per episode of ``seconds`` including
    the reset).
    """
    v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz, inner_loops=inner_loops)  # type: ignore[arg-type]
    hold = HoldController()
    t_reset = time.process_time()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    hold.reset()
    t0 = time.process_time()
    for i in range(round(seconds / DECISION_DT)):
        heading = 30.0 * ((i // 50) % 2)  # a turn every 5 s, as an agent would command
        s = v.state()
        v.step(
            hold.update(s, speed=15.0, heading=heading, height=100.0, dt=DECISION_DT), DECISION_DT
        )
    t1 = time.process_time()
    return seconds * fdm_rate_hz / (t1 - t0), t1 - t_reset


def world_steps_per_s(inner_loops: str = "jsbsim", episodes: int = 20) -> float:
    """The harness loop (World.fly: guidance, two JSBSim UAVs, endings, the to-goal policy):
    FDM steps of both UAVs per CPU second, resets included."""
    from harness.config import load_config, with_overrides
    from harness.inprocess.batch import WorldRunner
    from harness.inprocess.world import spawn_streams

    cfg = with_overrides(load_config(None), {"dynamics.model": "jsbsim"})
    runner = WorldRunner(cfg, spawn_streams(0, 1))
    for veh in (runner.world.f, runner.world.e):
        veh.inner_loops = inner_loops  # type: ignore[attr-defined]
    t0 = time.process_time()
    res = runner.batch(episodes, "to-goal", None, False)
    cpu = time.process_time() - t0
    return 2.0 * float(res.sim_time.sum()) * cfg.dynamics.jsbsim.fdm_rate / cpu


def reset_ms(n: int = 50, inner_loops: str = "jsbsim") -> float:
    """CPU cost of one episode reset (new FGFDMExec, model load, run_ic), ms."""
    v = JSBSimVehicle(inner_loops=inner_loops)  # type: ignore[arg-type]
    rng = np.random.default_rng(0)
    t0 = time.process_time()
    for _ in range(n):
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=rng)
    return (time.process_time() - t0) / n * 1000.0


def memory_per_vehicle_kib(n: int = 40) -> float:
    """RSS growth per live vehicle (FGFDMExec + Python wrapper), KiB."""
    before = _rss_kib()
    keep = []
    for _ in range(n):
        v = _vehicle()
        v.step(AttitudeSetpoint(0.0, 2.0, 0.0, 0.5), 0.1)
        keep.append(v)
    return (_rss_kib() - before) / n


def training_wall(episodes: int = 300, seed: int = 0) -> dict[str, float]:
    """A measured Sarsa training run on ``--dynamics jsbsim`` and two extrapolations to 14,362.

    * per episode: ``14,362 x`` the measured seconds per episode (early episodes are shorter
      than late ones, so this underestimates);
    * per simulated second: ``14,362 x`` the measured per-episode overhead plus the measured
      seconds per simulated second ``x`` the simulated time of the kinematic model's full
      training run for the same seed (its episodes grow from ~16 s to ~23 s as f learns).
    """
    from harness.config import load_config, with_overrides
    from harness.experiments.compare import train, warm_up

    base = load_config(None)
    warm_up(base)
    _, kin = train(base, seed)
    cfg = with_overrides(base, {"dynamics.model": "jsbsim"})
    t0, c0 = time.perf_counter(), time.process_time()
    _, res = train(cfg, seed, episodes=episodes)
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    sim = float(res.sim_time.sum())
    reset_s = 2.0 * reset_ms(20) / 1000.0  # f and e
    per_sim_s = max(cpu - episodes * reset_s, 1e-9) / sim
    kin_sim = float(kin.sim_time[:EPISODES].sum())
    return {
        "train_episodes_measured": episodes,
        "train_measured_wall_s": round(wall, 1),
        "train_measured_cpu_s": round(cpu, 1),
        "train_measured_mean_sim_s": round(sim / episodes, 1),
        "train_14362_min_per_episode_extrapolation": round(EPISODES * cpu / episodes / 60.0, 1),
        "train_measured_reset_ms_per_vehicle": round(reset_s * 500.0, 2),
        "train_measured_cpu_per_sim_s_ms": round(per_sim_s * 1000.0, 2),
        "kinematic_14362_mean_sim_s": round(kin_sim / EPISODES, 1),
        "train_14362_min_per_sim_second_extrapolation": round(
            (EPISODES * reset_s + per_sim_s * kin_sim) / 60.0, 1
        ),
    }


def step_responses(
    inner_loops: str = "jsbsim", fdm_rate_hz: float = FDM_RATE_HZ
) -> dict[str, float]:
    """Settling times (s) and peak height errors (m) of the issue's steps under HoldController.

    Settle 2 s at 15 m/s, heading 0, 100 m; then step heading 5 deg (band 0.5 deg), heading
    90 deg (0.5 deg), speed 15 -> 20 m/s (0.3 m/s). Same procedure as the tests.
    """
    out: dict[str, float] = {}
    for name, speed1, heading1, seconds, tol in (
        ("heading_5deg", 15.0, 5.0, 12.0, 0.5),
        ("heading_90deg", 15.0, 90.0, 16.0, 0.5),
        ("speed_15_20", 20.0, 0.0, 20.0, 0.3),
    ):
        v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz, inner_loops=inner_loops)  # type: ignore[arg-type]
        hold = HoldController()
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
        for _ in range(20):
            v.step(hold.update(v.state(), speed=15.0, heading=0.0, height=100.0, dt=0.1), 0.1)
        t0 = v.state().time
        rows = []
        for _ in range(round(seconds / 0.1)):
            s = v.state()
            v.step(hold.update(s, speed=speed1, heading=heading1, height=100.0, dt=0.1), 0.1)
            s = v.state()
            err = wrap180(s.heading - heading1) if name != "speed_15_20" else s.speed - speed1
            rows.append((s.time - t0, err, s.height - 100.0))
        r = np.array(rows)
        outside = np.nonzero(np.abs(r[:, 1]) > tol)[0]
        settle = 0.0 if len(outside) == 0 else float(r[min(outside[-1] + 1, len(r) - 1), 0])
        out[f"{name}_settle_s"] = round(settle, 1)
        out[f"{name}_max_height_err_m"] = round(float(np.abs(r[:, 2]).max()), 2)
        out[f"{name}_final_err"] = round(float(r[-1, 1]), 3)
    return out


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


TRAJECTORY_RATES = (40.0, 50.0, 60.0, 120.0, 200.0)
REFERENCE_RATE_HZ = 100.0
"""The FDM rate the model was flown and validated at before 50 Hz became the default."""
CONVERGED_RATE_HZ = 1000.0
"""A rate high enough to stand for the continuous-time model (halving dt again moves < 0.1 deg)."""


def trajectory_check(
    rates: tuple[float, ...] = TRAJECTORY_RATES,
    reference: float = REFERENCE_RATE_HZ,
    converged: float = CONVERGED_RATE_HZ,
    inner_loops: str = "jsbsim",
) -> dict[str, dict[str, float]]:
    """Largest deviations of each step manoeuvre (:mod:`sim_bridge.rate_check`) at each rate
    from the ``reference`` rate, and of every rate (the reference included) from ``converged``.

    Keys ``"<manoeuvre> <rate> vs <reference>"`` and ``"<manoeuvre> <rate> vs <converged>"``,
    values :func:`sim_bridge.rate_check.deviation` (deg, m/s, m).
    """
    from sim_bridge.rate_check import MANOEUVRES, deviation, step_trajectory

    out: dict[str, dict[str, float]] = {}
    for m in MANOEUVRES:
        ref = step_trajectory(m, reference, inner_loops)
        conv = step_trajectory(m, converged, inner_loops)
        out[f"{m} {reference:g} vs {converged:g}"] = deviation(ref, conv)
        for rate in rates:
            run = step_trajectory(m, rate, inner_loops)
            out[f"{m} {rate:g} vs {reference:g}"] = deviation(run, ref)
            out[f"{m} {rate:g} vs {converged:g}"] = deviation(run, conv)
    return out


def print_trajectory_check(result: dict[str, dict[str, float]]) -> None:
    """The result of :func:`trajectory_check` as a markdown table."""
    print("| manoeuvre | rate Hz vs Hz | roll deg | pitch deg | airspeed m/s | position m "
          "| height m | course deg |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    for key, d in result.items():
        m, rest = key.split(" ", 1)
        print(f"| {m} | {rest} | {d['roll_deg']:.2f} | {d['pitch_deg']:.2f} | "
              f"{d['airspeed_mps']:.3f} | {d['position_m']:.2f} | {d['height_m']:.3f} | "
              f"{d['course_deg']:.2f} |")  # fmt: skip


def train_full(
    episodes: int = EPISODES, seed: int = 0, extra: tuple[str, ...] = (), keep: str | None = None
) -> dict:
    """The paper's training run on JSBSim as `evade train` runs it, in a child process.

    ``python -m harness.cli train --dynamics jsbsim --seed S --episodes N`` into a temporary
    store; returns its wall time, its CPU time (user + system of the child, from
    ``getrusage(RUSAGE_CHILDREN)``) and the 1-minute load average before and after (other jobs
    on a shared machine slow the wall time down; the CPU time much less). ``keep``: a folder
    for the store and the weights (``w.npz``, for ``evade evaluate --weights``) instead of a
    temporary one.
    """
    import contextlib
    import subprocess
    import sys
    import tempfile

    if keep:
        os.makedirs(keep, exist_ok=True)
    with contextlib.nullcontext(keep) if keep else tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "harness.cli", "train", "--dynamics", "jsbsim",
               "--seed", str(seed), "--episodes", str(episodes), "--store", f"{tmp}/s.sqlite",
               "--out", f"{tmp}/w.npz", *extra]  # fmt: skip
        load0 = os.getloadavg()[0]
        r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    return {
        "train_full_episodes": episodes,
        "train_full_wall_s": round(wall, 1),
        "train_full_cpu_s": round(cpu, 1),
        "train_full_episodes_per_cpu_s": round(episodes / cpu, 2),
        "train_full_load_before": round(load0, 2),
        "train_full_load_after": round(os.getloadavg()[0], 2),
    }


def train_slice(
    rates: tuple[float, ...] = (REFERENCE_RATE_HZ, FDM_RATE_HZ),
    episodes: int = 100,
    checkpoint: str | None = None,
    rounds: int = 2,
    seed: int = 0,
) -> dict[str, float]:
    """CPU seconds of the same ``episodes`` Sarsa learning episodes at each FDM rate, in this
    process, rounds interleaved (best of ``rounds``), from zero weights or from a training
    ``checkpoint`` (``runs/<run-id>/checkpoint_*.npz``: its weights and generator states, so
    every rate starts from the same policy and entries). Per episode, per simulated second.
    """
    from harness.config import load_config, with_overrides
    from harness.inprocess.batch import run_episodes
    from harness.inprocess.checkpoint import read_checkpoint, restore
    from harness.inprocess.components import make_learner
    from harness.inprocess.world import TRAIN, spawn_streams

    base = with_overrides(load_config(None), {"dynamics.model": "jsbsim"})
    ckpt = read_checkpoint(checkpoint) if checkpoint else None
    best: dict[float, tuple[float, float]] = {}
    for _ in range(rounds):
        for rate in rates:
            cfg = with_overrides(base, {"dynamics.jsbsim.fdm_rate": rate})
            learner = make_learner(cfg)
            streams = spawn_streams(seed, TRAIN)
            if ckpt is not None:
                restore(ckpt, learner, streams)
            t0 = time.process_time()
            res = run_episodes(cfg, n=episodes, policy="learned", streams=streams,
                               learner=learner, learning=True)  # fmt: skip
            cpu = time.process_time() - t0
            if rate not in best or cpu < best[rate][0]:
                best[rate] = (cpu, float(res.sim_time.sum()))
    out: dict[str, float] = {"train_slice_episodes": episodes,
                             "train_slice_from_episode": ckpt.episodes if ckpt else 0}  # fmt: skip
    for rate, (cpu, sim) in best.items():
        out[f"train_slice_{rate:g}hz_cpu_ms_per_episode"] = round(cpu / episodes * 1000.0, 2)
        out[f"train_slice_{rate:g}hz_cpu_ms_per_sim_s"] = round(cpu / sim * 1000.0, 3)
        out[f"train_slice_{rate:g}hz_mean_sim_s"] = round(sim / episodes, 2)
    return out


def margin_check(
    rates: tuple[float, ...] = (FDM_RATE_HZ, REFERENCE_RATE_HZ), episodes: int = 20
) -> dict[str, float]:
    """Margin of a rate beyond the default case: severe Dryden turbulence (MIL-F-8785C index 6,
    22.9 m/s at 20 ft) on ``episodes`` 40-s flights with a heading step every 10 s, and the roll
    step of :mod:`sim_bridge.rate_check` with the rate-loop P gains doubled (``FW_RR_P``,
    ``FW_PR_P``). Per rate: envelope errors, the largest |roll| (deg) in turbulence, and the
    roll overshoot (deg above 30) with doubled gains.
    """
    from dataclasses import replace

    from sim_bridge.autopilot import FwAttitudeParams
    from sim_bridge.dynamics import FlightEnvelopeError, Weather

    out: dict[str, float] = {}
    severe = Weather(turbulence="dryden", severity=6, windspeed_20ft_mps=22.9)
    for rate in rates:
        errors, max_roll = 0, 0.0
        for k in range(episodes):
            v = JSBSimVehicle(fdm_rate_hz=rate, weather=severe)
            v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0,
                    rng=np.random.default_rng(k))  # fmt: skip
            hold = HoldController()
            try:
                for i in range(400):
                    heading = 90.0 * ((i // 100) % 2)
                    s = v.state()
                    v.step(hold.update(s, speed=15.0, heading=heading, height=100.0, dt=0.1), 0.1)
                    max_roll = max(max_roll, abs(v.full_state().roll))
            except FlightEnvelopeError:
                errors += 1
        out[f"margin_{rate:g}hz_severe_turbulence_envelope_errors"] = errors
        out[f"margin_{rate:g}hz_severe_turbulence_max_abs_roll_deg"] = round(max_roll, 1)
        stiff = replace(FwAttitudeParams(), FW_RR_P=0.2, FW_PR_P=0.16)
        v = JSBSimVehicle(fdm_rate_hz=rate, autopilot_params=stiff)
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
        thrust = steady_thrust_for_speed(15.0)
        peak = 0.0
        for i in range(100):
            v.step(AttitudeSetpoint(0.0 if i < 20 else 30.0, 2.0, 0.0, thrust), 0.1)
            peak = max(peak, v.full_state().roll)
        out[f"margin_{rate:g}hz_doubled_p_gains_roll_overshoot_deg"] = round(peak - 30.0, 2)
    return out


def exec_reuse_check(episodes: int = 6) -> dict[str, float]:
    """Why each episode gets a new ``FGFDMExec``: a vehicle that re-uses one (every writable
    ``ap/*`` and ``fcs/*`` property put back to its freshly loaded value, then
    ``reset_to_initial_conditions`` without RunIC, which ``reset`` runs) against fresh ones,
    over ``episodes`` random 25-s episodes in calm air and in light Dryden turbulence.
    Per weather: episodes that are bit-identical, the largest horizontal distance between the
    two (m), and the properties that differ right after a reset."""
    from sim_bridge.dynamics import Weather

    fresh = JSBSimVehicle()._new_exec()
    writable = [x.split(" ")[0] for x in fresh.query_property_catalog("").split("\n")
                if x.endswith("(RW)")]  # fmt: skip
    snapshot = [(n, fresh[n]) for n in writable if n.startswith(("ap/", "fcs/"))]

    class Reused(JSBSimVehicle):
        def _new_exec(self):  # type: ignore[override]
            fdm = self._fdm
            if fdm is None:
                return JSBSimVehicle._new_exec(self)
            for name, value in snapshot:
                fdm[name] = value
            fdm.reset_to_initial_conditions(2)  # InitializeModels, time 0; reset() runs RunIC
            return fdm

    def episode(v: JSBSimVehicle, k: int) -> np.ndarray:
        rng = np.random.default_rng(k)
        v.reset(x=float(rng.uniform(0, 400)), y=float(rng.uniform(0, 500)), height=100.0,
                speed=float(rng.uniform(12, 18)), heading=float(rng.uniform(0, 360)),
                rng=rng)  # fmt: skip
        hold, heading, rows = HoldController(), 0.0, []
        for i in range(250):
            if i % 30 == 0:
                heading = float(rng.uniform(0, 360))
            s = v.state()
            v.step(hold.update(s, speed=10.0 + (i // 40) % 3 * 4.0, heading=heading,
                               height=100.0, dt=0.1), 0.1)  # fmt: skip
            rows.append(tuple(v.full_state().__dict__.values()))
        return np.array(rows)

    out: dict[str, float] = {}
    for name, weather in (("calm", None), ("dryden", Weather(turbulence="dryden", severity=3))):
        a, b = JSBSimVehicle(weather=weather), Reused(weather=weather)
        same, worst = 0, 0.0
        for k in range(episodes):
            ta, tb = episode(a, k), episode(b, k)
            same += int(np.array_equal(ta, tb))
            worst = max(worst, float(np.hypot(ta[:, 1] - tb[:, 1], ta[:, 2] - tb[:, 2]).max()))
        for v in (a, b):
            v.reset(x=10.0, y=20.0, height=100.0, speed=15.0, heading=30.0,
                    rng=np.random.default_rng(5))  # fmt: skip
        names = [x.split(" ")[0] for x in a._fdm.query_property_catalog("").split("\n") if x]
        differ = sum(1 for n in names if a._fdm[n] != b._fdm[n] and a._fdm[n] == a._fdm[n])
        out[f"exec_reuse_{name}_identical_episodes_of_{episodes}"] = same
        out[f"exec_reuse_{name}_largest_position_difference_m"] = float(f"{worst:.3g}")
        out[f"exec_reuse_{name}_properties_differing_after_reset"] = differ
    return out


def run(
    include_thrust_table: bool = False,
    include_step_responses: bool = False,
    train_episodes: int = 300,
    rounds: int = 5,
) -> dict:
    """Measure and print everything; returns a flat dict of numbers."""
    world_steps_per_s("jsbsim", episodes=1)  # load the numba caches of guidance and MDP
    best: dict[str, float] = {}
    for _ in range(rounds):  # interleaved, best of `rounds`: a shared machine only slows down
        for key, value in (
            ("bare", bare_steps_per_s()),
            ("bare_fcs", bare_steps_per_s(fcs_inner_loops=True)),
            *((f"loop_{opt}", loop_steps_per_s(opt)[0]) for opt in INNER_LOOPS),
            *((f"episode_{opt}", -loop_steps_per_s(opt)[1]) for opt in INNER_LOOPS),
            *((f"world_{opt}", world_steps_per_s(opt, episodes=5)) for opt in INNER_LOOPS),
        ):
            best[key] = max(best.get(key, -float("inf")), value)
    bare = best["bare"]
    results: dict = {
        "fdm_rate_hz": FDM_RATE_HZ,
        "best_of_rounds": rounds,
        "bare_steps_per_s": round(bare),
        "bare_steps_per_s_fcs_inner_loops_engaged": round(best["bare_fcs"]),
    }
    for opt in INNER_LOOPS:
        loop, world = best[f"loop_{opt}"], best[f"world_{opt}"]
        episode_cpu = -best[f"episode_{opt}"]
        results |= {
            f"loop_steps_per_s_{opt}": round(loop),
            f"loop_fraction_of_bare_{opt}": round(loop / bare, 3),
            f"loop_with_reset_steps_per_s_{opt}": round(3000.0 / episode_cpu),
            f"loop_with_reset_fraction_of_bare_{opt}": round(3000.0 / episode_cpu / bare, 3),
            f"world_steps_per_s_{opt}": round(world),
            f"world_fraction_of_bare_{opt}": round(world / bare, 3),
            f"inner_loops_and_python_us_per_step_{opt}": round(1e6 / loop - 1e6 / bare, 2),
            f"episode_30s_cpu_s_{opt}": round(episode_cpu, 4),
            f"reset_ms_{opt}": round(reset_ms(inner_loops=opt), 2),
        }
    results["memory_per_vehicle_kib"] = round(memory_per_vehicle_kib(), 1)
    if train_episodes:
        results |= training_wall(train_episodes)
    if include_step_responses:
        for opt in INNER_LOOPS:
            for rate in (50.0, 100.0, 200.0):
                for k, val in step_responses(opt, rate).items():
                    results[f"step_{opt}_{rate:g}hz_{k}"] = val
    if include_thrust_table:
        results["thrust_table"] = thrust_table()
    for key, value in results.items():
        print(f"{key:52s} {value}")
    return results


def main(argv: list[str] | None = None) -> int:
    """``python -m benchmarks.bench_jsbsim [--trajectories] [--train-full [--episodes N]]``.

    Without flags: everything :func:`run` measures, with the thrust table and step responses.
    ``--trajectories``: only :func:`trajectory_check` (a markdown table, a minute or two).
    ``--train-full``: only :func:`train_full` (the 14,362-episode run: ten minutes or more).
    """
    import argparse

    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_jsbsim")
    p.add_argument("--trajectories", action="store_true", help="step-response deviations only")
    p.add_argument("--train-full", action="store_true", help="the full JSBSim training run only")
    p.add_argument("--episodes", type=int, default=EPISODES, help="episodes of --train-full")
    p.add_argument("--seed", type=int, default=0, help="seed of --train-full")
    p.add_argument("--keep", help="folder for --train-full's store and weights (w.npz)")
    p.add_argument("--train-slice", action="store_true",
                   help="the same learning episodes at 100 Hz and at the default rate")  # fmt: skip
    p.add_argument("--checkpoint", help="start --train-slice from this training checkpoint")
    p.add_argument("--margin", action="store_true", help="severe turbulence, doubled gains")
    p.add_argument("--exec-reuse", action="store_true", help="re-used FGFDMExec vs fresh ones")
    p.add_argument("--slice-episodes", type=int, default=100, help="episodes of --train-slice")
    args = p.parse_args(argv)
    if args.trajectories:
        print_trajectory_check(trajectory_check())
    if args.train_full:
        for key, value in train_full(args.episodes, args.seed, keep=args.keep).items():
            print(f"{key:52s} {value}")
    if args.train_slice:
        for key, value in train_slice(episodes=args.slice_episodes,
                                      checkpoint=args.checkpoint).items():  # fmt: skip
            print(f"{key:52s} {value}")
    if args.margin:
        for key, value in margin_check().items():
            print(f"{key:52s} {value}")
    if args.exec_reuse:
        for key, value in exec_reuse_check().items():
            print(f"{key:52s} {value}")
    if not (args.trajectories or args.train_full or args.train_slice or args.margin
            or args.exec_reuse):  # fmt: skip
        run(include_thrust_table=True, include_step_responses=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
