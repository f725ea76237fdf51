"""``evade fly``: episodes through MAVLink with the ground station, stored like in-process runs.

The ground station (:mod:`groundstation.station`) speaks only MAVLink; this module builds it
from a config, optionally starts the emulated vehicles (``--start-sim``), writes every episode
to the run store with ``via = mavlink`` and reports progress (episodes, endings, real-time
factor = autopilot seconds per wall second).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import re
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.episode import EpisodeAgent
from agent.mdp import Ending
from agent.sarsa import SarsaLearner
from agent.tiles import TileCoder
from common.geodesy import GeoOrigin
from groundstation.router_client import emergency_hold, routed
from groundstation.station import (
    GroundStation,
    StationSettings,
    Transition,
    WireEpisode,
    draw_entry,
)
from groundstation.tlog import record_links
from groundstation.vehicle_link import LinkError, LinkSettings, VehicleLink
from harness.config import EvadeConfig
from harness.flight.fault_proxy import FaultLayer
from harness.flight.flight_logs import collect_emulator_ulogs, emulator_log_dir
from harness.inprocess.components import (
    compile_decisions,
    guidance_params,
    make_learner,
    make_policy,
    model_specs,
    weights_meta,
)
from harness.inprocess.world import EVALUATE, TRAIN, spawn_streams
from harness.runs.store import RunStore


@dataclass
class FlyResult:
    """What a ``fly`` run produced."""

    run_id: str
    episodes: list[WireEpisode] = field(default_factory=list)
    autopilot_s: float = 0.0
    wall_s: float = 0.0
    weights: str | None = None
    status: str = "done"
    autopilot: dict[str, Any] = field(default_factory=dict)
    run_dir: Path | None = None
    faults: dict[str, Any] | None = (
        None  # the fault proxies' counters (harness/flight/fault_proxy.py)
    )
    pairs: int = 1
    """Vehicle pairs that flew the run (``evade fly --pairs``)."""
    stations: str = "loop"
    """Where the pairs' ground stations ran: one event loop, or one process per pair."""
    indices: list[int] = field(default_factory=list)
    """Episode number of each entry of ``episodes`` (with several pairs they finish out of
    order; episode k always started from the k-th drawn entry)."""
    pair_of: list[int] = field(default_factory=list)
    """Which pair flew each entry of ``episodes``."""
    router: dict[str, Any] | None = None
    """The link router's final counters per vehicle (groundstation/link_router.py), with
    ``foreign_dropped``: frames of senders other than the latched partner, dropped."""
    cpu_s: dict[str, float] = field(default_factory=dict)
    """CPU seconds spent while the episodes were flown (after setup), by ``ground_stations``
    and ``emulators`` (``evade fly --pairs``; Linux /proc)."""

    @property
    def realtime_factor(self) -> float:
        """Autopilot seconds per wall second over the run, per vehicle pair."""
        return self.autopilot_s / self.wall_s / self.pairs if self.wall_s > 0 else 0.0

    @property
    def episodes_per_wall_s(self) -> float:
        """Episodes finished per wall second (setup excluded), all pairs together."""
        return len(self.episodes) / self.wall_s if self.wall_s > 0 else 0.0

    def endings(self) -> Counter[str]:
        """Ending names counted over the episodes."""
        return Counter(ep.stats.ending.name.lower() for ep in self.episodes)


def _port(url: str) -> int | None:
    m = re.search(r":(\d+)$", url)
    return int(m.group(1)) if m else None


Autopilots = Callable[[Path], AbstractContextManager[dict[str, Any]]]
"""Starts the vehicles of a run (given the run's folder) and yields which autopilot flies them,
as recorded in the store: ``{"kind": "emulated" | "px4_sitl" | "external", "version": …}``."""

EMULATED_PX4_VERSION = "v1.16.0"
"""The PX4 release the emulator is held to (tests/conformance, docs/conformance.md)."""


