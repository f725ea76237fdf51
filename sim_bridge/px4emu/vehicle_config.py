"""Configuration of one emulated vehicle and the flight model it flies.

``dynamics="jsbsim"`` flies :class:`sim_bridge.dynamics.JSBSimVehicle` (aerosonde_mini under the
PX4-like attitude controller), ``"kinematic"`` the surrogate :class:`sim_bridge.kinematic.
KinematicVehicle`; both behind :class:`sim_bridge.vehicle.Vehicle`, with the trim thrust the
guidance (:mod:`sim_bridge.navigation`) uses as its feed-forward.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, fields
from typing import Any

from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, GCS_PORT
from common.signing import SigningKey
from sim_bridge.model_spec import DYNAMICS, ModelSpec, build_model
from sim_bridge.px4emu.geo import GeoOrigin
from sim_bridge.px4emu.px4_release import DEFAULT_LINE, release
from sim_bridge.vehicle import Vehicle

GCS_STREAMS = ("px4", "wall", "off")
"""What the GCS link streams by default: ``px4`` PX4's ``normal``-mode rates in simulation time
(as PX4 SITL in lockstep: K times as many per wall second), ``wall`` the same rates in wall time
(for a human's QGroundControl or MAVProxy at K > 1: ~260 messages a wall second per vehicle at
any K, instead of ~260 K), ``off`` none (HEARTBEAT and replies still go out; a GCS can ask for
any stream with SET_MESSAGE_INTERVAL)."""


@dataclass(frozen=True)
class VehicleSettings:
    """The settings every emulated vehicle of a run shares, written once: the base of both
    :class:`sim_bridge.px4emu.emulator.EmulatorConfig` (the run's N vehicles, built from the
    harness config and sent to the child as JSON) and :class:`VehicleConfig` (one vehicle,
    built from it: :meth:`~sim_bridge.px4emu.emulator.EmulatorConfig.vehicle_configs`).

    Attributes:
        origin: local frame origin (lat/lon degrees, alt AMSL m).
        dynamics: "kinematic" or "jsbsim".
        speed_factor: K > 0, simulation seconds per wall second (the harness passes its
            config's ``link.speed_factor``; nothing here reads the environment).
        dt: physics step, simulation s.
        bind_host, remote_host: local address to bind, address to send to.
        gcs_port: the GCS's UDP port (remote; PX4 SITL: 14550 for every instance).
        airborne: start armed, launched, AUTO.LOITER at ``start_height`` m.
        seed: the run's seed; vehicle i's random generator is seeded by (seed, i).
        signing_key: the MAVLink 2 signing key the vehicles start with (None: signing off
            until a SETUP_SIGNING; :mod:`.signing`). Never printed (``repr`` hides it).
        gcs_streams: the GCS link's default streams, one of :data:`GCS_STREAMS`.
        px4_version: the PX4 release emulated ("1.16", "1.17": :mod:`.px4_release`).
        state_log_dir: the folder of each vehicle's ground-truth log (:mod:`.state_log`;
            None: none). The emulator's command line fills it from ``EVADE_EMU_STATE_LOG``;
            nothing below it reads the environment.
        lockstep_path: the shared step-count file of vehicles in separate processes
            (:mod:`.lockstep`: none runs more than ``AHEAD_STEPS`` ahead of another); None:
            each paced on its own (vehicles of one process keep together by themselves).
    """

    origin: GeoOrigin = field(default_factory=GeoOrigin)
    dynamics: str = "kinematic"
    speed_factor: float = 1.0
    dt: float = 0.01
    bind_host: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    gcs_port: int = GCS_PORT
    airborne: bool = False
    start_height: float = 100.0
    seed: int = 0
    signing_key: SigningKey | None = field(default=None, repr=False)
    gcs_streams: str = "px4"
    px4_version: str = DEFAULT_LINE
    state_log_dir: str | None = None
    lockstep_path: str | None = None

    def __post_init__(self) -> None:
        if self.lockstep_path is not None and not isinstance(self.lockstep_path, str):
            raise ValueError(f"lockstep_path must be a path or null, got {self.lockstep_path!r}")
        k = self.speed_factor
        number = isinstance(k, int | float) and not isinstance(k, bool)
        if not (number and math.isfinite(k) and k > 0):
            raise ValueError(f"speed_factor must be a number > 0, got {k!r}")
        if not isinstance(self.px4_version, str):
            raise ValueError(f"px4_version must be a string, got {self.px4_version!r}")
        release(self.px4_version)  # a release the emulator knows, or ValueError
        if self.gcs_streams not in GCS_STREAMS:
            raise ValueError(f"gcs_streams must be one of {GCS_STREAMS}, got {self.gcs_streams!r}")

    def shared(self) -> dict[str, Any]:
        """The :class:`VehicleSettings` fields of this object, by name (to build the other
        kind from: ``VehicleConfig(instance=i, ..., **emulator_config.shared())``)."""
        return {f.name: getattr(self, f.name) for f in fields(VehicleSettings)}


@dataclass(frozen=True)
class VehicleConfig(VehicleSettings):
    """One emulated vehicle. Ports follow PX4 SITL for instance ``i`` (sysid i+1); the
    settings every vehicle shares are :class:`VehicleSettings`'s.

    Attributes:
        instance: i ≥ 0.
        home: home (x North, y East) m in the local frame; heading deg for launches.
        api_port, api_bind_port, gcs_bind_port: UDP ports (remote, local).
        params: PX4 parameter overrides.
        model: the flight model (:class:`sim_bridge.model_spec.ModelSpec`: kinematic noise,
            JSBSim rate and weather); None: ``ModelSpec(dynamics=dynamics)``.
        log_dir: the vehicle's log directory (PX4's ``<storage>/log``): a ULog per arming in
            ``<log_dir>/<date>/<time>.ulg`` (:mod:`.flight_log`), served over MAVLink's log
            protocol (:mod:`.log_handler`); None keeps no logs.
    """

    instance: int = 0
    home: tuple[float, float] = (0.0, 0.0)
    home_heading: float = 0.0
    api_port: int = API_PORT
    api_bind_port: int = API_BIND_PORT
    gcs_bind_port: int = GCS_BIND_PORT
    params: dict[str, float] = field(default_factory=dict)
    model: ModelSpec | None = None
    log_dir: str | None = None

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.model is not None and self.model.dynamics != self.dynamics:
            raise ValueError(
                f"model.dynamics {self.model.dynamics!r} != dynamics {self.dynamics!r}"
            )

    @property
    def model_spec(self) -> ModelSpec:
        """The flight model this vehicle flies."""
        return self.model if self.model is not None else ModelSpec(dynamics=self.dynamics)

    def gcs_stream_scale(self) -> float:
        """The divisor of the GCS link's default rates (see :data:`GCS_STREAMS`)."""
        scale = {"px4": 1.0, "wall": max(1.0, self.speed_factor), "off": math.inf}
        if self.gcs_streams not in scale:
            raise ValueError(f"gcs_streams must be one of {GCS_STREAMS}, got {self.gcs_streams!r}")
        return scale[self.gcs_streams]

    @property
    def sysid(self) -> int:
        """MAVLink system id, instance + 1."""
        return self.instance + 1


def make_model(cfg: VehicleConfig) -> tuple[Vehicle, Callable[[float], float]]:
    """The flight model of ``cfg`` and its level-flight thrust for an airspeed (m/s)."""
    if cfg.dynamics not in DYNAMICS:
        raise ValueError(f"dynamics must be one of {DYNAMICS}, got {cfg.dynamics!r}")
    return build_model(cfg.model_spec, cfg.origin)
