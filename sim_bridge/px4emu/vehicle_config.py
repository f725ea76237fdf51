"""Configuration of one emulated vehicle and the flight model it flies.

``dynamics="jsbsim"`` flies :class:`sim_bridge.dynamics.JSBSimVehicle` (aerosonde_mini under the
PX4-like attitude controller), ``"kinematic"`` the surrogate :class:`sim_bridge.kinematic.
KinematicVehicle`; both behind :class:`sim_bridge.vehicle.Vehicle`, with the trim thrust the
guidance (:mod:`sim_bridge.navigation`) uses as its feed-forward.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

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
class VehicleConfig:
    """One emulated vehicle. Ports follow PX4 SITL for instance ``i`` (sysid i+1).

    Attributes:
        instance: i ≥ 0.
        origin: local frame origin (lat/lon degrees, alt AMSL m).
        home: home (x North, y East) m in the local frame; heading deg for launches.
        dynamics: "kinematic" or "jsbsim".
        speed_factor: simulation seconds per wall second.
        dt: physics step, simulation s.
        bind_host, remote_host: local address to bind, address to send to.
        api_port, api_bind_port, gcs_port, gcs_bind_port: UDP ports (remote, local).
        airborne: start armed, launched, AUTO.LOITER at ``start_height`` m.
        seed: the run's seed; the vehicle's random generator is seeded by (seed, instance).
        params: PX4 parameter overrides.
        model: the flight model (:class:`sim_bridge.model_spec.ModelSpec`: kinematic noise,
            JSBSim rate and weather); None: ``ModelSpec(dynamics=dynamics)``.
        log_dir: the vehicle's log directory (PX4's ``<storage>/log``): a ULog per arming in
            ``<log_dir>/<date>/<time>.ulg`` (:mod:`.flight_log`), served over MAVLink's log
            protocol (:mod:`.log_handler`); None keeps no logs.
        signing_key: the MAVLink 2 signing key the vehicle starts with (None: signing off
            until a SETUP_SIGNING; :mod:`.signing`). Never printed (``repr`` hides it).
        gcs_streams: the GCS link's default streams, one of :data:`GCS_STREAMS`.
        px4_version: the PX4 release emulated ("1.16", "1.17": :mod:`.px4_release`).
    """

    instance: int = 0
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    home: tuple[float, float] = (0.0, 0.0)
    home_heading: float = 0.0
    dynamics: str = "kinematic"
    speed_factor: float = 1.0
    dt: float = 0.01
    bind_host: str = "127.0.0.1"
    remote_host: str = "127.0.0.1"
    api_port: int = API_PORT
    api_bind_port: int = API_BIND_PORT
    gcs_port: int = GCS_PORT
    gcs_bind_port: int = GCS_BIND_PORT
    airborne: bool = False
    start_height: float = 100.0
    seed: int = 0
    params: dict[str, float] = field(default_factory=dict)
    model: ModelSpec | None = None
    log_dir: str | None = None
    signing_key: SigningKey | None = field(default=None, repr=False)
    px4_version: str = DEFAULT_LINE

    def __post_init__(self) -> None:
        release(self.px4_version)  # a release the emulator knows, or ValueError
        if self.model is not None and self.model.dynamics != self.dynamics:
            raise ValueError(
                f"model.dynamics {self.model.dynamics!r} != dynamics {self.dynamics!r}"
            )

    @property
    def model_spec(self) -> ModelSpec:
        """The flight model this vehicle flies."""
        return self.model if self.model is not None else ModelSpec(dynamics=self.dynamics)

    gcs_streams: str = "px4"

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
