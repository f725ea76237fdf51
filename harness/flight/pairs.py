"""``evade fly --pairs P``: one run's episodes flown by P independent (f, e) vehicle pairs.

Each pair is two emulated PX4s in their own ``python -m sim_bridge`` process on their own port
block (PX4 conventions inside the pair: f sysid 1 on the block's API port, e sysid 2 on the next;
pair 0 keeps the config's ports, pairs 1… get free blocks from :func:`common.ports.
free_port_blocks`) and one ground station (:class:`groundstation.station.GroundStation`) with
its own two MAVSDK instances. The pairs' ground stations run either all in this process's event
loop (``stations="loop"``) or each in a process of its own (``stations="process"``).

Episodes are handed out one at a time to whichever pair is free, but every episode's start is
drawn up front in episode order from the run's entry stream
(:func:`harness.flight.fly.draw_entries`): episode k starts from the same drawn entry whatever P is,
and the store gets episode k under number k, once. Only this process writes the store. What P does
not keep equal: anything the wire itself makes different (timing, hence endings), and the random
policy's draws (each pair has its own policy stream; pair 0's is the P = 1 run's).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agent.learner import Learner
from groundstation.episode_types import Transition
from groundstation.link_types import LinkError
from groundstation.station import GroundStation
from harness.config import EvadeConfig
from harness.flight.fly import draw_entries
from harness.flight.pair import (
    _Collector,
    _tlog_dir,
    fly_pair,
    make_agent,
    pair_configs,
)
from harness.flight.pair_processes import _in_processes
from harness.flight.provision import emulated_vehicles
from harness.flight.result import FlyResult, summary, write_entries
from harness.inprocess.components import make_learner, weights_meta
from harness.inprocess.world import EVALUATE, TRAIN, spawn_streams
from harness.runs.store import RunStore

STATIONS = ("loop", "process")
"""Where the pairs' ground stations run: one event loop here, or one process per pair."""


