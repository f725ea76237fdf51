"""PX4-like navigation modes for any Vehicle: hold, fly to a point, loiter (AUTO.LOITER).

Everything here maps a :class:`~common.types.VehicleState` (X North, Y East, m; height up,
m; speed m/s; course deg) and a target to an :class:`~common.types.AttitudeSetpoint` (deg,
thrust 0..1), so it flies the JSBSim model (through :mod:`sim_bridge.autopilot`) and the
kinematic model alike. These are the modes the emulated PX4 needs without offboard control.

* :class:`HoldController` — altitude, airspeed and course hold, a reduced TECS: climb-rate
  demand from the height error (limited by ``FW_T_CLMB_MAX`` / ``FW_T_SINK_MAX``), pitch from
  the climb-rate error with an integrator; thrust = trim feed-forward + PI on airspeed + a climb
  term; roll from course error through a coordinated turn, ``roll = atan(V * chi_dot / g)``,
  limited by ``FW_R_LIM``. (PX4: ``src/lib/tecs/TECS.cpp``,
  ``src/modules/fw_pos_control/FixedwingPositionControl.cpp``.)
* :func:`npfg_lateral_accel` — an NPFG-like lateral law (PX4 ``src/lib/npfg/npfg.cpp``,
  Stastny & Siegwart 2018): a look-ahead bearing that blends "toward the path" and "along the
  path" with the normalised track error ``e / e_b``, ``e_b = V * NPFG_PERIOD * NPFG_DAMPING``
  (PX4's ``trackErrorBound`` with ``timeConst = period * damping``); lateral acceleration
  ``a = k * V * sin(bearing error) + path-curvature feed-forward``, ``k = 4 pi zeta / period``.
  Simplifications: no wind triangle (course ~ heading, ground speed ~ airspeed), no bearing
  feasibility or adaptive period.
* :class:`LoiterController` — NAV_LOITER_UNLIM around a centre with a radius and direction
  (+1 clockwise seen from above, PX4's ``loiter_direction``), via :func:`npfg_lateral_accel`.
* :class:`GotoController` — fly to a point at a height and speed; after ``NAV_ACC_RAD`` it
  loiters there (PX4 behaviour at the end of a mission item).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

from common import px4_defaults as px4
from common.types import AttitudeSetpoint, VehicleState
from sim_bridge.dynamics import steady_thrust_for_speed

GRAVITY = 9.80665


def wrap180(angle_deg: float) -> float:
    """Wrap an angle to [-180, 180) degrees."""
    return (angle_deg + 180.0) % 360.0 - 180.0


@dataclass(frozen=True)
class NavParams:
    """Navigation parameters (PX4 names where PX4 has one; deg, m, s, m/s)."""

    FW_R_LIM: float = px4.FW_R_LIM
    FW_P_LIM_MAX: float = px4.FW_P_LIM_MAX
    FW_P_LIM_MIN: float = px4.FW_P_LIM_MIN
    FW_T_CLMB_MAX: float = 5.0
    FW_T_SINK_MAX: float = 5.0
    NPFG_PERIOD: float = 10.0
    NPFG_DAMPING: float = 0.7
    NAV_LOITER_RAD: float = 80.0
    NAV_ACC_RAD: float = 10.0
    course_time_constant_s: float = 1.5
    """Course error -> turn-rate demand, s (chi_dot = error / tau)."""
    course_i: float = 0.02
    course_i_window_deg: float = 5.0
    """Integral of the course error (within +-window deg) -> turn-rate demand, 1/s²; it removes the
    steady offset a sideslip left by the PX4 yaw-rate integrator would otherwise cause."""
    max_turn_rate_deg_s: float = 30.0
    height_time_constant_s: float = 2.5
    """Height error -> climb-rate demand, s."""
    climb_to_pitch_gain: float = 2.0
    """deg of pitch per m/s of climb-rate error (P)."""
    climb_to_pitch_i: float = 1.0
    """deg of pitch per m/s·s of integrated climb-rate error (I)."""
    speed_p: float = 0.08
    """thrust per m/s of airspeed error."""
    speed_i: float = 0.04
    """thrust per m/s·s of integrated airspeed error."""
    climb_thrust_gain: float = 0.05
    """thrust per m/s of climb-rate demand."""
    trim_thrust: Callable[[float], float] = field(default=steady_thrust_for_speed)
    """Level-flight thrust for an airspeed (the JSBSim model's measured table by default)."""


class HoldController:
    """Altitude, airspeed and course hold: (speed, course, height) demand -> AttitudeSetpoint."""

    def __init__(self, params: NavParams | None = None) -> None:
        self.params = params or NavParams()
        self.reset()

    def set_params(self, params: NavParams) -> None:
        """Fly with ``params`` from now on (the integrators are kept)."""
        self.params = params

    def reset(self) -> None:
        """Forget the integrators and the height history (a new episode)."""
        self._pitch_i = 0.0
        self._course_i = 0.0
        self._thrust_i = 0.0
        self._last_height: float | None = None
        self._last_time: float | None = None
        self._climb = 0.0

    def update(
        self, state: VehicleState, *, speed: float, heading: float, height: float, dt: float
    ) -> AttitudeSetpoint:
        """Course hold: turn toward ``heading`` (deg) at ``speed`` (m/s) and ``height`` (m)."""
        pr = self.params
        error = wrap180(heading - state.heading)
        if abs(error) < self.params.course_i_window_deg:
            self._course_i = max(-5.0, min(5.0, self._course_i + pr.course_i * error * dt))
        rate = error / pr.course_time_constant_s + self._course_i
        rate = max(-pr.max_turn_rate_deg_s, min(pr.max_turn_rate_deg_s, rate))
        lateral_accel = max(state.speed, 1.0) * math.radians(rate)
        return self.update_lateral(
            state, lateral_accel=lateral_accel, speed=speed, height=height, dt=dt
        )

    def update_lateral(
        self, state: VehicleState, *, lateral_accel: float, speed: float, height: float, dt: float
    ) -> AttitudeSetpoint:
        """Hold ``speed`` and ``height`` while turning with ``lateral_accel`` (m/s², + right)."""
        pr = self.params
        roll = math.degrees(math.atan2(lateral_accel, GRAVITY))
        roll = max(-pr.FW_R_LIM, min(pr.FW_R_LIM, roll))
        climb = self._climb_rate(state)
        climb_sp = (height - state.height) / pr.height_time_constant_s
        climb_sp = max(-pr.FW_T_SINK_MAX, min(pr.FW_T_CLMB_MAX, climb_sp))
        v = max(state.speed, 1.0)
        climb_err = climb_sp - climb
        pitch_ff = math.degrees(math.asin(max(-1.0, min(1.0, climb_sp / v))))
        self._pitch_i += pr.climb_to_pitch_i * climb_err * dt
        self._pitch_i = max(pr.FW_P_LIM_MIN, min(pr.FW_P_LIM_MAX, self._pitch_i))
        pitch = pitch_ff + pr.climb_to_pitch_gain * climb_err + self._pitch_i
        pitch = max(pr.FW_P_LIM_MIN, min(pr.FW_P_LIM_MAX, pitch))
        speed_err = speed - state.speed
        self._thrust_i = max(-0.3, min(0.3, self._thrust_i + pr.speed_i * speed_err * dt))
        thrust = pr.trim_thrust(speed) + pr.speed_p * speed_err + self._thrust_i
        thrust += pr.climb_thrust_gain * climb_sp
        return AttitudeSetpoint(
            roll=roll, pitch=pitch, yaw=state.heading, thrust=max(0.0, min(1.0, thrust))
        )

    def _climb_rate(self, state: VehicleState) -> float:
        if self._last_time is not None and state.time > self._last_time:
            raw = (state.height - self._last_height) / (state.time - self._last_time)
            self._climb += 0.5 * (raw - self._climb)  # light smoothing of the finite difference
        self._last_height, self._last_time = state.height, state.time
        return self._climb


def npfg_lateral_accel(
    *,
    speed: float,
    course_deg: float,
    track_error: float,
    toward_path_deg: float,
    tangent_deg: float,
    curvature: float,
    period_s: float,
    damping: float,
) -> float:
    """NPFG-like lateral acceleration (m/s², + right) to converge on and follow a path.

    Args:
        speed: ground speed (here: airspeed), m/s.
        course_deg: current course, deg clockwise from North.
        track_error: distance to the path, m (>= 0).
        toward_path_deg: direction from the vehicle to the nearest path point, deg.
        tangent_deg: path direction at that point, deg.
        curvature: signed path curvature, 1/m (+ for a right-hand, clockwise turn).
        period_s, damping: NPFG_PERIOD and NPFG_DAMPING.
    """
    v = max(speed, 1.0)
    bound = max(v * period_s * damping, 1.0)
    normalized = min(track_error / bound, 1.0)
    look_ahead = 0.5 * math.pi * (1.0 - normalized) ** 2
    toward, along = math.radians(toward_path_deg), math.radians(tangent_deg)
    bx = math.cos(look_ahead) * math.cos(toward) + math.sin(look_ahead) * math.cos(along)
    by = math.cos(look_ahead) * math.sin(toward) + math.sin(look_ahead) * math.sin(along)
    bearing_err = math.radians(wrap180(math.degrees(math.atan2(by, bx)) - course_deg))
    gain = 4.0 * math.pi * damping / period_s
    feedforward = v * v * curvature * (1.0 - normalized)
    return gain * v * math.sin(bearing_err) + feedforward


class LoiterController:
    """NAV_LOITER_UNLIM: circle (x, y) m with ``radius`` m, ``direction`` +1 cw / -1 ccw.

    ``hold``: the hold controller to steer with (shared with other modes: one TECS, as PX4);
    None: a new one.
    """

    def __init__(self, params: NavParams | None = None, hold: HoldController | None = None) -> None:
        self.params = params or NavParams()
        self.hold = hold if hold is not None else HoldController(self.params)

    def set_params(self, params: NavParams) -> None:
        """Circle with ``params`` from now on (its hold controller's are set separately)."""
        self.params = params

    def use_hold(self, hold: HoldController) -> None:
        """Steer with ``hold`` from now on (keeps its integrators across a mode switch)."""
        self.hold = hold

    def reset(self) -> None:
        """Forget the hold integrators."""
        self.hold.reset()

    def update(
        self,
        state: VehicleState,
        *,
        x: float,
        y: float,
        radius: float | None = None,
        direction: int = 1,
        height: float,
        speed: float,
        dt: float,
    ) -> AttitudeSetpoint:
        """One step of loitering around (x, y) at ``height`` m and ``speed`` m/s."""
        pr = self.params
        r = pr.NAV_LOITER_RAD if radius is None else radius
        d_sign = 1.0 if direction >= 0 else -1.0
        rx, ry = state.x - x, state.y - y
        dist = math.hypot(rx, ry)
        radial = math.degrees(math.atan2(ry, rx)) if dist > 1e-6 else state.heading
        error = dist - r
        toward = radial + 180.0 if error > 0.0 else radial
        tangent = radial + 90.0 * d_sign
        accel = npfg_lateral_accel(
            speed=state.speed,
            course_deg=state.heading,
            track_error=abs(error),
            toward_path_deg=toward,
            tangent_deg=tangent,
            curvature=d_sign / max(r, 1.0),
            period_s=pr.NPFG_PERIOD,
            damping=pr.NPFG_DAMPING,
        )
        return self.hold.update_lateral(
            state, lateral_accel=accel, speed=speed, height=height, dt=dt
        )


class GotoController:
    """Fly to (x, y) at ``height`` and ``speed``; within NAV_ACC_RAD, loiter there."""

    def __init__(self, params: NavParams | None = None) -> None:
        self.params = params or NavParams()
        self.hold = HoldController(self.params)
        self.loiter = LoiterController(self.params)
        self.reached = False

    def reset(self) -> None:
        """Forget integrators and the reached flag."""
        self.hold.reset()
        self.loiter.reset()
        self.reached = False

    def update(
        self,
        state: VehicleState,
        *,
        x: float,
        y: float,
        height: float,
        speed: float,
        dt: float,
        loiter_radius: float | None = None,
        loiter_direction: int = 1,
    ) -> AttitudeSetpoint:
        """One step toward the point; ``reached`` turns True at NAV_ACC_RAD (m)."""
        dx, dy = x - state.x, y - state.y
        if not self.reached and math.hypot(dx, dy) <= self.params.NAV_ACC_RAD:
            self.reached = True
            self.loiter.use_hold(self.hold)  # keep the integrators across the switch
        if self.reached:
            return self.loiter.update(
                state,
                x=x,
                y=y,
                radius=loiter_radius,
                direction=loiter_direction,
                height=height,
                speed=speed,
                dt=dt,
            )
        bearing = math.degrees(math.atan2(dy, dx)) % 360.0
        return self.hold.update(state, speed=speed, heading=bearing, height=height, dt=dt)
