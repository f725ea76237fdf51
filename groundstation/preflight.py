"""Preflight checks of one or both vehicles over MAVSDK: is the autopilot set up for evade?

Each check gives PASS / WARN / FAIL with the value seen and the value expected:

==================  =================================================  =========================
check               source (PX4 → MAVLink → MAVSDK)                    expected
==================  =================================================  =========================
autopilot           HEARTBEAT.autopilot → ``System.autopilot_type``    PX4 (FAIL otherwise)
vehicle type        HEARTBEAT.type → ``System.vehicle_type``           fixed-wing
firmware            AUTOPILOT_VERSION → ``Info.get_version``           v1.16 or v1.17 (tested)
                                                                       (other ≥ v1.14: WARN)
sysid               HEARTBEAT source system                            ``link.<v>.sysid``
GPS fix             GPS_RAW_INT.fix_type → ``gps_info``                3D fix or better
GPS satellites      GPS_RAW_INT.satellites_visible                     ≥ 6 (PX4 EKF2_REQ_NSATS)
home position       HOME_POSITION → ``home``                           set; < 5 km from origin
battery             SYS_STATUS/BATTERY_STATUS → ``battery``            ≥ 60 % (WARN), ≥ 30 %
pre-arm health      SYS_STATUS health bit MAV_SYS_STATUS_PREARM_CHECK  set (``Health.is_armable``)
COM_OF_LOSS_T       offboard loss timeout, s                           2 setpoint periods ..
                                                                       link.link_timeout
COM_OBL_RC_ACT      offboard loss action                               5 Hold (3 Return: WARN)
FW_AIRSPD_MIN/MAX   airspeed limits, m/s                               cover the MDP's speeds
NAV_LOITER_RAD      Hold-mode loiter radius, m                         scenario.loiter_radius
GF_ACTION           geofence action                                    2 Hold or 3 Return
==================  =================================================  =========================

The MDP's speed range is ``scenario.speed_min..speed_max`` (10–20 m/s) for f and
``enemy_speed_min..max`` for e. Parameter values and their meanings are PX4's
(``commander_params.c``, ``fw_pos_control_params.c``, ``navigator_params.c``,
``geofence_params.c``). COM_OBL_RC_ACT 0..2 (Position/Altitude/Stabilized — "Manual" before
PX4 v1.15; ``commander/commander_params.yaml``, ``failsafe/failsafe.cpp``
``fromOffboardLossActParam``) hand the vehicle to a pilot's sticks, and evade flies without one
(centred sticks fly a fixed-wing straight on, out of the region), so only Hold passes; Land,
Terminate and Disarm are failures for a fixed-wing over the test area.

The firmware row knows the PX4 lines evade is tested against (:mod:`groundstation.px4_lines`):
a release of one of them passes and says what the ground station does differently for it (v1.17:
the TECS reset in MANUAL before each takeoff from the ground, docs/px4_sitl.md); another
release from v1.14 on runs with the nearest line's steps and warns, as does anything older.

A parameter row that is not PASS carries the value that fixes it; :func:`apply_fixes` sets
those after the caller confirmed the diff.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import AsyncGenerator, Callable, Mapping
from dataclasses import dataclass
from enum import Enum
from typing import Any

from common.geodesy import GeoOrigin
from groundstation.link_types import LinkError, LinkSettings
from groundstation.mavsdk_system import SystemSession
from groundstation.px4_lines import TESTED, known, px4_line

WAIT_S = 4.0  # wall s to wait for one telemetry stream (HOME_POSITION comes at 0.5 Hz)
MIN_SATELLITES = 6
MIN_FIRMWARE = (1, 14, 0)
HOME_MAX_DISTANCE_M = 5000.0


class Status(Enum):
    """Outcome of one check."""

    PASS = "PASS"
    WARN = "WARN"
    FAIL = "FAIL"


@dataclass(frozen=True)
class ParamFix:
    """A parameter value that makes a check pass."""

    name: str
    is_int: bool
    value: float


@dataclass(frozen=True)
class Check:
    """One row of the report."""

    vehicle: str
    name: str
    status: Status
    seen: str
    expected: str
    fix: ParamFix | None = None


@dataclass(frozen=True)
class Expectations:
    """What a vehicle must be, from the run configuration."""

    vehicle: str
    sysid: int
    speed_min: float
    speed_max: float
    loiter_radius: float
    of_loss_min: float
    of_loss_max: float
    origin: GeoOrigin

    @classmethod
    def from_config(cls, cfg: Any, vehicle: str) -> Expectations:
        s, link = cfg.scenario, cfg.link
        lo, hi = (
            (s.speed_min, s.speed_max) if vehicle == "f" else (s.enemy_speed_min, s.enemy_speed_max)
        )
        o = link.origin
        return cls(
            vehicle,
            getattr(link, vehicle).sysid,
            lo,
            hi,
            s.loiter_radius,
            2.0 / link.setpoint_rate,
            link.link_timeout,
            GeoOrigin(o.lat, o.lon, o.alt),
        )


#: parameter → is INT32 (PX4 types; MAVSDK's get/set must use the matching type)
PARAMS = {
    "COM_OF_LOSS_T": False,
    "COM_OBL_RC_ACT": True,
    "FW_AIRSPD_MIN": False,
    "FW_AIRSPD_MAX": False,
    "NAV_LOITER_RAD": False,
    "GF_ACTION": True,
}
# PX4 commander_params.yaml COM_OBL_RC_ACT (2 was "Manual" before v1.15)
OBL_ACTIONS = {0: "Position", 1: "Altitude", 2: "Stabilized", 3: "Return", 4: "Land", 5: "Hold",
               6: "Terminate", 7: "Disarm"}  # fmt: skip
# PX4 navigator/geofence_params.yaml GF_ACTION
GF_ACTIONS = {0: "None", 1: "Warning", 2: "Hold", 3: "Return", 4: "Terminate", 5: "Land"}


@dataclass
class Observed:
    """What was read from one vehicle (None: not received in time)."""

    autopilot: str | None = None
    vehicle_type: str | None = None
    version: tuple[int, int, int] | None = None
    version_type: str = ""
    sysid: int | None = None
    gps: Any = None  # mavsdk GpsInfo
    home: Any = None  # mavsdk Position
    battery: Any = None  # mavsdk Battery
    health: Any = None  # mavsdk Health
    params: dict[str, float | str] | None = None  # value, or the error text


async def _until(
    stream: AsyncGenerator[Any, None], ok: Callable[[Any], bool], timeout: float
) -> Any | None:
    """Values of ``stream`` until one is ``ok`` (or ``timeout`` wall s); the last one seen."""
    last = None
    try:
        async with asyncio.timeout(timeout):
            async for value in stream:
                last = value
                if ok(value):
                    break
    except TimeoutError:
        pass
    finally:
        await stream.aclose()
    return last


async def read_params(session: SystemSession, names: dict[str, bool]) -> dict[str, float | str]:
    """The named parameters (INT32 if True), each its value or the error's text."""
    from mavsdk.asyncio.plugins.param import ParamAsync

    p = session.plugin(ParamAsync)
    out: dict[str, float | str] = {}
    for name, is_int in names.items():
        getter = p.get_param_int if is_int else p.get_param_float
        for attempt in range(3):
            try:
                async with asyncio.timeout(session.settings.command_timeout):
                    out[name] = float(await getter(name))
                break
            except Exception as exc:  # ParamError (unknown name, wrong type), timeout
                out[name] = f"not readable ({exc or 'timeout'})"
                if attempt < 2:
                    await asyncio.sleep(0.3)
    return out


