"""Incoming MAVLink of one emulated vehicle: what PX4's ``MavlinkReceiver`` does with it.

Routing as ``src/modules/mavlink/mavlink_receiver.cpp``: COMMAND_LONG/COMMAND_INT to
:mod:`.commands`; MISSION_* to the mission manager (``mavlink_mission.cpp``); SET_ATTITUDE_TARGET
and SET_POSITION_TARGET_LOCAL_NED/GLOBAL_INT to the offboard monitor; PARAM_REQUEST_LIST/READ/SET
to the parameter store (``mavlink_parameters.cpp``: a PARAM_SET is echoed as PARAM_VALUE on every
link; a list streams at PX4's bounded rate, :mod:`.param_list`; PARAM_REQUEST_READ by index
counts listed parameters only, by name any); LOG_REQUEST_LIST/DATA/END and LOG_ERASE to the
link's log handler (``mavlink_log_handler.cpp``, :mod:`.log_handler`); PING answered when
addressed to all; TIMESYNC requests answered with simulation time.
Frames for an unknown parameter, a PARAM_SET whose param_type is not the parameter's (PX4:
"param types mismatch", no reply), a bad index or an out-of-range value are counted on the link
as out of range and otherwise dropped. Setpoints are validated before they reach the vehicle:
finite, |x|, |y| ≤ :data:`LOCAL_MAX_M` and a height within the commands' altitude range
(:func:`.commands.alt_ok`); anything else is counted as out of range and is no
keep-alive of the offboard stream (PX4 drops non-finite setpoints the same way).
"""

from __future__ import annotations

import math
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from common.geodesy import GeoOrigin
from sim_bridge.px4emu import offboard
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.commands import CommandHandler, alt_ok
from sim_bridge.px4emu.flight import FlightController
from sim_bridge.px4emu.log_handler import LogService
from sim_bridge.px4emu.mission import MissionManager
from sim_bridge.px4emu.mission_control import MissionControl
from sim_bridge.px4emu.offboard import OffboardMonitor, OffboardSetpoint, Rejected
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.param_list import ParamLists
from sim_bridge.px4emu.params import HASH_PARAM, ParamStore, decode_value
from sim_bridge.px4emu.udp_link import MavlinkLink

R = mavlink
LOCAL_MAX_M = 1e6
"""Largest |x| or |y| of a position setpoint in the local frame, m."""
_SETPOINTS = frozenset(
    {"SET_ATTITUDE_TARGET", "SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"}
)


class HomeSource(Protocol):
    """Where home is (GLOBAL_RELATIVE_ALT_INT setpoints are relative to it)."""

    @property
    def home(self) -> tuple[float, float, float]:
        """Local home (x, y, height) m."""
        ...


