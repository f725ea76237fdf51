"""The small value types every path exchanges with the agent.

Frame: local tangent plane, X North, Y East, metres; height positive up, metres above the
origin. Angles in degrees, headings clockwise from North in [0, 360). Speeds in m/s.

* :class:`VehicleState` — what the agent needs to know about one UAV. The in-process vehicle
  models, the JSBSim model and the ground station's telemetry picture all adapt to it.
* :class:`DesiredAttitude` — the paper's "desired attitude": desired speed, heading and height,
  which the actions change.
* :class:`AttitudeSetpoint` — what the translator (guidance law) sends to the autopilot: the
  content of a MAVLink ``SET_ATTITUDE_TARGET`` for PX4 fixed-wing offboard (roll, pitch, yaw and
  normalised thrust). Every vehicle model takes this same type.
"""

from __future__ import annotations

from typing import NamedTuple


class VehicleState(NamedTuple):
    """State of one UAV as the agent sees it.

    Attributes:
        x: North position, m.
        y: East position, m.
        height: height above the origin, m (positive up).
        speed: horizontal speed, m/s (airspeed for the in-process models; ground speed from
            telemetry when no airspeed is available).
        heading: course over ground, degrees clockwise from North, [0, 360).
        time: the producer's clock, s (simulation time or autopilot time, never wall time).
    """

    x: float
    y: float
    height: float
    speed: float
    heading: float
    time: float = 0.0


class DesiredAttitude(NamedTuple):
    """The paper's desired attitude, changed by the actions.

    Attributes:
        speed: desired speed, m/s, kept within the MDP's speed range.
        heading: desired heading, degrees clockwise from North, [0, 360).
        height: desired height, m above the origin.
    """

    speed: float
    heading: float
    height: float


class AttitudeSetpoint(NamedTuple):
    """A PX4 fixed-wing offboard attitude setpoint (``SET_ATTITUDE_TARGET``), in Euler form.

    Attributes:
        roll: desired roll angle, degrees, positive right wing down.
        pitch: desired pitch angle, degrees, positive nose up.
        yaw: desired yaw, degrees clockwise from North (PX4 fixed-wing ignores it outside
            coordinated turns; carried for completeness).
        thrust: normalised thrust in [0, 1].
    """

    roll: float
    pitch: float
    yaw: float
    thrust: float
