"""The scenario region as a PX4 inclusion geofence, so the autopilot itself enforces it.

The polygon is built in the local frame (X North, Y East, m; the region is
``0..width × 0..length`` with the origin at its SW corner) and mapped to WGS-84 with the one
frame mapping, :class:`common.geodesy.GeoOrigin`. It is uploaded with the mission protocol as
``MAV_MISSION_TYPE_FENCE`` items, one NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) per vertex with
param1 = the vertex count, as PX4's navigator reads a polygon (``geofence.cpp``).

The loiter points lie outside the region (f waits West of it, e East of it) and PX4 checks the
fence in every mode, so by default the fence is the smallest rectangle holding the region and
both loiter circles, grown by ``margin`` m on every side; ``region_only`` gives the region
itself (then the vehicles breach it while they loiter). What PX4 does on a breach is GF_ACTION
(``evade preflight`` checks it).

PX4 drops, when it loads the fence, every polygon that does not contain home (if home is set)
or, while the vehicle flies with GF_ACTION ≠ 0, the vehicle's position
(``src/modules/navigator/geofence.cpp``, ``checkHomeRequirementsForGeofence`` and
``checkCurrentPositionRequirementsForGeofence``); the items stay stored, so a download still
shows them. :func:`where_vehicle_is` reads home and position so ``evade fence`` can say so.
"""

from __future__ import annotations

import asyncio
import math
from dataclasses import dataclass
from typing import Any

from common.geodesy import GeoOrigin

POLY_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXCLUSION = 5002
MISSION_TYPE_FENCE = 1
FRAME_GLOBAL = 0  # MAV_FRAME_GLOBAL (vertices carry no altitude)


@dataclass(frozen=True)
class Vertex:
    """One fence vertex in both frames."""

    x: float  # m North of the origin
    y: float  # m East
    lat: float  # deg
    lon: float  # deg


def fence_polygon(cfg: Any, *, margin: float = 50.0, region_only: bool = False) -> list[tuple]:
    """The fence rectangle's local vertices (x, y) m: SW, NW, NE, SE."""
    s = cfg.scenario
    south, north, west, east = 0.0, s.width, 0.0, s.length
    if not region_only:
        r = s.loiter_radius
        for x, y in ((s.loiter_f_x, s.loiter_f_y), (s.loiter_e_x, s.loiter_e_y)):
            south, north = min(south, x - r), max(north, x + r)
            west, east = min(west, y - r), max(east, y + r)
    south, west, north, east = south - margin, west - margin, north + margin, east + margin
    return [(south, west), (north, west), (north, east), (south, east)]


def origin_of(cfg: Any) -> GeoOrigin:
    """The local frame's geodetic origin from the config's link section."""
    o = cfg.link.origin
    return GeoOrigin(o.lat, o.lon, o.alt)


def to_vertices(polygon: list[tuple], origin: GeoOrigin) -> list[Vertex]:
    """Local vertices with their latitude/longitude, rounded to the wire's 1e-7 deg."""
    out = []
    for x, y in polygon:
        lat, lon, _ = origin.to_global(x, y)
        out.append(Vertex(x, y, round(lat * 1e7) * 1e-7, round(lon * 1e7) * 1e-7))
    return out


def fence_items(vertices: list[Vertex]) -> list[Any]:
    """MAVSDK raw mission items of one inclusion polygon (mission_type FENCE)."""
    from mavsdk.plugins.mission_raw import MissionItem

    n = len(vertices)
    if n < 3:
        raise ValueError(f"a fence polygon needs at least 3 vertices, got {n}")
    return [
        MissionItem(i, FRAME_GLOBAL, POLY_INCLUSION, 0, 1, float(n), 0.0, 0.0, 0.0,
                    round(v.lat * 1e7), round(v.lon * 1e7), 0.0, MISSION_TYPE_FENCE)
        for i, v in enumerate(vertices)
    ]  # fmt: skip


@dataclass(frozen=True)
class Polygon:
    """A polygon read back from a vehicle."""

    inclusion: bool
    vertices: list[Vertex]


def vertex_count(param1: float) -> int:
    """A polygon vertex's param1 as PX4 reads it, ``(uint16_t)(param1 + 0.5f)``
    (``src/modules/mavlink/mavlink_mission.cpp``); 0 if not a finite count."""
    if not math.isfinite(param1) or param1 < 0:
        return 0
    return min(int(param1 + 0.5), 0xFFFF)


