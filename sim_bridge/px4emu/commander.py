"""Arming, flight modes, launch and home of one emulated vehicle: what PX4's Commander decides.

Results are MAV_RESULT values, as ``Commander::handle_command`` (PX4 v1.16
``src/modules/commander/Commander.cpp``) answers: a refused arm or mode change is
TEMPORARILY_REJECTED.

* Arming is refused after a flight termination (until restart) and in OFFBOARD without a recent
  setpoint (``offboardCheck.cpp``). Disarming in the air needs the force magic (21196).
* Mode changes, as ``UserModeIntention::change``: while disarmed every change is accepted
  (arming is refused later); armed, OFFBOARD needs a recent setpoint and AUTO.MISSION a valid
  mission (:meth:`.mission_control.MissionControl.valid`), else "Switching to <mode> is currently
  not available".
* Ground handling: a disarmed vehicle sits at home (landed). Arming in AUTO.TAKEOFF,
  AUTO.MISSION or OFFBOARD launches it (a hand launch, :data:`.flight.LAUNCH_HEIGHT_M` above
  home); landing (the land detector) and any disarm put it back at home.
* Every arm, disarm and mode change sends a HEARTBEAT at once (:class:`.heartbeat.Heartbeat`).
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from sim_bridge.px4emu.airframe import Airframe
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.flight import LAUNCH_HEIGHT_M, FlightController
from sim_bridge.px4emu.geofence import FenceMonitor
from sim_bridge.px4emu.heartbeat import Heartbeat
from sim_bridge.px4emu.mission_control import MissionControl
from sim_bridge.px4emu.offboard import OffboardMonitor
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.params import ParamStore
from sim_bridge.px4emu.recorder import FlightRecorder

log = logging.getLogger(__name__)
R = mavlink
LAUNCH_MODES = frozenset({FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_MISSION, FlightMode.OFFBOARD})
"""Modes in which arming launches the vehicle."""


class Commander:
    """Arming, modes, launch and home of one vehicle (see the module docstring).

    Args:
        sysid: the vehicle's MAVLink system id (for log lines).
        params: its parameters.
        clock: its simulation clock.
        flight: what each mode flies (the current mode is its).
        airframe: the flight model and its state.
        mission_control: validity of the mission.
        offboard: the offboard setpoint stream.
        fence: the geofence (it learns where home is).
        outbox: the vehicle's links.
        recorder: the flight log (a log per arming).
        home: local home (x, y, height) m.

    Attributes:
        heartbeat: the vehicle's HEARTBEAT (reports this commander's status).
    """

    def __init__(
        self,
        *,
        sysid: int,
        params: ParamStore,
        clock: SimClock,
        flight: FlightController,
        airframe: Airframe,
        mission_control: MissionControl,
        offboard: OffboardMonitor,
        fence: FenceMonitor,
        outbox: Outbox,
        recorder: FlightRecorder,
        home: tuple[float, float, float],
    ) -> None:
        self._sysid = sysid
        self._params = params
        self._clock = clock
        self._flight = flight
        self._airframe = airframe
        self._mission = mission_control
        self._offboard = offboard
        self._fence = fence
        self._outbox = outbox
        self._recorder = recorder
        self._home = home
        self._armed = False
        self._terminated = False  # GF_ACTION 4: flight termination until restart
        self.heartbeat = Heartbeat(outbox, params, clock, recorder, status=self)

    # -- status (what the heartbeat reports) -----------------------------------------------
    @property
    def mode(self) -> FlightMode:
        """The current flight mode."""
        return self._flight.mode

    @property
    def armed(self) -> bool:
        """True while armed."""
        return self._armed

    @property
    def terminated(self) -> bool:
        """True after a flight termination (GF_ACTION 4): no arming until restart."""
        return self._terminated

    @property
    def home(self) -> tuple[float, float, float]:
        """Local home (x, y, height) m."""
        return self._home

    # -- requests (MAV_RESULT) ------------------------------------------------------------
    def try_arm(self) -> int:
        """Arm; refused after a termination and in OFFBOARD without a setpoint stream."""
        if self._armed:
            return R.MAV_RESULT_ACCEPTED
        if self._terminated:
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode is FlightMode.OFFBOARD and not self._offboard_ok():
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self._armed = True
        self._recorder.start(self._clock.time_usec)
        self._outbox.statustext("Armed by external command")
        self._maybe_launch()
        self.heartbeat.send()
        return R.MAV_RESULT_ACCEPTED

    def try_disarm(self, *, force: bool) -> int:
        """Disarm; in the air only with the force magic (``force``)."""
        if not self._armed:
            return R.MAV_RESULT_ACCEPTED
        if self._airframe.launched and not force:
            self._outbox.statustext("Disarming denied: not landed", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self.disarm()
        return R.MAV_RESULT_ACCEPTED

    def try_set_mode(self, mode: FlightMode) -> int:
        """Switch to ``mode`` with PX4's preconditions (see the module docstring)."""
        if mode is self.mode:
            return R.MAV_RESULT_ACCEPTED
        if not self._armed:
            self.switch_mode(mode)
            return R.MAV_RESULT_ACCEPTED
        if mode is FlightMode.OFFBOARD and not self._offboard_ok():
            now = self._clock.sim_time
            log.warning(
                "sysid %d: OFFBOARD refused at sim t = %.3f s: %s",
                self._sysid,
                now,
                self._offboard.describe(now),
            )
            self._outbox.statustext(
                "Switching to Offboard is currently not available", R.MAV_SEVERITY_CRITICAL
            )
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is FlightMode.AUTO_MISSION and not self._mission.valid():
            self._outbox.statustext(
                "Switching to Mission is currently not available", R.MAV_SEVERITY_CRITICAL
            )
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self.switch_mode(mode)
        return R.MAV_RESULT_ACCEPTED

    def takeoff(self, height: float, *, altitude_given: bool) -> int:
        """NAV_TAKEOFF: AUTO.TAKEOFF to local ``height`` m (``altitude_given``: the command
        carried an altitude)."""
        self._flight.set_takeoff(height, altitude_given=altitude_given)
        return self.try_set_mode(FlightMode.AUTO_TAKEOFF)

    def reposition(self, x: float, y: float, height: float, radius: float) -> None:
        """DO_REPOSITION: AUTO.LOITER at local (x, y, height) m with ``radius`` m (NaN, 0 or
        tiny: NAV_LOITER_RAD)."""
        self._flight.reposition(x, y, height, radius)
        self.heartbeat.send()

    def set_home(self, home: tuple[float, float, float]) -> None:
        """DO_SET_HOME: home is local ``home`` (x, y, height) m from now on."""
        self._home = home
        self._flight.set_home(home)
        self._fence.set_home((home[0], home[1]))  # PX4 drops fence areas without home

    # -- what happens ---------------------------------------------------------------------
    def switch_mode(self, mode: FlightMode) -> None:
        """Enter ``mode`` without preconditions (an accepted request, a failsafe's action);
        AUTO.MISSION armed re-checks the mission (``Mission::on_activation``) and loiters
        without a valid one."""
        self._flight.enter(mode, self._airframe.state if self._airframe.launched else None)
        self._maybe_launch()
        if mode is FlightMode.AUTO_MISSION and self._armed:
            # Mission::on_activation re-checks; MissionBase::update_mission says what it does
            if self._mission.check(forced=True):
                self._outbox.statustext("Executing Mission")
            else:
                self._outbox.statustext(
                    "No valid mission available, loitering", R.MAV_SEVERITY_CRITICAL
                )
                self._flight.hold_mission(self._airframe.state)
        self.heartbeat.send()

    def start_airborne(self, x: float, y: float, height: float) -> None:
        """Start armed and loitering at local (x, y, height) m (``VehicleConfig.airborne``)."""
        self._launch(x, y, height)
        self._armed = True
        self._recorder.start(self._clock.time_usec)
        self._flight.enter(FlightMode.AUTO_LOITER, self._airframe.state)

    def disarm(self) -> None:
        """Disarm now (a command, a crash, landing, a failsafe): back at home, landed."""
        self._armed = False
        self._airframe.land(self._home, self._clock.sim_time)
        self._outbox.statustext("Disarmed by external command")
        self._recorder.stop()
        self.heartbeat.send()

    def hold_and_disarm(self) -> None:
        """COM_OBL_RC_ACT 7 (Disarm): AUTO.LOITER where the vehicle is, then disarm."""
        self._flight.enter(FlightMode.AUTO_LOITER, self._airframe.state)
        self.disarm()

    def terminate(self) -> None:
        """Flight termination (GF_ACTION 4): outputs off; no arming until restart. The caller
        disarms."""
        self._terminated = True

    def check_landed(self) -> None:
        """After a physics step: disarm if the vehicle has just landed (PX4's land detector)."""
        if self._flight.consume_landed():
            self._outbox.statustext("Landing detected")
            self.disarm()

    # -- internals ------------------------------------------------------------------------
    def _offboard_ok(self) -> bool:
        """PX4 v1.16 offboardCheck.cpp: a valid setpoint within COM_OF_LOSS_T."""
        return self._offboard.switch_allowed(self._clock.sim_time, self._params["COM_OF_LOSS_T"])

    def _maybe_launch(self) -> None:
        if self._armed and not self._airframe.launched and self.mode in LAUNCH_MODES:
            alt_given = self._flight.consume_takeoff_alt_given()
            if self.mode is FlightMode.AUTO_TAKEOFF and not alt_given:
                # navigator/takeoff.cpp set_takeoff_position: no finite altitude commanded
                alt = self._params["MIS_TAKEOFF_ALT"]
                self._outbox.statustext(f"Using default takeoff altitude: {alt:.1f} m")
            home = self._home
            self._launch(home[0], home[1], home[2] + LAUNCH_HEIGHT_M)
            self._outbox.statustext("Takeoff detected")  # Commander.cpp: land detector: airborne

    def _launch(self, x: float, y: float, height: float) -> None:
        speed = self._params["FW_AIRSPD_TRIM"]
        self._airframe.launch(x, y, height, speed=speed, sim_time=self._clock.sim_time)
        self._flight.reset_guidance()
        self._flight.enter(self.mode, self._airframe.state)
