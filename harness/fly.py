"""``evade fly``: episodes through MAVLink with the ground station, stored like in-process runs.

The ground station (:mod:`groundstation.station`) speaks only MAVLink; this module builds it
from a config, optionally starts the emulated vehicles (``--start-sim``), writes every episode
to the run store with ``via = mavlink`` and reports progress (episodes, endings, real-time
factor = autopilot seconds per wall second).
"""

from __future__ import annotations

import asyncio
import contextlib
import re
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.episode import EpisodeAgent
from agent.frame import GeoOrigin
from agent.sarsa import SarsaLearner
from agent.tiles import TileCoder
from groundstation.link import LinkError, LinkSettings, VehicleLink
from groundstation.station import GroundStation, StationSettings, Transition, WireEpisode
from harness.components import guidance_params, make_learner, make_policy, weights_meta
from harness.config import EvadeConfig
from harness.store import RunStore
from harness.world import EVALUATE, TRAIN, spawn_streams


@dataclass
class FlyResult:
    """What a ``fly`` run produced."""

    run_id: str
    episodes: list[WireEpisode] = field(default_factory=list)
    autopilot_s: float = 0.0
    wall_s: float = 0.0
    weights: str | None = None
    status: str = "done"

    @property
    def realtime_factor(self) -> float:
        """Autopilot seconds per wall second over the run."""
        return self.autopilot_s / self.wall_s if self.wall_s > 0 else 0.0

    def endings(self) -> Counter[str]:
        """Ending names counted over the episodes."""
        return Counter(ep.stats.ending.name.lower() for ep in self.episodes)


def _port(url: str) -> int | None:
    m = re.search(r":(\d+)$", url)
    return int(m.group(1)) if m else None


@contextlib.contextmanager
def emulated_vehicles(cfg: EvadeConfig, log_path: str | None = None) -> Iterator[None]:
    """Start two emulated PX4s loitering at the loiter points on the config's link ports."""
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.runner import with_ports

    s, link = cfg.scenario, cfg.link
    pf, pe = _port(link.f.url), _port(link.e.url)
    if pf is None or pe != pf + 1 or not link.f.url.startswith("udpin://"):
        raise LinkError("--start-sim needs link.f.url = udpin://HOST:P and link.e.url on P + 1")
    if (link.f.sysid, link.e.sysid) != (1, 2):
        raise LinkError("--start-sim starts vehicles with sysid 1 and 2 (PX4 SITL instances 0, 1)")
    emu = EmulatorConfig(
        vehicles=2, dynamics=cfg.dynamics.model, speed_factor=link.speed_factor,
        origin=GeoOrigin(link.origin.lat, link.origin.lon, link.origin.alt),
        homes=[(s.loiter_f_x, s.loiter_f_y), (s.loiter_e_x, s.loiter_e_y)],
        airborne=True, start_height=s.height,
        # set up as `evade preflight` expects: Hold on offboard loss, the configured loiter radius
        params={"NAV_LOITER_RAD": s.loiter_radius, "COM_OBL_RC_ACT": 5, **link.sim_params},
    )  # fmt: skip
    if pf != 14540:
        emu = with_ports(emu, pf)
    with EmulatorProcess(emu, timeout=60.0, log_path=log_path):
        yield


def _links(cfg: EvadeConfig) -> tuple[VehicleLink, VehicleLink]:
    lk = cfg.link
    origin = GeoOrigin(lk.origin.lat, lk.origin.lon, lk.origin.alt)

    def settings(name: str, v: Any) -> LinkSettings:
        return LinkSettings(
            name,
            v.url,
            v.sysid,
            connect_timeout=lk.connect_timeout,
            command_timeout=lk.command_timeout,
            retries=lk.command_retries,
        )

    return VehicleLink(settings("f", lk.f), origin), VehicleLink(settings("e", lk.e), origin)


def station_settings(cfg: EvadeConfig) -> StationSettings:
    """The ground station's timing from the config."""
    lk = cfg.link
    return StationSettings(
        decision_period=cfg.episode.decision_period, setpoint_rate=lk.setpoint_rate,
        telemetry_rate=lk.telemetry_rate, offboard_warmup=lk.offboard_warmup,
        entry=lk.entry, entry_delay_max=lk.entry_delay_max, loiter_tolerance=lk.loiter_tolerance,
        phase_timeout=lk.phase_timeout, speed_factor=lk.speed_factor,
        link_timeout=lk.link_timeout,
    )  # fmt: skip


