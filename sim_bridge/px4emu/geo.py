"""Flat-earth conversion between the local frame and WGS84 latitude/longitude.

Local frame: X North, Y East, metres, height positive up above the origin (the agent's frame,
see :mod:`agent.interfaces`). MAVLink's local NED is (x, y, -height). Over the few kilometres
of a scenario the flat-earth error is far below a GPS's noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

EARTH_RADIUS_M = 6_378_137.0
"""WGS84 equatorial radius, m."""


@dataclass(frozen=True)
class GeoOrigin:
    """The local frame's origin.

    Attributes:
        lat: latitude, degrees.
        lon: longitude, degrees.
        alt: altitude AMSL of height 0, m.
    """

    lat: float = 47.397742
    lon: float = 8.545594
    alt: float = 488.0

    def to_global(self, x: float, y: float, height: float = 0.0) -> tuple[float, float, float]:
        """Local (x North m, y East m, height m) to (lat deg, lon deg, alt AMSL m)."""
        lat = self.lat + math.degrees(x / EARTH_RADIUS_M)
        lon = self.lon + math.degrees(y / (EARTH_RADIUS_M * math.cos(math.radians(self.lat))))
        return lat, lon, self.alt + height

    def to_local(
        self, lat: float, lon: float, alt: float | None = None
    ) -> tuple[float, float, float]:
        """(lat deg, lon deg, alt AMSL m) to local (x North m, y East m, height m).

        ``alt=None`` gives height 0.
        """
        x = math.radians(lat - self.lat) * EARTH_RADIUS_M
        y = math.radians(lon - self.lon) * EARTH_RADIUS_M * math.cos(math.radians(self.lat))
        return x, y, (0.0 if alt is None else alt - self.alt)
