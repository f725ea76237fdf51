"""The geofence of one emulated vehicle: the fence list of the mission protocol, enforced.

Storage and transfer are the mission protocol's (``mission_type`` MAV_MISSION_TYPE_FENCE = 1,
:mod:`.mission`); this module reads that list as PX4's navigator does
(``src/modules/navigator/geofence.cpp``, ``Geofence::loadFromDataman`` and
``checkPolygons``):

* NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002): consecutive items form one
  polygon; param1 of every vertex is the polygon's vertex count (≥ 3), read as PX4 reads it,
  ``(uint16_t)(param1 + 0.5f)`` (``src/modules/mavlink/mavlink_mission.cpp``,
  ``parse_mavlink_mission_item``). A polygon whose vertices do not all carry the same count,
  or that runs past the end of the list, is discarded, as PX4 discards an invalid fence.
* NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004): centre x/y, param1 radius (m).
* Inside = inside *every* inclusion area and outside every exclusion area: PX4 ANDs the
  result of every area (``Geofence::isInsidePolygonOrCircle`` → ``checkPointAgainstPolygonCircle``
  in ``geofence.cpp``, PX4 v1.14 and later; PX4 issue #27099 reports it against the MAVLink
  "inclusion group" text, which PX4 does not implement). Older PX4 (≤ v1.13) took the union
  of the inclusion areas.
* When the list is loaded, PX4 drops every area that does not contain home
  (``checkHomeRequirementsForGeofence``, if :attr:`FenceMonitor.home` is known) or, while the
  vehicle flies with GF_ACTION ≠ 0, the current position (``checkCurrentPositionRequirements
  ForGeofence``): a fence that would be breached at once is not enforced. The items stay
  stored (a download returns them); :attr:`FenceMonitor.discarded` tells why each was dropped.

Breach and action (``GF_ACTION``, ``geofence_params.c``: 0 None, 1 Warning, 2 Hold mode,
3 Return mode, 4 Terminate, 5 Land mode): only an armed vehicle in the air is checked, every
:data:`CHECK_PERIOD_S` of simulation time (``Navigator::geofence_breach_check``,
``GEOFENCE_CHECK_INTERVAL_US`` = 200 ms). A breach is the change from inside to outside; the
action runs once per breach (PX4's failsafe, ``commander/failsafe/failsafe.cpp``
``fromGfActParam``, clears on a mode change or disarm and is not re-triggered meanwhile), with
a STATUSTEXT. Unlike PX4's failsafe framework (COM_FAIL_ACT_T) the action is not delayed by a
hold first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from common.geodesy import GeoOrigin
from common.px4_modes import FlightMode
from sim_bridge.px4emu.mission import MissionItem

if TYPE_CHECKING:
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

POLY_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXCLUSION = 5002
CIRCLE_INCLUSION = 5003
CIRCLE_EXCLUSION = 5004
CHECK_PERIOD_S = 0.2  # s; navigator.h GEOFENCE_CHECK_INTERVAL_US = 200 ms


class GeofenceAction(IntEnum):
    """GF_ACTION values (PX4 ``geofence_params.c``)."""

    NONE = 0
    WARNING = 1
    HOLD = 2
    RETURN = 3
    TERMINATE = 4
    LAND = 5


@dataclass(frozen=True)
class Area:
    """One fence area in the local frame: a polygon (x, y vertices) or a circle."""

    inclusion: bool
    vertices: tuple[tuple[float, float], ...] = ()
    centre: tuple[float, float] | None = None
    radius: float = 0.0

    def contains(self, x: float, y: float) -> bool:
        """True if (x, y) m is inside the area (even-odd rule for polygons)."""
        if self.centre is not None:
            return math.hypot(x - self.centre[0], y - self.centre[1]) <= self.radius
        inside = False
        v = self.vertices
        j = len(v) - 1
        for i in range(len(v)):
            (xi, yi), (xj, yj) = v[i], v[j]
            if (yi > y) != (yj > y) and x < (xj - xi) * (y - yi) / (yj - yi) + xi:
                inside = not inside
            j = i
        return inside


def vertex_count(param1: float) -> int:
    """A polygon vertex's param1 as PX4 stores it: ``(uint16_t)(param1 + 0.5f)``
    (``mavlink_mission.cpp``); 0 for a non-finite or negative value."""
    if not math.isfinite(param1) or param1 < 0:
        return 0
    return min(int(param1 + 0.5), 0xFFFF)


def parse_fence(items: list[MissionItem], origin: GeoOrigin) -> list[Area]:
    """The valid areas of a fence list (invalid polygons dropped, see module docstring)."""
    areas: list[Area] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (POLY_INCLUSION, POLY_EXCLUSION):
            n = vertex_count(it.param1)
            group = items[i : i + n] if n >= 3 else []
            if len(group) == n and all(
                g.command == it.command and vertex_count(g.param1) == n for g in group
            ):
                verts = tuple(origin.to_local(g.lat, g.lon)[:2] for g in group)
                areas.append(Area(it.command == POLY_INCLUSION, vertices=verts))
                i += n
                continue
        elif it.command in (CIRCLE_INCLUSION, CIRCLE_EXCLUSION) and it.param1 > 0:
            c = origin.to_local(it.lat, it.lon)[:2]
            areas.append(Area(it.command == CIRCLE_INCLUSION, centre=c, radius=it.param1))
        i += 1
    return areas


def inside_fence(areas: list[Area], x: float, y: float) -> bool:
    """PX4's rule (v1.14+): inside every inclusion area and outside every exclusion area."""
    return all(a.contains(x, y) == a.inclusion for a in areas)


