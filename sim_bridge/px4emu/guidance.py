"""Small fixed-wing guidance: course, loiter and fly-to laws producing AttitudeSetpoints.

A private stand-in until the project's ``sim_bridge.navigation`` lands; same inputs and
outputs (VehicleState in, AttitudeSetpoint out). Frame X North, Y East, height up, metres;
degrees; m/s.

* Lateral: roll = k·(course error) + turn feed-forward, clipped to ±FW_R_LIM.
* Loiter (PX4 convention: positive radius clockwise): desired course
  ``bearing(centre→vehicle) ± (90° + atan((d − R)/L))`` so the vehicle converges onto the
  circle from inside or outside, plus the steady-turn bank ``atan(V²/(g·R))``.
* Longitudinal: pitch from the height error, thrust = trim feed-forward + PI on airspeed.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from agent.interfaces import AttitudeSetpoint, VehicleState

G = 9.80665


def wrap180(deg: float) -> float:
    """Angle wrapped to [-180, 180) degrees."""
    return (deg + 180.0) % 360.0 - 180.0


def bearing_deg(x0: float, y0: float, x1: float, y1: float) -> float:
    """Bearing from (x0, y0) to (x1, y1), degrees clockwise from North, [0, 360)."""
    return math.degrees(math.atan2(y1 - y0, x1 - x0)) % 360.0


def turn_radius(speed: float, roll_limit_deg: float) -> float:
    """Radius of a coordinated turn at ``speed`` m/s and the roll limit, m."""
    return speed * speed / (G * math.tan(math.radians(max(5.0, roll_limit_deg))))


@dataclass
class GuidanceLimits:
    """Limits from the parameters (deg, m/s)."""

    roll_limit: float = 50.0
    pitch_max: float = 30.0
    pitch_min: float = -30.0
    speed_min: float = 10.0
    speed_max: float = 20.0


class Guidance:
    """Stateful guidance of one vehicle (holds the airspeed integrator).

    Args:
        trim_thrust: steady level-flight thrust for an airspeed (m/s → 0..1).
    """

    def __init__(self, trim_thrust: Callable[[float], float]) -> None:
        self.trim_thrust = trim_thrust
        self.limits = GuidanceLimits()
        self._i_speed = 0.0

    def reset(self) -> None:
        """Forget the integrators."""
        self._i_speed = 0.0

    def _longitudinal(
        self, s: VehicleState, height: float, speed: float, dt: float
    ) -> tuple[float, float]:
        lim = self.limits
        speed = min(max(speed, lim.speed_min), lim.speed_max)
        pitch = min(
            max(0.6 * (height - s.height), max(lim.pitch_min, -15.0)), min(lim.pitch_max, 15.0)
        )
        err = speed - s.speed
        self._i_speed = min(max(self._i_speed + 0.02 * err * dt, -0.3), 0.3)
        climb_ff = 0.01 * max(0.0, pitch)
        thrust = self.trim_thrust(speed) + 0.08 * err + self._i_speed + climb_ff
        return pitch, min(max(thrust, 0.0), 1.0)

    def course(
        self,
        s: VehicleState,
        course: float,
        height: float,
        speed: float,
        dt: float,
        roll_ff: float = 0.0,
    ) -> AttitudeSetpoint:
        """Hold ``course`` (deg) at ``height`` (m) and airspeed ``speed`` (m/s)."""
        lim = self.limits.roll_limit
        roll = min(max(1.2 * wrap180(course - s.heading) + roll_ff, -lim), lim)
        pitch, thrust = self._longitudinal(s, height, speed, dt)
        return AttitudeSetpoint(roll, pitch, course, thrust)

    def fly_to(
        self, s: VehicleState, x: float, y: float, height: float, speed: float, dt: float
    ) -> AttitudeSetpoint:
        """Head for (x, y) m at ``height`` m."""
        return self.course(s, bearing_deg(s.x, s.y, x, y), height, speed, dt)

    def loiter(
        self,
        s: VehicleState,
        x: float,
        y: float,
        radius: float,
        height: float,
        speed: float,
        dt: float,
    ) -> AttitudeSetpoint:
        """Circle (x, y) at |radius| m, clockwise if radius > 0, at ``height`` m."""
        direction = 1.0 if radius >= 0 else -1.0
        r = max(abs(radius), 1.0)
        d = math.hypot(s.x - x, s.y - y)
        theta = bearing_deg(x, y, s.x, s.y)
        lookahead = max(15.0, 0.35 * r)
        alpha = math.degrees(math.atan((d - r) / lookahead))
        course = theta + direction * (90.0 + alpha)
        v = max(s.speed, 1.0)
        blend = max(0.0, 1.0 - abs(d - r) / (0.5 * r))
        roll_ff = direction * math.degrees(math.atan(v * v / (G * r))) * blend
        return self.course(s, course % 360.0, height, speed, dt, roll_ff)