async def fly(cfg: EvadeConfig, *, policy: str, episodes: int, store: RunStore,
              train: bool = False, coder: TileCoder | None = None,
              learner: SarsaLearner | None = None,
              on_episode: Callable[[FlyResult], None] | None = None,
              log: Callable[[Transition], None] | None = None) -> FlyResult:  # fmt: skip
    """Fly ``episodes`` episodes of ``policy`` (or Sarsa learning with ``train``)."""
    if (train or policy == "learned") and (coder is None or learner is None):
        coder, learner = make_learner(cfg)
    streams = spawn_streams(cfg.seed, TRAIN if train else EVALUATE)
    agent = EpisodeAgent(
        cfg.scenario_tuple(), streams.policy, max_steps=cfg.episode.max_steps,
        policy=None if train else make_policy(policy, cfg, coder, learner),
        learner=learner if (train or policy == "learned") else None,
        coder=coder if (train or policy == "learned") else None, learning=train,
    )  # fmt: skip
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    result = FlyResult(run_id)
    f, e = _links(cfg)
    gf, ge = guidance_params(cfg)
    t_wall = time.monotonic()
    try:
        await asyncio.gather(f.connect(), e.connect())
        gs = GroundStation(
            cfg.scenario_tuple(),
            f,
            e,
            guidance_f=gf,
            guidance_e=ge,
            settings=station_settings(cfg),
            rng=streams.entry,
            log=log,
        )
        await gs.setup()
        t_wall, t_ap = time.monotonic(), f.tel.time or 0.0
        phase = "train" if train else "test"
        name = "sarsa" if train else policy
        aborts = 0
        for i in range(episodes):
            ep = await gs.run_episode(agent)
            st = ep.stats
            store.add_episodes(run_id, phase=phase, policy=name, seed=cfg.seed, first=i,
                               ending=np.array([int(st.ending)]), steps=np.array([st.steps]),
                               ret=np.array([st.ret]), mean_q=np.array([st.mean_q]),
                               sim_time=np.array([st.sim_time]), via="mavlink")  # fmt: skip
            result.episodes.append(ep)
            result.autopilot_s = (f.tel.time or 0.0) - t_ap
            result.wall_s = time.monotonic() - t_wall
            if on_episode is not None:
                on_episode(result)
            if ep.stats.ending.name in ("LINK_LOST", "ABORT"):
                aborts += 1
                if aborts > cfg.link.max_aborts:
                    raise LinkError(f"{aborts} episodes in a row aborted; last: "
                                    f"{ep.transitions[-1].detail}")  # fmt: skip
                await _recover(gs, f, e, cfg)
            else:
                aborts = 0
    except (asyncio.CancelledError, KeyboardInterrupt):
        result.status = "interrupted"
        await _hold_both(f, e)
        raise
    except LinkError:
        result.status = "failed"
        raise
    finally:
        if train and learner is not None:
            path = store.artefact_dir(run_id) / "weights.npz"
            result.weights = str(learner.save(path, weights_meta(cfg), coder))
        store.finish_run(run_id, result.status, summary(result))
        await f.close()
        await e.close()
    return result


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
        with contextlib.suppress(Exception):
            async with asyncio.timeout(5.0):
                if link.tel.mode == "OFFBOARD":
                    await link.stop_offboard()  # MAVSDK puts it in AUTO.LOITER
                else:
                    await link.hold()


_NOT_COUNTED = ("ABORT", "LINK_LOST")
"""Endings of episodes the wire could not fly (stored, not counted in the fractions)."""


def summary(result: FlyResult) -> dict[str, Any]:
    """The run's summary for the store and the console."""
    counted = [ep for ep in result.episodes if ep.stats.ending.terminated or
               ep.stats.ending.name == "TIMEOUT"]  # fmt: skip
    n = max(len(counted), 1)
    late = np.array([x for ep in result.episodes for x in ep.decision_lateness])
    lateness = (
        {"mean": float(late.mean()), "p95": float(np.percentile(late, 95)),
         "max": float(late.max()), "decisions": int(late.size)}
        if late.size else None
    )  # fmt: skip
    return {
        "episodes": len(result.episodes), "counted": len(counted),
        "endings": {k: v for k, v in result.endings().items()},
        "fractions": {name: sum(ep.stats.ending.name.lower() == name for ep in counted) / n
                      for name in ("goal", "collision", "attack", "out", "timeout")},
        "realtime_factor": result.realtime_factor, "autopilot_s": result.autopilot_s,
        "wall_s": result.wall_s, "weights": result.weights, "status": result.status,
        "decision_lateness_s": lateness,
        "not_counted": [
            {"episode": i, "ending": ep.stats.ending.name.lower(),
             "reason": ep.transitions[-1].detail if ep.transitions else ""}
            for i, ep in enumerate(result.episodes) if ep.stats.ending.name in _NOT_COUNTED
        ],
    }  # fmt: skip
