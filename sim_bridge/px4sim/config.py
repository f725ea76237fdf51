"""Settings of ``evade sim --px4``: N JSBSim instances as PX4's simulator (see :mod:`.instance`).

Instance i listens on TCP ``base_port + i`` (or drives one flight controller over a serial port,
HITL), starts ``i * homes_spacing_m`` east of the origin and seeds its models with child i of
the run's seed. Rates are Hz of simulation time, rounded to whole physics steps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from common.geodesy import GeoOrigin
from sim_bridge.dynamics import Weather
from sim_bridge.px4sim.actuators import ActuatorMap
from sim_bridge.px4sim.gps import GpsNoise
from sim_bridge.px4sim.launcher import Launcher
from sim_bridge.px4sim.sensors import MagneticField, SensorNoise


@dataclass(frozen=True)
class Px4SimConfig:
    """Settings of ``evade sim --px4`` (all instances alike except port, home and seed).

    Attributes:
        instances: N ≥ 1; instance i listens on ``base_port + i``.
        first_index: the index of this process's first instance (its home, seed, weather and
            world slot; a process per PX4 instance serves one, ``first_index`` = its PX4's i).
        world_file: the world clock's shared file when the instances of one world run in
            several processes (:class:`~.world_clock.SharedWorldClock`; None: this process's
            instances share an in-process :class:`~.world_clock.WorldClock`).
        world_size: the world's instances in all processes (the file's slots; with
            ``world_file``).
        host: listen address (loopback by default; PX4_SIM_HOSTNAME on another machine needs
            "0.0.0.0").
        serial, baud: HITL on a serial device instead of TCP (one instance, real time).
        speed_factor: K ≥ 0 (0 = free-running); HITL needs 1.
        rate_hz: physics and HIL_SENSOR rate.
        lockstep_timeout_s: wall seconds to wait for PX4's next actuator message (and for
            the slowest instance, :mod:`.world_clock`).
        pace_slack_s: wall seconds a step may be taken before the speed factor's schedule has
            it due (:class:`~.lockstep.Pacer`; steps in bursts, fewer wake-ups).
        world_lead_s: how far, in simulation seconds, an instance may run ahead of the
            slowest one (:mod:`.world_clock`; 0.04 s, well inside the ground station's
            0.25 s picture-age bound).
        pin_cores: instance i's thread on the i-th core its process may use, as evade's
            launcher pins PX4 instance i (:mod:`common.cpu_pinning`).
        origin, homes_spacing_m: local frame; instance i starts ``i * homes_spacing_m`` east.
        start_height, start_speed, start_heading: start condition (m, m/s, deg).
        weather: steady wind and turbulence (the in-process :class:`Weather`).
        instance_weather: instance i's weather, overriding ``weather`` (e.g. the config's
            ``dynamics.jsbsim.f`` / ``.e``: calm for f, light Dryden turbulence for e).
        actuator_map: PX4 outputs → model surfaces.
        mag_field, sensor_noise, gps_noise: sensor models.
        prearm: "launcher", "hold" or "free" (see :mod:`.instance`).
        launcher: the catapult of ``prearm="launcher"``.
        seed: root seed; instance i uses child i of ``SeedSequence(seed)``.
        mag_hz, baro_hz, gps_hz, state_hz: message rates (rounded to whole steps).
    """

    instances: int = 1
    first_index: int = 0
    world_file: str | None = None
    world_size: int = 0
    host: str = "127.0.0.1"
    base_port: int = 4560
    serial: str | None = None
    baud: int = 921600
    speed_factor: float = 1.0
    rate_hz: float = 250.0
    lockstep_timeout_s: float = 1.0
    pin_cores: bool = False
    world_lead_s: float = 0.04
    pace_slack_s: float = 0.002
    origin: GeoOrigin = field(default_factory=GeoOrigin)
    homes_spacing_m: float = 30.0
    start_height: float = 100.0
    start_speed: float = 15.0
    start_heading: float = 0.0
    weather: Weather = field(default_factory=Weather)
    instance_weather: dict[int, Weather] = field(default_factory=dict)
    actuator_map: ActuatorMap = field(default_factory=ActuatorMap)
    mag_field: MagneticField = field(default_factory=MagneticField)
    sensor_noise: SensorNoise = field(default_factory=SensorNoise)
    gps_noise: GpsNoise = field(default_factory=GpsNoise)
    prearm: Literal["launcher", "hold", "free"] = "launcher"
    launcher: Launcher = field(default_factory=Launcher)
    seed: int = 0
    mag_hz: float = 125.0
    baro_hz: float = 50.0
    gps_hz: float = 10.0
    state_hz: float = 50.0

    def __post_init__(self) -> None:
        if self.instances < 1:
            raise ValueError("instances must be >= 1")
        if self.first_index < 0:
            raise ValueError(f"first_index must be >= 0, got {self.first_index}")
        if self.world_file is not None and self.world_size < self.first_index + self.instances:
            raise ValueError(
                f"world_size {self.world_size} has no slot for instances {self.first_index}.."
                f"{self.first_index + self.instances - 1}"
            )
        if self.serial is not None and self.instances != 1:
            raise ValueError("HITL (--serial) drives one flight controller: instances must be 1")
        if self.serial is not None and self.speed_factor != 1.0:
            raise ValueError("HITL runs in real time: the speed factor must be 1")
        if not (math.isfinite(self.speed_factor) and self.speed_factor >= 0.0):
            raise ValueError(f"speed factor must be >= 0, got {self.speed_factor}")
        if not (math.isfinite(self.world_lead_s) and self.world_lead_s > 0.0):
            raise ValueError(f"world_lead_s must be > 0, got {self.world_lead_s}")
        if not (math.isfinite(self.pace_slack_s) and 0.0 <= self.pace_slack_s <= 0.1):
            raise ValueError(f"pace_slack_s must be 0..0.1 wall s, got {self.pace_slack_s}")
        if not 20.0 <= self.rate_hz <= 2000.0:
            raise ValueError(f"rate_hz must be in [20, 2000], got {self.rate_hz}")
        if self.prearm not in ("launcher", "hold", "free"):
            raise ValueError(f"prearm must be 'launcher', 'hold' or 'free', got {self.prearm!r}")

    def weather_of(self, index: int) -> Weather:
        """The weather instance ``index`` flies in."""
        return self.instance_weather.get(index, self.weather)

    def every(self, hz: float) -> int:
        """Steps between two messages of rate ``hz``."""
        return max(1, round(self.rate_hz / hz))