class FenceMonitor:
    """Watches one vehicle's position against its fence list; reports breaches.

    ``home`` (x North, y East) m in the local frame, if known, is used as PX4 uses it when a
    fence is loaded (areas without home are dropped).
    """

    def __init__(self, origin: GeoOrigin, home: tuple[float, float] | None = None) -> None:
        self.origin = origin
        self.home = home
        self.areas: list[Area] = []
        self.discarded: list[str] = []
        """Why areas of the current list were dropped when it was loaded (PX4's messages)."""
        self.inside = True
        self.breaches = 0
        self._source: list[MissionItem] | None = None
        self._pending: list[MissionItem] | None = None
        self._next_check = 0.0

    def set_home(self, home: tuple[float, float]) -> None:
        """Home moved to (x North, y East) m: checked against areas from the next load on (PX4
        drops fence areas without home when it loads a fence)."""
        self.home = home

    def load(self, items: list[MissionItem]) -> None:
        """Use the fence list ``items`` from the next check on (again only when the list object
        changes); the areas are validated then, against home and the position of that check."""
        if items is not self._source:
            self._source = items
            self._pending = items

    def _validate(self, x: float, y: float, flying: bool) -> None:
        """Parse the pending list and drop the areas PX4 drops at load (geofence.cpp
        ``_updateFence``): without home, or — flying — without the current position (x, y) m."""
        assert self._pending is not None
        self.areas, self.discarded = [], []
        for area in parse_fence(self._pending, self.origin):
            if self.home is not None and area.contains(*self.home) != area.inclusion:
                self.discarded.append("Geofence invalid, doesn't contain Home position")
            elif flying and area.contains(x, y) != area.inclusion:
                self.discarded.append("Geofence invalid, doesn't contain current vehicle position")
            else:
                self.areas.append(area)
        self._pending = None
        self.inside = True

    def check(self, x: float, y: float, sim_time: float, *, active: bool, action: int = 1) -> bool:
        """True on a breach (inside → outside) at local (x, y) m; checks every CHECK_PERIOD_S
        s of simulation time. ``active``: armed in the air; ``action``: GF_ACTION (0 turns
        the load-time current-position check off, as in PX4)."""
        if sim_time + 1e-9 < self._next_check:
            return False
        self._next_check = sim_time + CHECK_PERIOD_S
        if self._pending is not None:
            self._validate(x, y, flying=active and action != GeofenceAction.NONE)
        if not active or not self.areas:
            self.inside = True
            return False
        was_inside, self.inside = self.inside, inside_fence(self.areas, x, y)
        if was_inside and not self.inside:
            self.breaches += 1
            return True
        return False


def on_breach(v: EmulatedVehicle) -> None:
    """Run GF_ACTION for a breach of vehicle ``v`` (STATUSTEXT first, as PX4 reports it)."""
    action = int(v.params["GF_ACTION"])
    if action == GeofenceAction.NONE:
        return
    critical = mavlink.MAV_SEVERITY_CRITICAL
    if action == GeofenceAction.WARNING:
        v.statustext("Geofence violation: warning only", mavlink.MAV_SEVERITY_WARNING)
    elif action == GeofenceAction.HOLD:
        v.statustext("Geofence violation: Hold", critical)
        v.try_set_mode(FlightMode.AUTO_LOITER)
    elif action == GeofenceAction.RETURN:
        v.statustext("Geofence violation: Return", critical)
        v.try_set_mode(FlightMode.AUTO_RTL)
    elif action == GeofenceAction.LAND:
        v.statustext("Geofence violation: Land", critical)
        v.try_set_mode(FlightMode.AUTO_LAND)
    elif action == GeofenceAction.TERMINATE:
        v.statustext("Geofence violation: Flight termination", mavlink.MAV_SEVERITY_EMERGENCY)
        v.terminated = True  # outputs off: the model stops flying; no re-arm until restart
        v.try_disarm(force=True)
