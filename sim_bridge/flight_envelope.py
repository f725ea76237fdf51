"""The flight envelope of the JSBSim model: its limits and the error raised beyond them.

:class:`~sim_bridge.dynamics.JSBSimVehicle` checks the state after every step that ran a frame:
airspeed (m/s), roll, pitch and angle of attack (deg), the height change since reset (m) and the
body rates (finite). A NaN anywhere fails the check. The error names the first violated limit.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NoReturn


class FlightEnvelopeError(RuntimeError):
    """The simulation produced a NaN, diverged, or left the flight envelope.

    Attributes:
        prop: the JSBSim property (or derived quantity) that failed.
        value: its value.
        limit: a description of the limit it violated.
        time: simulation time, s.
    """

    def __init__(self, prop: str, value: float, limit: str, time: float) -> None:
        super().__init__(f"{prop} = {value!r} violates {limit} at t = {time:.3f} s")
        self.prop, self.value, self.limit, self.time = prop, value, limit, time


@dataclass(frozen=True)
class Envelope:
    """Limits beyond which :meth:`JSBSimVehicle.step` raises :class:`FlightEnvelopeError`."""

    min_airspeed_mps: float = 5.0
    max_airspeed_mps: float = 40.0
    max_abs_roll_deg: float = 85.0
    max_abs_pitch_deg: float = 60.0
    max_abs_alpha_deg: float = 30.0
    max_height_change_m: float = 300.0
    """Largest allowed |height - height at reset|, m."""


def raise_violation(
    env: Envelope,
    *,
    vt: float,
    phi: float,
    theta: float,
    alpha: float,
    dh: float,
    p: float,
    q: float,
    r: float,
    t: float,
) -> NoReturn:
    """Raise :class:`FlightEnvelopeError` for the first limit of ``env`` the state violates.

    Args:
        vt: airspeed, m/s. phi, theta, alpha: roll, pitch, angle of attack, deg.
        dh: height change since reset, m. p, q, r: body rates, rad/s. t: simulation time, s.
    """
    for prop, value in (
        ("velocities/p-rad_sec", p),
        ("velocities/q-rad_sec", q),
        ("velocities/r-rad_sec", r),
    ):
        if not math.isfinite(value):
            raise FlightEnvelopeError(prop, value, "finite", t)
    for prop, value, low, high in (
        ("velocities/vt-fps (airspeed m/s)", vt, env.min_airspeed_mps, env.max_airspeed_mps),
        ("attitude/phi-deg", phi, -env.max_abs_roll_deg, env.max_abs_roll_deg),
        ("attitude/theta-deg", theta, -env.max_abs_pitch_deg, env.max_abs_pitch_deg),
        ("aero/alpha-deg", alpha, -env.max_abs_alpha_deg, env.max_abs_alpha_deg),
        (
            "position/h-sl-meters (change since reset)",
            dh,
            -env.max_height_change_m,
            env.max_height_change_m,
        ),
    ):
        if not low <= value <= high:  # also False for NaN
            limit = "finite" if not math.isfinite(value) else f"[{low}, {high}]"
            raise FlightEnvelopeError(prop, value, limit, t)
    raise AssertionError("raise_violation called inside the envelope")  # pragma: no cover
