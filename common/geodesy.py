"""The local frame of the scenario and its mapping to latitude/longitude, as PX4 maps them.

Local frame: X North, Y East, metres, height positive up, metres above the origin's altitude
(AMSL). :class:`GeoOrigin` converts with **PX4's own map projection**: the azimuthal
equidistant projection on a sphere of radius 6,371,000 m around the reference (PX4 v1.16
``src/lib/geo/geo.cpp``, ``MapProjection::project`` / ``reproject``; ``CONSTANTS_RADIUS_OF_EARTH``
in ``geo.h``), the projection PX4 uses between its global position and its local NED frame
(EKF2's origin, ``LOCAL_POSITION_NED``, ``SET_POSITION_TARGET_GLOBAL_INT`` in
``mavlink_receiver.cpp``, mission items in the navigator). So the local frame of this module *is*
PX4's local frame when the origin is PX4's reference: the ground station's picture from
``GLOBAL_POSITION_INT`` and PX4's ``LOCAL_POSITION_NED`` agree, and the emulated PX4 sends the
pair PX4 would. PX4 computes in double and rounds x, y to float32 (≈ 0.03 mm at 600 m); this
module keeps double.

Accuracy, measured (``tests/test_geodesy.py``, against pymap3d): against an independent
spherical azimuthal-equidistant reference (pymap3d's Vincenty on the 6,371 km sphere) it agrees
to below 1 µm within 5 km. As a map of the WGS-84 ellipsoid it is *not* millimetre-exact, as
PX4's is not: at the origin Zurich (47.4° N), against the WGS-84 local tangent plane (pymap3d
``geodetic2enu``) it is 1.81 m off at the region's far corner (450 m North, 600 m East), 15.1 m
at 5 km East and 0.33 m at 5 km North (the sphere's radius against the ellipsoid's
prime-vertical radius there, 0.3 %, and against its meridian radius, 0.007 %). The
ellipsoid's own metric, for vehicle models that live on WGS-84 (JSBSim), is
:func:`radii_of_curvature`. Every MAVLink path of evade converts with this one module: the
emulated PX4, the ground station's telemetry, missions and fences.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.px4_defaults import HOME_ALT, HOME_LAT, HOME_LON

WGS84_A = 6_378_137.0  # semi-major axis, m
WGS84_E2 = 6.694379990141316e-3  # first eccentricity squared
PX4_EARTH_RADIUS = 6_371_000.0  # CONSTANTS_RADIUS_OF_EARTH, PX4 v1.16 src/lib/geo/geo.h, m


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """(meridian radius, prime-vertical radius × cos φ) of the WGS-84 ellipsoid at latitude φ,
    metres per radian of latitude and of longitude there."""
    s = math.sin(math.radians(lat_deg))
    w = 1.0 - WGS84_E2 * s * s
    meridian = WGS84_A * (1.0 - WGS84_E2) / w**1.5
    normal = WGS84_A / math.sqrt(w)
    return meridian, normal * math.cos(math.radians(lat_deg))


@dataclass(frozen=True)
class GeoOrigin:
    """The local frame's origin: latitude, longitude (degrees) and altitude AMSL (m) of height 0.

    The default is PX4 SITL's default home (Zurich, PX4_HOME_LAT/LON/ALT).
    """

    lat: float = HOME_LAT
    lon: float = HOME_LON
    alt: float = HOME_ALT

    def __post_init__(self) -> None:
        if not (-89.0 <= self.lat <= 89.0 and -180.0 <= self.lon <= 180.0):
            raise ValueError(f"origin ({self.lat}, {self.lon}) is not a latitude/longitude")

    def to_global(self, x: float, y: float, height: float = 0.0) -> tuple[float, float, float]:
        """Local (x North m, y East m, height m) to (lat deg, lon deg, alt AMSL m).

        PX4's ``MapProjection::reproject`` (v1.16 src/lib/geo/geo.cpp), in double.
        """
        lat0, lon0 = math.radians(self.lat), math.radians(self.lon)
        x_rad, y_rad = x / PX4_EARTH_RADIUS, y / PX4_EARTH_RADIUS
        c = math.sqrt(x_rad * x_rad + y_rad * y_rad)
        if c == 0.0:
            return self.lat, self.lon, self.alt + height
        sin_c, cos_c = math.sin(c), math.cos(c)
        sin0, cos0 = math.sin(lat0), math.cos(lat0)
        lat = math.asin(cos_c * sin0 + x_rad * sin_c * cos0 / c)
        lon = lon0 + math.atan2(y_rad * sin_c, c * cos0 * cos_c - x_rad * sin0 * sin_c)
        return math.degrees(lat), math.degrees(lon), self.alt + height

    def to_local(
        self, lat: float, lon: float, alt: float | None = None
    ) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) to local (x North m, y East m, height m).

        PX4's ``MapProjection::project`` (v1.16 src/lib/geo/geo.cpp), in double. ``alt=None``
        gives height 0.
        """
        lat0, lon0 = math.radians(self.lat), math.radians(self.lon)
        lat_r, lon_r = math.radians(lat), math.radians(lon)
        sin0, cos0 = math.sin(lat0), math.cos(lat0)
        sin_lat, cos_lat = math.sin(lat_r), math.cos(lat_r)
        cos_d_lon = math.cos(lon_r - lon0)
        arg = min(max(sin0 * sin_lat + cos0 * cos_lat * cos_d_lon, -1.0), 1.0)
        c = math.acos(arg)
        k = c / math.sin(c) if abs(c) > 0.0 else 1.0
        return (
            k * (cos0 * sin_lat - sin0 * cos_lat * cos_d_lon) * PX4_EARTH_RADIUS,
            k * cos_lat * math.sin(lon_r - lon0) * PX4_EARTH_RADIUS,
            (0.0 if alt is None else alt - self.alt),
        )
