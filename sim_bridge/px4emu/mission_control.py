"""The vehicle side of one emulated vehicle's mission: validity, progress reports, current item.

The mission protocol and storage are :class:`.mission.MissionManager`'s, flying the items is
:class:`.flight.FlightController`'s; this part answers "may this mission be flown" and tells the
links where the mission stands:

* Validity: PX4's feasibility check (``MissionBase::check_mission_valid``: MIS_TKO_LAND_REQ,
  :func:`feasibility`), cached per mission_id as PX4's ``mission_result.valid``.
* MISSION_CURRENT on every change of the mission or its current item and at 1 Hz of simulation
  time (``mavlink_mission.cpp``, on PX4's hrt clock); MISSION_ITEM_REACHED for each reached item.
  Its mission_state and mission_mode as PX4 v1.17's ``update_mission_state`` fills them in, when
  the emulated release does (:attr:`.px4_release.Px4Release.mission_state_reported`): the
  navigator's result of the *previous* check on the message sent at the change itself (PX4's
  navigator checks a new mission after the MAVLink thread has reported it: NO_MISSION after a
  first upload), the current check's on every later one.
"""

from __future__ import annotations

import logging

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from sim_bridge.px4emu.airframe import Airframe
from sim_bridge.px4emu.flight import FlightController
from sim_bridge.px4emu.mission import MissionItem, MissionManager
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.params import ParamStore

log = logging.getLogger(__name__)
R = mavlink
MISSION_STATE_UNKNOWN = 0
"""MISSION_STATE_UNKNOWN (MAVLink common.xml), what PX4 v1.16 always reports."""
MISSION_MODE_ACTIVE, MISSION_MODE_SUSPENDED = 1, 2
"""MISSION_CURRENT.mission_mode: 1 in a mission mode, 2 suspended (common.xml has no enum for
it; PX4's are mavlink_mission.h's MISSION_MODE)."""
CURRENT_PERIOD_S = 1.0
"""MISSION_CURRENT period, simulation s (PX4 mavlink_mission.cpp: 1 Hz)."""


