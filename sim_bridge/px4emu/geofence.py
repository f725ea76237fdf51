"""The geofence of one emulated vehicle: the fence list of the mission protocol, enforced.

Storage and transfer are the mission protocol's (``mission_type`` MAV_MISSION_TYPE_FENCE = 1,
:mod:`.mission`); this module reads that list as PX4's navigator does
(``src/modules/navigator/geofence.cpp``, ``Geofence::loadFromDataman`` and
``checkPolygons``):

* NAV_FENCE_POLYGON_VERTEX_INCLUSION (5001) / _EXCLUSION (5002): consecutive items form one
  polygon; param1 of every vertex is the polygon's vertex count (≥ 3). A polygon whose
  vertices do not all carry the same count, or that runs past the end of the list, is
  discarded, as PX4 discards an invalid fence.
* NAV_FENCE_CIRCLE_INCLUSION (5003) / _EXCLUSION (5004): centre x/y, param1 radius (m).
* Inside = inside at least one inclusion area (if there is any) and outside every exclusion.

Breach and action (``GF_ACTION``, ``geofence_params.c``: 0 None, 1 Warning, 2 Hold mode,
3 Return mode, 4 Terminate, 5 Land mode): only an armed vehicle in the air is checked, at
:data:`CHECK_PERIOD_S` of simulation time (PX4's navigator runs its geofence check with each
position update). A breach is the change from inside to outside; the action runs once per
breach (PX4's failsafe does not re-trigger while the operator handles it), with a STATUSTEXT.
Unlike PX4's failsafe framework (COM_FAIL_ACT_T) the action is not delayed by a hold first.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from agent.frame import GeoOrigin
from sim_bridge.px4emu.mission import MissionItem
from sim_bridge.px4emu.modes import FlightMode

if TYPE_CHECKING:
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

POLY_INCLUSION = 5001  # MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXCLUSION = 5002
CIRCLE_INCLUSION = 5003
CIRCLE_EXCLUSION = 5004
CHECK_PERIOD_S = 0.1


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


def parse_fence(items: list[MissionItem], origin: GeoOrigin) -> list[Area]:
    """The valid areas of a fence list (invalid polygons dropped, see module docstring)."""
    areas: list[Area] = []
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in (POLY_INCLUSION, POLY_EXCLUSION):
            n = int(it.param1) if math.isfinite(it.param1) else 0
            group = items[i : i + n] if n >= 3 else []
            if len(group) == n and all(
                g.command == it.command and int(g.param1) == n for g in group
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
    """PX4's rule: inside one inclusion (if any) and outside every exclusion."""
    inclusions = [a for a in areas if a.inclusion]
    if inclusions and not any(a.contains(x, y) for a in inclusions):
        return False
    return not any(a.contains(x, y) for a in areas if not a.inclusion)


class FenceMonitor:
    """Watches one vehicle's position against its fence list; reports breaches."""

    def __init__(self, origin: GeoOrigin) -> None:
        self.origin = origin
        self.areas: list[Area] = []
        self.inside = True
        self.breaches = 0
        self._source: list[MissionItem] | None = None
        self._next_check = 0.0

    def load(self, items: list[MissionItem]) -> None:
        """Use the fence list ``items`` (parsed again only when the list object changes)."""
        if items is not self._source:
            self._source = items
            self.areas = parse_fence(items, self.origin)

    def check(self, x: float, y: float, sim_time: float, *, active: bool) -> bool:
        """True on a breach (inside → outside) at local (x, y); checks every CHECK_PERIOD_S."""
        if sim_time + 1e-9 < self._next_check:
            return False
        self._next_check = sim_time + CHECK_PERIOD_S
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
