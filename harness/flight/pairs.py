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
import multiprocessing as mp
import queue
import re
import signal
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np

from agent.episode import EpisodeAgent
from agent.sarsa import SarsaLearner
from agent.tiles import TileCoder
from common.ports import free_port_blocks
from groundstation.station import GroundStation, Transition, WireEpisode
from groundstation.tlog import record_links
from groundstation.vehicle_link import LinkError
from harness.config import EvadeConfig, with_overrides
from harness.flight.fly import (
    EMULATED_PX4_VERSION,
    FlyResult,
    _hold_both,
    _links,
    _port,
    _recover,
    draw_entries,
    emulated_vehicles,
    station_settings,
    summary,
    write_entries,
)
from harness.inprocess.components import (
    compile_decisions,
    guidance_params,
    make_learner,
    make_policy,
    weights_meta,
)
from harness.inprocess.world import EVALUATE, spawn_streams
from harness.runs.store import RunStore

STATIONS = ("loop", "process")
"""Where the pairs' ground stations run: one event loop here, or one process per pair."""
_NOT_COUNTED = ("LINK_LOST", "ABORT")
SETUP_TRIES = 3
"""Times a pair tries its setup (at the start, and after an aborted episode) before the run
fails: on a starved machine a link can look lost for a few wall seconds."""
_RESULT_POLL_S = 0.2
"""Wall s between looks at the result queue (and at whether the pair processes live)."""


def pair_configs(cfg: EvadeConfig, pairs: int) -> list[EvadeConfig]:
    """The config of each pair: pair 0 the config itself, pair i ≥ 1 on a free port block.

    Raises:
        LinkError: when the config's link is not two emulator ports P, P + 1 (``udpin://``).
    """
    pf, pe = _port(cfg.link.f.url), _port(cfg.link.e.url)
    if pf is None or pe != pf + 1 or not cfg.link.f.url.startswith("udpin://"):
        raise LinkError("--pairs needs link.f.url = udpin://HOST:P and link.e.url on P + 1")
    out = [cfg]
    for base in free_port_blocks(pairs - 1, avoid=(pf,)):
        out.append(
            with_overrides(
                cfg,
                {
                    "link.f.url": re.sub(r":\d+$", f":{base}", cfg.link.f.url),
                    "link.e.url": re.sub(r":\d+$", f":{base + 1}", cfg.link.e.url),
                },
            )
        )
    return out


def policy_rng(cfg: EvadeConfig, pair: int) -> np.random.Generator:
    """Pair ``pair``'s policy stream: pair 0 has the single-pair run's, the others their own."""
    if pair == 0:
        return spawn_streams(cfg.seed, EVALUATE).policy
    return np.random.default_rng(np.random.SeedSequence([cfg.seed, EVALUATE, 0x9A125, pair]))


def make_agent(
    cfg: EvadeConfig, policy: str, pair: int, coder: TileCoder | None, learner: SarsaLearner | None
) -> EpisodeAgent:
    """A test-policy agent for one pair (no learning: pairs fly test episodes)."""
    learned = policy == "learned"
    compile_decisions(cfg, policy)
    return EpisodeAgent(
        cfg.scenario_tuple(),
        policy_rng(cfg, pair),
        max_steps=cfg.episode.max_steps,
        policy=make_policy(policy, cfg, coder, learner),
        learner=learner if learned else None,
        coder=coder if learned else None,
        learning=False,
    )


NextTask = Callable[[], Awaitable[tuple[int, tuple[float, ...]] | None]]
Done = Callable[[int, int, WireEpisode, float], None]


