"""A catapult launcher: the aircraft at rest before arming, then a launch under PX4's control.

A bench flight of a small fixed-wing UAV (Aerosonde class) starts on a rail launcher: the
autopilot boots, its estimator converges and its preflight checks run with the aircraft *at
rest*; the crew arms, PX4's Takeoff mode runs the motor up, the catapult fires and PX4's own
takeoff controller flies the climb-out. This module is that start for the HIL simulator.

Phases (:class:`LaunchPhase`):

``REST``
    On the rail at the instance's home, ``height_m`` above the local origin, heading
    ``heading_deg``, pitched at the trim angle of attack of the release speed. Sensors read a
    vehicle at rest: specific force = −g rotated into the body, zero rates, zero velocity, zero
    dynamic pressure, a fixed GPS position (plus the GPS model's noise). JSBSim is not stepped.
``STROKE``
    Fired when PX4 is armed and commands throttle ≥ ``trigger_throttle`` (PX4 v1.16
    ``FixedwingPositionControl::control_auto_takeoff``: without runway takeoff and with
    ``FW_LAUN_DETC_ON`` = 0 the launch detector is forced to *flying* and TECS runs the motor up;
    while landed in any other mode PX4 holds ``FW_THR_IDLE``, 0 by default, so the catapult only
    fires in Takeoff mode or a mission takeoff). The carriage accelerates the aircraft at
    ``accel_mps2`` along the rail until ``speed_mps``: sensors show the stroke's specific force
    and the velocity and position it gives.
``FLYING``
    JSBSim starts at the end of the stroke at the release speed and PX4's outputs fly it. A
    height below the ground (the local origin's altitude) is a ground contact: the aircraft is
    put back on the rail, at rest (logged), and the crew can launch again.

With launch detection on (``FW_LAUN_DETC_ON`` = 1) PX4 holds idle throttle until it measures
the launch, so the trigger would never fire: evade sets it to 0 (docs/px4_sitl.md).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from sim_bridge.px4sim.gps import radii_of_curvature

GRAVITY = 9.80665
LBF = 4.4482216152605  # N per lbf
SLUG = 14.59390294  # kg per slug
FT = 0.3048  # m per ft


class LaunchPhase(Enum):
    """Where the aircraft is in the launch."""

    REST = "rest"
    STROKE = "stroke"
    FLYING = "flying"


@dataclass(frozen=True)
class Launcher:
    """The rail launcher of one instance.

    Attributes:
        speed_mps: release airspeed (above PX4's FW_AIRSPD_MIN, 10 m/s for evade's aircraft).
        accel_mps2: carriage acceleration along the rail (3 g by default).
        height_m: rail height above the local origin (the ground), m.
        trigger_throttle: PX4 throttle output (0..1) at which the crew fires the catapult.
        retry_within_s: a ground contact less than this long (s of simulation time) after the
            release is a failed launch: the crew puts the aircraft back on the rail and the
            catapult fires again at PX4's takeoff throttle. Later, with PX4 still armed, it is a
            crash: the wreck lies where it hit until PX4 disarms (:mod:`.instance`).
    """

    speed_mps: float = 16.0
    accel_mps2: float = 30.0
    height_m: float = 2.0
    trigger_throttle: float = 0.5
    retry_within_s: float = 5.0

    def __post_init__(self) -> None:
        for name in ("speed_mps", "accel_mps2", "height_m", "trigger_throttle"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0.0):
                raise ValueError(f"launcher {name} must be finite and > 0, got {v}")
        if not (math.isfinite(self.retry_within_s) and self.retry_within_s >= 0.0):
            raise ValueError(
                f"launcher retry_within_s must be finite and >= 0, got {self.retry_within_s}"
            )
        if self.trigger_throttle > 1.0:
            raise ValueError(f"launcher trigger_throttle must be <= 1, got {self.trigger_throttle}")

    @property
    def stroke_s(self) -> float:
        """Duration of the catapult stroke, s."""
        return self.speed_mps / self.accel_mps2

    @property
    def stroke_m(self) -> float:
        """Length of the catapult stroke, m."""
        return self.speed_mps**2 / (2.0 * self.accel_mps2)


class RailState:
    """A vehicle on the rail, read through the JSBSim property names the sensor models use.

    ``vehicle`` is a :class:`~sim_bridge.dynamics.JSBSimVehicle` reset at the rail (position,
    atmosphere, mass and the release attitude come from it, unstepped); ``t`` s into the stroke
    (0 at rest) sets the carriage's speed, specific force and distance along the rail.
    """

    def __init__(self, vehicle, launcher: Launcher, heading_deg: float) -> None:
        self.vehicle = vehicle
        self.launcher = launcher
        self.psi = math.radians(heading_deg)
        self.theta = vehicle.property("attitude/theta-rad")
        self.lat0 = vehicle.property("position/lat-geod-deg")
        self.lon0 = vehicle.property("position/long-gc-deg")
        self.mass_slugs = vehicle.property("inertia/mass-slugs")
        m_lat, m_lon = radii_of_curvature(self.lat0)  # metres per radian at the rail
        self._m_per_deg = (math.radians(m_lat), math.radians(m_lon))
        self.t = 0.0

    def advance(self, dt: float) -> None:
        """``dt`` s further into the stroke."""
        self.t += dt

    @property
    def speed(self) -> float:
        """Carriage speed along the rail, m/s."""
        return min(self.launcher.accel_mps2 * self.t, self.launcher.speed_mps)

    @property
    def distance(self) -> float:
        """Distance travelled along the rail, m."""
        return min(0.5 * self.launcher.accel_mps2 * self.t**2, self.launcher.stroke_m)

    def _specific_force_body(self) -> tuple[float, float, float]:
        # f = a − g in NED, a along the (level) rail; body = pitch θ about y, no roll, heading ψ
        a = self.launcher.accel_mps2 if 0.0 < self.t < self.launcher.stroke_s else 0.0
        th = self.theta
        fx = a * math.cos(th) + GRAVITY * math.sin(th)
        fz = a * math.sin(th) - GRAVITY * math.cos(th)
        return fx, 0.0, fz

    def property(self, name: str) -> float:
        """The value of JSBSim property ``name`` for the vehicle on the rail."""
        v = self.speed
        if name.startswith("forces/fb"):
            f = self._specific_force_body()["xyz".index(name[9])]
            return f * self.mass_slugs * SLUG / LBF
        if name.startswith("velocities/") and name.endswith("rad_sec"):
            return 0.0
        if name == "attitude/phi-rad":
            return 0.0
        if name == "attitude/theta-rad":
            return self.theta
        if name == "attitude/psi-rad":
            return self.psi
        if name == "velocities/v-north-fps":
            return v * math.cos(self.psi) / FT
        if name == "velocities/v-east-fps":
            return v * math.sin(self.psi) / FT
        if name == "velocities/v-down-fps":
            return 0.0
        if name == "velocities/vt-fps":
            return v / FT
        if name == "aero/qbar-psf":
            rho = self.vehicle.property("atmosphere/rho-slugs_ft3")
            return 0.5 * rho * (v / FT) ** 2
        if name == "position/lat-geod-deg":
            return self.lat0 + self.distance * math.cos(self.psi) / self._m_per_deg[0]
        if name == "position/long-gc-deg":
            return self.lon0 + self.distance * math.sin(self.psi) / self._m_per_deg[1]
        return self.vehicle.property(name)
