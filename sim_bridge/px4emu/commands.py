"""COMMAND_LONG / COMMAND_INT handling with COMMAND_ACK to the sender, as PX4 answers.

Results follow PX4's Commander (``Commander::handle_command`` in
``src/modules/commander/Commander.cpp``) and the MAVLink receiver: a refused arm or mode change
is TEMPORARILY_REJECTED, an unknown command UNSUPPORTED, a malformed one DENIED. NaN in unused
params is normal and never an error. Supported:

========================================  ===================================================
MAV_CMD_COMPONENT_ARM_DISARM (400)        p1 1/0; p2 21196 forces a disarm in the air
MAV_CMD_DO_SET_MODE (176)                 p1 base mode with CUSTOM_MODE_ENABLED, p2 main, p3 sub
MAV_CMD_REQUEST_MESSAGE (512)             p1 message id → ACK, then the message once
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES    (520) → AUTOPILOT_VERSION
MAV_CMD_SET_MESSAGE_INTERVAL (511)        p1 id, p2 interval µs (< 0 off, 0 default), as PX4
MAV_CMD_GET_MESSAGE_INTERVAL (510)        → MESSAGE_INTERVAL
MAV_CMD_DO_CHANGE_SPEED (178)             p2 airspeed m/s (clipped to FW_AIRSPD_MIN..MAX)
MAV_CMD_DO_REPOSITION (192)               p3 loiter radius, x/y lat/lon (NaN: here), z alt AMSL
MAV_CMD_NAV_RETURN_TO_LAUNCH (20)         → AUTO.RTL
MAV_CMD_NAV_TAKEOFF (22)                  p7 takeoff altitude AMSL (NaN: MIS_TAKEOFF_ALT)
MAV_CMD_MISSION_START (300)               p1 first item → AUTO.MISSION
MAV_CMD_DO_SET_MISSION_CURRENT (224)      p1 item
MAV_CMD_DO_SET_HOME (179)                 p1 1 = here, else x/y/z
========================================  ===================================================

Target and source (``MavlinkReceiver::evaluate_target_ok`` in ``mavlink_receiver.cpp``, PX4
v1.16): a command is executed only if its target_system is ours and its target_component ours
or 0 — broadcast (target_system 0) only for REQUEST_AUTOPILOT_CAPABILITIES (520) and
REQUEST_PROTOCOL_VERSION (519); anything else is ignored without an ack. The *source* sysid is
not checked: PX4 obeys a command addressed to it from any system (sysid 77, 200, …), and so does
the emulator. What protects a PX4 link from foreign senders is MAVLink 2 signing, not sysids.

Validation (security): every parameter a command uses must be finite and in range, else the
command is refused with DENIED, the result PX4 gives for malformed parameters (e.g.
``Commander::handle_command`` DO_SET_HOME with a non-finite lat/lon/alt). Ranges: latitude
±90°, longitude ±180°, altitudes AMSL within [:data:`ALT_MIN_M`, :data:`ALT_MAX_M`] (PX4 itself
accepts any finite altitude; here a value that would overflow the int32 millimetres of
GLOBAL_POSITION_INT/HOME_POSITION is refused, never accepted), loiter radius ≤
:data:`RADIUS_MAX_M`. COMMAND_LONG with param5 and param6 both ≈ INT32_MAX (an int sent in a
float) is DENIED as in ``handle_message_command_long``. Two commands read any value as PX4
v1.16 does instead: DO_SET_MODE casts its params to uint8 (a non-finite one is mode 0: nothing
changes, ACCEPTED, :func:`_px4_uint8`) and SET_MESSAGE_INTERVAL takes PX4's thresholds (any
negative interval off, 0 / tiny / NaN default, :func:`_set_message_interval`).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode, MainMode, from_main_sub
from sim_bridge.px4emu.telemetry import c_int, f32

if TYPE_CHECKING:
    from sim_bridge.px4emu.udp_link import MavlinkLink
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

R = mavlink
FORCE_MAGIC = 21196
ALT_MIN_M = -1000.0
"""Lowest altitude AMSL (or relative to home) a command may ask for, m."""
ALT_MAX_M = 50_000.0
"""Highest altitude AMSL (or relative to home) a command may ask for, m."""
RADIUS_MAX_M = 100_000.0
"""Largest loiter radius a command may ask for, m."""
_BROADCAST_OK = frozenset({R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 519})
_INT32_MAX_F = (2147483520.0, 2147483904.0)
"""nextafterf((float)INT32_MAX, 0) and nextafterf((float)INT32_MAX, INFINITY), as float32."""


def _finite(v: float) -> bool:
    return v is not None and math.isfinite(v)


def alt_ok(alt_m: float) -> bool:
    """True if ``alt_m`` (m, AMSL or relative) is finite and within [ALT_MIN_M, ALT_MAX_M]."""
    return _finite(alt_m) and ALT_MIN_M <= alt_m <= ALT_MAX_M


def target_ok(node_sysid: int, node_compid: int, cmd: int, system: int, component: int) -> bool:
    """PX4's ``evaluate_target_ok``: is a command for (system, component) ours?"""
    if cmd in _BROADCAST_OK:
        return system in (0, node_sysid)
    return system == node_sysid and component in (node_compid, 0)


