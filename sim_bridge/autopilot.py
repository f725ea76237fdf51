"""PX4-like fixed-wing attitude and rate control: attitude setpoint in, surfaces and throttle out.

What it emulates (PX4 v1.14/v1.15, read for reference, not copied):

* ``src/modules/fw_att_control/ecl_roll_controller.cpp`` and ``ecl_pitch_controller.cpp`` —
  angle loop ``rate_sp = (angle_sp - angle) / FW_*_TC``, limited to ``FW_R_RMAX`` /
  ``FW_P_RMAX_POS`` / ``FW_P_RMAX_NEG``; Euler rates turned into body rates with the
  Jacobian (``control_euler_rate``).
* ``src/modules/fw_att_control/ecl_yaw_controller.cpp`` — turn coordination: the yaw rate of a
  coordinated turn, ``tan(roll) cos(pitch) g / V``, roll clamped to +-80 deg for the tangent.
* ``ecl_roll_controller.cpp::control_bodyrate`` / ``src/modules/fw_rate_control`` — rate PI with
  feed-forward and airspeed scaling ``s = FW_AIRSPD_TRIM / V``:
  ``u = FF * sp * s + P * (sp - rate) * s**2 + I``, integrator ``I += I_gain * err * dt * s**2``
  clamped to ``+-FW_*_IMAX`` and frozen while the output saturates (anti-windup).
* ``src/modules/fw_att_control/fw_att_control_params.c`` — parameter names and defaults; the
  setpoint limits ``FW_R_LIM``, ``FW_P_LIM_MAX``, ``FW_P_LIM_MIN`` (applied in PX4's position
  controller, here at the input so offboard setpoints obey them too); airspeed-dependent pitch
  trim ``TRIM_PITCH`` + ``FW_DTRIM_P_VMIN`` / ``FW_DTRIM_P_VMAX``
  (``FixedwingAttitudeControl.cpp``).

Defaults are PX4's, except the trims, which are measured for ``aerosonde_mini`` (see
:class:`FwAttitudeParams`). Units: angles rad inside, setpoints in the public
:class:`~common.types.AttitudeSetpoint` in degrees. Body frame: x forward, y right, z down;
p, q, r positive roll right, pitch up, yaw right.

Outputs are PX4-style normalised torque commands (:class:`ActuatorCommand`): aileron +1 rolls
right, elevator +1 pitches nose up, rudder +1 yaws nose right, all in [-1, 1]; throttle in
[0, 1]. :class:`sim_bridge.dynamics.JSBSimVehicle` maps them to the JSBSim conventions.

The same loops also exist as JSBSim FCS components
(``sim_bridge/aircraft/aerosonde_mini/Systems/px4_fw_att_control.xml``), which
:class:`sim_bridge.dynamics.JSBSimVehicle` runs by default (``inner_loops="jsbsim"``): measured
in ``benchmarks/bench_jsbsim.py`` they are faster than this Python controller (numbers in
docs/dynamics.md). This class stays the reference the FCS version is tested against, the
``inner_loops="python"`` option, and the controller of :meth:`update_rates` (body-rate
setpoints, which the FCS version does not take).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from common import px4_defaults as px4
from common.types import AttitudeSetpoint

GRAVITY = 9.80665
"""Standard gravity, m/s²."""


class Measurement(NamedTuple):
    """What the attitude controller reads (the PX4 vehicle_attitude / angular_velocity topics).

    Attributes:
        roll, pitch, yaw: Euler angles, rad (yaw clockwise from North).
        p, q, r: body rates, rad/s.
        airspeed: indicated (here: true) airspeed, m/s.
    """

    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    airspeed: float


class ActuatorCommand(NamedTuple):
    """Normalised actuator commands, PX4 signs: surfaces in [-1, 1], throttle in [0, 1]."""

    aileron: float
    elevator: float
    rudder: float
    throttle: float


class BodyRateSetpoint(NamedTuple):
    """A PX4 body-rate setpoint (``SET_ATTITUDE_TARGET`` with the attitude ignored).

    Attributes:
        roll_rate, pitch_rate, yaw_rate: body rates, deg/s.
        thrust: normalised thrust in [0, 1].
    """

    roll_rate: float
    pitch_rate: float
    yaw_rate: float
    thrust: float


@dataclass(frozen=True)
class FwAttitudeParams:
    """PX4 fixed-wing attitude/rate parameters (names as in PX4; angles deg, rates deg/s).

    Gains, time constants and limits are the PX4 defaults except four, tuned for
    ``aerosonde_mini`` as an operator would after a first flight (its roll damping C_ell_p is
    high against C_ell_delta_a, so PX4's defaults leave a sluggish roll loop and a 90 deg turn
    that settles in ~16 s): ``FW_R_TC`` 0.4 -> 0.3 s, ``FW_RR_P`` 0.05 -> 0.1,
    ``FW_RR_I`` 0.1 -> 0.3, and ``FW_YR_I`` 0.1 -> 0 (the yaw-rate integrator winds up in a turn
    and leaves a sideslip, hence a course offset, afterwards). ``TRIM_PITCH``, ``FW_DTRIM_P_VMIN``
    and ``FW_DTRIM_P_VMAX`` (PX4 default 0) are the measured level-flight elevator trims of
    ``aerosonde_mini`` at 15, 10 and 20 m/s, as an operator would set them after a trim flight.
    """

    FW_R_TC: float = 0.3
    FW_P_TC: float = 0.4
    FW_R_RMAX: float = 70.0
    FW_P_RMAX_POS: float = 60.0
    FW_P_RMAX_NEG: float = 60.0
    FW_Y_RMAX: float = 50.0
    FW_R_LIM: float = px4.FW_R_LIM
    FW_P_LIM_MAX: float = px4.FW_P_LIM_MAX
    FW_P_LIM_MIN: float = px4.FW_P_LIM_MIN
    FW_RR_P: float = 0.1
    FW_RR_I: float = 0.3
    FW_RR_IMAX: float = 0.2
    FW_RR_FF: float = 0.5
    FW_PR_P: float = 0.08
    FW_PR_I: float = 0.1
    FW_PR_IMAX: float = 0.4
    FW_PR_FF: float = 0.5
    FW_YR_P: float = 0.05
    FW_YR_I: float = 0.0
    FW_YR_IMAX: float = 0.2
    FW_YR_FF: float = 0.3
    FW_RLL_TO_YAW_FF: float = 0.0
    FW_AIRSPD_MIN: float = 10.0
    FW_AIRSPD_TRIM: float = 15.0
    FW_AIRSPD_MAX: float = 20.0
    FW_THR_MIN: float = 0.0
    FW_THR_MAX: float = 1.0
    TRIM_ROLL: float = 0.0
    TRIM_PITCH: float = 0.18
    TRIM_YAW: float = 0.0
    FW_DTRIM_P_VMIN: float = 0.52
    FW_DTRIM_P_VMAX: float = -0.19


def _clamp(value: float, low: float, high: float) -> float:
    return low if value < low else high if value > high else value


class _RateLoop:
    """One axis of the PX4 rate controller (PI + feed-forward, airspeed scaled)."""

    __slots__ = ("ff", "i_gain", "imax", "integrator", "last_output", "p")

    def __init__(self, p: float, i_gain: float, imax: float, ff: float) -> None:
        self.p, self.i_gain, self.imax, self.ff = p, i_gain, imax, ff
        self.integrator = 0.0
        self.last_output = 0.0

    def reset(self) -> None:
        """Zero the integrator and the last output."""
        self.integrator = 0.0
        self.last_output = 0.0

    def update(self, setpoint: float, rate: float, scaler: float, dt: float) -> float:
        error = setpoint - rate
        s2 = scaler * scaler
        if self.i_gain > 0.0:
            step = error * dt * s2
            if self.last_output < -1.0:
                step = max(step, 0.0)
            elif self.last_output > 1.0:
                step = min(step, 0.0)
            self.integrator = _clamp(self.integrator + step * self.i_gain, -self.imax, self.imax)
        self.last_output = setpoint * self.ff * scaler + error * self.p * s2 + self.integrator
        return self.last_output


class FwAttitudeController:
    """PX4-like fixed-wing attitude controller (angle loops, turn coordination, rate loops).

    Use :meth:`update` with an :class:`AttitudeSetpoint` (deg) or :meth:`update_rates` with a
    :class:`BodyRateSetpoint` (deg/s); both return an :class:`ActuatorCommand`. ``dt`` is the
    controller period in seconds (PX4 runs it on every attitude sample).
    """

    def __init__(self, params: FwAttitudeParams | None = None) -> None:
        self.params = params or FwAttitudeParams()
        pr = self.params
        self._roll = _RateLoop(pr.FW_RR_P, pr.FW_RR_I, pr.FW_RR_IMAX, pr.FW_RR_FF)
        self._pitch = _RateLoop(pr.FW_PR_P, pr.FW_PR_I, pr.FW_PR_IMAX, pr.FW_PR_FF)
        self._yaw = _RateLoop(pr.FW_YR_P, pr.FW_YR_I, pr.FW_YR_IMAX, pr.FW_YR_FF)
        d = math.radians
        self._r_lim, self._p_max, self._p_min = (
            d(pr.FW_R_LIM),
            d(pr.FW_P_LIM_MAX),
            d(pr.FW_P_LIM_MIN),
        )
        self._r_rmax, self._p_rmax_pos = d(pr.FW_R_RMAX), d(pr.FW_P_RMAX_POS)
        self._p_rmax_neg, self._y_rmax = d(pr.FW_P_RMAX_NEG), d(pr.FW_Y_RMAX)
        self._roll_limit_coord = d(80.0)

    def reset(self) -> None:
        """Zero the integrators (a new episode)."""
        for loop in (self._roll, self._pitch, self._yaw):
            loop.reset()

    def _scaler(self, airspeed: float) -> float:
        pr = self.params
        return pr.FW_AIRSPD_TRIM / _clamp(airspeed, pr.FW_AIRSPD_MIN * 0.5, pr.FW_AIRSPD_MAX * 1.5)

    def pitch_trim(self, airspeed: float) -> float:
        """Airspeed-dependent pitch trim (normalised, + nose up), as PX4's FW_DTRIM_P_*."""
        pr = self.params
        v = _clamp(airspeed, pr.FW_AIRSPD_MIN, pr.FW_AIRSPD_MAX)
        if v < pr.FW_AIRSPD_TRIM:
            frac = (pr.FW_AIRSPD_TRIM - v) / (pr.FW_AIRSPD_TRIM - pr.FW_AIRSPD_MIN)
            return pr.TRIM_PITCH + frac * pr.FW_DTRIM_P_VMIN
        frac = (v - pr.FW_AIRSPD_TRIM) / (pr.FW_AIRSPD_MAX - pr.FW_AIRSPD_TRIM)
        return pr.TRIM_PITCH + frac * pr.FW_DTRIM_P_VMAX

    def update(self, setpoint: AttitudeSetpoint, meas: Measurement, dt: float) -> ActuatorCommand:
        """One controller step from an attitude setpoint (deg, thrust 0..1)."""
        roll_sp = _clamp(math.radians(setpoint.roll), -self._r_lim, self._r_lim)
        pitch_sp = _clamp(math.radians(setpoint.pitch), self._p_min, self._p_max)
        pr = self.params
        roll_rate = _clamp((roll_sp - meas.roll) / pr.FW_R_TC, -self._r_rmax, self._r_rmax)
        pitch_rate = _clamp(
            (pitch_sp - meas.pitch) / pr.FW_P_TC, -self._p_rmax_neg, self._p_rmax_pos
        )
        roll_c = _clamp(meas.roll, -self._roll_limit_coord, self._roll_limit_coord)
        v = max(meas.airspeed, pr.FW_AIRSPD_MIN)
        yaw_rate = math.tan(roll_c) * math.cos(meas.pitch) * GRAVITY / v
        # Euler rates -> body rates (PX4 control_euler_rate Jacobian).
        sr, cr = math.sin(meas.roll), math.cos(meas.roll)
        sp, cp = math.sin(meas.pitch), math.cos(meas.pitch)
        p_sp = roll_rate - sp * yaw_rate
        q_sp = cr * pitch_rate + cp * sr * yaw_rate
        r_sp = -sr * pitch_rate + cr * cp * yaw_rate
        r_sp = _clamp(r_sp, -self._y_rmax, self._y_rmax)
        return self._rates(p_sp, q_sp, r_sp, setpoint.thrust, meas, dt)

    def update_rates(
        self, setpoint: BodyRateSetpoint, meas: Measurement, dt: float
    ) -> ActuatorCommand:
        """One controller step from a body-rate setpoint (deg/s, thrust 0..1)."""
        d = math.radians
        p_sp = _clamp(d(setpoint.roll_rate), -self._r_rmax, self._r_rmax)
        q_sp = _clamp(d(setpoint.pitch_rate), -self._p_rmax_neg, self._p_rmax_pos)
        r_sp = _clamp(d(setpoint.yaw_rate), -self._y_rmax, self._y_rmax)
        return self._rates(p_sp, q_sp, r_sp, setpoint.thrust, meas, dt)

    def _rates(
        self, p_sp: float, q_sp: float, r_sp: float, thrust: float, meas: Measurement, dt: float
    ) -> ActuatorCommand:
        pr = self.params
        s = self._scaler(meas.airspeed)
        u_roll = self._roll.update(p_sp, meas.p, s, dt) + pr.TRIM_ROLL
        u_pitch = self._pitch.update(q_sp, meas.q, s, dt) + self.pitch_trim(meas.airspeed)
        u_yaw = self._yaw.update(r_sp, meas.r, s, dt) + pr.TRIM_YAW
        u_yaw += pr.FW_RLL_TO_YAW_FF * u_roll
        return ActuatorCommand(
            _clamp(u_roll, -1.0, 1.0),
            _clamp(u_pitch, -1.0, 1.0),
            _clamp(u_yaw, -1.0, 1.0),
            _clamp(thrust, pr.FW_THR_MIN, pr.FW_THR_MAX),
        )
