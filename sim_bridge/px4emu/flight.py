"""What each PX4 mode flies: the setpoint source of one emulated fixed-wing.

* AUTO.TAKEOFF: a hand launch (the model starts at ``LAUNCH_HEIGHT_M`` and FW_AIRSPD_TRIM),
  climb on the launch heading to the takeoff height, then AUTO.LOITER there (PX4 fixed-wing
  takeoff ends in a loiter).
* AUTO.LOITER: circle the point where the mode was entered (or the DO_REPOSITION point) at
  NAV_LOITER_RAD (clockwise), holding height.
* AUTO.MISSION: NAV_WAYPOINT (acceptance max(param2 or NAV_ACC_RAD, 2 turn radii), as PX4
  fixed-wing widens it to its guidance distance), NAV_LOITER_UNLIM (forever),
  NAV_LOITER_TIME (param1 s after reaching the circle), NAV_LOITER_TURNS (param1 turns),
  NAV_TAKEOFF, DO_CHANGE_SPEED, NAV_RETURN_TO_LAUNCH, DO_LAND_START (a marker), NAV_LAND
  (circled down at the item's point as AUTO.LAND below); loiter radius param3 for all three
  loiter items, as MAV_CMD defines (0 → NAV_LOITER_RAD, sign = direction).
  MISSION_ITEM_REACHED on each item; after the last item it loiters at the last
  position, as PX4's navigator does.
* AUTO.RTL: climb to RTL_RETURN_ALT, fly home, loiter at NAV_LOITER_RAD.
* AUTO.LAND (the geofence's Land action): no landing pattern is planned; the vehicle circles
  down at NAV_LOITER_RAD around where the mode was entered and is landed at home height
  (``landed`` is set; the vehicle disarms, as PX4's land detector would).
* OFFBOARD: attitude setpoints flown as given (roll clipped to FW_R_LIM), body rates integrated
  into an attitude, positions circled at NAV_LOITER_RAD.
* MANUAL/STABILIZED/ALTCTL/POSCTL: no RC is attached, so sticks are centred: MANUAL and
  STABILIZED fly wings level at trim thrust; ALTCTL holds height wings level; POSCTL holds
  height and the course it was entered on (PX4 fixed-wing position mode, sticks centred).

Guidance is :mod:`sim_bridge.navigation`, the project's one guidance law: a single
:class:`~sim_bridge.navigation.HoldController` (PX4 has one TECS instance across modes, so the
integrators carry over mode switches) flies course and height; loiters go through
:class:`~sim_bridge.navigation.LoiterController` (NPFG) sharing that hold controller. Its
:class:`~sim_bridge.navigation.NavParams` follow the live PX4 parameters FW_R_LIM,
FW_P_LIM_MAX/MIN, NAV_LOITER_RAD and NAV_ACC_RAD; the airspeed demand is clipped to
FW_AIRSPD_MIN..MAX.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from common.types import AttitudeSetpoint, VehicleState
from sim_bridge.navigation import GRAVITY, HoldController, LoiterController, NavParams
from sim_bridge.px4emu.mission import MissionItem, MissionManager
from sim_bridge.px4emu.offboard import OffboardSetpoint, SetpointKind
from sim_bridge.px4emu.params import ParamStore

LAUNCH_HEIGHT_M = 10.0
"""Height above home at which a launch puts the airborne model, m."""

_NAV_PARAM_NAMES = ("FW_R_LIM", "FW_P_LIM_MAX", "FW_P_LIM_MIN", "NAV_LOITER_RAD", "NAV_ACC_RAD")


def turn_radius(speed: float, roll_limit_deg: float) -> float:
    """Radius of a coordinated turn at ``speed`` m/s and the roll limit (deg), m."""
    return speed * speed / (GRAVITY * math.tan(math.radians(max(5.0, roll_limit_deg))))


def bearing_deg(x0: float, y0: float, x1: float, y1: float) -> float:
    """Bearing from (x0, y0) to (x1, y1), degrees clockwise from North, [0, 360)."""
    return math.degrees(math.atan2(y1 - y0, x1 - x0)) % 360.0


@dataclass
class LoiterTarget:
    """A circle: centre (x, y) m, signed radius m (> 0 clockwise), height m."""

    x: float
    y: float
    radius: float
    height: float


class FlightController:
    """Mode logic and guidance of one vehicle.

    Args:
        params: the vehicle's parameters (read live).
        mission: its mission store (current item is advanced here).
        to_local: (lat, lon, alt AMSL) → local (x, y, height).
        home: local home (x, y, height) m.
        trim_thrust: level-flight thrust of the model for an airspeed (m/s -> 0..1).
        on_reached: called with the seq of each reached mission item.
        on_mode: called with the new mode when the controller changes mode by itself.
    """

    def __init__(
        self,
        params: ParamStore,
        mission: MissionManager,
        to_local: Callable[[float, float, float], tuple[float, float, float]],
        home: tuple[float, float, float],
        trim_thrust: Callable[[float], float],
        on_reached: Callable[[int], None],
        on_mode: Callable[[FlightMode], None],
    ) -> None:
        self.params = params
        self.mission = mission
        self.to_local = to_local
        self.home = home
        self._nav_base = NavParams(trim_thrust=trim_thrust)
        self._nav_version = -1
        self.hold = HoldController(self._nav_base)
        self.loiter_law = LoiterController(self._nav_base, hold=self.hold)  # one TECS, as PX4
        self._sync_nav_params()
        self.on_reached = on_reached
        self.on_mode = on_mode
        self.mode = FlightMode.AUTO_LOITER
        self.airspeed_sp = params["FW_AIRSPD_TRIM"]
        self.loiter = LoiterTarget(home[0], home[1], params["NAV_LOITER_RAD"], home[2] + 30.0)
        self.takeoff_height = home[2] + params["MIS_TAKEOFF_ALT"]
        self.takeoff_alt_given = False
        """NAV_TAKEOFF carried a finite altitude (else PX4 says it uses MIS_TAKEOFF_ALT)."""
        self.mission_finished = False
        self.landed = False
        self.offboard_sp: OffboardSetpoint | None = None
        self.last_setpoint = AttitudeSetpoint(0.0, 0.0, 0.0, 0.0)
        self._item_reached_at: float | None = None
        self._swept = 0.0
        self._last_bearing: float | None = None
        self._rate_att = [0.0, 0.0]
        self._hold_course = 0.0
        self._hold_height = 0.0

    # -- guidance --------------------------------------------------------------------------
    def reset_guidance(self) -> None:
        """Forget the guidance integrators (a new launch)."""
        self.hold.reset()

    def _sync_nav_params(self) -> None:
        if self.params.version == self._nav_version:
            return
        p = self.params
        nav = replace(self._nav_base, **{n: p[n] for n in _NAV_PARAM_NAMES})
        self.hold.set_params(nav)
        self.loiter_law.set_params(nav)
        self._nav_version = p.version

    def _speed(self) -> float:
        p = self.params
        return min(max(self.airspeed_sp, p["FW_AIRSPD_MIN"]), p["FW_AIRSPD_MAX"])

    def _course(self, s: VehicleState, course: float, height: float, dt: float) -> AttitudeSetpoint:
        return self.hold.update(s, speed=self._speed(), heading=course, height=height, dt=dt)

    def _trim(self) -> float:
        return self.hold.params.trim_thrust(self._speed())

    # -- mode entry ----------------------------------------------------------------------
    def enter(self, mode: FlightMode, s: VehicleState | None) -> None:
        """Set up ``mode``'s targets from the current state ``s`` (None on the ground)."""
        self.mode = mode
        here = s if s is not None else VehicleState(*self.home, 0.0, 0.0)
        if mode in (FlightMode.AUTO_LOITER, FlightMode.AUTO_LAND):
            self.loiter = LoiterTarget(here.x, here.y, self.params["NAV_LOITER_RAD"], here.height)
        elif mode is FlightMode.AUTO_MISSION:
            self._start_item()
        elif mode is FlightMode.OFFBOARD:
            self._rate_att = [0.0, 0.0]
        self._hold_course, self._hold_height = here.heading, here.height

    def reposition(self, x: float, y: float, height: float, radius: float | None) -> None:
        """DO_REPOSITION: loiter at (x, y, height) m with ``radius`` m (None → NAV_LOITER_RAD)."""
        r = radius if radius and math.isfinite(radius) and abs(radius) > 1 else None
        self.mode = FlightMode.AUTO_LOITER
        self.loiter = LoiterTarget(x, y, r or self.params["NAV_LOITER_RAD"], height)

    def hold_mission(self, s: VehicleState) -> None:
        """AUTO.MISSION without a valid mission: loiter where the vehicle is."""
        self.mission_finished = True
        self.loiter = LoiterTarget(s.x, s.y, self.params["NAV_LOITER_RAD"], s.height)

    def restart_mission_item(self) -> None:
        """The current item changed (upload, set current): start it afresh."""
        self.mission_finished = False
        if self.mode is FlightMode.AUTO_MISSION:
            self._start_item()

    # -- what commands and setpoints set ------------------------------------------------
    def set_home(self, home: tuple[float, float, float]) -> None:
        """DO_SET_HOME: home is now local (x, y, height) m (RTL, landing, relative heights)."""
        self.home = home

    def set_airspeed(self, speed: float) -> None:
        """DO_CHANGE_SPEED: the airspeed demand, m/s (flown clipped to FW_AIRSPD_MIN..MAX)."""
        self.airspeed_sp = speed

    def set_takeoff(self, height: float, *, altitude_given: bool) -> None:
        """NAV_TAKEOFF: climb to ``height`` m (local frame); ``altitude_given``: the command
        carried a finite altitude (else PX4 reports that it uses MIS_TAKEOFF_ALT)."""
        self.takeoff_height = height
        self.takeoff_alt_given = altitude_given

    def consume_takeoff_alt_given(self) -> bool:
        """Whether the last NAV_TAKEOFF carried an altitude; a launch consumes it (False after)."""
        given, self.takeoff_alt_given = self.takeoff_alt_given, False
        return given

    def set_offboard_setpoint(self, sp: OffboardSetpoint) -> None:
        """The latest accepted offboard setpoint (flown in OFFBOARD)."""
        self.offboard_sp = sp

    def consume_landed(self) -> bool:
        """True once when the vehicle has landed (AUTO.LAND or a NAV_LAND item reached home
        height); the flag is then cleared."""
        landed, self.landed = self.landed, False
        return landed

    # -- per physics step ----------------------------------------------------------------
    def update(self, s: VehicleState, dt: float) -> AttitudeSetpoint:
        """The attitude setpoint for this step (deg, deg, deg, 0..1)."""
        self._sync_nav_params()
        p = self.params
        mode = self.mode
        if mode is FlightMode.AUTO_TAKEOFF:
            sp = self._course(s, self._hold_course, self.takeoff_height + 5.0, dt)
            if s.height >= self.takeoff_height - 1.0:
                self.enter(FlightMode.AUTO_LOITER, s)
                self.on_mode(FlightMode.AUTO_LOITER)
        elif mode is FlightMode.AUTO_LOITER:
            sp = self._circle(s, self.loiter, dt)
        elif mode is FlightMode.AUTO_RTL:
            rtl_h = max(self.home[2] + p["RTL_RETURN_ALT"], min(s.height, self.home[2] + 500))
            home = LoiterTarget(self.home[0], self.home[1], p["NAV_LOITER_RAD"], rtl_h)
            sp = self._circle(s, home, dt)
        elif mode is FlightMode.AUTO_MISSION:
            sp = self._mission(s, dt)
        elif mode is FlightMode.AUTO_LAND:
            down = LoiterTarget(self.loiter.x, self.loiter.y, self.loiter.radius, self.home[2])
            sp = self._circle(s, down, dt)
            self.landed = s.height <= self.home[2] + 1.0
        elif mode is FlightMode.OFFBOARD:
            sp = self._offboard(s, dt)
        elif mode is FlightMode.POSCTL:
            sp = self._course(s, self._hold_course, self._hold_height, dt)
        elif mode is FlightMode.ALTCTL:
            sp = self.hold.update_lateral(
                s, lateral_accel=0.0, speed=self._speed(), height=self._hold_height, dt=dt
            )
        else:  # MANUAL, STABILIZED with centred sticks
            sp = AttitudeSetpoint(0.0, 0.0, s.heading, self._trim())
        self.last_setpoint = sp
        return sp

    def _circle(self, s: VehicleState, t: LoiterTarget, dt: float) -> AttitudeSetpoint:
        return self.loiter_law.update(
            s,
            x=t.x,
            y=t.y,
            radius=abs(t.radius),
            direction=1 if t.radius >= 0 else -1,
            height=t.height,
            speed=self._speed(),
            dt=dt,
        )

    def _offboard(self, s: VehicleState, dt: float) -> AttitudeSetpoint:
        sp = self.offboard_sp
        lim = self.params["FW_R_LIM"]
        if sp is None:
            return AttitudeSetpoint(0.0, 0.0, s.heading, self._trim())
        if sp.kind is SetpointKind.ATTITUDE and sp.attitude is not None:
            a = sp.attitude
            return AttitudeSetpoint(max(-lim, min(lim, a.roll)), a.pitch, a.yaw, a.thrust)
        if sp.kind is SetpointKind.RATES and sp.rates is not None and sp.attitude is not None:
            self._rate_att[0] = max(-lim, min(lim, self._rate_att[0] + sp.rates[0] * dt))
            self._rate_att[1] = max(-30.0, min(30.0, self._rate_att[1] + sp.rates[1] * dt))
            return AttitudeSetpoint(
                self._rate_att[0], self._rate_att[1], s.heading, sp.attitude.thrust
            )
        x, y, h = sp.position or (s.x, s.y, s.height)
        return self._circle(s, LoiterTarget(x, y, self.params["NAV_LOITER_RAD"], h), dt)

    # -- mission -------------------------------------------------------------------------
    def _item(self) -> MissionItem | None:
        items = self.mission.items
        i = self.mission.current
        return items[i] if 0 <= i < len(items) else None

    def _start_item(self) -> None:
        self._item_reached_at = None
        self._swept = 0.0
        self._last_bearing = None

    def _item_target(self, it: MissionItem, s: VehicleState) -> tuple[float, float, float]:
        if it.frame == mavlink.MAV_FRAME_MISSION or (it.x == 0 and it.y == 0):
            x, y = s.x, s.y
        else:
            x, y, _ = self.to_local(it.lat, it.lon, 0.0)
        h = self.home[2] + it.z if it.relative_alt else self.to_local(it.lat, it.lon, it.z)[2]
        return x, y, h

    def _advance(self, s: VehicleState) -> None:
        self.on_reached(self.mission.current)
        if self.mission.current + 1 < len(self.mission.items):
            self.mission.advance_current()
            self._start_item()
        else:
            self.mission_finished = True
            self.loiter = LoiterTarget(s.x, s.y, self.params["NAV_LOITER_RAD"], s.height)

    def _mission(self, s: VehicleState, dt: float) -> AttitudeSetpoint:
        it = self._item()
        if it is None or self.mission_finished:
            return self._circle(s, self.loiter, dt)
        cmd = it.command
        if cmd == mavlink.MAV_CMD_DO_LAND_START:  # a marker (RTL's landing sequence)
            self._advance(s)
            return self._circle(
                s, LoiterTarget(s.x, s.y, self.params["NAV_LOITER_RAD"], s.height), dt
            )
        if cmd == mavlink.MAV_CMD_DO_CHANGE_SPEED:
            if math.isfinite(it.param2) and it.param2 > 0:
                self.airspeed_sp = it.param2
            self._advance(s)
            return self._circle(
                s, LoiterTarget(s.x, s.y, self.params["NAV_LOITER_RAD"], s.height), dt
            )
        if cmd == mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH:
            self.mode = FlightMode.AUTO_RTL
            self.on_reached(self.mission.current)
            self.on_mode(FlightMode.AUTO_RTL)
            return self.update(s, dt)
        x, y, h = self._item_target(it, s)
        if cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
            sp = self._course(s, s.heading, h + 5.0, dt)
            if s.height >= h - 1.0:
                self._advance(s)
            return sp
        d = math.hypot(s.x - x, s.y - y)
        if cmd == mavlink.MAV_CMD_NAV_LAND:
            # no landing pattern: as AUTO.LAND, circle down at the item's point to home height
            down = LoiterTarget(x, y, self.params["NAV_LOITER_RAD"], self.home[2])
            self.landed = s.height <= self.home[2] + 1.0
            return self._circle(s, down, dt)
        if cmd == mavlink.MAV_CMD_NAV_WAYPOINT:
            acc = (
                it.param2
                if math.isfinite(it.param2) and it.param2 > 0
                else self.params["NAV_ACC_RAD"]
            )
            acc = max(acc, 2.0 * turn_radius(max(s.speed, 1.0), self.params["FW_R_LIM"]))
            if d <= acc:
                self._advance(s)
            return self._course(s, bearing_deg(s.x, s.y, x, y), h, dt)
        # loiter items: radius in param3 (sign = direction), 0/NaN → NAV_LOITER_RAD
        r = (
            it.param3
            if math.isfinite(it.param3) and abs(it.param3) >= 1.0
            else self.params["NAV_LOITER_RAD"]
        )
        sp = self._circle(s, LoiterTarget(x, y, r, h), dt)
        if self._item_reached_at is None:
            if abs(d - abs(r)) < max(10.0, 0.15 * abs(r)):
                self._item_reached_at = s.time
                if cmd == mavlink.MAV_CMD_NAV_LOITER_UNLIM:
                    self.on_reached(self.mission.current)
            return sp
        if cmd == mavlink.MAV_CMD_NAV_LOITER_TIME:
            hold = it.param1 if math.isfinite(it.param1) else 0.0
            if s.time - self._item_reached_at >= hold:
                self._advance(s)
        elif cmd == mavlink.MAV_CMD_NAV_LOITER_TURNS:
            b = math.degrees(math.atan2(s.y - y, s.x - x))
            if self._last_bearing is not None:
                self._swept += abs((b - self._last_bearing + 180.0) % 360.0 - 180.0)
            self._last_bearing = b
            turns = it.param1 if math.isfinite(it.param1) else 1.0
            if self._swept >= 360.0 * turns:
                self._advance(s)
        return sp
