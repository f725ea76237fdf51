"""``evade fly``: episodes through MAVLink with the ground station, stored like in-process runs.

The ground station (:mod:`groundstation.station`) speaks only MAVLink; this module builds it
from a config, optionally starts the emulated vehicles (``--start-sim``), writes every episode
to the run store with ``via = mavlink`` and reports progress (episodes, endings, real-time
factor = autopilot seconds per wall second).
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import sys
import time
from collections.abc import Callable, Coroutine
from typing import Any, ParamSpec

import numpy as np

from agent.episode import EpisodeAgent
from agent.learner import Learner
from agent.user_policy import GuardedPolicy
from common.geodesy import GeoOrigin
from common.gil_switch import switch_interval
from common.rt_threads import promote_threads, realtime_threads
from groundstation.episode_types import StationSettings, Transition, draw_entry
from groundstation.link_types import LinkError, LinkSettings
from groundstation.router_client import ClockHoldSpec, emergency_hold, routed
from groundstation.station import GroundStation
from groundstation.vehicle_link import VehicleLink
from harness.config import EvadeConfig
from harness.flight.enemy_links import enemy_vehicle_links, link_settings
from harness.flight.provision import Autopilots
from harness.flight.result import FlyResult, add_episode, summary, write_entries
from harness.inprocess.components import (
    compile_decisions,
    guidance_params,
    make_learner,
    make_policy,
    weights_meta,
)
from harness.inprocess.user_policy import is_builtin, load_user_policy
from harness.inprocess.world import EVALUATE, TRAIN, spawn_streams
from harness.runs.store import RunStore

P = ParamSpec("P")


def _links(
    cfg: EvadeConfig, key: Any = None, urls: dict[str, str] | None = None
) -> tuple[VehicleLink, VehicleLink]:
    lk = cfg.link
    urls = urls or {"f": lk.f.url, "e": lk.e.url}
    origin = GeoOrigin(lk.origin.lat, lk.origin.lon, lk.origin.alt)

    def settings(name: str, v: Any) -> LinkSettings:
        return link_settings(cfg, name, urls[name], v.sysid, key)

    return VehicleLink(settings("f", lk.f), origin), VehicleLink(settings("e", lk.e), origin)


def realtime_wanted(cfg: EvadeConfig, kind: str | None) -> bool:
    """Whether the ground station's threads go to SCHED_RR for this run (``link.gs_realtime``:
    ``"px4"`` when the run started PX4 SITL itself, autopilot ``kind`` ``px4_sitl``)."""
    want = cfg.link.gs_realtime
    return want is True or (want == "px4" and kind == "px4_sitl")


def station_settings(cfg: EvadeConfig) -> StationSettings:
    """The ground station's timing from the config."""
    lk = cfg.link
    return StationSettings(
        decision_period=cfg.episode.decision_period,
        setpoint_rate=lk.setpoint_rate,
        telemetry_rate=lk.telemetry_rate,
        offboard_warmup=lk.offboard_warmup,
        entry=lk.entry,
        entry_delay_max=lk.entry_delay_max,
        loiter_tolerance=lk.loiter_tolerance,
        phase_timeout=lk.phase_timeout,
        speed_factor=lk.speed_factor,
        link_timeout=lk.link_timeout,
        entry_tolerance=lk.entry_tolerance,
        entry_attempts=lk.entry_attempts,
        max_picture_age=lk.max_picture_age,
        max_defer_wall=lk.max_defer_wall,
    )


def _flight_process(
    run: Callable[P, Coroutine[Any, Any, FlyResult]],
) -> Callable[P, Coroutine[Any, Any, FlyResult]]:
    """``run`` (:func:`fly`, whose first argument is the config) under the flight's process
    settings: the ground station's GIL switch interval (``link.gil_switch_ms``; MAVSDK calls
    back on threads of its own that must take the GIL: common/gil_switch.py) and, where
    ``link.gs_realtime`` allows, its threads at SCHED_RR (common/rt_threads.py)."""

    @functools.wraps(run)
    async def flight(*args: P.args, **kwargs: P.kwargs) -> FlyResult:
        cfg = args[0] if args else kwargs["cfg"]
        assert isinstance(cfg, EvadeConfig)
        link = cfg.link
        with switch_interval(link.gil_switch_ms), realtime_threads(link.gs_realtime is not False):
            return await run(*args, **kwargs)

    return flight


