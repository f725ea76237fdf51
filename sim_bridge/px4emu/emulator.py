"""N emulated vehicles, in-process or as a subprocess.

In-process (tests, ``evade sim``)::

    async with run_vehicles(EmulatorConfig(vehicles=2, speed_factor=5)) as swarm:
        swarm.vehicles[0].mode  # FlightMode.AUTO_LOITER

Subprocess (conformance tests, the ground station's tests)::

    with EmulatorProcess(EmulatorConfig(vehicles=1, api_port=24540, ...)) as proc:
        ...  # connect MAVSDK to udpin://127.0.0.1:24540

Ports of instance i, as PX4 SITL: offboard-API link to ``api_port + i`` bound on
``api_bind_port + i``; GCS link to ``gcs_port`` bound on ``gcs_bind_port + i``. One process may
run instances ``first_instance`` … ``first_instance + vehicles - 1`` (``python -m sim_bridge
--instance I``, as PX4 SITL's ``px4 -i I``): ``evade fly --start-sim`` with
``link.sim_processes: vehicle`` runs one process per vehicle, as PX4 SITL runs one ``px4`` per
instance, so each vehicle has a core of its own (:func:`harness.flight.provision.
emulated_vehicles`; the default is one process for all).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from collections import deque
from collections.abc import AsyncIterator, Sequence
from dataclasses import dataclass, field, fields, replace

from common.gc_pauses import freeze_heap
from common.ports import (
    API_BIND_PORT,
    API_PORT,
    BLOCK_API,
    BLOCK_API_BIND,
    BLOCK_GCS,
    BLOCK_GCS_BIND,
    GCS_BIND_PORT,
)
from common.processes import spawn, terminate
from sim_bridge.model_spec import ModelSpec
from sim_bridge.px4emu.geo import GeoOrigin
from sim_bridge.px4emu.lockstep import local_group
from sim_bridge.px4emu.udp_link import PortInUseError
from sim_bridge.px4emu.vehicle_config import VehicleConfig, VehicleSettings
from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

__all__ = ["EmulatorConfig", "EmulatorProcess", "PortInUseError", "Swarm", "run_vehicles", "serve"]

READY_LINE = "px4emu ready"
STATS_LINE = "px4emu stats vehicle"
"""Prefix of the line each vehicle's counters (:meth:`EmulatedVehicle.stats`, JSON) are printed
with when :func:`serve` stops: simulation steps, schedule rebases and the simulated seconds
given up in them (the emulator could not keep K), frames per link."""
EXIT_VEHICLE_FAILED = 3
"""Exit status of ``python -m sim_bridge`` when a vehicle's task failed (see :func:`serve`)."""
OUTPUT_LINES_KEPT = 500
"""Lines of an emulator child's output kept in memory (all of them go to its log file)."""
SIGNING_KEY_ENV = "EVADE_EMULATOR_SIGNING_KEY"
"""Environment variable through which :class:`EmulatorProcess` hands its child the key."""
SENSOR_DEFAULTS = {"SIM_GPS_FIX": 3, "SIM_GPS_USED": 10, "SIM_BAT_PCT": 100}


class EmulatorStartError(RuntimeError):
    """The emulator child process did not come up (its output is in the message)."""


