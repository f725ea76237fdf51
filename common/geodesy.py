"""The local frame of the scenario and its mapping to WGS-84 latitude/longitude.

Local frame: X North, Y East, metres, height positive up, metres above the origin's altitude
(AMSL). The mapping is a flat-earth tangent plane scaled by the WGS-84 meridian and prime-
vertical radii of curvature at the origin — over the few kilometres of a scenario its error is
millimetres, far below GPS noise. Every path converts with this one module: the emulated PX4,
the JSBSim model's initial conditions and the ground station's telemetry picture.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from common.px4_defaults import HOME_ALT, HOME_LAT, HOME_LON

WGS84_A = 6_378_137.0  # semi-major axis, m
WGS84_E2 = 6.694379990141316e-3  # first eccentricity squared


def radii_of_curvature(lat_deg: float) -> tuple[float, float]:
    """(meridian radius, prime-vertical radius × cos φ) at latitude φ, metres."""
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

    def _scale(self) -> tuple[float, float]:
        m, n = radii_of_curvature(self.lat)
        return math.radians(1.0) * m, math.radians(1.0) * n  # metres per degree

    def to_global(self, x: float, y: float, height: float = 0.0) -> tuple[float, float, float]:
        """Local (x North m, y East m, height m) to (lat deg, lon deg, alt AMSL m)."""
        m_lat, m_lon = self._scale()
        return self.lat + x / m_lat, self.lon + y / m_lon, self.alt + height

    def to_local(
        self, lat: float, lon: float, alt: float | None = None
    ) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) to local (x North m, y East m, height m).

        ``alt=None`` gives height 0.
        """
        m_lat, m_lon = self._scale()
        return (
            (lat - self.lat) * m_lat,
            (lon - self.lon) * m_lon,
            (0.0 if alt is None else alt - self.alt),
        )