async def observe(session: SystemSession) -> Observed:
    """Read everything the checks need from one connected system."""
    from mavsdk.asyncio.plugins.info import InfoAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    sys_ = session.system
    obs = Observed()
    limit = session.settings.command_timeout

    async def bounded(aw: Any, what: str) -> Any:
        try:
            async with asyncio.timeout(limit):
                return await aw
        except TimeoutError:
            raise LinkError(f"{session.where()}: no {what} within {limit:g} s") from None

    obs.sysid = await bounded(sys_.get_system_id(), "system id")
    obs.autopilot = (await bounded(sys_.autopilot_type(), "autopilot type")).name
    obs.vehicle_type = (await bounded(sys_.vehicle_type(), "vehicle type")).name
    info = session.plugin(InfoAsync)
    tel = session.plugin(TelemetryAsync)

    async def version() -> None:
        for _ in range(int(WAIT_S / 0.25)):
            try:
                async with asyncio.timeout(limit):
                    v = await info.get_version()
                obs.version = (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch)
                obs.version_type = v.flight_sw_version_type.name.lower()
                return
            except Exception:  # InfoError: AUTOPILOT_VERSION not received yet
                await asyncio.sleep(0.25)

    async def gps() -> None:
        obs.gps = await _until(tel.subscribe_gps_info(), lambda g: g.fix_type.value >= 3, WAIT_S)

    async def home() -> None:
        obs.home = await _until(
            tel.subscribe_home(), lambda h: math.isfinite(h.latitude_deg), WAIT_S
        )

    async def battery() -> None:
        obs.battery = await _until(
            tel.subscribe_battery(), lambda b: math.isfinite(b.remaining_percent), WAIT_S
        )

    async def health() -> None:
        obs.health = await _until(tel.subscribe_health(), lambda h: h.is_armable, WAIT_S)

    async def params() -> None:
        obs.params = await read_params(session, PARAMS)

    async with asyncio.TaskGroup() as tg:
        for fn in (version, gps, home, battery, health, params):
            tg.create_task(fn())
    return obs