@dataclass(frozen=True)
class EmulatorConfig(VehicleSettings):
    """N vehicles (ports as PX4 SITL by default); the settings they share are the fields of
    :class:`sim_bridge.px4emu.vehicle_config.VehicleSettings` (origin, dynamics, speed factor
    K, dt, hosts, GCS port, airborne and start height, seed, signing key, GCS streams, PX4
    release), written there once and handed to every :class:`VehicleConfig` as they are.

    Attributes:
        vehicles: N ≥ 1.
        first_instance: the PX4 SITL instance number of this process's first vehicle (≥ 0;
            PX4's ``px4 -i``): vehicle j is instance ``first_instance + j``, with that
            instance's ports, sysid, random generator and ULog folder.
        homes: home (x North, y East) m per vehicle of this process (default: instance i at
            30·i m east).
        api_port, api_bind_port, gcs_bind_port: instance 0's UDP ports; instance i's are + i.
        params: PX4 parameter overrides for every vehicle.
        signing_key (shared): a child process gets it in the environment variable
            :data:`SIGNING_KEY_ENV`, never on its command line (which ``ps`` shows to every
            user).
        gps_fix, gps_satellites, battery_remaining: the sensor state every vehicle reports
            (GPS_FIX_TYPE, satellites, percent), to provoke failing checks; they become the
            simulator parameters SIM_GPS_FIX, SIM_GPS_USED and SIM_BAT_PCT (:mod:`.params`),
            which can also be changed at run time with PARAM_SET.
        models: each instance's flight model (:class:`sim_bridge.model_spec.ModelSpec`:
            kinematic noise, JSBSim rate and weather), one per vehicle; None: ``dynamics``'s
            defaults for all.
        seed: the run's seed (vehicle i's random generator: SeedSequence([seed, i])).
        log_dir: where the vehicles keep their ULogs: vehicle i in ``<log_dir>/<i>/<date>/
            <time>.ulg``, one file per arming (:mod:`.flight_log`), downloadable with the
            MAVLink log protocol (:mod:`.log_handler`); None (default) keeps no logs.

    A configuration travels to the child process as one JSON file (:meth:`to_json`,
    ``python -m sim_bridge --config FILE``), not as a flag list.
    """

    vehicles: int = 2
    first_instance: int = 0
    homes: Sequence[tuple[float, float]] | None = None
    api_port: int = API_PORT
    api_bind_port: int = API_BIND_PORT
    gcs_bind_port: int = GCS_BIND_PORT
    params: dict[str, float] = field(default_factory=dict)
    gps_fix: int = 3
    gps_satellites: int = 10
    battery_remaining: int = 100
    models: Sequence[ModelSpec] | None = None
    log_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.first_instance < 0:
            raise ValueError(f"first_instance must be >= 0, got {self.first_instance}")
        if self.models is not None:
            if len(self.models) != self.vehicles:
                raise ValueError(f"{len(self.models)} models for {self.vehicles} vehicles")
            if any(m.dynamics != self.dynamics for m in self.models):
                raise ValueError(f"every model must have dynamics {self.dynamics!r}")

    def to_json(self) -> str:
        """Every setting as JSON (:meth:`from_json` reads it back, strictly) — except the
        signing key, which never goes into a file (:data:`SIGNING_KEY_ENV`)."""
        data = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "signing_key"}
        data["origin"] = {"lat": self.origin.lat, "lon": self.origin.lon, "alt": self.origin.alt}
        data["homes"] = [list(h) for h in self.homes] if self.homes is not None else None
        data["models"] = [m.to_dict() for m in self.models] if self.models is not None else None
        data["params"] = dict(self.params)
        return json.dumps(data, indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text: str) -> EmulatorConfig:
        """The configuration of :meth:`to_json`'s output.

        Raises:
            ValueError: not JSON, an unknown key, a wrong type or a value out of range.
        """
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            raise ValueError(f"not JSON: {exc}") from None
        if not isinstance(data, dict):
            raise ValueError("the emulator configuration must be a JSON object")
        known = {f.name for f in fields(cls)} - {"signing_key"}
        if set(data) - known:
            raise ValueError(f"unknown keys {sorted(set(data) - known)}")
        out = dict(data)
        if "origin" in data:
            o = data["origin"]
            if not isinstance(o, dict) or set(o) != {"lat", "lon", "alt"}:
                raise ValueError("origin must be {lat, lon, alt}")
            out["origin"] = GeoOrigin(float(o["lat"]), float(o["lon"]), float(o["alt"]))
        if data.get("homes") is not None:
            out["homes"] = [(float(x), float(y)) for x, y in data["homes"]]
        if data.get("models") is not None:
            out["models"] = tuple(ModelSpec.from_dict(m) for m in data["models"])
        for name in (
            "vehicles",
            "first_instance",
            "api_port",
            "api_bind_port",
            "gcs_port",
            "gcs_bind_port",
            "gps_fix",
            "gps_satellites",
            "battery_remaining",
            "seed",
        ):
            if name in data and (isinstance(data[name], bool) or not isinstance(data[name], int)):
                raise ValueError(f"{name} must be an integer, got {data[name]!r}")
        if data.get("log_dir") is not None and not isinstance(data["log_dir"], str):
            raise ValueError(f"log_dir must be a path or null, got {data['log_dir']!r}")
        try:
            return cls(**out)
        except TypeError as exc:
            raise ValueError(str(exc)) from None

    def vehicle_configs(self) -> list[VehicleConfig]:
        """The per-instance configurations."""
        out = []
        for j in range(self.vehicles):
            i = self.first_instance + j
            home = self.homes[j] if self.homes else (0.0, 30.0 * i)
            out.append(
                VehicleConfig(
                    instance=i,
                    home=home,
                    api_port=self.api_port + i,
                    api_bind_port=self.api_bind_port + i,
                    gcs_bind_port=self.gcs_bind_port + i,
                    params={**self._sensor_params(), **self.params},
                    model=self.models[j] if self.models is not None else None,
                    log_dir=None if self.log_dir is None else os.path.join(self.log_dir, str(i)),
                    **self.shared(),
                )
            )
        return out

    def cli_args(self) -> list[str]:
        """The ``python -m sim_bridge`` arguments for this configuration."""
        o = self.origin
        flags = [
            ("--vehicles", str(self.vehicles)),
            ("--instance", str(self.first_instance)),
            ("--dynamics", self.dynamics),
            ("--origin", f"{o.lat},{o.lon},{o.alt}"),
            ("--bind", self.bind_host),
            ("--remote", self.remote_host),
            ("--api-port", str(self.api_port)),
            ("--api-bind-port", str(self.api_bind_port)),
            ("--gcs-port", str(self.gcs_port)),
            ("--gcs-bind-port", str(self.gcs_bind_port)),
        ]
        args = [arg for flag in flags for arg in flag]
        args += ["--speed-factor", str(self.speed_factor)]
        if self.gcs_streams != "px4":
            args += ["--gcs-streams", self.gcs_streams]
        if self.airborne:
            args += ["--airborne", "--start-height", str(self.start_height)]
        if self.log_dir is not None:
            args += ["--log-dir", str(self.log_dir)]
        for x, y in self.homes or ():
            args.append(f"--home={x!r},{y!r}")  # "=": a negative X is no option
        for name, value in self.params.items():
            args += ["--param", f"{name}={value}"]
        for name, value in self._sensor_params().items():
            if name not in self.params:
                args += ["--param", f"{name}={value}"]
        if self.signing_key is not None:
            args += ["--signing-key-env", SIGNING_KEY_ENV]
        return args

    def _sensor_params(self) -> dict[str, float]:
        """The simulator parameters of the sensor state that differ from the defaults."""
        state = {
            "SIM_GPS_FIX": self.gps_fix,
            "SIM_GPS_USED": self.gps_satellites,
            "SIM_BAT_PCT": self.battery_remaining,
        }
        return {k: float(v) for k, v in state.items() if v != SENSOR_DEFAULTS[k]}