@_flight_process
async def fly(
    cfg: EvadeConfig,
    *,
    policy: str | GuardedPolicy,
    episodes: int,
    store: RunStore,
    train: bool = False,
    learner: Learner | None = None,
    on_episode: Callable[[FlyResult], None] | None = None,
    log: Callable[[Transition], None] | None = None,
    autopilots: Autopilots | None = None,
    observer: Callable[[str, GroundStation], None] | None = None,
    stop: Callable[[], bool] | None = None,
    pairs: int = 1,
    stations: str = "loop",
    first: int = 0,
) -> FlyResult:
    """Fly ``episodes`` episodes of ``policy`` (or Sarsa learning with ``train``).

    ``first`` > 0 (one pair): fly only episodes ``first`` … ``episodes`` − 1, each from its own
    drawn entry (all ``episodes`` entries are drawn up front as always, so episode k meets the
    same entry as in a run from 0) and stored under its number — a resumed run
    (:mod:`harness.experiments.ladder`).

    ``pairs`` P > 1: P emulated vehicle pairs share the run (:func:`harness.flight.pairs.
    fly_pairs`, which starts them itself: ``autopilots`` must be None), with train, observer
    (pair 0's) and stop as here; each pair's links through a link router of its own.

    ``policy``: a built-in's name, a user policy's ``--policy`` text (loaded here, threaded:
    :mod:`harness.inprocess.user_policy`) or a loaded :class:`agent.user_policy.GuardedPolicy`.
    A user policy's fault aborts its episode (ABORT, not counted; both vehicles told to hold by
    the ground station); the run goes on, and stops as for any abort after more than
    ``link.max_aborts`` in a row. Its wall time per decision is in ``result.policy``.

    ``stop``: asked before every episode; True ends the run as a cancellation does (both
    vehicles told to hold, the run marked interrupted) — the Ctrl-C of ``evade fly``, which
    also cancels the flight, so a cancellation lost on the way still stops it.

    ``autopilots`` starts the vehicles in the run's folder (:func:`emulated_vehicles`,
    :func:`px4_sitl_vehicles`); without it they must be running already. ``observer`` is the
    ground station's observer hook (:class:`harness.flight.live_view.LiveView`'s ``observe``).
    """
    if pairs > 1:
        from harness.flight.pairs import fly_pairs  # the pairs build on this module's parts

        if autopilots is not None:
            raise ValueError("pairs > 1 start their own emulated vehicles: autopilots is None")
        if first:
            raise ValueError("first > 0 resumes a one-pair run: pairs is 1")
        text = policy.name if isinstance(policy, GuardedPolicy) else policy
        return await fly_pairs(
            cfg, policy=text, episodes=episodes, store=store, pairs=pairs, stations=stations,
            learner=learner, on_episode=on_episode, log=log, train=train,
            observer=observer, stop=stop,
        )  # fmt: skip
    if isinstance(policy, str) and not train and not is_builtin(policy):
        policy = load_user_policy(policy, cfg, threaded=True)
    user = policy if isinstance(policy, GuardedPolicy) else None
    name = policy.name if isinstance(policy, GuardedPolicy) else policy
    if (train or name == "learned") and learner is None:
        learner = make_learner(cfg)
    compile_decisions(cfg, name)
    streams = spawn_streams(cfg.seed, TRAIN if train else EVALUATE)
    agent = EpisodeAgent(
        cfg.scenario_tuple(),
        streams.policy,
        max_steps=cfg.episode.max_steps,
        policy=None if train else user or make_policy(name, cfg, learner),
        learner=learner if (train or name == "learned") else None,
        learning=train,
    )
    key = cfg.link.signing.load() if cfg.link.signing else None  # ConfigError before the run
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    result = FlyResult(run_id)
    f, e = _links(cfg, key, {"f": cfg.link.f.url, "e": cfg.link.e.url})
    more = enemy_vehicle_links(cfg, key)  # e2 …: a scenario's enemies after e
    gf, ge = guidance_params(cfg)
    result.run_dir = store.artefact_dir(run_id)
    vehicles = (
        autopilots(result.run_dir)
        if autopilots is not None
        else contextlib.nullcontext({"kind": "external"})
    )
    try:
        with vehicles as autopilot:
            key = autopilot.get("signing_key") or key  # --start-sim's per-run key
            hold_pids = autopilot.get("hold_pids")  # --start-px4 with SIH (clock_hold)
            autopilot = {
                k: v for k, v in autopilot.items() if k not in ("pid", "signing_key", "hold_pids")
            }
            autopilot["signing"] = key is not None
            result.autopilot = autopilot
            store.set_autopilot(run_id, autopilot)
            router = (
                routed(
                    [f, e, *more],
                    key=key,
                    log_path=result.run_dir / "router.log",
                    tlog_dir=result.run_dir if cfg.link.tlog else None,
                    faults=cfg.link.faults.link_faults(cfg.seed)
                    if cfg.link.faults.active
                    else None,
                    speed_factor=cfg.link.speed_factor,
                    **_clock_hold(cfg, hold_pids),
                )
                if cfg.link.router
                else contextlib.nullcontext(None)
            )
            with router as rt:
                watch = (
                    asyncio.get_running_loop().create_task(_watch_router(rt, f, e, *more))
                    if rt is not None
                    else None
                )
                try:
                    await _fly_episodes(
                        cfg,
                        result,
                        store,
                        f,
                        e,
                        gf,
                        ge,
                        streams,
                        agent,
                        policy=name,
                        episodes=episodes,
                        train=train,
                        log=log,
                        on_episode=on_episode,
                        observer=observer,
                        stop=stop,
                        first=first,
                        more=more,
                    )
                except (asyncio.CancelledError, KeyboardInterrupt):
                    result.status = "interrupted"
                    await _hold_both(f, e, *more)  # while the vehicles still run
                    raise
                finally:
                    if watch is not None:
                        watch.cancel()
                    if rt is not None and not rt.alive and not rt.final_stats:
                        for link, spec in zip((f, e, *more), rt.routes, strict=True):
                            emergency_hold(spec.url, link.settings.sysid, key)
                    # MAVSDK lets go of its router connections before the router stops, so it
                    # never reports "Connect error: Connection refused" at the end of a run
                    for link in (f, e, *more):
                        await link.close()
            if rt is not None:
                result.router = rt.final_stats
                result.faults = _fault_stats(rt.final_stats)
    except LinkError:
        result.status = "failed"
        raise
    finally:
        if user is not None:
            result.policy = {"name": name, **user.timing.summary(), "faults": len(user.faults)}
        if train and learner is not None:
            path = store.artefact_dir(run_id) / "weights.npz"
            result.weights = str(learner.save(path, weights_meta(cfg)))
        store.finish_run(run_id, result.status, summary(result))
        write_entries(result.run_dir, result)
        await f.close()
        await e.close()
        for link in more:
            await link.close()
    return result