@contextlib.contextmanager
def emulated_vehicles(
    cfg: EvadeConfig,
    log_path: str | None = None,
    run_dir: Path | None = None,
    *,
    sign: bool = False,
) -> Iterator[dict[str, Any]]:
    """Start two emulated PX4s loitering at the loiter points on the config's link ports (one
    ``python -m sim_bridge`` process; ``log_path`` gets its output; the yielded ``pid`` is it).

    With ``run_dir`` they keep ULogs, collected into ``<run_dir>/ulog/<i>/`` when they stop as
    PX4 SITL's are (:mod:`harness.flight.flight_logs`). With ``sign`` and no ``link.signing`` they
    get a fresh per-run MAVLink 2 key (32 random bytes, never stored, printed or logged),
    yielded as ``signing_key`` for the link router (:func:`fly` takes it from there)."""
    import os

    from common.signing import SigningKey
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.emulator import with_ports

    s, link = cfg.scenario, cfg.link
    pf, pe = _port(link.f.url), _port(link.e.url)
    if pf is None or pe != pf + 1 or not link.f.url.startswith("udpin://"):
        raise LinkError("--start-sim needs link.f.url = udpin://HOST:P and link.e.url on P + 1")
    if (link.f.sysid, link.e.sysid) != (1, 2):
        raise LinkError("--start-sim starts vehicles with sysid 1 and 2 (PX4 SITL instances 0, 1)")
    key = (
        link.signing.load()
        if link.signing
        else SigningKey(os.urandom(32), "per-run")
        if sign
        else None
    )
    emu = EmulatorConfig(
        vehicles=2,
        dynamics=cfg.dynamics.model,
        speed_factor=link.speed_factor,
        models=model_specs(cfg),
        seed=cfg.seed,  # the in-process vehicles, noise and weather
        origin=GeoOrigin(link.origin.lat, link.origin.lon, link.origin.alt),
        homes=[(s.loiter_f_x, s.loiter_f_y), (s.loiter_e_x, s.loiter_e_y)],
        airborne=True,
        start_height=s.height,
        # set up as `evade preflight` expects: Hold on offboard loss, the configured loiter radius
        params={
            "NAV_LOITER_RAD": s.loiter_radius,
            "COM_OBL_RC_ACT": 5,
            "MIS_TKO_LAND_REQ": 0,
            **({"MAV_SIGN_CFG": 2} if key else {}),
            **link.sim_params,
        },
        log_dir=None if run_dir is None else str(emulator_log_dir(run_dir).resolve()),
        signing_key=key,
        gcs_streams=link.sim_gcs_streams,
    )
    if pf != 14540:
        emu = with_ports(emu, pf)
    try:
        with EmulatorProcess(emu, timeout=60.0, log_path=log_path) as proc:
            pid = proc.proc.pid if proc.proc is not None else None
            per_run = {"signing_key": key} if key is not None and not link.signing else {}
            yield {
                "kind": "emulated",
                "version": EMULATED_PX4_VERSION,
                "dynamics": emu.dynamics,
                "pid": pid,
                **per_run,
            }
    finally:
        if run_dir is not None:
            collect_emulator_ulogs(run_dir)


def px4_instances(cfg: EvadeConfig) -> tuple[int, int]:
    """PX4 SITL instance numbers of f and e from the config's ports (14540 + i, sysid i + 1).

    Raises:
        LinkError: when the link section is not PX4 SITL's layout.
    """
    pf, pe = _port(cfg.link.f.url), _port(cfg.link.e.url)
    if pf is None or pe is None or not cfg.link.f.url.startswith("udpin://"):
        raise LinkError("--start-px4 needs link.f/e.url = udpin://127.0.0.1:14540+i")
    i_f, i_e = pf - 14540, pe - 14540
    if not (0 <= i_f <= 9 and i_e == i_f + 1):
        raise LinkError(
            f"--start-px4: link ports {pf}, {pe} are not PX4 SITL instances i, i + 1 "
            "(offboard API 14540 + i; px4-rc.mavlink)"
        )
    for name, v, i in (("f", cfg.link.f, i_f), ("e", cfg.link.e, i_e)):
        if v.sysid != i + 1:
            raise LinkError(
                f"--start-px4: link.{name}.sysid must be {i + 1} (PX4 instance {i} "
                "has MAV_SYS_ID i + 1, rcS)"
            )
    return i_f, i_e