@dataclass
class Swarm:
    """The running vehicles."""

    vehicles: list[EmulatedVehicle]
    config: EmulatorConfig

    def stats(self) -> list[dict[str, dict[str, int]]]:
        """Per-vehicle counters."""
        return [v.stats() for v in self.vehicles]

    async def wait_failure(self) -> EmulatedVehicle:
        """Wait until a vehicle has failed (its task died, see :mod:`.vehicle_node`); that one."""
        waits = {asyncio.ensure_future(v.failed.wait()): v for v in self.vehicles}
        try:
            done, _ = await asyncio.wait(waits, return_when=asyncio.FIRST_COMPLETED)
            return waits[next(iter(done))]
        finally:
            for w in waits:
                w.cancel()


@contextlib.asynccontextmanager
async def run_vehicles(config: EmulatorConfig | None = None) -> AsyncIterator[Swarm]:
    """Start N vehicles on the running loop; stop them on exit.

    Raises :class:`PortInUseError` (naming the port) before anything runs if a port is taken.
    """
    config = config or EmulatorConfig()
    configs = config.vehicle_configs()
    # the vehicles of this process on one simulation time (lockstep.py); the ones of a
    # process per vehicle share a file instead (VehicleSettings.lockstep_path)
    local = len(configs) > 1 and not any(c.lockstep_path for c in configs)
    steps = local_group(len(configs)) if local else [None] * len(configs)
    vehicles = [EmulatedVehicle(c, lockstep=s) for c, s in zip(configs, steps, strict=True)]
    started: list[EmulatedVehicle] = []
    try:
        for v in vehicles:
            await v.start()
            started.append(v)
        if local:  # one schedule: the last vehicle's start (the others wait for it)
            start = max(v.clock.start_wall for v in vehicles)
            for v in vehicles:
                v.clock.align(start)
        yield Swarm(vehicles, config)
    finally:
        for v in started:
            await v.stop()


