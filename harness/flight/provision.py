"""Provisioning the vehicles of a ``fly`` run: two emulated PX4s (``--start-sim``) or PX4 SITL
instances with evade's JSBSim HIL simulator or PX4's SIH (``--start-px4``), started in the run's
folder and stopped after it (:data:`Autopilots`)."""

from __future__ import annotations

import contextlib
import json
import re
from collections.abc import Callable, Iterator
from contextlib import AbstractContextManager
from pathlib import Path
from typing import Any

from common.geodesy import GeoOrigin
from groundstation.link_types import LinkError
from harness.config import EvadeConfig
from harness.flight.flight_logs import collect_emulator_ulogs, emulator_log_dir
from harness.inprocess.components import (
    model_specs,
)


def _port(url: str) -> int | None:
    m = re.search(r":(\d+)$", url)
    return int(m.group(1)) if m else None


Autopilots = Callable[[Path], AbstractContextManager[dict[str, Any]]]
"""Starts the vehicles of a run (given the run's folder) and yields which autopilot flies them,
as recorded in the store: ``{"kind": "emulated" | "px4_sitl" | "external", "version": …}``."""


EMULATED_PX4_VERSION = "v1.17.0"
"""The PX4 release the emulator emulates by default (``link.sim_px4_version``; each release it
can emulate is held to that PX4 by tests/conformance, docs/conformance.md)."""


@contextlib.contextmanager
def emulated_vehicles(
    cfg: EvadeConfig,
    log_path: str | None = None,
    run_dir: Path | None = None,
    *,
    sign: bool = False,
) -> Iterator[dict[str, Any]]:
    """Start the emulated PX4s (f, e and, with a second enemy, e2: ``scenario.n_enemies`` + 1,
    PX4 SITL instances 0, 1, 2 …) loitering at the loiter points on the config's link ports:
    all in one ``python -m sim_bridge`` process (``link.sim_processes: one``, the default), or one
    ``python -m sim_bridge --instance i`` per vehicle (``vehicle``), as PX4 SITL runs one ``px4
    -i i`` per instance. ``log_path`` gets their output; the yielded ``pids`` are theirs
    (``pid`` the first).

    With ``run_dir`` they keep ULogs, collected into ``<run_dir>/ulog/<i>/`` when they stop as
    PX4 SITL's are (:mod:`harness.flight.flight_logs`). With ``sign`` and no ``link.signing`` they
    get a fresh per-run MAVLink 2 key (32 random bytes, never stored, printed or logged),
    yielded as ``signing_key`` for the link router (:func:`fly` takes it from there)."""
    import os

    from common.signing import SigningKey
    from groundstation.enemies import e2_loiter
    from harness.config.enemy_links import enemy_links
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.emulator import with_ports

    s, link = cfg.scenario, cfg.link
    pf, pe = _port(link.f.url), _port(link.e.url)
    if pf is None or pe != pf + 1 or not link.f.url.startswith("udpin://"):
        raise LinkError("--start-sim needs link.f.url = udpin://HOST:P and link.e.url on P + 1")
    if (link.f.sysid, link.e.sysid) != (1, 2):
        raise LinkError("--start-sim starts vehicles with sysid 1 and 2 (PX4 SITL instances 0, 1)")
    more = enemy_links(cfg)  # e2 …: instances 2 … (px4-rc.mavlink 14540 + i, rcS sysid i + 1)
    for k, v in enumerate(more, start=2):
        if _port(v.url) != pf + k or v.sysid != k + 1 or not v.url.startswith("udpin://"):
            raise LinkError(
                f"--start-sim: enemy link {v.url} sysid {v.sysid} is not PX4 SITL instance {k} "
                f"(udpin://HOST:{pf + k}, sysid {k + 1})"
            )
    spec_f, spec_e = model_specs(cfg)
    key = (
        link.signing.load()
        if link.signing
        else SigningKey(os.urandom(32), "per-run")
        if sign
        else None
    )
    emu = EmulatorConfig(
        vehicles=2 + len(more),
        dynamics=cfg.dynamics.model,
        speed_factor=link.speed_factor,
        models=(spec_f, spec_e, *(spec_e for _ in more)),  # each enemy built like e
        seed=cfg.seed,  # the in-process vehicles, noise and weather
        origin=GeoOrigin(link.origin.lat, link.origin.lon, link.origin.alt),
        homes=[
            (s.loiter_f_x, s.loiter_f_y),
            (s.loiter_e_x, s.loiter_e_y),
            *(e2_loiter(cfg.scenario_tuple(), True) for _ in more),
        ],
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
        px4_version=link.sim_px4_version,
    )
    if pf != 14540:
        emu = with_ports(emu, pf)
    try:
        with contextlib.ExitStack() as stack:
            steps = None
            if link.sim_processes == "vehicle" and emu.vehicles > 1:
                steps = stack.enter_context(_lockstep_file(emu.vehicles))
            procs = [
                EmulatorProcess(c, timeout=60.0, log_path=log_path)
                for c in _processes(emu, link.sim_processes, steps)
            ]
            for proc in procs:  # every child boots at once, then each is waited for
                stack.callback(proc.stop)
                proc.launch()
            for proc in procs:
                proc.wait_ready()
            pids = [proc.proc.pid for proc in procs if proc.proc is not None]
            per_run = {"signing_key": key} if key is not None and not link.signing else {}
            yield {
                "kind": "emulated",
                "version": f"v{link.sim_px4_version}.0",
                "dynamics": emu.dynamics,
                "pid": pids[0] if pids else None,
                "pids": pids,
                **per_run,
            }
    finally:
        if run_dir is not None:
            collect_emulator_ulogs(run_dir)