def _fault_stats(router: dict[str, Any] | None) -> dict[str, Any] | None:
    """Each link's fault counters from the router's final stats (None without faults)."""
    out = {
        name: st["faults"]
        for name, st in (router or {}).items()
        if isinstance(st, dict) and st.get("faults")
    }
    return out or None


def _clock_hold(cfg: EvadeConfig, pids: list[int] | None) -> dict[str, Any]:
    """The router's clock hold for PX4 SITL with SIH that the run started (``pids``: one per
    link, f, e, e2 …), ``link.sih_world_lead`` autopilot s of lead (0: none)."""
    lead = cfg.link.sih_world_lead
    if not pids or lead <= 0:
        return {}
    return {"hold_pids": pids, "hold": ClockHoldSpec(lead_s=lead, resume_s=lead / 4)}


async def _watch_router(router: Any, f: VehicleLink, e: VehicleLink, *more: VehicleLink) -> None:
    """When the link router dies mid-run: every link fails with the reason at once (the
    episode aborts, not counted; the run stops, and the vehicles are sent to hold)."""
    reason = await router.watch()
    if reason:
        for link in (f, e, *more):
            if link.failure is None:
                link.failure = LinkError(f"{link.where()}: {reason}")


async def _fly_episodes(
    cfg: EvadeConfig,
    result: FlyResult,
    store: RunStore,
    f: VehicleLink,
    e: VehicleLink,
    gf: Any,
    ge: Any,
    streams: Any,
    agent: EpisodeAgent,
    *,
    policy: str,
    episodes: int,
    train: bool,
    log: Callable[[Transition], None] | None,
    on_episode: Callable[[FlyResult], None] | None,
    observer: Callable[[str, GroundStation], None] | None = None,
    stop: Callable[[], bool] | None = None,
    first: int = 0,
    more: list[VehicleLink] | None = None,
) -> None:
    """Connect, set up every vehicle and fly episodes ``first`` … ``episodes`` − 1 into
    ``result`` and the store (``more``: the enemies' links after e)."""
    more = more or []
    async with asyncio.TaskGroup() as tg:  # every link; the first failure cancels the others
        for link in (f, e, *more):
            tg.create_task(link.connect())
    gs = GroundStation(
        cfg.scenario_tuple(),
        f,
        e,
        guidance_f=gf,
        guidance_e=ge,
        settings=station_settings(cfg),
        rng=streams.entry,
        log=log,
        observer=observer,
        enemies=more,
    )
    if realtime_wanted(cfg, result.autopilot.get("kind")):  # MAVSDK's threads exist now
        promote_threads()  # common/rt_threads.py
    entries = draw_entries(cfg, streams.entry, episodes)
    await gs.setup()
    t_wall, t_ap = time.monotonic(), f.tel.time or 0.0
    phase = "train" if train else "test"
    name = "sarsa" if train else policy
    aborts = 0
    for i in range(first, episodes):
        if stop is not None and stop():
            raise asyncio.CancelledError  # fly() holds both vehicles, marks the run interrupted
        ep = await gs.run_episode(agent, entries[i])
        add_episode(store, result, phase=phase, policy=name, seed=cfg.seed, k=i, pair=0, ep=ep)
        result.autopilot_s = (f.tel.time or 0.0) - t_ap
        result.wall_s = time.monotonic() - t_wall
        if on_episode is not None:
            on_episode(result)
        if not ep.stats.ending.counted:  # LINK_LOST / ABORT (agent.mdp.is_counted)
            aborts += 1
            for link in gs.links:  # no link without its router: the run stops here
                if link.failure is not None and "link router died" in str(link.failure):
                    raise link.failure
            if aborts > cfg.link.max_aborts:
                raise LinkError(
                    f"{aborts} episodes in a row aborted; last: {ep.transitions[-1].detail}"
                )
            await _recover(gs, f, e, cfg)
        else:
            aborts = 0


