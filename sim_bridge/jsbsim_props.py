"""How the JSBSim model talks to JSBSim: the properties it reads and writes, and its full state.

JSBSim works in feet (:data:`FT`), radians for the rates and the inner loops' inputs, degrees
for the attitude it reports. :class:`FullState` is what the bridge and MAVLink need, in SI units
and degrees in the local frame of the vehicle's origin (X North, Y East, height up).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from common.types import VehicleState

FT = 0.3048
"""Metres per foot."""

MEAS_PROPS = (
    "attitude/phi-rad",
    "attitude/theta-rad",
    "attitude/psi-rad",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
    "velocities/vt-fps",
)
"""What the Python inner loops measure (attitude rad, body rates rad/s, airspeed ft/s)."""
CMD_PROPS = (
    "fcs/aileron-cmd-norm",
    "fcs/elevator-cmd-norm",
    "fcs/rudder-cmd-norm",
    "fcs/throttle-cmd-norm",
)
"""The normalised surface and throttle commands (the elevator in JSBSim's sign, + nose down)."""
SP_PROPS = ("fcs/roll-sp-rad", "fcs/pitch-sp-rad", "fcs/throttle-sp")
"""The FCS inner loops' attitude setpoint (rad) and throttle (0..1)."""
AP_OUT_PROPS = ("ap/aileron-norm", "ap/elevator-cmd-jsbsim", "ap/rudder-norm", "ap/throttle-norm")
"""The FCS inner loops' commands; the elevator's in JSBSim's sign (+ nose down)."""
STATE_PROPS = (
    "position/lat-geod-deg",
    "position/long-gc-deg",
    "position/h-sl-meters",
    "velocities/vt-fps",
    "velocities/v-north-fps",
    "velocities/v-east-fps",
    "attitude/psi-deg",
    "simulation/sim-time-sec",
    "attitude/phi-deg",
    "attitude/theta-deg",
    "aero/alpha-deg",
    "velocities/p-rad_sec",
    "velocities/q-rad_sec",
    "velocities/r-rad_sec",
)
"""What is read after every step (the envelope check and the cached VehicleState)."""


@dataclass(frozen=True)
class FullState:
    """Everything the bridge and MAVLink need, SI/degrees, local frame of the vehicle's origin.

    Attitude in degrees (roll right-wing-down +, pitch nose-up +, yaw clockwise from North);
    body rates p, q, r in deg/s; velocities in m/s (NED for ``vn``/``ve``/``vd``).
    """

    time: float
    x: float
    y: float
    height: float
    lat_deg: float
    lon_deg: float
    alt_msl_m: float
    roll: float
    pitch: float
    yaw: float
    p: float
    q: float
    r: float
    airspeed: float
    groundspeed: float
    course: float
    vn: float
    ve: float
    vd: float
    alpha: float
    beta: float
    throttle: float


def read_full_state(fdm: Any, s: VehicleState) -> FullState:
    """The full state of the running ``fdm`` (an ``FGFDMExec``) whose VehicleState is ``s``."""
    vn, ve, vd = (fdm[f"velocities/v-{a}-fps"] * FT for a in ("north", "east", "down"))
    return FullState(
        time=s.time,
        x=s.x,
        y=s.y,
        height=s.height,
        lat_deg=fdm["position/lat-geod-deg"],
        lon_deg=fdm["position/long-gc-deg"],
        alt_msl_m=fdm["position/h-sl-meters"],
        roll=fdm["attitude/phi-deg"],
        pitch=fdm["attitude/theta-deg"],
        yaw=fdm["attitude/psi-deg"] % 360.0,
        p=math.degrees(fdm["velocities/p-rad_sec"]),
        q=math.degrees(fdm["velocities/q-rad_sec"]),
        r=math.degrees(fdm["velocities/r-rad_sec"]),
        airspeed=s.speed,
        groundspeed=math.hypot(vn, ve),
        course=s.heading,
        vn=vn,
        ve=ve,
        vd=vd,
        alpha=fdm["aero/alpha-deg"],
        beta=fdm["aero/beta-deg"],
        throttle=fdm["fcs/throttle-pos-norm"],
    )
