"""common.geodesy is PX4's map projection (v1.16 src/lib/geo/geo.cpp MapProjection): checked
against an independent spherical azimuthal-equidistant reference (pymap3d's Vincenty on PX4's
6,371 km sphere), and its stated distance from the WGS-84 ellipsoid measured (pymap3d ENU)."""

import math

import pytest

from common.geodesy import PX4_EARTH_RADIUS, GeoOrigin

pm = pytest.importorskip("pymap3d")  # a dev dependency
from pymap3d import vincenty  # noqa: E402

ORIGINS = [GeoOrigin(), GeoOrigin(-33.9, 151.2, 10.0), GeoOrigin(64.1, -21.9, 0.0),
           GeoOrigin(0.0, 179.9, 5.0)]  # fmt: skip
POINTS = [(450.0, 600.0), (0.0, 600.0), (450.0, 0.0), (-450.0, -600.0), (5000.0, 0.0),
          (0.0, 5000.0), (3535.0, -3535.0), (0.001, -0.002), (0.0, 0.0)]  # fmt: skip
SPHERE = pm.Ellipsoid(PX4_EARTH_RADIUS, PX4_EARTH_RADIUS, "PX4 sphere")


@pytest.mark.parametrize("origin", ORIGINS, ids=lambda o: f"{o.lat},{o.lon}")
def test_px4_projection_against_an_independent_azimuthal_equidistant_reference(origin):
    for x, y in POINTS:
        lat, lon, alt = origin.to_global(x, y, 12.5)
        assert alt == origin.alt + 12.5
        if (x, y) == (0.0, 0.0):
            assert (lat, lon) == (origin.lat, origin.lon)
            continue
        # AEQD: the great-circle distance from the origin along the initial azimuth
        d, az = vincenty.vdist(origin.lat, origin.lon, lat, lon, ell=SPHERE)
        xr, yr = d * math.cos(math.radians(az)), d * math.sin(math.radians(az))
        assert math.hypot(xr - x, yr - y) < 1e-6, (x, y, xr, yr)
        bx, by, h = origin.to_local(lat, lon, origin.alt + 12.5)
        assert math.hypot(bx - x, by - y) < 1e-6 and h == pytest.approx(12.5)


def test_px4_project_formula_by_hand():
    """One point through PX4's project() written out (geo.cpp lines 67–88)."""
    o = GeoOrigin()
    lat, lon = 47.401, 8.552
    la0, lo0, la, lo = map(math.radians, (o.lat, o.lon, lat, lon))
    c = math.acos(math.sin(la0) * math.sin(la) + math.cos(la0) * math.cos(la) * math.cos(lo - lo0))
    k = c / math.sin(c)
    x = k * (math.cos(la0) * math.sin(la) - math.sin(la0) * math.cos(la) * math.cos(lo - lo0))
    y = k * math.cos(la) * math.sin(lo - lo0)
    got = o.to_local(lat, lon)
    assert got[0] == pytest.approx(x * 6_371_000.0, abs=1e-9)
    assert got[1] == pytest.approx(y * 6_371_000.0, abs=1e-9)


def test_distance_from_the_wgs84_ellipsoid_is_as_the_docstring_states():
    """The module docstring's numbers: 1.81 m at the region's far corner, 15.1 m at 5 km East,
    0.33 m at 5 km North, from the WGS-84 local tangent plane at PX4's default home."""
    o = GeoOrigin()
    stated = {(450.0, 600.0): 1.81, (0.0, 5000.0): 15.1, (5000.0, 0.0): 0.33}
    for (x, y), metres in stated.items():
        lat, lon, _ = o.to_global(x, y)
        e, n, _u = pm.geodetic2enu(lat, lon, o.alt, o.lat, o.lon, o.alt)
        assert math.hypot(n - x, e - y) == pytest.approx(metres, rel=0.01)
