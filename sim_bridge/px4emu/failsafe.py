"""The failsafes of one emulated vehicle: offboard loss and geofence breach, and what they do.

* Offboard loss (PX4 v1.16 ``commander/failsafe/framework.cpp``): armed in OFFBOARD with no valid
  setpoint for COM_OF_LOSS_T simulation seconds, "Failsafe activated" (CRITICAL) and the
  COM_OBL_RC_ACT action: 0 Position, 1 Altitude, 2 Manual, 3 Return, 7 Disarm (after a hold),
  anything else Hold. No failsafe action while disarmed (``getSelectedAction``). Checked by the
  vehicle's 20 Hz wall loop. On PX4 v1.17 (``offboard_loss_no_rc``, :mod:`.px4_release`) a
  Position, Altitude or Manual action needs RC, which the emulator never has, so it becomes
  NAV_RCL_ACT's action instead (v1.17 ``failsafe.cpp`` checkModeFallback, PR #26391): 1 Hold,
  2 Return, 3 Land, 5 flight termination, 6 disarm (lockdown), 0 none, after which the
  offboard mode cannot run and PX4 returns (its last fallback).
* Geofence breach (:mod:`.geofence` checks, every physics step, the fence list of the mission
  protocol): the GF_ACTION action with its STATUSTEXT first, as PX4 reports it: 1 a warning,
  2 Hold, 3 Return, 4 flight termination (disarmed, no arming until restart), 5 Land.
"""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from sim_bridge.px4emu.airframe import Airframe
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.commander import Commander
from sim_bridge.px4emu.geofence import FenceMonitor, GeofenceAction
from sim_bridge.px4emu.mission import MissionManager
from sim_bridge.px4emu.offboard import OffboardMonitor
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.params import ParamStore

R = mavlink
FENCE_LIST = R.MAV_MISSION_TYPE_FENCE
"""mission_type of the fence list (1)."""
OFFBOARD_LOSS_MODES = {
    0: FlightMode.POSCTL,
    1: FlightMode.ALTCTL,
    2: FlightMode.MANUAL,
    3: FlightMode.AUTO_RTL,
}
"""COM_OBL_RC_ACT → the mode it switches to (7: disarm; any other: AUTO.LOITER)."""
OFFBOARD_LOSS_DISARM = 7
NEEDS_RC = (0, 1, 2)
"""COM_OBL_RC_ACT Position, Altitude, Manual (Stabilized): modes that need RC (PX4 v1.17)."""
RC_LOSS_MODES = {1: FlightMode.AUTO_LOITER, 2: FlightMode.AUTO_RTL, 3: FlightMode.AUTO_LAND}
"""NAV_RCL_ACT → the mode it switches to (5: terminate; 6: disarm; 0 and any other: Return)."""


class Failsafe:
    """Watches one vehicle for offboard loss and geofence breaches and acts (module docstring).

    Args:
        commander: switches modes, disarms, terminates.
        fence: the geofence monitor.
        mission: the mission store (its fence list).
        airframe: where the vehicle is, whether it flies.
        offboard: the offboard setpoint stream.
        params: the vehicle's parameters (COM_OF_LOSS_T, COM_OBL_RC_ACT, GF_ACTION).
        clock: its simulation clock.
        outbox: the vehicle's links.
        offboard_loss_no_rc: PX4 v1.17's fallback for offboard loss without RC (module
            docstring; also reads NAV_RCL_ACT).
    """

    def __init__(
        self,
        *,
        commander: Commander,
        fence: FenceMonitor,
        mission: MissionManager,
        airframe: Airframe,
        offboard: OffboardMonitor,
        params: ParamStore,
        clock: SimClock,
        outbox: Outbox,
        offboard_loss_no_rc: bool = False,
    ) -> None:
        self._no_rc = offboard_loss_no_rc
        self._commander = commander
        self._fence = fence
        self._mission = mission
        self._airframe = airframe
        self._offboard = offboard
        self._params = params
        self._clock = clock
        self._outbox = outbox

    def check_offboard_loss(self) -> None:
        """Act if the offboard stream is lost while armed in OFFBOARD."""
        c = self._commander
        if (
            c.armed
            and c.mode is FlightMode.OFFBOARD
            and self._offboard.lost(self._clock.sim_time, self._params["COM_OF_LOSS_T"])
        ):
            self._offboard_lost()

    def check_geofence(self, sim_time: float) -> None:
        """After a physics step at ``sim_time`` s: check the fence list (re-read when it
        changed), act on a breach."""
        self._fence.load(self._mission.lists[FENCE_LIST])
        active = self._commander.armed and self._airframe.launched
        action = int(self._params["GF_ACTION"])
        s = self._airframe.state
        if self._fence.check(s.x, s.y, sim_time, active=active, action=action):
            self._geofence_breached()

    def _offboard_lost(self) -> None:
        action = int(self._params["COM_OBL_RC_ACT"])
        self._outbox.statustext("Failsafe activated", R.MAV_SEVERITY_CRITICAL)  # framework.cpp
        if action == OFFBOARD_LOSS_DISARM:
            self._commander.hold_and_disarm()
            return
        if self._no_rc and action in NEEDS_RC:
            rc_loss = int(self._params["NAV_RCL_ACT"])
            if rc_loss == 6:
                self._commander.hold_and_disarm()
            elif rc_loss == 5:
                self._commander.terminate()
            else:
                self._commander.switch_mode(RC_LOSS_MODES.get(rc_loss, FlightMode.AUTO_RTL))
            return
        self._commander.switch_mode(OFFBOARD_LOSS_MODES.get(action, FlightMode.AUTO_LOITER))

    def _geofence_breached(self) -> None:
        """Run GF_ACTION (STATUSTEXT first, as PX4 reports it)."""
        action = int(self._params["GF_ACTION"])
        if action == GeofenceAction.NONE:
            return
        text, c = self._outbox.statustext, self._commander
        critical = R.MAV_SEVERITY_CRITICAL
        if action == GeofenceAction.WARNING:
            text("Geofence violation: warning only", R.MAV_SEVERITY_WARNING)
        elif action == GeofenceAction.HOLD:
            text("Geofence violation: Hold", critical)
            c.try_set_mode(FlightMode.AUTO_LOITER)
        elif action == GeofenceAction.RETURN:
            text("Geofence violation: Return", critical)
            c.try_set_mode(FlightMode.AUTO_RTL)
        elif action == GeofenceAction.LAND:
            text("Geofence violation: Land", critical)
            c.try_set_mode(FlightMode.AUTO_LAND)
        elif action == GeofenceAction.TERMINATE:
            text("Geofence violation: Flight termination", R.MAV_SEVERITY_EMERGENCY)
            c.terminate()  # outputs off: the model stops flying; no re-arm until restart
            c.try_disarm(force=True)