async def fly_pair(
    pair: int,
    cfg: EvadeConfig,
    agent: EpisodeAgent,
    next_task: NextTask,
    done: Done,
    ready: Callable[[int, float], None],
    *,
    tlog_dir: Path | None = None,
    log: Callable[[Transition], None] | None = None,
) -> None:
    """One pair's ground station: connect, set up, then fly episodes until ``next_task`` says
    None. ``done(pair, k, episode, autopilot_s)`` after each (autopilot s since the pair was
    ready); ``ready(pair, monotonic wall s)`` once set up.

    Raises:
        LinkError: the vehicles cannot be reached, or more than ``link.max_aborts`` episodes
            in a row were aborted. Cancelled: both vehicles are told to hold first.
    """
    f, e = _links(cfg)
    if tlog_dir is not None:
        record_links(tlog_dir, f, e)
    gf, ge = guidance_params(cfg)
    try:
        await asyncio.gather(f.connect(), e.connect())
        gs = GroundStation(
            cfg.scenario_tuple(),
            f,
            e,
            guidance_f=gf,
            guidance_e=ge,
            settings=station_settings(cfg),
            rng=np.random.default_rng(0),  # unused: every entry is given
            log=log,
        )
        for attempt in range(SETUP_TRIES):  # a link lost in setup (a starved machine): again
            try:
                await gs.setup()
                break
            except LinkError:
                if attempt == SETUP_TRIES - 1:
                    raise
                await _recover_links(gs, f, e, cfg)
        t_ap = f.tel.time or 0.0
        ready(pair, time.monotonic())
        aborts = 0
        while (task := await next_task()) is not None:
            k, entry = task
            ep = await gs.run_episode(agent, entry)
            done(pair, k, ep, (f.tel.time or 0.0) - t_ap)
            if ep.stats.ending.name in _NOT_COUNTED:
                aborts += 1
                if aborts > cfg.link.max_aborts:
                    raise LinkError(
                        f"pair {pair}: {aborts} episodes in a row aborted; last: "
                        f"{ep.transitions[-1].detail}"
                    )
                for attempt in range(SETUP_TRIES):  # set up again, as after a failed setup
                    try:
                        await _recover(gs, f, e, cfg)
                        break
                    except LinkError:
                        if attempt == SETUP_TRIES - 1:
                            raise
            else:
                aborts = 0
    except (asyncio.CancelledError, KeyboardInterrupt):
        await _hold_both(f, e)
        raise
    finally:
        await f.close()
        await e.close()


def cpu_seconds(pids: list[int]) -> float | None:
    """User + system CPU seconds the processes ``pids`` used so far (Linux /proc; None
    elsewhere or when one has gone)."""
    import os

    tick = os.sysconf("SC_CLK_TCK")
    total = 0
    try:
        for pid in pids:
            with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
            total += int(fields[11]) + int(fields[12])  # utime, stime (stat fields 14, 15)
    except (OSError, ValueError, IndexError):
        return None
    return total / tick


async def _recover_links(gs: GroundStation, f: Any, e: Any, cfg: EvadeConfig) -> None:
    """Before another setup: both links answering again, reboots acknowledged."""
    for link in (f, e):
        await link.wait_samples(3, cfg.link.connect_timeout)
    gs.acknowledge_reboots()


class _Collector:
    """This process's side: every finished episode into the store and the result."""

    def __init__(
        self,
        cfg: EvadeConfig,
        result: FlyResult,
        store: RunStore,
        policy: str,
        on_episode: Callable[[FlyResult], None] | None,
    ) -> None:
        import os

        self.cfg, self.result, self.store, self.policy = cfg, result, store, policy
        self.on_episode = on_episode
        self.ready_at: dict[int, float] = {}
        self.autopilot: dict[int, float] = {}
        self.pids: dict[str, list[int]] = {"ground_stations": [os.getpid()], "emulators": []}
        self._cpu0: dict[str, float | None] = {}

    def ready(self, pair: int, wall: float) -> None:
        self.ready_at[pair] = wall
        if not self._cpu0:  # the episodes begin: CPU from here on
            self._cpu0 = {k: cpu_seconds(v) for k, v in self.pids.items()}

    def _cpu(self) -> None:
        now = {k: cpu_seconds(v) for k, v in self.pids.items()}
        self.result.cpu_s = {
            k: round(now[k] - c0, 2)
            for k, c0 in self._cpu0.items()
            if c0 is not None and now[k] is not None
        }

    def done(self, pair: int, k: int, ep: WireEpisode, autopilot_s: float) -> None:
        st, r = ep.stats, self.result
        self.store.add_episodes(
            r.run_id,
            phase="test",
            policy=self.policy,
            seed=self.cfg.seed,
            first=k,
            ending=np.array([int(st.ending)]),
            steps=np.array([st.steps]),
            ret=np.array([st.ret]),
            mean_q=np.array([st.mean_q]),
            sim_time=np.array([st.sim_time]),
            via="mavlink",
        )
        r.episodes.append(ep)
        r.indices.append(k)
        r.pair_of.append(pair)
        self.autopilot[pair] = autopilot_s
        r.autopilot_s = sum(self.autopilot.values())
        r.wall_s = time.monotonic() - min(self.ready_at.values())
        self._cpu()
        if self.on_episode is not None:
            self.on_episode(r)

    def order(self) -> None:
        """Episodes in episode order (they finish out of order)."""
        r = self.result
        rows = sorted(zip(r.indices, r.pair_of, r.episodes, strict=True), key=lambda x: x[0])
        r.indices = [k for k, _, _ in rows]
        r.pair_of = [p for _, p, _ in rows]
        r.episodes = [ep for _, _, ep in rows]