async def fly_pairs(
    cfg: EvadeConfig,
    *,
    policy: str,
    episodes: int,
    store: RunStore,
    pairs: int,
    stations: str = "process",
    learner: Learner | None = None,
    on_episode: Callable[[FlyResult], None] | None = None,
    log: Callable[[Transition], None] | None = None,
    train: bool = False,
    observer: Callable[[str, GroundStation], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> FlyResult:
    """Fly ``episodes`` episodes of ``policy`` (or Sarsa learning with ``train``) with ``pairs``
    emulated vehicle pairs.

    Starts every pair's emulator (``<run>/emulator-<i>.log``; with the link router, the default,
    each pair with a fresh per-run signing key and a router of its own), then the ground
    stations (``stations``: :data:`STATIONS`). ``on_episode`` and ``log`` are called in this
    process (``log`` only for ground stations in this loop). ``train`` (stations in this loop
    only): every pair learns into the one ``learner``, episodes stored in the order they end
    under their numbers, the weights saved with the run. ``observer``: pair 0's ground station's
    observer hook (the live view). ``stop``: asked before every episode is handed out; True
    ends the run as a cancellation does (each pair holds its vehicles, the run is interrupted).
    """
    if stations not in STATIONS:
        raise ValueError(f"stations must be one of {STATIONS}, got {stations!r}")
    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    if (train or policy == "learned") and learner is None:
        learner = make_learner(cfg)
    if train and stations != "loop":
        raise ValueError("train shares one learner: the pairs' stations must be in this loop")
    cfgs = pair_configs(cfg, pairs)
    purpose = TRAIN if train else EVALUATE
    entries = draw_entries(cfg, spawn_streams(cfg.seed, purpose).entry, episodes)
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    result = FlyResult(run_id, pairs=pairs, stations=stations)
    run_dir = result.run_dir = store.artefact_dir(run_id)
    collector = _Collector(cfg, result, store, "sarsa" if train else policy, on_episode)
    collector.phase = "train" if train else "test"
    keys: list[Any] = []

    def on_router(pair: int, stats: dict[str, Any]) -> None:
        collector.routers[f"pair{pair}"] = stats

    try:
        with contextlib.ExitStack() as vehicles:
            for i, c in enumerate(cfgs):
                ap = vehicles.enter_context(
                    emulated_vehicles(
                        c, log_path=str(run_dir / f"emulator-{i}.log"), sign=cfg.link.router
                    )
                )
                keys.append(
                    ap.get("signing_key") or (c.link.signing.load() if c.link.signing else None)
                )
                collector.pids["emulators"].extend(ap.get("pids", ()))
            result.autopilot = {
                "kind": "emulated",
                "version": f"v{cfg.link.sim_px4_version}.0",
                "dynamics": cfg.dynamics.model,
                "pairs": pairs,
                "ports": [c.link.f.url for c in cfgs],
                "signing": any(k is not None for k in keys),
            }
            store.set_autopilot(run_id, result.autopilot)
            try:
                if stations == "loop":
                    await _in_loop(
                        cfgs, entries, policy, learner, collector, log, run_dir,
                        train=train, keys=keys, observer=observer, stop=stop,
                        on_router=on_router,
                    )  # fmt: skip
                else:
                    await _in_processes(
                        cfgs, entries, policy, learner, collector, run_dir, keys=keys,
                        stop=stop, on_router=on_router,
                    )  # fmt: skip
            except (asyncio.CancelledError, KeyboardInterrupt):
                result.status = "interrupted"
                raise
    except LinkError:
        result.status = "failed"
        raise
    finally:
        result.router = collector.routers or None
        routers_cpu = [st.get("cpu_s") for st in collector.routers.values()]
        if routers_cpu and all(isinstance(c, float | int) for c in routers_cpu):
            # each router's whole life (its setup included: a little more than the episodes')
            result.cpu_s["routers"] = round(float(sum(routers_cpu)), 2)
        if train and learner is not None:
            path = run_dir / "weights.npz"
            result.weights = str(learner.save(path, weights_meta(cfg)))
        collector.order()
        write_entries(run_dir, result)
        store.finish_run(run_id, result.status, summary(result))
    return result


async def _in_loop(
    cfgs: list[EvadeConfig],
    entries: list[tuple[float, ...]],
    policy: str,
    learner: Learner | None,
    collector: _Collector,
    log: Callable[[Transition], None] | None,
    run_dir: Path,
    *,
    train: bool = False,
    keys: list[Any] | None = None,
    observer: Callable[[str, GroundStation], None] | None = None,
    stop: Callable[[], bool] | None = None,
    on_router: Callable[[int, dict[str, Any]], None] | None = None,
) -> None:
    """Every pair's ground station as a task of this event loop."""
    todo = iter(range(len(entries)))
    all_ready = asyncio.Event()

    def ready(pair: int, wall: float) -> None:
        collector.ready(pair, wall)
        if len(collector.ready_at) == len(cfgs):
            all_ready.set()

    async def next_task() -> tuple[int, tuple[float, ...]] | None:
        await all_ready.wait()  # every pair starts together: each gets the next free episode
        if stop is not None and stop():
            raise asyncio.CancelledError  # the pair holds its vehicles; the run is interrupted
        k = next(todo, None)
        return None if k is None else (k, entries[k])

    tasks = [
        asyncio.ensure_future(
            fly_pair(
                i,
                c,
                make_agent(c, policy, i, learner, train=train),
                next_task,
                collector.done,
                ready,
                tlog_dir=_tlog_dir(c, run_dir, i),
                log=log,
                run_dir=run_dir,
                key=keys[i] if keys else None,
                observer=observer if i == 0 else None,
                on_router=on_router,
            )
        )
        for i, c in enumerate(cfgs)
    ]
    try:
        await asyncio.gather(*tasks)
    finally:  # one pair failed (or we were cancelled): the others hold and close
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)