def firmware_check(
    version: tuple[int, int, int] | None, version_type: str = ""
) -> tuple[Status, str, str]:
    """The firmware row's (status, seen, expected) for AUTOPILOT_VERSION's ``version``
    (major, minor, patch) and its type (``release``, ``rc``, ``dev`` …): PASS for a release of
    a tested line (v1.16, v1.17; the seen text names the line's step before takeoff, if any),
    WARN for another version from v1.14 on (flown with the nearest line's steps) and for older
    ones, FAIL without AUTOPILOT_VERSION."""
    want = f"PX4 {' or '.join(TESTED)} (tested); ≥ v{'.'.join(map(str, MIN_FIRMWARE))} runs"
    if version is None:
        return Status.FAIL, "no AUTOPILOT_VERSION", want
    line = px4_line(version)
    seen = "v" + ".".join(map(str, version)) + (f" {version_type}" if version_type else "")
    if line.tecs_reset_s > 0:
        seen += f"; before takeoff: TECS reset ({line.tecs_reset_s:g} s in MANUAL)"
    if known(version):
        return Status.PASS, seen, want
    if version >= MIN_FIRMWARE:
        return Status.WARN, f"{seen}; untested line, flown as {line.name}", want
    return Status.WARN, f"{seen}; older than v{'.'.join(map(str, MIN_FIRMWARE))}", want


def _fmt(v: float) -> str:
    return f"{v:g}"