async def serve(config: EmulatorConfig, stop: asyncio.Event) -> None:
    """Run until ``stop`` is set (the CLI's main).

    Raises:
        SystemExit: with :data:`EXIT_VEHICLE_FAILED` when a vehicle failed (its traceback is
            logged and its CRITICAL STATUSTEXT sent when it happens): every vehicle is stopped
            and the process ends non-zero, never left running half-frozen.
    """
    async with run_vehicles(config) as swarm:
        k = swarm.vehicles[0].clock.speed_factor
        for v in swarm.vehicles:
            c = v.cfg
            print(
                f"vehicle {c.sysid}: api {c.bind_host}:{c.api_bind_port} -> "
                f"{c.remote_host}:{c.api_port}, gcs {c.bind_host}:{c.gcs_bind_port} -> "
                f"{c.remote_host}:{c.gcs_port}",
                flush=True,
            )
            # what this vehicle flies, as the harness asked (tests read it back)
            print(
                f"vehicle {c.sysid} model: {json.dumps(c.model_spec.to_dict())} seed {c.seed}",
                flush=True,
            )
        freeze_heap()  # no full collection pauses the physics loops from here on (gc_pauses)
        print(
            f"{READY_LINE}: {len(swarm.vehicles)} vehicles, {config.dynamics}, K={k:g}", flush=True
        )
        stopped = asyncio.ensure_future(stop.wait())
        failed = asyncio.ensure_future(swarm.wait_failure())
        try:
            await asyncio.wait({stopped, failed}, return_when=asyncio.FIRST_COMPLETED)
        finally:
            stopped.cancel()
            failed.cancel()
        for v in swarm.vehicles:  # how well K was kept, what went over the links
            print(f"{STATS_LINE} {v.sysid}: {json.dumps(v.stats())}", flush=True)
        bad = [v for v in swarm.vehicles if v.failure is not None]
    if bad:
        for v in bad:
            print(f"error: vehicle {v.sysid} failed: {v.failure}", file=sys.stderr, flush=True)
        raise SystemExit(EXIT_VEHICLE_FAILED)