@contextlib.contextmanager
def _lockstep_file(instances: int) -> Iterator[str]:
    """The shared step counts of emulators in separate processes (:mod:`sim_bridge.px4emu.
    lockstep`), in memory (``/dev/shm``) where the machine has it; removed afterwards."""
    import os
    import tempfile

    from sim_bridge.px4emu.lockstep import create

    where = "/dev/shm" if os.path.isdir("/dev/shm") and os.access("/dev/shm", os.W_OK) else None
    fd, path = tempfile.mkstemp(prefix="evade-lockstep-", suffix=".bin", dir=where)
    os.close(fd)
    try:
        create(path, instances)
        yield path
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(path)


def _processes(emu: Any, how: str, lockstep_path: str | None = None) -> list[Any]:
    """The emulator processes' configurations: ``emu`` itself (``how`` = "one"), or one per
    vehicle ("vehicle"): instance i alone, with its home and model (PX4 SITL's ``px4 -i i``),
    all on the shared step counts at ``lockstep_path`` (:mod:`sim_bridge.px4emu.lockstep`)."""
    from dataclasses import replace

    if how == "one" or emu.vehicles == 1:
        return [emu]
    return [
        replace(
            emu,
            vehicles=1,
            first_instance=emu.first_instance + j,
            homes=None if emu.homes is None else [emu.homes[j]],
            models=None if emu.models is None else (emu.models[j],),
            lockstep_path=lockstep_path,
        )
        for j in range(emu.vehicles)
    ]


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
        # every enemy after e flies e's weather (instance 2 …, as the emulator builds it)
        instance_weather={
            i: spec_f.weather if i == 0 else spec_e.weather
            for i in range(1 + cfg.scenario_tuple().n_enemies)
        },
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
    from harness.config.enemy_links import enemy_links

    first, _ = px4_instances(cfg)
    more = enemy_links(cfg)  # e2 …: PX4 instances first + 2 … (14540 + i, sysid i + 1)
    for k, v in enumerate(more, start=first + 2):
        if _port(v.url) != 14540 + k or v.sysid != k + 1:
            raise LinkError(
                f"--start-px4: enemy link {v.url} sysid {v.sysid} is not PX4 SITL instance {k} "
                f"(udpin://127.0.0.1:{14540 + k}, sysid {k + 1}; px4-rc.mavlink, rcS)"
            )
    try:
        build = require_px4(px4_dir)
    except Px4NotFoundError as exc:
        raise LinkError(str(exc)) from None

    @contextlib.contextmanager
    def start(run_dir: Path) -> Iterator[dict[str, Any]]:
        sitl_cfg = Px4SitlConfig(
            build=build,
            run_dir=run_dir,
            instances=tuple(range(first, first + 2 + len(more))),
            simulator=simulator,
            speed_factor=cfg.link.speed_factor,
            params=evade_params(cfg),
            sim_args=("--config", str(simulator_config_file(cfg, run_dir / "simulator.json"))),
            # the HIL lockstep pair on one core ("hil", "all"); SIH's too with "all" (default)
            pin_cores=cfg.link.px4_pin_cores == "all"
            or (cfg.link.px4_pin_cores == "hil" and simulator == "jsbsim"),
            sim_processes=cfg.link.hil_processes,
            nice=cfg.link.px4_nice,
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
                # SIH: each instance its own world clock, held together by the router
                "hold_pids": [i.pid for i in instances] if simulator == "sih" else None,
            }
        finally:
            sitl.stop()

    return start