def draw_entries(
    cfg: EvadeConfig, rng: np.random.Generator, episodes: int
) -> list[tuple[float, ...]]:
    """Every episode's start, drawn up front in episode order from the run's entry stream:
    episode k starts from the k-th draw whichever pair flies it and whatever aborted before."""
    s = cfg.scenario_tuple()
    return [draw_entry(rng, s, cfg.link.entry) for _ in range(episodes)]


async def _recover(gs: GroundStation, f: VehicleLink, e: VehicleLink, cfg: EvadeConfig) -> None:
    """After a lost link or a stuck phase: wait for both links, then set up again.

    Setup is idempotent: a vehicle that kept flying just gets its mission re-uploaded and
    goes back to its loiter circle; one that rebooted is armed and launched again.
    """
    for link in gs.links:  # fresh samples show whether the autopilot clock restarted
        await link.wait_samples(3, cfg.link.connect_timeout)
    gs.acknowledge_reboots()
    await gs.setup()


async def _hold_both(f: VehicleLink, e: VehicleLink, *more: VehicleLink) -> None:
    """Ctrl-C: every vehicle to AUTO.LOITER, each within a few seconds."""
    for link in (f, e, *more):
        try:
            async with asyncio.timeout(5.0):
                if link.tel.mode == "OFFBOARD":
                    await link.stop_offboard()  # MAVSDK puts it in AUTO.LOITER
                else:
                    await link.hold()
        except Exception as exc:  # Ctrl-C path: report it, go on with the other vehicle
            print(
                f"warning: {link.where()}: could not command Hold: {type(exc).__name__}: {exc}",
                file=sys.stderr,
            )
