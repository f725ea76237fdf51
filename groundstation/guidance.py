"""The translator's outer loop: desired (speed, heading, height) → PX4 attitude setpoint.

Pure and shared by every path (in-process kinematic and JSBSim models, the emulated PX4 and
real PX4 through offboard). Frame: headings degrees clockwise from North, heights metres up,
speeds m/s. Control law:

    e_ψ   = wrap180(ψ_d − ψ)                                     heading error, deg
    ψ̇_d  = clip(heading_gain · e_ψ, ±turn_rate_max)              desired turn rate, deg/s
    φ_sp  = clip(atan(V · ψ̇_d / g), ±roll_limit)                coordinated turn, deg
    θ_sp  = clip(height_gain · (h_d − h), pitch_min, pitch_max)  deg
    T_sp  = clip(trim(V_d) + speed_gain · (V_d − V), 0, 1)       normalised thrust

``trim`` is the thrust that holds a speed in level flight, linear between
(``trim_speed_low``, ``trim_thrust_low``) and (``trim_speed_high``, ``trim_thrust_high``): set it
from the vehicle's measured thrust→speed curve. The yaw setpoint is the desired heading.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

from numba import njit

from common.types import AttitudeSetpoint, DesiredAttitude, VehicleState

G = 9.80665


class GuidanceParams(NamedTuple):
    """Gains and limits of the guidance law (deg, m, m/s, s)."""

    heading_gain: float = 0.8  # desired turn rate per degree of heading error, 1/s
    turn_rate_max: float = 25.0  # deg/s
    roll_limit: float = 45.0  # deg, below PX4's FW_R_LIM
    height_gain: float = 0.5  # deg of pitch per m of height error
    pitch_max: float = 15.0  # deg
    pitch_min: float = -15.0  # deg
    speed_gain: float = 0.1  # thrust per m/s of speed error
    trim_speed_low: float = 10.0  # m/s
    trim_thrust_low: float = 0.0
    trim_speed_high: float = 20.0  # m/s
    trim_thrust_high: float = 1.0


@njit(cache=True)
def attitude_setpoint(
    p: GuidanceParams,
    des_speed: float,
    des_heading: float,
    des_height: float,
    speed: float,
    heading: float,
    height: float,
) -> tuple[float, float, float, float]:
    """(roll deg, pitch deg, yaw deg, thrust 0..1) for the desired and current state."""
    err = des_heading - heading
    if err < -180.0 or err >= 180.0:
        err = (err + 180.0) % 360.0 - 180.0
    rate = min(max(p.heading_gain * err, -p.turn_rate_max), p.turn_rate_max)
    roll = math.degrees(math.atan(max(speed, 1.0) * math.radians(rate) / G))
    roll = min(max(roll, -p.roll_limit), p.roll_limit)
    pitch = min(max(p.height_gain * (des_height - height), p.pitch_min), p.pitch_max)
    slope = (p.trim_thrust_high - p.trim_thrust_low) / (p.trim_speed_high - p.trim_speed_low)
    trim = p.trim_thrust_low + slope * (des_speed - p.trim_speed_low)
    thrust = min(max(trim + p.speed_gain * (des_speed - speed), 0.0), 1.0)
    yaw = des_heading if 0.0 <= des_heading < 360.0 else des_heading % 360.0
    return roll, pitch, yaw, thrust


def guide(
    desired: DesiredAttitude, state: VehicleState, params: GuidanceParams | None = None
) -> AttitudeSetpoint:
    """The attitude setpoint that steers ``state`` toward ``desired``: :func:`guide_function`'s
    setpoint, bound for this one call (the same bits as the compiled :func:`attitude_setpoint`;
    a loop that calls it at every step binds it once with :func:`guide_function`)."""
    return guide_function(params)(desired, state)


def guide_function(
    params: GuidanceParams | None = None,
) -> Callable[[DesiredAttitude, VehicleState], AttitudeSetpoint]:
    """:func:`guide` with ``params`` bound, for Python loops that call it at every control step.

    It runs :func:`attitude_setpoint`'s own source as plain Python (numba's ``py_func``: one
    law, not a twin), because calling the compiled function from Python costs microseconds of
    argument typing for the parameter tuple alone. The same operations in the same order give
    the same bits (``tests/test_kinematic_guidance.py``, ``tests/test_fastloop.py``).
    """
    p = params or GuidanceParams()
    law = getattr(attitude_setpoint, "py_func", attitude_setpoint)

    def setpoint(desired: DesiredAttitude, state: VehicleState) -> AttitudeSetpoint:
        return AttitudeSetpoint(
            *law(
                p,
                desired.speed,
                desired.heading,
                desired.height,
                state.speed,
                state.heading,
                state.height,
            )
        )

    return setpoint