def simulator_config_file(cfg: EvadeConfig, path: Path) -> Path:
    """Write the HIL simulator's settings from the run's config (one JSON file for
    ``python -m sim_bridge --px4 --config FILE``; the runner adds only the process wiring:
    instances, port, speed factor): the origin, the run's seed and each instance's weather —
    f's and e's from ``dynamics.jsbsim`` as in-process (calm for f, light Dryden turbulence for
    e by default, :func:`harness.inprocess.components.model_specs`)."""
    from sim_bridge.plain import to_plain
    from sim_bridge.px4sim import Px4SimConfig

    o = cfg.link.origin
    spec_f, spec_e = model_specs(cfg)
    sim = Px4SimConfig(
        origin=GeoOrigin(o.lat, o.lon, o.alt),
        seed=cfg.seed,
        instance_weather={0: spec_f.weather, 1: spec_e.weather},
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(to_plain(sim), indent=1, allow_nan=False), encoding="utf-8")
    return path


def px4_sitl_vehicles(
    cfg: EvadeConfig, *, px4_dir: str | None = None, simulator: str = "jsbsim"
) -> Autopilots:
    """Two real PX4 SITL instances (:mod:`harness.autopilots.sitl`) flying evade's JSBSim aircraft.

    The simulator (``python -m sim_bridge --px4``) starts each aircraft at rest on a catapult
    launcher; the ground station arms it and commands a takeoff, PX4 runs the motor up, the
    catapult fires and PX4 flies the climb-out. evade's parameters
    (:mod:`harness.autopilots.params`) are set over MAVLink after boot. PX4's ULog files end up in
    ``<run folder>/ulog/<i>/``.
    """
    from harness.autopilots.locate import Px4NotFoundError, require_px4
    from harness.autopilots.params import evade_params
    from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig, Px4SitlError

    first, _ = px4_instances(cfg)
    try:
        build = require_px4(px4_dir)
    except Px4NotFoundError as exc:
        raise LinkError(str(exc)) from None

    @contextlib.contextmanager
    def start(run_dir: Path) -> Iterator[dict[str, Any]]:
        sitl_cfg = Px4SitlConfig(
            build=build,
            run_dir=run_dir,
            instances=(first, first + 1),
            simulator=simulator,
            speed_factor=cfg.link.speed_factor,
            params=evade_params(cfg),
            sim_args=("--config", str(simulator_config_file(cfg, run_dir / "simulator.json"))),
        )
        sitl = Px4Sitl(sitl_cfg)
        try:
            instances = sitl.start()
        except Px4SitlError as exc:
            raise LinkError(f"PX4 SITL did not start: {exc}") from None
        try:
            yield {
                "kind": "px4_sitl",
                "version": instances[0].version,
                "git_hash": instances[0].git_hash,
                "build": str(build.root),
                "found_by": build.source,
                "simulator": simulator,
                "instances": [i.index for i in instances],
                "speed_factor": cfg.link.speed_factor,
            }
        finally:
            sitl.stop()

    return start


def _links(
    cfg: EvadeConfig, key: Any = None, urls: dict[str, str] | None = None
) -> tuple[VehicleLink, VehicleLink]:
    lk = cfg.link
    urls = urls or {"f": lk.f.url, "e": lk.e.url}
    origin = GeoOrigin(lk.origin.lat, lk.origin.lon, lk.origin.alt)

    def settings(name: str, v: Any) -> LinkSettings:
        return LinkSettings(
            name,
            urls[name],
            v.sysid,
            connect_timeout=lk.connect_timeout,
            command_timeout=lk.command_timeout,
            retries=lk.command_retries,
            link_timeout=lk.link_timeout,
            signing=key,
        )

    return VehicleLink(settings("f", lk.f), origin), VehicleLink(settings("e", lk.e), origin)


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
        max_picture_age=lk.max_picture_age,
    )


