"""HIL_GPS at 10 Hz from the JSBSim state, with a realistic 3D fix.

Fields (``common.xml`` HIL_GPS; PX4 decodes them in ``SimulatorMavlink::handle_message_hil_gps``):

==================  ========  ====================================================================
field               unit      value
==================  ========  ====================================================================
time_usec           µs        UTC: ``utc_epoch_usec`` + simulation time (PX4 stores it as the
                              receiver's UTC time)
fix_type            —         3 (3D fix)
lat, lon            degE7     ``position/lat-geod-deg``, ``position/long-gc-deg`` + position error
alt                 mm        ``position/h-sl-meters`` (AMSL) + vertical error (PX4 uses it as
                              both MSL and ellipsoid altitude)
eph, epv            cm        the configured 1-σ horizontal / vertical accuracy (PX4 divides by 100
                              and uses them as accuracies in m; EKF2_REQ_EPH/EPV gate on them)
vel                 cm/s      ground speed (horizontal)
vn, ve, vd          cm/s      NED ground velocity (+ white noise)
cog                 cdeg      course over ground 0..35999 (65535 when slower than 0.5 m/s; PX4
                              reads 65535 as unknown)
satellites_visible  —         the configured count (PX4 copies it to satellites_used)
id, yaw             —         0 (``id`` picks PX4's GPS instance); yaw 0 = none (PX4 ignores it
                              and sets heading NaN)
==================  ========  ====================================================================

Position error: a first-order Gauss–Markov process per axis (σ and correlation time in
:class:`GpsNoise`), as GNSS error wanders slowly rather than jumping at every fix; velocity
error white. The rate is 10 Hz (px4-jsbsim-bridge sends 1 Hz: ``SensorGpsPlugin`` sets
``_update_rate = 1.0``), which is what a u-blox M8/M9 gives PX4 in flight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from common.geodesy import radii_of_curvature

FT = 0.3048


@dataclass(frozen=True)
class GpsNoise:
    """GPS error model and the accuracies the receiver reports."""

    horizontal_m: float = 0.4
    """1-σ of the Gauss–Markov horizontal position error per axis, m."""
    vertical_m: float = 0.6
    correlation_s: float = 30.0
    velocity_mps: float = 0.05
    """1-σ white error on each NED velocity component, m/s."""
    eph_m: float = 0.8
    epv_m: float = 1.2
    satellites: int = 14

    @classmethod
    def none(cls) -> GpsNoise:
        """Exact positions and velocities (the reported accuracies stay)."""
        return cls(0.0, 0.0, 30.0, 0.0)


class GpsModel:
    """HIL_GPS messages of one vehicle.

    Args:
        noise: the error model.
        rng: the instance's random generator.
        utc_epoch_usec: UTC time at simulation time 0, µs.
    """

    RATE_HZ = 10.0

    def __init__(
        self, *, noise: GpsNoise | None = None, rng: np.random.Generator, utc_epoch_usec: int
    ) -> None:
        self.noise = noise or GpsNoise()
        self.rng = rng
        self.utc_epoch_usec = int(utc_epoch_usec)
        self._err = np.zeros(3)  # north, east, down error, m
        self._last_t: float | None = None

    def _advance_error(self, t: float) -> None:
        n = self.noise
        sigma = np.array([n.horizontal_m, n.horizontal_m, n.vertical_m])
        if self._last_t is None:
            self._err = sigma * self.rng.standard_normal(3)  # start in the stationary spread
        else:
            a = math.exp(-max(0.0, t - self._last_t) / n.correlation_s)
            self._err = a * self._err + sigma * math.sqrt(1.0 - a * a) * self.rng.standard_normal(3)
        self._last_t = t

    def values(self, vehicle, sim_time_s: float) -> tuple[int, ...]:
        """HIL_GPS's fields (``hil_gps_encode``'s order) for the vehicle's current state at
        ``sim_time_s``; advances the error model (call once per fix)."""
        prop = vehicle.property
        self._advance_error(sim_time_s)
        lat = prop("position/lat-geod-deg")
        lon = prop("position/long-gc-deg")
        alt = prop("position/h-sl-meters")
        m_lat, m_lon = radii_of_curvature(lat)
        lat += math.degrees(self._err[0] / m_lat)
        lon += math.degrees(self._err[1] / m_lon)
        alt -= self._err[2]
        sv = self.noise.velocity_mps
        dv = sv * self.rng.standard_normal(3) if sv > 0 else (0.0, 0.0, 0.0)
        vn = prop("velocities/v-north-fps") * FT + dv[0]
        ve = prop("velocities/v-east-fps") * FT + dv[1]
        vd = prop("velocities/v-down-fps") * FT + dv[2]
        speed = math.hypot(vn, ve)
        cog = round(math.degrees(math.atan2(ve, vn)) % 360.0 * 100.0) % 36000
        n = self.noise

        def cm(v: float) -> int:
            return int(max(-32767, min(32767, round(v * 100.0))))

        return (
            self.utc_epoch_usec + int(round(sim_time_s * 1e6)),
            3,
            int(round(lat * 1e7)),
            int(round(lon * 1e7)),
            int(round(alt * 1000.0)),
            int(round(n.eph_m * 100.0)),
            int(round(n.epv_m * 100.0)),
            int(min(65534, round(speed * 100.0))),
            cm(vn),
            cm(ve),
            cm(vd),
            cog if speed >= 0.5 else 65535,
            int(n.satellites),
            0,
            0,
        )

    def message(self, mav, vehicle, sim_time_s: float):
        """The HIL_GPS message (pymavlink) of :meth:`values`."""
        return mav.hil_gps_encode(*self.values(vehicle, sim_time_s))