def evaluate(obs: Observed, exp: Expectations) -> list[Check]:
    """The report rows for what was observed against what is expected."""
    v = exp.vehicle
    rows: list[Check] = []

    def row(name: str, ok: Status, seen: str, expected: str, fix: ParamFix | None = None) -> None:
        rows.append(Check(v, name, ok, seen, expected, fix))

    P, W, F = Status.PASS, Status.WARN, Status.FAIL
    row("autopilot", P if obs.autopilot == "PX4" else F, str(obs.autopilot), "PX4")
    row(
        "vehicle type",
        P if obs.vehicle_type == "FIXED_WING" else F,
        str(obs.vehicle_type),
        "FIXED_WING",
    )
    row("firmware", *firmware_check(obs.version, obs.version_type))
    row("sysid", P if obs.sysid == exp.sysid else F, str(obs.sysid), str(exp.sysid))
    g = obs.gps
    if g is None:
        row("GPS fix", F, "no GPS_RAW_INT", "3D fix or better")
        row("GPS satellites", F, "no GPS_RAW_INT", f"≥ {MIN_SATELLITES}")
    else:
        row("GPS fix", P if g.fix_type.value >= 3 else F, g.fix_type.name, "FIX_3D or better")
        n = g.num_satellites
        row("GPS satellites", P if n >= MIN_SATELLITES else F, str(n), f"≥ {MIN_SATELLITES}")
    h = obs.home
    if h is None or not math.isfinite(h.latitude_deg):
        row("home position", F, "not set", "set")
    else:
        x, y, _ = exp.origin.to_local(h.latitude_deg, h.longitude_deg)
        d = math.hypot(x, y)
        seen = f"{h.latitude_deg:.7f}, {h.longitude_deg:.7f} ({d:.0f} m from origin)"
        row(
            "home position",
            P if d <= HOME_MAX_DISTANCE_M else W,
            seen,
            f"set, ≤ {HOME_MAX_DISTANCE_M:.0f} m from link.origin",
        )
    b = obs.battery
    pct = b.remaining_percent if b is not None else math.nan
    if not math.isfinite(pct):
        row("battery", F, "no battery status", "≥ 60 %")
    else:
        row(
            "battery",
            P if pct >= 60 else (W if pct >= 30 else F),
            f"{pct:.0f} % ({b.voltage_v:.2f} V)",
            "≥ 60 % (below 30 %: fail)",
        )
    hl = obs.health
    armable = bool(hl is not None and hl.is_armable)
    row(
        "pre-arm health",
        P if armable else F,
        "no SYS_STATUS" if hl is None else ("ok" if armable else "pre-arm check failing"),
        "SYS_STATUS pre-arm bit healthy",
    )
    rows += _param_rows(obs.params or {}, exp)
    return rows


def _param_rows(params: dict[str, float | str], exp: Expectations) -> list[Check]:
    v = exp.vehicle
    P, W, F = Status.PASS, Status.WARN, Status.FAIL
    rows: list[Check] = []

    def row(name: str, ok: Status, seen: str, expected: str, fix_value: float) -> None:
        fix = None if ok is P else ParamFix(name, PARAMS[name], fix_value)
        rows.append(Check(v, name, ok, seen, expected, fix))

    def get(name: str) -> float | None:
        value = params.get(name, "not read")
        if isinstance(value, str):
            rows.append(Check(v, name, F, value, "readable"))
            return None
        return value

    lo, hi = exp.of_loss_min, exp.of_loss_max
    if (t := get("COM_OF_LOSS_T")) is not None:
        ok = lo <= t <= hi
        row("COM_OF_LOSS_T", P if ok else F, f"{t:g} s", f"{lo:g}..{hi:g} s", min(max(1.0, lo), hi))
    if (a := get("COM_OBL_RC_ACT")) is not None:
        ai = int(a)
        st = P if ai == 5 else (W if ai == 3 else F)
        row("COM_OBL_RC_ACT", st, f"{ai} {OBL_ACTIONS.get(ai, '?')}", "5 Hold", 5)
    if (mn := get("FW_AIRSPD_MIN")) is not None:
        row(
            "FW_AIRSPD_MIN",
            P if mn <= exp.speed_min else F,
            f"{mn:g} m/s",
            f"≤ {exp.speed_min:g} m/s",
            exp.speed_min,
        )
    if (mx := get("FW_AIRSPD_MAX")) is not None:
        row(
            "FW_AIRSPD_MAX",
            P if mx >= exp.speed_max else F,
            f"{mx:g} m/s",
            f"≥ {exp.speed_max:g} m/s",
            exp.speed_max,
        )
    if (r := get("NAV_LOITER_RAD")) is not None:
        ok = abs(r - exp.loiter_radius) <= 1.0
        row(
            "NAV_LOITER_RAD",
            P if ok else W,
            f"{r:g} m",
            f"{exp.loiter_radius:g} m (Hold loiters)",
            exp.loiter_radius,
        )
    if (g := get("GF_ACTION")) is not None:
        gi = int(g)
        st = P if gi in (2, 3) else (W if gi in (0, 1) else F)
        row("GF_ACTION", st, f"{gi} {GF_ACTIONS.get(gi, '?')}", "2 Hold or 3 Return", 2)
    return rows