async def fly_pairs(
    cfg: EvadeConfig,
    *,
    policy: str,
    episodes: int,
    store: RunStore,
    pairs: int,
    stations: str = "process",
    coder: TileCoder | None = None,
    learner: SarsaLearner | None = None,
    on_episode: Callable[[FlyResult], None] | None = None,
    log: Callable[[Transition], None] | None = None,
) -> FlyResult:
    """Fly ``episodes`` test episodes of ``policy`` with ``pairs`` emulated vehicle pairs.

    Starts every pair's emulator (``<run>/emulator-<i>.log``), then the ground stations
    (``stations``: :data:`STATIONS`). ``on_episode`` and ``log`` are called in this process
    (``log`` only for ground stations in this loop).
    """
    if stations not in STATIONS:
        raise ValueError(f"stations must be one of {STATIONS}, got {stations!r}")
    if pairs < 1:
        raise ValueError(f"pairs must be >= 1, got {pairs}")
    if policy == "learned" and (coder is None or learner is None):
        raise ValueError("--policy learned needs the coder and learner")
    cfgs = pair_configs(cfg, pairs)
    entries = draw_entries(cfg, spawn_streams(cfg.seed, EVALUATE).entry, episodes)
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    result = FlyResult(run_id, pairs=pairs, stations=stations)
    run_dir = result.run_dir = store.artefact_dir(run_id)
    collector = _Collector(cfg, result, store, policy, on_episode)
    try:
        with contextlib.ExitStack() as vehicles:
            for i, c in enumerate(cfgs):
                ap = vehicles.enter_context(
                    emulated_vehicles(c, log_path=str(run_dir / f"emulator-{i}.log"))
                )
                if ap.get("pid") is not None:
                    collector.pids["emulators"].append(ap["pid"])
            result.autopilot = {
                "kind": "emulated",
                "version": EMULATED_PX4_VERSION,
                "dynamics": cfg.dynamics.model,
                "pairs": pairs,
                "ports": [c.link.f.url for c in cfgs],
            }
            store.set_autopilot(run_id, result.autopilot)
            try:
                if stations == "loop":
                    await _in_loop(cfgs, entries, policy, coder, learner, collector, log, run_dir)
                else:
                    await _in_processes(cfgs, entries, policy, coder, learner, collector, run_dir)
            except (asyncio.CancelledError, KeyboardInterrupt):
                result.status = "interrupted"
                raise
    except LinkError:
        result.status = "failed"
        raise
    finally:
        collector.order()
        write_entries(run_dir, result)
        store.finish_run(run_id, result.status, summary(result))
    return result


def _tlog_dir(cfg: EvadeConfig, run_dir: Path, pair: int) -> Path | None:
    if not cfg.link.tlog:
        return None
    d = run_dir / f"pair-{pair}"
    d.mkdir(parents=True, exist_ok=True)
    return d


