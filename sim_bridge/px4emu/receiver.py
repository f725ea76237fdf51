"""Incoming MAVLink of one emulated vehicle: what PX4's ``MavlinkReceiver`` does with it.

Routing as ``src/modules/mavlink/mavlink_receiver.cpp``: COMMAND_LONG/COMMAND_INT to
:mod:`.commands`; MISSION_* to the mission manager (``mavlink_mission.cpp``); SET_ATTITUDE_TARGET
and SET_POSITION_TARGET_LOCAL_NED/GLOBAL_INT to the offboard monitor; PARAM_REQUEST_LIST/READ/SET
to the parameter store (``mavlink_parameters.cpp``: a PARAM_SET is echoed as PARAM_VALUE on every
link); LOG_REQUEST_LIST/DATA/END and LOG_ERASE to the link's log handler
(``mavlink_log_handler.cpp``, :mod:`.log_handler`); PING answered when addressed to all;
TIMESYNC requests answered with simulation time.
Frames for an unknown parameter, a bad index or an out-of-range value are counted on the link
as out of range and otherwise dropped. Setpoints are validated before they reach the vehicle:
finite, |x|, |y| ≤ :data:`LOCAL_MAX_M` and a height within the commands' altitude range
(:func:`sim_bridge.px4emu.commands.alt_ok`); anything else is counted as out of range and is no
keep-alive of the offboard stream (PX4 drops non-finite setpoints the same way).
"""

from __future__ import annotations

import math
import time
from typing import TYPE_CHECKING

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu import commands, offboard
from sim_bridge.px4emu.offboard import OffboardSetpoint, Rejected
from sim_bridge.px4emu.params import decode_value

if TYPE_CHECKING:
    from sim_bridge.px4emu.udp_link import MavlinkLink
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

R = mavlink
LOCAL_MAX_M = 1e6
"""Largest |x| or |y| of a position setpoint in the local frame, m."""


def dispatch(v: EmulatedVehicle, msg: mavlink.MAVLink_message, link: MavlinkLink) -> None:
    """Handle one received message (anything unexpected is counted on ``link``, never raised
    past the caller's guard)."""
    kind = msg.get_type()
    now = time.monotonic()
    if kind in ("COMMAND_LONG", "COMMAND_INT"):
        commands.handle_command(v, link, msg)
    elif kind.startswith("MISSION_"):
        if kind == "MISSION_SET_CURRENT":
            if not v.set_mission_current(int(msg.seq)):
                link.count_out_of_range()
        elif not v.mission.handle(msg, link.send, v.clock.sim_time):  # PX4 time, as hrt
            link.count_out_of_range()
    elif kind in ("SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED",
                  "SET_POSITION_TARGET_GLOBAL_INT"):  # fmt: skip
        _setpoint(v, msg, kind, link, now)
    elif kind.startswith("PARAM_"):
        _param(v, msg, kind, link)
    elif kind.startswith("LOG_"):  # mavlink_receiver.cpp: to the link's MavlinkLogHandler
        if v.log_handlers[link.name].handle(msg):
            v.log_work.set()
    elif kind == "PING":
        if msg.target_system == 0 and msg.target_component == 0:
            src = (msg.get_srcSystem(), msg.get_srcComponent())
            link.send(R.MAVLink_ping_message(msg.time_usec, msg.seq, *src))
    elif kind == "TIMESYNC" and msg.tc1 == 0:
        link.send(R.MAVLink_timesync_message(max(1, v.clock.time_usec * 1000), msg.ts1))


def _setpoint(v: EmulatedVehicle, msg, kind: str, link: MavlinkLink, now: float) -> None:
    if kind == "SET_ATTITUDE_TARGET":
        sp = offboard.parse_attitude_target(msg)
    elif kind == "SET_POSITION_TARGET_LOCAL_NED":
        sp = offboard.parse_position_local(msg)
    else:
        sp = offboard.parse_position_global(msg, v.geo.to_local, v.geo.to_global(*v.home)[2])
    if isinstance(sp, OffboardSetpoint) and _setpoint_ok(sp):
        v.offboard.on_setpoint(sp, v.clock.sim_time)
        v.flight.set_offboard_setpoint(sp)
    elif sp is Rejected.IGNORED:
        v.offboard.count_ignored()
    else:  # Rejected.OUT_OF_RANGE, or a setpoint whose numbers are not finite or in range
        link.count_out_of_range()


def _setpoint_ok(sp: OffboardSetpoint) -> bool:
    """True if every number of ``sp`` is finite and in range (see the module docstring)."""
    if sp.position is not None:
        x, y, h = sp.position
        if not (
            math.isfinite(x) and math.isfinite(y) and abs(x) <= LOCAL_MAX_M
            and abs(y) <= LOCAL_MAX_M and commands.alt_ok(h)
        ):  # fmt: skip
            return False
    values = [*(sp.attitude or ()), *(sp.rates or ())]
    return all(math.isfinite(float(x)) for x in values)


def _param(v: EmulatedVehicle, msg, kind: str, link: MavlinkLink) -> None:
    if kind == "PARAM_REQUEST_LIST":
        for name in v.params.names():
            link.send(v.params.param_value_msg(name))
        return
    raw = msg.param_id
    name = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
    name = name.rstrip("\x00")
    if kind == "PARAM_REQUEST_READ":
        names = v.params.names()
        if 0 <= msg.param_index < len(names):
            name = names[msg.param_index]
        if v.params.spec(name) is None:
            link.count_out_of_range()
            return
        link.send(v.params.param_value_msg(name))
    elif kind == "PARAM_SET":
        spec = v.params.spec(name)
        if spec is None:
            link.count_out_of_range()
            return
        if not v.params.set(name, decode_value(float(msg.param_value), spec.type)):
            link.count_out_of_range()
        v.send_all(v.params.param_value_msg(name))  # PX4 echoes on every link