def handle_command(node: EmulatedVehicle, link: MavlinkLink, msg: mavlink.MAVLink_message) -> None:
    """Execute one COMMAND_LONG/COMMAND_INT and send its COMMAND_ACK (wall clock, at once)."""
    is_int = msg.get_type() == "COMMAND_INT"
    cmd = int(msg.command)
    if not target_ok(link.sysid, link.compid, cmd, msg.target_system, msg.target_component):
        return  # PX4: "Ignore command …", no ack
    lo, hi = _INT32_MAX_F
    if not is_int and lo <= msg.param5 <= hi and lo <= msg.param6 <= hi:
        link.count_out_of_range()
        link.send(
            mavlink.MAVLink_command_ack_message(
                cmd, R.MAV_RESULT_DENIED, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
            )
        )
        return
    p = [float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)]
    if is_int:
        lat = msg.x * 1e-7 if msg.x != 0 else math.nan
        lon = msg.y * 1e-7 if msg.y != 0 else math.nan
        alt = float(msg.z)
        frame = int(msg.frame)
    else:
        lat, lon, alt = float(msg.param5), float(msg.param6), float(msg.param7)
        frame = R.MAV_FRAME_GLOBAL
    after = None
    before = None
    result: int | None = R.MAV_RESULT_UNSUPPORTED

    def ack(res: int) -> None:
        link.send(mavlink.MAVLink_command_ack_message(
            cmd, res, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()))  # fmt: skip

    if cmd == R.MAV_CMD_COMPONENT_ARM_DISARM:
        action = round(p[0]) if _finite(p[0]) else None
        if action == 1:
            result = node.try_arm()
        elif action == 0:
            result = node.try_disarm(force=_finite(p[1]) and round(p[1]) == FORCE_MAGIC)
        else:
            # PX4 v1.16 Commander.cpp: a CRITICAL STATUSTEXT and no COMMAND_ACK at all (the
            # result stays UNSUPPORTED, which Commander leaves to other modules to answer)
            node.statustext(f"Unsupported ARM_DISARM param: {p[0]:.3f}", R.MAV_SEVERITY_CRITICAL)
            result = None
    elif cmd == R.MAV_CMD_DO_SET_MODE:
        # PX4 v1.16: mavlink_receiver.cpp acks DO_SET_MODE ACCEPTED when it forwards it to
        # Commander; Commander then acks the outcome (a second COMMAND_ACK)
        ack(R.MAV_RESULT_ACCEPTED)
        result = _set_mode(node, p)
    elif cmd in (R.MAV_CMD_REQUEST_MESSAGE, R.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
        msg_id = int(p[0]) if cmd == R.MAV_CMD_REQUEST_MESSAGE and _finite(p[0]) else 148
        if node.can_send_once(msg_id):
            result = R.MAV_RESULT_ACCEPTED

            def after() -> None:
                node.send_once(msg_id, link)
        else:
            result = R.MAV_RESULT_DENIED
    elif cmd == R.MAV_CMD_SET_MESSAGE_INTERVAL:
        result = _set_message_interval(node, link, p, alt)
    elif cmd == R.MAV_CMD_GET_MESSAGE_INTERVAL:
        # get_message_interval: MESSAGE_INTERVAL first (0 for an unknown stream), then ACCEPTED
        iv = node.streams[link.name].interval_us(int(p[0])) if _finite(p[0]) else None
        iv = 0 if iv is None else max(-1, min(iv, 2**31 - 1))  # interval_us is an int32
        result = R.MAV_RESULT_ACCEPTED
        msg_id = int(p[0]) if _finite(p[0]) else 0

        def before() -> None:
            link.send(mavlink.MAVLink_message_interval_message(msg_id, iv))
    elif cmd == R.MAV_CMD_DO_CHANGE_SPEED:
        result = _change_speed(node, p[1]) if _finite(p[1]) else R.MAV_RESULT_DENIED
    elif cmd == R.MAV_CMD_DO_REPOSITION:
        result = _reposition(node, lat, lon, alt, p[2], frame)
    elif cmd == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        result = node.try_set_mode(FlightMode.AUTO_RTL)
    elif cmd == R.MAV_CMD_NAV_TAKEOFF:
        result = _takeoff(node, alt)
    elif cmd == R.MAV_CMD_MISSION_START:
        first = int(p[0]) if _finite(p[0]) and p[0] >= 0 else None
        result = _mission_start(node, first)
    elif cmd == R.MAV_CMD_DO_SET_MISSION_CURRENT:
        ok = _finite(p[0]) and node.set_mission_current(int(p[0]))
        result = R.MAV_RESULT_ACCEPTED if ok else R.MAV_RESULT_DENIED
    elif cmd == R.MAV_CMD_DO_SET_HOME:
        result = _set_home(node, use_current=p[0] > 0.5, lat=lat, lon=lon, alt=alt)

    if result == R.MAV_RESULT_DENIED:
        link.count_out_of_range()
    if before is not None:
        before()
    if result is not None:
        ack(result)
    if after is not None:
        after()


_PX4_AUTO_SUBS = frozenset({0, 2, 3, 4, 5, 6, 8, 9, *range(11, 19)})
"""AUTO sub modes Commander.cpp knows (0 = MISSION; TAKEOFF … LAND, FOLLOW_TARGET, PRECLAND,
EXTERNAL1..8); any other is "Unsupported auto mode"."""


def _set_mode(node: EmulatedVehicle, p: list[float]) -> int:
    """DO_SET_MODE as Commander.cpp: custom (main, sub) or the base-mode flags. An unknown main
    mode changes nothing and is ACCEPTED (no desired nav state: TRANSITION_NOT_CHANGED); an
    unknown AUTO sub mode is refused with "Unsupported auto mode" (CRITICAL) and
    TEMPORARILY_REJECTED (its ``main_ret = TRANSITION_DENIED``, measured on PX4 v1.16 SITL); a
    mode the emulator does not fly is ACCEPTED and ignored. Each param is read with
    :func:`_px4_uint8`, so a non-finite or huge one is mode 0: no mode (param2 = inf: ACCEPTED,
    nothing changes, as on PX4 v1.16 SITL)."""
    base, main, sub = (_px4_uint8(v) for v in p[:3])
    if base & R.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        if main == MainMode.AUTO and sub not in _PX4_AUTO_SUBS:
            node.statustext("Unsupported auto mode", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        mode = from_main_sub(main, sub)
    elif base & R.MAV_MODE_FLAG_AUTO_ENABLED:
        mode = FlightMode.AUTO_MISSION
    elif base & R.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED:
        if base & R.MAV_MODE_FLAG_GUIDED_ENABLED:
            mode = FlightMode.POSCTL
        elif base & R.MAV_MODE_FLAG_STABILIZE_ENABLED:
            mode = FlightMode.STABILIZED
        else:
            mode = FlightMode.MANUAL
    else:
        mode = None
    return R.MAV_RESULT_ACCEPTED if mode is None else node.try_set_mode(mode)


def _px4_uint8(v: float) -> int:
    """Commander's ``(uint8_t)cmd.param1`` (PX4 v1.16 src/modules/commander/Commander.cpp,
    ``Commander::handle_command``, VEHICLE_CMD_DO_SET_MODE): the float truncated to int, its low
    byte. NaN, ±inf and |v| ≥ 2^31 convert to INT32_MIN on x86-64 SITL (gcc emits
    ``cvttss2si``; the C++ conversion is undefined), low byte 0 (:func:`c_int`)."""
    return c_int(v) & 0xFF


def _set_message_interval(
    node: EmulatedVehicle, link: MavlinkLink, p: list[float], p7: float
) -> int:
    """MAV_CMD_SET_MESSAGE_INTERVAL as PX4 v1.16 ``MavlinkReceiver::set_message_interval``
    (src/modules/mavlink/mavlink_receiver.cpp), called with ``(int)(param1 + 0.5f)``: HEARTBEAT,
    a finite param3, param4 or param7 that rounds to non-zero (not supported), or an id without
    a stream is FAILED; else the interval (param2, :func:`.telemetry.px4_stream_interval_us`:
    any negative off, 0 / ±1e-30 / NaN the default rate) is set and ACCEPTED."""
    msg_id = c_int(f32(p[0] + 0.5))
    if msg_id == R.MAVLINK_MSG_ID_HEARTBEAT:
        return R.MAV_RESULT_FAILED
    if any(_finite(v) and c_int(f32(v + 0.5)) != 0 for v in (p[2], p[3], p7)):
        return R.MAV_RESULT_FAILED
    if msg_id == 0 or not node.set_message_interval(link, msg_id, p[1]):
        return R.MAV_RESULT_FAILED
    return R.MAV_RESULT_ACCEPTED


def _change_speed(node: EmulatedVehicle, speed: float) -> int:
    """DO_CHANGE_SPEED airspeed (m/s); -1 or 0 keeps the current one."""
    if speed <= 0:
        return R.MAV_RESULT_ACCEPTED
    lo, hi = node.params["FW_AIRSPD_MIN"], node.params["FW_AIRSPD_MAX"]
    node.flight.set_airspeed(min(max(speed, lo), hi))
    return R.MAV_RESULT_ACCEPTED


def _reposition(
    node: EmulatedVehicle, lat: float, lon: float, alt: float, radius: float, frame: int
) -> int:
    """DO_REPOSITION: loiter at the point (NaN fields: current position/height); DENIED for an
    infinite or out-of-range latitude, longitude, altitude or radius."""
    if math.isinf(lat) or math.isinf(lon) or (not math.isnan(alt) and not alt_ok(alt)):
        return R.MAV_RESULT_DENIED
    if not math.isnan(radius) and not (_finite(radius) and abs(radius) <= RADIUS_MAX_M):
        return R.MAV_RESULT_DENIED
    s = node.state()
    if math.isfinite(lat) and math.isfinite(lon):
        if abs(lat) > 90 or abs(lon) > 180:
            return R.MAV_RESULT_DENIED
        x, y, _ = node.geo.to_local(lat, lon)
    else:
        x, y = s.x, s.y
    if not math.isfinite(alt):
        h = s.height
    elif frame in (R.MAV_FRAME_GLOBAL_RELATIVE_ALT, R.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
        h = node.home[2] + alt
    else:
        h = alt - node.geo.alt
    node.flight.reposition(x, y, h, radius)
    node.send_heartbeat()
    return R.MAV_RESULT_ACCEPTED


def _takeoff(node: EmulatedVehicle, alt_amsl: float) -> int:
    """NAV_TAKEOFF to ``alt_amsl`` (NaN: MIS_TAKEOFF_ALT above home; infinite or out of
    range: DENIED)."""
    if not math.isnan(alt_amsl) and not alt_ok(alt_amsl):
        return R.MAV_RESULT_DENIED
    h = node.home[2] + node.params["MIS_TAKEOFF_ALT"]
    if math.isfinite(alt_amsl) and alt_amsl - node.geo.alt > node.home[2] + 5.0:
        h = alt_amsl - node.geo.alt
    node.flight.set_takeoff(h, altitude_given=math.isfinite(alt_amsl))
    return node.try_set_mode(FlightMode.AUTO_TAKEOFF)


def _mission_start(node: EmulatedVehicle, first: int | None) -> int:
    """MISSION_START from item ``first`` (None: current), as Commander.cpp: DENIED with "Mission
    start denied! No valid mission" unless a mission passed its feasibility check
    (``auto_mission_missing``), DENIED for an item out of range; then AUTO.MISSION and arm."""
    if not node.mission_valid():
        node.statustext("Mission start denied! No valid mission", R.MAV_SEVERITY_CRITICAL)
        return R.MAV_RESULT_DENIED
    if first is not None and not node.mission.set_current(first):
        return R.MAV_RESULT_DENIED
    result = node.try_set_mode(FlightMode.AUTO_MISSION)
    if result == R.MAV_RESULT_ACCEPTED and not node.armed:
        result = node.try_arm()  # "switch to AUTO_MISSION and ARM"
    return result


def _set_home(
    node: EmulatedVehicle, *, use_current: bool, lat: float, lon: float, alt: float
) -> int:
    """DO_SET_HOME: here, or at lat/lon/alt (all finite, in range, else DENIED as PX4's
    Commander for non-finite values; an altitude outside [ALT_MIN_M, ALT_MAX_M] too)."""
    if use_current:
        s = node.state()
        node.home = (s.x, s.y, s.height)
    elif _finite(lat) and _finite(lon) and abs(lat) <= 90 and abs(lon) <= 180 and alt_ok(alt):
        node.home = node.geo.to_local(lat, lon, alt)
    else:
        return R.MAV_RESULT_DENIED
    node.flight.set_home(node.home)
    node.fence.set_home((node.home[0], node.home[1]))  # PX4 drops fence areas without home
    return R.MAV_RESULT_ACCEPTED