async def apply_fixes(session: SystemSession, fixes: list[ParamFix]) -> dict[str, float | str]:
    """Set each parameter, then read it back; name → value read back (or the error)."""
    from mavsdk.asyncio.plugins.param import ParamAsync

    p = session.plugin(ParamAsync)
    for f in fixes:
        try:
            async with asyncio.timeout(session.settings.command_timeout):
                if f.is_int:
                    await p.set_param_int(f.name, int(round(f.value)))
                else:
                    await p.set_param_float(f.name, float(f.value))
        except Exception as exc:  # ParamError, timeout
            raise LinkError(f"{session.where()}: setting {f.name} failed ({exc})") from None
    return await read_params(session, {f.name: f.is_int for f in fixes})


def settings_for(cfg: Any, vehicle: str) -> LinkSettings:
    """MAVSDK link settings of vehicle "f" or "e" from the config's link section."""
    link = cfg.link
    v = getattr(link, vehicle)
    return LinkSettings(
        name=vehicle,
        url=v.url,
        sysid=v.sysid,
        connect_timeout=link.connect_timeout,
        command_timeout=link.command_timeout,
        retries=link.command_retries,
        signing=link.signing.load() if getattr(link, "signing", None) else None,
    )


Confirm = Callable[[list[Check]], bool]


async def check_vehicle(
    cfg: Any,
    vehicle: str,
    *,
    confirm: Confirm | None = None,
    settings: LinkSettings | None = None,
) -> list[Check]:
    """Connect to one vehicle (through ``settings``, e.g. the link router's; default: the
    config's own URL, :func:`settings_for`), run the checks; with ``confirm`` (the fix mode)
    show the rows to fix to it and, if it agrees, set them and re-check the parameters."""
    exp = Expectations.from_config(cfg, vehicle)
    try:
        async with SystemSession(settings or settings_for(cfg, vehicle)) as session:
            obs = await observe(session)
            rows = evaluate(obs, exp)
            todo = [r for r in rows if r.fix is not None]
            if confirm is None or not todo or not confirm(todo):
                return rows
            await apply_fixes(session, [r.fix for r in todo if r.fix is not None])
            obs.params = await read_params(session, PARAMS)
            return evaluate(obs, exp)
    except LinkError as exc:
        return [Check(vehicle, "connection", Status.FAIL, str(exc), "an autopilot answering")]


async def preflight(
    cfg: Any,
    vehicles: list[str],
    *,
    confirm: Confirm | None = None,
    settings: Mapping[str, LinkSettings] | None = None,
) -> list[Check]:
    """The checks of every named vehicle ("f", "e"), run side by side; ``settings``: each
    vehicle's link (``evade preflight`` gives the link router's, ``harness/cli/commands/
    vehicles.py``; a vehicle not in it: the config's own URL)."""
    links = settings or {}
    async with asyncio.TaskGroup() as tg:
        tasks = [
            tg.create_task(check_vehicle(cfg, v, confirm=confirm, settings=links.get(v)))
            for v in vehicles
        ]
    return [row for t in tasks for row in t.result()]


def passed(rows: list[Check]) -> bool:
    """True if no row failed."""
    return all(r.status is not Status.FAIL for r in rows)
