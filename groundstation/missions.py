"""The loiter missions of both vehicles: what ``evade mission upload`` sends and ``show`` reads.

Each vehicle waits for an episode on one NAV_LOITER_UNLIM (17) at its loiter point
(``scenario.loiter_f_x/y``, ``loiter_e_x/y``) at ``scenario.height`` with radius
``scenario.loiter_radius`` (param3, positive = clockwise), frame MAV_FRAME_GLOBAL (altitude
AMSL). The item is the one the ground station uploads at every episode start
(:meth:`groundstation.vehicle_link.VehicleLink.upload_loiter`), so a crew can load and inspect it
before the first episode.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from common.geodesy import GeoOrigin

NAV_LOITER_UNLIM = 17
COMMAND_NAMES = {16: "NAV_WAYPOINT", 17: "NAV_LOITER_UNLIM", 18: "NAV_LOITER_TURNS",
                 19: "NAV_LOITER_TIME", 20: "NAV_RETURN_TO_LAUNCH", 22: "NAV_TAKEOFF",
                 178: "DO_CHANGE_SPEED"}  # fmt: skip


@dataclass(frozen=True)
class Loiter:
    """The loiter a vehicle should hold: local (x, y, height) m and radius m."""

    x: float
    y: float
    height: float
    radius: float


def loiter_of(cfg: Any, vehicle: str) -> Loiter:
    """The configured loiter of vehicle "f" or "e"."""
    s = cfg.scenario
    x, y = (s.loiter_f_x, s.loiter_f_y) if vehicle == "f" else (s.loiter_e_x, s.loiter_e_y)
    return Loiter(x, y, s.height, s.loiter_radius)


@dataclass(frozen=True)
class ItemRow:
    """One downloaded mission item in both frames."""

    seq: int
    command: str
    lat: float
    lon: float
    alt: float
    radius: float
    x: float
    y: float
    height: float


def describe(items: list[Any], origin: GeoOrigin) -> list[ItemRow]:
    """Rows for downloaded raw mission items (altitudes AMSL; relative frames as sent)."""
    rows = []
    for it in items:
        lat, lon = it.x * 1e-7, it.y * 1e-7
        x, y, h = origin.to_local(lat, lon, it.z)
        name = COMMAND_NAMES.get(it.command, f"MAV_CMD {it.command}")
        rows.append(ItemRow(it.seq, name, lat, lon, it.z, it.param3, x, y, h))
    return rows


def matches(items: list[Any], want: Loiter, origin: GeoOrigin, tol_m: float = 0.05) -> bool:
    """True if the vehicle holds exactly the configured loiter (one item)."""
    if len(items) != 1 or items[0].command != NAV_LOITER_UNLIM:
        return False
    row = describe(items, origin)[0]
    return (
        math.hypot(row.x - want.x, row.y - want.y) <= tol_m
        and abs(row.height - want.height) <= 0.01
        and abs(row.radius - want.radius) <= 0.01
    )