async def _in_loop(
    cfgs: list[EvadeConfig],
    entries: list[tuple[float, ...]],
    policy: str,
    coder: TileCoder | None,
    learner: SarsaLearner | None,
    collector: _Collector,
    log: Callable[[Transition], None] | None,
    run_dir: Path,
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
        k = next(todo, None)
        return None if k is None else (k, entries[k])

    tasks = [
        asyncio.ensure_future(
            fly_pair(
                i,
                c,
                make_agent(c, policy, i, coder, learner),
                next_task,
                collector.done,
                ready,
                tlog_dir=_tlog_dir(c, run_dir, i),
                log=log,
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


def _pair_process(
    pair: int,
    cfg_dump: dict[str, Any],
    policy: str,
    weights: str | None,
    tlog_dir: str | None,
    tasks: Any,
    results: Any,
) -> None:
    """A pair's ground station in a process of its own (multiprocessing, spawn)."""
    cfg = EvadeConfig.model_validate(cfg_dump)
    coder = learner = None
    if weights is not None:
        coder, learner = make_learner(cfg)
        learner.load(weights, weights_meta(cfg), coder)
    agent = make_agent(cfg, policy, pair, coder, learner)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        me = asyncio.current_task()
        if me is not None:
            loop.add_signal_handler(signal.SIGTERM, me.cancel)

        async def next_task() -> tuple[int, tuple[float, ...]] | None:
            while True:  # short waits: a cancelled pair's thread never blocks the exit
                with contextlib.suppress(queue.Empty):
                    return await loop.run_in_executor(None, tasks.get, True, 1.0)

        await fly_pair(
            pair,
            cfg,
            agent,
            next_task,
            lambda i, k, ep, ap: results.put(("episode", i, k, ep, ap)),
            lambda i, t: results.put(("ready", i, t)),
            tlog_dir=Path(tlog_dir) if tlog_dir else None,
        )

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides: it sends SIGTERM
    try:
        asyncio.run(main())
        results.put(("finished", pair, ""))
    except LinkError as exc:
        results.put(("error", pair, str(exc)))
    except asyncio.CancelledError:
        results.put(("interrupted", pair, ""))
    except Exception as exc:  # reported to the parent as this pair's failure, with its type
        results.put(("error", pair, f"{type(exc).__name__}: {exc}"))


async def _in_processes(
    cfgs: list[EvadeConfig],
    entries: list[tuple[float, ...]],
    policy: str,
    coder: TileCoder | None,
    learner: SarsaLearner | None,
    collector: _Collector,
    run_dir: Path,
) -> None:
    """Every pair's ground station in a process of its own; this process stores."""
    ctx = mp.get_context("spawn")  # MAVSDK's native threads do not survive a fork
    tasks, results = ctx.Queue(), ctx.Queue()

    def hand_out() -> None:  # once every pair is set up, so that they start together
        for k, entry in enumerate(entries):
            tasks.put((k, entry))
        for _ in cfgs:
            tasks.put(None)

    weights = None
    if policy == "learned" and learner is not None:
        weights = str(learner.save(run_dir / "pairs-weights.npz", weights_meta(cfgs[0]), coder))
    procs = [
        ctx.Process(
            target=_pair_process,
            name=f"evade-pair-{i}",
            daemon=True,
            args=(
                i,
                c.model_dump(),
                policy,
                weights,
                str(d) if (d := _tlog_dir(c, run_dir, i)) else None,
                tasks,
                results,
            ),
        )
        for i, c in enumerate(cfgs)
    ]
    for p in procs:
        p.start()
        if p.pid is not None:
            collector.pids["ground_stations"].append(p.pid)
    loop = asyncio.get_running_loop()
    finished: set[int] = set()
    error: str | None = None
    try:
        while len(finished) < len(procs):
            try:
                msg = await loop.run_in_executor(None, results.get, True, _RESULT_POLL_S)
            except queue.Empty:
                dead = [
                    i for i, p in enumerate(procs) if i not in finished and p.exitcode is not None
                ]
                if dead:
                    # its last messages may still be in the pipe: look once more
                    with contextlib.suppress(queue.Empty):
                        while True:
                            _handle(results.get(True, 0.5), collector, finished, procs)
                    lost = [i for i in dead if i not in finished]
                    if lost:
                        raise LinkError(
                            f"pair {lost[0]}'s ground station process ended "
                            f"(exit {procs[lost[0]].exitcode})"
                        ) from None
                continue
            ready = len(collector.ready_at)
            error = _handle(msg, collector, finished, procs) or error
            if error is not None:
                raise LinkError(error)
            if ready < len(procs) == len(collector.ready_at):
                hand_out()
    finally:
        for p in procs:  # SIGTERM: a pair still flying holds its vehicles, then ends
            if p.exitcode is None:
                p.terminate()
        for p in procs:
            await loop.run_in_executor(None, p.join, 10.0)
            if p.exitcode is None:
                p.kill()
                p.join(3.0)
        # what the pairs sent before they ended (their held vehicles' last episodes)
        with contextlib.suppress(queue.Empty, OSError, ValueError):
            while True:
                _handle(results.get_nowait(), collector, finished, procs)


def _handle(
    msg: tuple[Any, ...], collector: _Collector, finished: set[int], procs: list[Any]
) -> str | None:
    """One message of a pair process; an error text if the pair failed."""
    kind, pair = msg[0], msg[1]
    if kind == "ready":
        collector.ready(pair, msg[2])
    elif kind == "episode":
        _, _, k, ep, ap = msg
        collector.done(pair, k, ep, ap)
    elif kind in ("finished", "interrupted"):
        finished.add(pair)
    elif kind == "error":
        finished.add(pair)
        return str(msg[2])
    return None