class MissionControl:
    """Validity and progress of one vehicle's mission (see the module docstring).

    Args:
        mission: the mission store and protocol.
        flight: what flies it (mode, mission finished, restart of the current item).
        airframe: whether the vehicle is in the air (the check of a landed vehicle differs).
        params: the vehicle's parameters (MIS_TKO_LAND_REQ).
        outbox: the vehicle's links.
        sysid: the vehicle's MAVLink system id (for log lines).
        report_state: fill in MISSION_CURRENT's mission_state and mission_mode (PX4 v1.17).
    """

    def __init__(
        self,
        mission: MissionManager,
        flight: FlightController,
        airframe: Airframe,
        params: ParamStore,
        outbox: Outbox,
        sysid: int,
        *,
        report_state: bool = False,
    ) -> None:
        self._report_state = report_state
        self._state = MISSION_STATE_UNKNOWN
        self._seq_reached = -1  # PX4 mission_result.seq_reached: -1 until an item is reached
        self._mission = mission
        self._flight = flight
        self._airframe = airframe
        self._params = params
        self._outbox = outbox
        self._sysid = sysid
        self._checked = (0, True)
        """(mission_id, valid) of the last feasibility check (PX4's mission_result.valid)."""
        self._current_sent = 0.0
        """Simulation time of the last periodic MISSION_CURRENT, s."""

    def valid(self) -> bool:
        """A mission is stored and passed PX4's feasibility check when it was uploaded (False
        is PX4's ``auto_mission_missing``)."""
        return bool(self._mission.items) and self.check()

    def check(self, *, forced: bool = False) -> bool:
        """Run the feasibility check if the mission changed since the last one (or ``forced``,
        as ``Mission::on_activation``); the result.

        PX4 v1.16 re-checks only for a new mission_id (the items' CRC: an identical upload
        changes nothing) or a new home, never for a parameter change. Its reason for a failure
        goes out only as an event (EVENT, not STATUSTEXT: FeasibilityChecker's mavlink_log_pub
        is never set, so its ``mavlink_log_critical`` sends nothing): here it is logged."""
        mid = self._mission.mission_id
        if forced or self._checked[0] != mid:
            why = None
            items = self._mission.items
            if items:
                req = int(self._params["MIS_TKO_LAND_REQ"])
                why = feasibility(items, req, landed=not self._airframe.launched)
            if why is not None:
                req = int(self._params["MIS_TKO_LAND_REQ"])
                log.info("vehicle %d: %s (MIS_TKO_LAND_REQ %d)", self._sysid, why, req)
            self._checked = (mid, why is None)
        return self._checked[1]

    def _update_state(self, valid: bool) -> None:
        """PX4 v1.17 ``MavlinkMissionManager::update_mission_state`` (mavlink_mission.cpp):
        ``valid`` is the navigator's mission_result.valid."""
        mode = self._flight.mode
        active = mode in (FlightMode.AUTO_MISSION, FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_LAND)
        mission_mode = MISSION_MODE_ACTIVE if active else MISSION_MODE_SUSPENDED
        if not self._mission.items or not valid:
            self._state = R.MISSION_STATE_NO_MISSION
        elif self._flight.mission_finished:
            self._state = R.MISSION_STATE_COMPLETE
        elif active:
            self._state = R.MISSION_STATE_ACTIVE
        elif self._seq_reached >= 0:
            self._state = R.MISSION_STATE_PAUSED
        elif self._mission.current < 1:
            self._state = R.MISSION_STATE_NOT_STARTED
        self._mission.reported_state = (self._state, mission_mode)

    def _result_valid(self) -> bool:
        """The last check's result for the mission stored now (PX4's mission_result.valid)."""
        return self._checked == (self._mission.mission_id, True)

    def current_msg(self, *, valid: bool | None = None) -> mavlink.MAVLink_message:
        """MISSION_CURRENT as it stands (``valid``: the navigator's result to report, default
        the last check's for the mission stored now)."""
        if self._report_state:
            self._update_state(self._result_valid() if valid is None else valid)
        return self._mission.current_msg(
            active=self._flight.mode is FlightMode.AUTO_MISSION,
            finished=self._flight.mission_finished,
        )

    def set_current(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT: item ``seq`` is current (and
        MISSION_CURRENT says so); False if out of range."""
        ok = self.jump_to(seq)
        if ok:
            self._outbox.send_all(self.current_msg())
        return ok

    def jump_to(self, seq: int) -> bool:
        """Make item ``seq`` current (MISSION_START's first item); False if out of range."""
        return self._mission.set_current(seq)

    # -- events ---------------------------------------------------------------------------
    def on_mission_changed(self) -> None:
        """A new mission or current item: restart the item, check a new mission at once (PX4
        onMissionUpdate), report it."""
        self._flight.restart_mission_item()
        was_valid = self._result_valid()  # what the navigator has published so far
        if self._mission.mission_id != self._checked[0]:
            self._seq_reached = -1  # a new mission: nothing of it reached yet
        self.check()
        self._outbox.send_all(self.current_msg(valid=was_valid))

    def on_item_reached(self, seq: int) -> None:
        """The flight reached item ``seq``: MISSION_ITEM_REACHED, then MISSION_CURRENT."""
        self._outbox.send_all(R.MAVLink_mission_item_reached_message(seq))
        self._seq_reached = seq
        self._outbox.send_all(self.current_msg())

    def tick(self, sim_time: float) -> None:
        """Every physics step: the protocol's retries and timeouts (PX4's mission timers run on
        its clock), then MISSION_CURRENT if one is due at ``sim_time`` s."""
        self._mission.tick(sim_time)
        if sim_time - self._current_sent >= CURRENT_PERIOD_S:
            self._current_sent = sim_time
            self._outbox.send_all(self.current_msg())


_TAKEOFFS = frozenset({mavlink.MAV_CMD_NAV_TAKEOFF, mavlink.MAV_CMD_NAV_VTOL_TAKEOFF})
LAND_REQUIRED = "Mission rejected: Landing waypoint/pattern required."


def feasibility(items: list[MissionItem], takeoff_land_req: int, landed: bool) -> str | None:
    """PX4 v1.16's MIS_TKO_LAND_REQ check of a fixed-wing mission, or None if it passes.

    ``navigator/MissionFeasibility/FeasibilityChecker.cpp`` ``checkTakeoffLandAvailable``: 0 no
    requirement, 1 a takeoff, 2 a landing, 3 both, 4 both or neither, 5 both or neither on the
    ground and a landing in the air. Returns PX4's STATUSTEXT for a failed check. A takeoff is
    NAV_TAKEOFF/VTOL_TAKEOFF; a fixed-wing landing is a NAV_LAND whose previous item is a
    NAV_WAYPOINT (``checkFixedWindLandApproach``: the approach entrance; the glide slope against
    FW_LND_ANG is not checked here). PX4 runs it when a mission is uploaded and at mission
    activation, not when the parameter changes.
    """
    has_takeoff = any(it.command in _TAKEOFFS for it in items)
    landing = any(
        it.command == mavlink.MAV_CMD_NAV_LAND
        and i > 0
        and items[i - 1].command == mavlink.MAV_CMD_NAV_WAYPOINT
        for i, it in enumerate(items)
    )

    def both_or_neither() -> str | None:
        if has_takeoff == landing:
            return None
        if has_takeoff:
            return "Mission rejected: Add Landing item or remove Takeoff."
        return "Mission rejected: Add Takeoff item or remove Landing."

    if takeoff_land_req == 1 and not has_takeoff:
        return "Mission rejected: Takeoff waypoint required."
    if takeoff_land_req == 2 and not landing:
        return LAND_REQUIRED
    if takeoff_land_req == 3 and not (has_takeoff and landing):
        return "Mission rejected: Takeoff or Landing item missing."
    if takeoff_land_req == 4 or (takeoff_land_req == 5 and landed):
        return both_or_neither()
    if takeoff_land_req == 5 and not landing:
        return LAND_REQUIRED
    return None