async def fly(
    cfg: EvadeConfig,
    *,
    policy: str,
    episodes: int,
    store: RunStore,
    train: bool = False,
    coder: TileCoder | None = None,
    learner: SarsaLearner | None = None,
    on_episode: Callable[[FlyResult], None] | None = None,
    log: Callable[[Transition], None] | None = None,
    autopilots: Autopilots | None = None,
    observer: Callable[[str, GroundStation], None] | None = None,
    stop: Callable[[], bool] | None = None,
) -> FlyResult:
    """Fly ``episodes`` episodes of ``policy`` (or Sarsa learning with ``train``).

    ``stop``: asked before every episode; True ends the run as a cancellation does (both
    vehicles told to hold, the run marked interrupted) — the Ctrl-C of ``evade fly``, which
    also cancels the flight, so a cancellation lost on the way still stops it.

    ``autopilots`` starts the vehicles in the run's folder (:func:`emulated_vehicles`,
    :func:`px4_sitl_vehicles`); without it they must be running already. ``observer`` is the
    ground station's observer hook (:class:`harness.flight.live_view.LiveView`'s ``observe``).
    """
    if (train or policy == "learned") and (coder is None or learner is None):
        coder, learner = make_learner(cfg)
    compile_decisions(cfg, policy)
    streams = spawn_streams(cfg.seed, TRAIN if train else EVALUATE)
    agent = EpisodeAgent(
        cfg.scenario_tuple(),
        streams.policy,
        max_steps=cfg.episode.max_steps,
        policy=None if train else make_policy(policy, cfg, coder, learner),
        learner=learner if (train or policy == "learned") else None,
        coder=coder if (train or policy == "learned") else None,
        learning=train,
    )
    key = cfg.link.signing.load() if cfg.link.signing else None  # ConfigError before the run
    faults = FaultLayer({"f": cfg.link.f.url, "e": cfg.link.e.url}, cfg.link.faults, cfg.seed)
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    result = FlyResult(run_id)
    f, e = _links(cfg, key, faults.urls)  # through the fault proxies when link.faults has any
    gf, ge = guidance_params(cfg)
    result.run_dir = store.artefact_dir(run_id)
    if cfg.link.tlog and not cfg.link.router:  # tlog hook: <run>/f.tlog, e.tlog (tlog.py)
        record_links(result.run_dir, f, e)
    vehicles = (
        autopilots(result.run_dir)
        if autopilots is not None
        else contextlib.nullcontext({"kind": "external"})
    )
    try:
        with vehicles as autopilot, faults:
            key = autopilot.get("signing_key") or key  # --start-sim's per-run key
            autopilot = {k: v for k, v in autopilot.items() if k not in ("pid", "signing_key")}
            autopilot["signing"] = key is not None
            result.autopilot = autopilot
            store.set_autopilot(run_id, autopilot)
            router = (
                routed(
                    [f, e],
                    key=key,
                    log_path=result.run_dir / "router.log",
                    tlog_dir=result.run_dir if cfg.link.tlog else None,
                )
                if cfg.link.router
                else contextlib.nullcontext(None)
            )
            with router as rt:
                watch = (
                    asyncio.get_running_loop().create_task(_watch_router(rt, f, e))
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
                        policy=policy,
                        episodes=episodes,
                        train=train,
                        log=log,
                        on_episode=on_episode,
                        observer=observer,
                        stop=stop,
                    )
                except (asyncio.CancelledError, KeyboardInterrupt):
                    result.status = "interrupted"
                    await _hold_both(f, e)  # while the vehicles still run
                    raise
                finally:
                    if watch is not None:
                        watch.cancel()
                    if rt is not None and not rt.alive and not rt.final_stats:
                        for link, spec in zip((f, e), rt.routes, strict=True):
                            emergency_hold(spec.url, link.settings.sysid, key)
            if rt is not None:
                result.router = rt.final_stats
    except LinkError:
        result.status = "failed"
        raise
    finally:
        result.faults = faults.stats()
        if train and learner is not None:
            path = store.artefact_dir(run_id) / "weights.npz"
            result.weights = str(learner.save(path, weights_meta(cfg), coder))
        store.finish_run(run_id, result.status, summary(result))
        write_entries(result.run_dir, result)
        await f.close()
        await e.close()
    return result