def polygons_from_items(items: list[Any], origin: GeoOrigin) -> tuple[list[Polygon], int]:
    """The polygons in a downloaded fence list and how many other items it held."""
    polys: list[Polygon] = []
    other = 0
    i = 0
    while i < len(items):
        it = items[i]
        n = vertex_count(it.param1)
        if it.command in (POLY_INCLUSION, POLY_EXCLUSION) and n >= 3:
            verts = []
            for g in items[i : i + n]:
                lat, lon = g.x * 1e-7, g.y * 1e-7
                x, y, _ = origin.to_local(lat, lon)
                verts.append(Vertex(x, y, lat, lon))
            polys.append(Polygon(it.command == POLY_INCLUSION, verts))
            i += n
        else:
            other += 1
            i += 1
    return polys, other


def same_polygon(a: list[Vertex], b: list[Vertex], tol_deg: float = 1e-7) -> bool:
    """True if both lists hold the same vertices in the same order within ``tol_deg``."""
    return len(a) == len(b) and all(
        abs(p.lat - q.lat) <= tol_deg and abs(p.lon - q.lon) <= tol_deg
        for p, q in zip(a, b, strict=True)
    )


def contains(vertices: list[Vertex], x: float, y: float) -> bool:
    """True if local (x, y) m is inside the polygon (even-odd rule, as PX4's PNPOLY)."""
    inside = False
    j = len(vertices) - 1
    for i, p in enumerate(vertices):
        q = vertices[j]
        if (p.y > y) != (q.y > y) and x < (q.x - p.x) * (y - p.y) / (q.y - p.y) + p.x:
            inside = not inside
        j = i
    return inside


@dataclass(frozen=True)
class Whereabouts:
    """Home and the vehicle in the local frame (x, y m; None: not received in time)."""

    home: tuple[float, float] | None
    position: tuple[float, float] | None
    in_air: bool | None


async def _first(stream: Any, timeout: float) -> Any | None:
    """The first value of a MAVSDK stream within ``timeout`` wall s (None if none came)."""
    try:
        async with asyncio.timeout(timeout):
            async for value in stream:
                return value
    except TimeoutError:
        return None
    finally:
        await stream.aclose()
    return None


async def where_vehicle_is(session: Any, origin: GeoOrigin, timeout: float = 4.0) -> Whereabouts:
    """HOME_POSITION, GLOBAL_POSITION_INT and EXTENDED_SYS_STATE of one vehicle, side by side
    (HOME_POSITION comes at 0.5 Hz: ``timeout`` wall s each)."""
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    tel = session.plugin(TelemetryAsync)
    h, p, air = await asyncio.gather(
        _first(tel.subscribe_home(), timeout),
        _first(tel.subscribe_position(), timeout),
        _first(tel.subscribe_in_air(), timeout),
    )

    def local(pos: Any) -> tuple[float, float] | None:
        if pos is None or not math.isfinite(pos.latitude_deg):
            return None
        return origin.to_local(pos.latitude_deg, pos.longitude_deg)[:2]

    return Whereabouts(local(h), local(p), None if air is None else bool(air))


def load_problems(vertices: list[Vertex], where: Whereabouts) -> list[str]:
    """Why PX4 would drop the inclusion polygon ``vertices`` on loading it (empty: it keeps
    it), after geofence.cpp ``_updateFence``. Home not known: not checked."""
    out = []
    if where.home is not None and not contains(vertices, *where.home):
        out.append("home lies outside the fence: PX4 drops this polygon")
    if where.in_air and where.position is not None and not contains(vertices, *where.position):
        out.append("the flying vehicle is outside the fence: PX4 drops it if loaded now")
    return out


async def upload(session: Any, vertices: list[Vertex]) -> None:
    """Replace the vehicle's fence list with the inclusion polygon ``vertices``."""
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    items = fence_items(vertices)
    mission = session.plugin(MissionRawAsync)
    await session.retry("geofence upload", lambda: mission.upload_geofence(items))


async def download(session: Any) -> list[Any]:
    """The vehicle's fence list as raw mission items."""
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    mission = session.plugin(MissionRawAsync)
    return list(await session.retry("geofence download", mission.download_geofence))


async def clear(session: Any) -> None:
    """Remove every fence item (MISSION_CLEAR_ALL, mission_type FENCE)."""
    from mavsdk.asyncio.plugins.geofence import GeofenceAsync

    geofence = session.plugin(GeofenceAsync)
    await session.retry("geofence clear", geofence.clear_geofence)
