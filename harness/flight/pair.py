"""One (f, e) vehicle pair of ``evade fly --pairs P``: its config (PX4 conventions inside the pair,
its own port block), its policy stream and agent, the loop that flies the episodes handed to it
(through its own link router, as a single-pair run's links), and the collector that stores what
every pair flew in episode order."""

from __future__ import annotations

import asyncio
import re
import time
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any

import numpy as np

from agent.episode import EpisodeAgent
from agent.learner import Learner
from common.ports import free_port_blocks
from common.rt_threads import promote_threads
from common.signing import SigningKey
from groundstation.episode_types import Transition, WireEpisode
from groundstation.link_types import LinkError
from groundstation.router_client import emergency_hold, routed
from groundstation.station import GroundStation
from harness.config import EvadeConfig, with_overrides
from harness.flight.fly import (
    _hold_both,
    _links,
    _recover,
    _watch_router,
    realtime_wanted,
    station_settings,
)
from harness.flight.provision import _port
from harness.flight.result import FlyResult, add_episode
from harness.inprocess.components import compile_decisions, guidance_params
from harness.inprocess.user_policy import resolve_policy
from harness.inprocess.world import EVALUATE, TRAIN, spawn_streams
from harness.runs.store import RunStore

NextTask = Callable[[], Awaitable[tuple[int, tuple[float, ...]] | None]]
Done = Callable[[int, int, WireEpisode, float], None]

_NOT_COUNTED = ("LINK_LOST", "ABORT")


SETUP_TRIES = 3
"""Times a pair tries its setup (at the start, and after an aborted episode) before the run
fails: on a starved machine a link can look lost for a few wall seconds."""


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


def policy_rng(cfg: EvadeConfig, pair: int, purpose: int = EVALUATE) -> np.random.Generator:
    """Pair ``pair``'s policy stream: pair 0 has the single-pair run's, the others their own."""
    if pair == 0:
        return spawn_streams(cfg.seed, purpose).policy
    return np.random.default_rng(np.random.SeedSequence([cfg.seed, purpose, 0x9A125, pair]))


def make_agent(
    cfg: EvadeConfig,
    policy: str,
    pair: int,
    learner: Learner | None,
    *,
    train: bool = False,
) -> EpisodeAgent:
    """One pair's agent: ``policy`` (a built-in's name or a user policy's ``--policy`` text,
    loaded here, threaded) tested, or with ``train`` Sarsa learning into ``learner`` — the one
    learner every pair of the run shares (its updates interleave in the order episodes end)."""
    if train:
        if learner is None:
            raise ValueError("train needs the learner")
        compile_decisions(cfg, "learned")
        return EpisodeAgent(
            cfg.scenario_tuple(),
            policy_rng(cfg, pair, TRAIN),
            max_steps=cfg.episode.max_steps,
            policy=None,
            learner=learner,
            learning=True,
        )
    learned = policy == "learned"
    compile_decisions(cfg, policy)
    return EpisodeAgent(
        cfg.scenario_tuple(),
        policy_rng(cfg, pair),
        max_steps=cfg.episode.max_steps,
        policy=resolve_policy(policy, cfg, learner, threaded=True),
        learner=learner if learned else None,
        learning=False,
    )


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
    run_dir: Path | None = None,
    key: SigningKey | None = None,
    observer: Callable[[str, GroundStation], None] | None = None,
    on_router: Callable[[int, dict[str, Any]], None] | None = None,
) -> None:
    """One pair's ground station: connect, set up, then fly episodes until ``next_task`` says
    None. ``done(pair, k, episode, autopilot_s)`` after each (autopilot s since the pair was
    ready); ``ready(pair, monotonic wall s)`` once set up.

    With ``link.router`` (the default) both links go through a link router of the pair's own
    (``<run_dir>/router-<pair>.log``; signing with ``key``, tlogs into ``tlog_dir``), whose final
    counters go to ``on_router(pair, stats)``; its death fails both links at once. ``observer``:
    the ground station's observer hook (the live view's, for one pair).

    Raises:
        LinkError: the vehicles cannot be reached, or more than ``link.max_aborts`` episodes
            in a row were aborted. Cancelled: both vehicles are told to hold first.
    """
    f, e = _links(cfg, key)
    if not cfg.link.router:  # then no tlog_dir (link.tlog is the router's: harness/config)
        await _fly_pair_links(pair, cfg, agent, next_task, done, ready, f, e, log, observer)
        return
    log_path = run_dir / f"router-{pair}.log" if run_dir is not None else None
    rt_cm = routed(
        [f, e],
        key=key,
        log_path=log_path,
        tlog_dir=tlog_dir,
        faults=cfg.link.faults.link_faults(cfg.seed) if cfg.link.faults.active else None,
        speed_factor=cfg.link.speed_factor,
    )
    with rt_cm as rt:
        watch = asyncio.get_running_loop().create_task(_watch_router(rt, f, e))
        try:
            await _fly_pair_links(pair, cfg, agent, next_task, done, ready, f, e, log, observer)
        finally:
            watch.cancel()
            if not rt.alive and not rt.final_stats:
                for link, spec in zip((f, e), rt.routes, strict=True):
                    emergency_hold(spec.url, link.settings.sysid, key)
    if on_router is not None:
        on_router(pair, rt.final_stats)


async def _fly_pair_links(
    pair: int,
    cfg: EvadeConfig,
    agent: EpisodeAgent,
    next_task: NextTask,
    done: Done,
    ready: Callable[[int, float], None],
    f: Any,
    e: Any,
    log: Callable[[Transition], None] | None,
    observer: Callable[[str, GroundStation], None] | None,
) -> None:
    """:func:`fly_pair` on its two (possibly routed) links."""
    gf, ge = guidance_params(cfg)
    try:
        await asyncio.gather(f.connect(), e.connect())
        if realtime_wanted(cfg, "emulated"):  # MAVSDK's threads exist now
            promote_threads()  # common/rt_threads.py
        gs = GroundStation(
            cfg.scenario_tuple(),
            f,
            e,
            guidance_f=gf,
            guidance_e=ge,
            settings=station_settings(cfg),
            rng=np.random.default_rng(0),  # unused: every entry is given
            log=log,
            observer=observer,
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
        self.phase = "test"
        self.routers: dict[str, Any] = {}  # each pair's link router's final counters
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
        r = self.result
        add_episode(
            self.store,
            r,
            phase=self.phase,
            policy=self.policy,
            seed=self.cfg.seed,
            k=k,
            pair=pair,
            ep=ep,
        )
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


def _tlog_dir(cfg: EvadeConfig, run_dir: Path, pair: int) -> Path | None:
    if not cfg.link.tlog:
        return None
    d = run_dir / f"pair-{pair}"
    d.mkdir(parents=True, exist_ok=True)
    return d