async def _watch_router(router: Any, f: VehicleLink, e: VehicleLink) -> None:
    """When the link router dies mid-run: both links fail with the reason at once (the
    episode aborts, not counted; the run stops, and the vehicles are sent to hold)."""
    reason = await router.watch()
    if reason:
        for link in (f, e):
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
) -> None:
    """Connect, set up both vehicles and fly the episodes into ``result`` and the store."""
    run_id = result.run_id
    async with asyncio.TaskGroup() as tg:  # both links; the first failure cancels the other
        tg.create_task(f.connect())
        tg.create_task(e.connect())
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
    )
    entries = draw_entries(cfg, streams.entry, episodes)
    await gs.setup()
    t_wall, t_ap = time.monotonic(), f.tel.time or 0.0
    phase = "train" if train else "test"
    name = "sarsa" if train else policy
    aborts = 0
    for i in range(episodes):
        if stop is not None and stop():
            raise asyncio.CancelledError  # fly() holds both vehicles, marks the run interrupted
        ep = await gs.run_episode(agent, entries[i])
        st = ep.stats
        store.add_episodes(
            run_id,
            phase=phase,
            policy=name,
            seed=cfg.seed,
            first=i,
            ending=np.array([int(st.ending)]),
            steps=np.array([st.steps]),
            ret=np.array([st.ret]),
            mean_q=np.array([st.mean_q]),
            sim_time=np.array([st.sim_time]),
            via="mavlink",
        )
        result.episodes.append(ep)
        result.indices.append(i)
        result.pair_of.append(0)
        result.autopilot_s = (f.tel.time or 0.0) - t_ap
        result.wall_s = time.monotonic() - t_wall
        if on_episode is not None:
            on_episode(result)
        if not ep.stats.ending.counted:  # LINK_LOST / ABORT (agent.mdp.is_counted)
            aborts += 1
            for link in (f, e):  # no link without its router: the run stops here
                if link.failure is not None and "link router died" in str(link.failure):
                    raise link.failure
            if aborts > cfg.link.max_aborts:
                raise LinkError(
                    f"{aborts} episodes in a row aborted; last: {ep.transitions[-1].detail}"
                )
            await _recover(gs, f, e, cfg)
        else:
            aborts = 0


def write_entries(run_dir: Path, result: FlyResult) -> Path:
    """``<run>/entries.json``: each flown episode's number, pair and drawn start
    (:func:`groundstation.station.draw_entry`), in episode order."""
    import json

    r = result
    index = r.indices if len(r.indices) == len(r.episodes) else range(len(r.episodes))
    pair = r.pair_of if len(r.pair_of) == len(r.episodes) else [0] * len(r.episodes)
    rows = [
        {"episode": k, "pair": p, "entry": list(ep.entry) if ep.entry else None}
        for k, p, ep in sorted(zip(index, pair, r.episodes, strict=True), key=lambda x: x[0])
    ]
    path = run_dir / "entries.json"
    path.write_text(json.dumps(rows, indent=1))
    return path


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
    for link in (f, e):  # fresh samples show whether the autopilot clock restarted
        await link.wait_samples(3, cfg.link.connect_timeout)
    gs.acknowledge_reboots()
    await gs.setup()


async def _hold_both(f: VehicleLink, e: VehicleLink) -> None:
    """Ctrl-C: both vehicles to AUTO.LOITER, each within a few seconds."""
    for link in (f, e):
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


def summary(result: FlyResult) -> dict[str, Any]:
    """The run's summary for the store and the console."""
    counted = [ep for ep in result.episodes if ep.stats.ending.counted]
    n = max(len(counted), 1)
    late = np.array([x for ep in result.episodes for x in ep.decision_lateness])
    index = result.indices if len(result.indices) == len(result.episodes) else None
    lateness = (
        {
            "mean": float(late.mean()),
            "p95": float(np.percentile(late, 95)),
            "max": float(late.max()),
            "decisions": int(late.size),
        }
        if late.size
        else None
    )
    return {
        "episodes": len(result.episodes),
        "counted": len(counted),
        "endings": {k: v for k, v in result.endings().items()},
        "fractions": {
            ending.name.lower(): sum(ep.stats.ending == ending for ep in counted) / n
            for ending in (Ending.GOAL, Ending.COLLISION, Ending.ATTACK, Ending.OUT, Ending.TIMEOUT)
        },
        "realtime_factor": result.realtime_factor,
        "autopilot_s": result.autopilot_s,
        "wall_s": result.wall_s,
        "weights": result.weights,
        "status": result.status,
        "autopilot": result.autopilot,
        "decision_lateness_s": lateness,
        **({"router": result.router} if result.router else {}),
        **({"faults": result.faults} if result.faults else {}),
        "pairs": result.pairs,
        "stations": result.stations,
        "episodes_per_wall_s": result.episodes_per_wall_s,
        "cpu_s": result.cpu_s or None,
        "not_counted": [
            {
                "episode": index[i] if index else i,
                "ending": ep.stats.ending.name.lower(),
                "reason": ep.transitions[-1].detail if ep.transitions else "",
            }
            for i, ep in enumerate(result.episodes)
            if not ep.stats.ending.counted
        ],
    }