class Receiver:
    """Routes what one vehicle receives to the part that handles it (see the module docstring).

    Args:
        commands: executes COMMAND_LONG / COMMAND_INT.
        mission: the mission protocol.
        mission_control: MISSION_SET_CURRENT.
        offboard: the offboard setpoint stream.
        flight: flies the accepted setpoints.
        params: the parameter store.
        logs: the log protocol of each link.
        outbox: the vehicle's links (a PARAM_SET is echoed on all of them).
        clock: the vehicle's simulation clock (mission timers, setpoint times, TIMESYNC).
        geo: the local frame's origin.
        home: where home is.
    """

    def __init__(
        self,
        *,
        commands: CommandHandler,
        mission: MissionManager,
        mission_control: MissionControl,
        offboard: OffboardMonitor,
        flight: FlightController,
        params: ParamStore,
        logs: LogService,
        outbox: Outbox,
        clock: SimClock,
        geo: GeoOrigin,
        home: HomeSource,
    ) -> None:
        self._commands = commands
        self._mission = mission
        self._mission_control = mission_control
        self._offboard = offboard
        self._flight = flight
        self._params = params
        self.param_lists = ParamLists(params, clock.speed_factor)
        """The PARAM_REQUEST_LIST downloads (one per link)."""
        self._logs = logs
        self._outbox = outbox
        self._clock = clock
        self._geo = geo
        self._home = home

    def dispatch(self, msg: mavlink.MAVLink_message, link: MavlinkLink) -> None:
        """Handle one message received on ``link`` (anything unexpected is counted on
        ``link``, never raised past the caller's guard)."""
        kind = msg.get_type()
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._commands.handle(link, msg)
        elif kind.startswith("MISSION_"):
            if kind == "MISSION_SET_CURRENT":
                if not self._mission_control.set_current(int(msg.seq)):
                    link.count_out_of_range()
            elif not self._mission.handle(msg, link.send, self._clock.sim_time):  # PX4: hrt
                link.count_out_of_range()
        elif kind in _SETPOINTS:
            self._setpoint(msg, kind, link)
        elif kind.startswith("PARAM_"):
            self._param(msg, kind, link)
        elif kind.startswith("LOG_"):  # mavlink_receiver.cpp: to the link's MavlinkLogHandler
            self._logs.handle(link.name, msg)
        elif kind == "PING":
            if msg.target_system == 0 and msg.target_component == 0:
                src = (msg.get_srcSystem(), msg.get_srcComponent())
                link.send(R.MAVLink_ping_message(msg.time_usec, msg.seq, *src))
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            tc1 = max(1, self._clock.time_usec * 1000)  # ns of simulation time
            link.send(R.MAVLink_timesync_message(tc1, msg.ts1))

    def _setpoint(self, msg: mavlink.MAVLink_message, kind: str, link: MavlinkLink) -> None:
        if kind == "SET_ATTITUDE_TARGET":
            sp = offboard.parse_attitude_target(msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            sp = offboard.parse_position_local(msg)
        else:
            home_alt = self._geo.to_global(*self._home.home)[2]
            sp = offboard.parse_position_global(msg, self._geo.to_local, home_alt)
        if isinstance(sp, OffboardSetpoint) and _setpoint_ok(sp):
            self._offboard.on_setpoint(sp, self._clock.sim_time)
            self._flight.set_offboard_setpoint(sp)
        elif sp is Rejected.IGNORED:
            self._offboard.count_ignored()
        else:  # Rejected.OUT_OF_RANGE, or a setpoint whose numbers are not finite or in range
            link.count_out_of_range()

    def _param(self, msg: mavlink.MAVLink_message, kind: str, link: MavlinkLink) -> None:
        params = self._params
        if kind == "PARAM_REQUEST_LIST":
            self.param_lists.request(link)
            return
        raw = msg.param_id
        name = raw.decode("ascii", "replace") if isinstance(raw, bytes) else str(raw)
        name = name.rstrip("\x00")
        if kind == "PARAM_REQUEST_READ":
            if msg.param_index >= 0:  # PX4: param_for_used_index; by name only when < 0
                name = params.name_at(msg.param_index) or ""
            elif name == HASH_PARAM:
                link.send(params.hash_msg())
                return
            if params.spec(name) is None:
                link.count_out_of_range()
                return
            link.send(params.param_value_msg(name))
        elif kind == "PARAM_SET":
            # PX4 v1.16.0 / v1.17.0 src/modules/mavlink/mavlink_parameters.cpp handle_message
            # PARAM_SET (v1.16.0 lines 122-136, v1.17.0 lines 123-137): an unknown name is
            # PX4_ERR "unknown param", and a param_type other than the parameter's own
            # (MAV_PARAM_TYPE_INT32 for an INT32, MAV_PARAM_TYPE_REAL32 for a float; no other
            # type and no conversion) is PX4_ERR "param types mismatch param": nothing is set
            # and nothing is sent (PX4_ERR goes to the console, not out as STATUSTEXT).
            spec = params.spec(name)
            if spec is None or int(msg.param_type) != spec.type:
                link.count_out_of_range()
                return
            if not params.set(name, decode_value(float(msg.param_value), spec.type)):
                link.count_out_of_range()
            self._outbox.send_all(params.param_value_msg(name))  # PX4 echoes on every link


def _setpoint_ok(sp: OffboardSetpoint) -> bool:
    """True if every number of ``sp`` is finite and in range (see the module docstring)."""
    if sp.position is not None:
        x, y, h = sp.position
        if not (
            math.isfinite(x)
            and math.isfinite(y)
            and abs(x) <= LOCAL_MAX_M
            and abs(y) <= LOCAL_MAX_M
            and alt_ok(h)
        ):
            return False
    values = [*(sp.attitude or ()), *(sp.rates or ())]
    return all(math.isfinite(float(x)) for x in values)