class EmulatorProcess:
    """``python -m sim_bridge`` as a child process (a context manager).

    Waits for the ready line (``timeout`` wall s); stop = SIGTERM, wait 3 s, kill.
    """

    def __init__(
        self, config: EmulatorConfig, *, timeout: float = 20.0, log_path: str | None = None
    ) -> None:
        self.config = config
        self.timeout = timeout
        self.log_path = log_path
        self.proc: subprocess.Popen[str] | None = None
        self.output: deque[str] = deque(maxlen=OUTPUT_LINES_KEPT)
        self._drain: threading.Thread | None = None
        self._config_path: str | None = None
        self._ready = threading.Event()
        self._deadline = 0.0

    def __enter__(self) -> EmulatorProcess:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> None:
        """Start the child and wait until it is ready (RuntimeError with its output if not).

        The child reads its whole configuration from one JSON file (:meth:`EmulatorConfig.
        to_json`), removed when the child stops.
        """
        self.launch()
        self.wait_ready()

    def launch(self) -> None:
        """Start the child without waiting for it (:meth:`wait_ready` waits): several
        children boot side by side."""
        fd, self._config_path = tempfile.mkstemp(prefix="evade-emulator-", suffix=".json")
        with os.fdopen(fd, "w") as fh:
            fh.write(self.config.to_json())
        cmd = [sys.executable, "-m", "sim_bridge", "--config", self._config_path]
        # the child stops by itself if this process dies (sim_bridge.__main__ watches its ppid)
        env = dict(os.environ, PYTHONUNBUFFERED="1", EVADE_PARENT_PID=str(os.getpid()))
        env.pop(SIGNING_KEY_ENV, None)  # a key only when this config has one
        if self.config.signing_key is not None:
            env[SIGNING_KEY_ENV] = self.config.signing_key.secret.hex()
        # common/processes.py; no PDEATHSIG: the child watches EVADE_PARENT_PID itself, and an
        # emulator may be started from a thread that ends before it (PDEATHSIG would fire then)
        self.proc = spawn(cmd, stdout=subprocess.PIPE, text=True, env=env, pdeathsig=False)
        # one thread reads the child's output from the first line on, so the wait for the
        # ready line is bounded by ``timeout`` even when the child prints nothing
        self._ready.clear()
        self._drain = threading.Thread(
            target=self._drain_output, daemon=True, name="emulator-output"
        )
        self._drain.start()
        self._deadline = time.monotonic() + self.timeout

    def wait_ready(self) -> None:
        """Wait until the launched child is ready, at most ``timeout`` wall s from its launch
        (:class:`EmulatorStartError` with its output, the child stopped, if not)."""
        drain, deadline = self._drain, self._deadline
        while drain is not None and time.monotonic() < deadline and drain.is_alive():
            if self._ready.wait(min(0.1, max(0.0, deadline - time.monotonic()))):
                return
        if self._ready.is_set():
            return
        self.stop()
        raise EmulatorStartError("emulator did not start:\n" + "\n".join(self.output))

    def _drain_output(self) -> None:
        """Read the child's output for as long as it runs (a full pipe would block the child):
        every line to ``log_path`` if given, the last OUTPUT_LINES_KEPT in ``output``."""
        proc = self.proc
        if proc is None or proc.stdout is None:
            return
        log = open(self.log_path, "a", encoding="utf-8") if self.log_path else None  # noqa: SIM115
        try:
            for line in proc.stdout:
                self.output.append(line.rstrip())
                if line.startswith(READY_LINE):
                    self._ready.set()
                if log is not None:
                    log.write(line)
                    log.flush()
        except (OSError, ValueError):  # the pipe closed under us at stop()
            pass
        finally:
            if log is not None:
                log.close()

    def stop(self) -> int | None:
        """Terminate the child; its exit code."""
        if self.proc is None:
            return None
        terminate(self.proc, grace=3.0)  # its process group: SIGTERM, 3 s, SIGKILL
        if self._drain is not None:
            self._drain.join(5.0)  # the child has exited: its output ends
            self._drain = None
        elif self.proc.stdout is not None:
            self.output.extend(self.proc.stdout.read().splitlines())
        if self.proc.stdout is not None:
            self.proc.stdout.close()
        code = self.proc.returncode
        self.proc = None
        if self._config_path is not None:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(self._config_path)
            self._config_path = None
        return code


def with_ports(config: EmulatorConfig, base: int) -> EmulatorConfig:
    """``config`` with every port moved into a block starting at ``base`` (for tests)."""
    return replace(
        config,
        api_port=base + BLOCK_API,
        api_bind_port=base + BLOCK_API_BIND,
        gcs_port=base + BLOCK_GCS,
        gcs_bind_port=base + BLOCK_GCS_BIND,
    )
