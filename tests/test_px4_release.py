"""The emulator's PX4 release table (sim_bridge/px4emu/px4_release.py): each row's behaviours, in
the parts that read them, without a process or a socket. The same behaviours are held to real
PX4 v1.16 and v1.17 SITL by the differential conformance suite (emulator and emulator-1.17)."""

from __future__ import annotations

import subprocess
import sys
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from sim_bridge.px4emu.emulator import EmulatorConfig
from sim_bridge.px4emu.failsafe import Failsafe
from sim_bridge.px4emu.mission import MissionManager
from sim_bridge.px4emu.mission_control import (
    MISSION_MODE_ACTIVE,
    MISSION_MODE_SUSPENDED,
    MissionControl,
)
from sim_bridge.px4emu.params import ParamStore
from sim_bridge.px4emu.px4_release import DEFAULT_LINE, RELEASES, release
from sim_bridge.px4emu.telemetry import autopilot_version
from sim_bridge.px4emu.vehicle_config import VehicleConfig

R = mavlink


def test_release_names_and_refusals() -> None:
    assert release().line == DEFAULT_LINE == "1.17"
    assert release("v1.17").line == release("1.17.0").line == release(" 1.17 ").line == "1.17"
    assert release("1.17").name == "PX4 v1.17.0"
    for bad in ("1.18", "1.17.1", "1", "x", "1.16.0.0"):
        with pytest.raises(ValueError, match=r"^the emulator knows PX4 1\.16, 1\.17, not "):
            release(bad)
    with pytest.raises(ValueError):
        VehicleConfig(px4_version="1.15")
    with pytest.raises(ValueError):
        EmulatorConfig(px4_version="2.0")
    cfg = EmulatorConfig(vehicles=2, px4_version="1.17")
    assert EmulatorConfig.from_json(cfg.to_json()).px4_version == "1.17"
    assert {v.px4_version for v in cfg.vehicle_configs()} == {"1.17"}


def test_autopilot_version_reports_the_release() -> None:
    got = {line: autopilot_version(1, r.flight_sw_version).flight_sw_version
           for line, r in RELEASES.items()}  # fmt: skip
    assert got == {"1.16": 0x011000FF, "1.17": 0x011100FF}  # as PX4 SITL reports each


def _upload_first_request(int_mode: bool) -> str:
    sent: list[mavlink.MAVLink_message] = []
    m = MissionManager(1, int_mode=int_mode)
    count = R.MAVLink_mission_count_message(1, 1, 2, 0)
    count._header = SimpleNamespace(srcSystem=255, srcComponent=190)
    assert m.handle(count, sent.append, 0.0)
    return sent[0].get_type()


def test_first_mission_request_follows_the_release() -> None:
    """v1.16 asks MISSION_REQUEST until the partner uses the int messages; v1.17 starts in
    int mode (``_int_mode{true}``, mavlink_mission.h)."""
    first = {line: _upload_first_request(r.mission_request_int_first)
             for line, r in RELEASES.items()}  # fmt: skip
    assert first == {"1.16": "MISSION_REQUEST", "1.17": "MISSION_REQUEST_INT"}


class _Outbox:
    def __init__(self) -> None:
        self.sent: list[mavlink.MAVLink_message] = []
        self.texts: list[str] = []

    def send_all(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)

    def statustext(self, text: str, severity: int) -> None:
        self.texts.append(text)


def _item(seq: int) -> object:
    from sim_bridge.px4emu.mission import MissionItem

    return MissionItem(seq=seq, frame=0, command=17, autocontinue=1, param1=0.0, param2=0.0,
                       param3=80.0, param4=0.0, x=473977420, y=85455940, z=100.0,
                       mission_type=0)  # fmt: skip


def _mission_control(report_state: bool) -> tuple[MissionControl, MissionManager, SimpleNamespace]:
    flight = SimpleNamespace(mode=FlightMode.AUTO_LOITER, mission_finished=False,
                             restart_mission_item=lambda: None)  # fmt: skip
    mission = MissionManager(1)
    air = SimpleNamespace(launched=True)
    params = ParamStore(MIS_TKO_LAND_REQ=0)
    mc = MissionControl(mission, flight, air, params, _Outbox(), 1, report_state=report_state)  # type: ignore[arg-type]
    mission.on_mission_changed = mc.on_mission_changed
    return mc, mission, flight


def _state(mc: MissionControl) -> tuple[int, int]:
    msg = mc.current_msg()
    return msg.mission_state, msg.mission_mode


def test_mission_current_state_as_each_release_fills_it_in() -> None:
    """v1.16 leaves mission_state and mission_mode 0; v1.17 reports them as
    update_mission_state does (mavlink_mission.cpp)."""
    mc, mission, flight = _mission_control(report_state=False)
    mission.lists[0] = [_item(0), _item(1)]
    mission.mission_id = 7
    mission._changed()
    assert _state(mc) == (0, 0)

    mc, mission, flight = _mission_control(report_state=True)
    outbox = mc._outbox
    assert _state(mc) == (R.MISSION_STATE_NO_MISSION, MISSION_MODE_SUSPENDED)
    mission.lists[0] = [_item(0), _item(1)]
    mission.mission_id = 7
    mission._changed()
    # the message sent at the upload itself: the navigator has not checked it yet
    assert outbox.sent[-1].mission_state == R.MISSION_STATE_NO_MISSION
    assert _state(mc) == (R.MISSION_STATE_NOT_STARTED, MISSION_MODE_SUSPENDED)
    flight.mode = FlightMode.AUTO_MISSION
    assert _state(mc) == (R.MISSION_STATE_ACTIVE, MISSION_MODE_ACTIVE)
    mc.on_item_reached(0)
    flight.mode = FlightMode.AUTO_LOITER
    assert _state(mc) == (R.MISSION_STATE_PAUSED, MISSION_MODE_SUSPENDED)
    flight.mission_finished = True
    assert _state(mc)[0] == R.MISSION_STATE_COMPLETE


class _Commander:
    def __init__(self) -> None:
        self.armed, self.mode = True, FlightMode.OFFBOARD
        self.did: list[object] = []

    def switch_mode(self, mode: FlightMode) -> None:
        self.did.append(mode)

    def hold_and_disarm(self) -> None:
        self.did.append("disarm")

    def terminate(self) -> None:
        self.did.append("terminate")


def _offboard_loss(no_rc: bool, **params: float) -> list[object]:
    c = _Commander()
    lost = SimpleNamespace(lost=lambda t, timeout: True)
    fs = Failsafe(commander=c, fence=None, mission=None, airframe=None,  # type: ignore[arg-type]
                  offboard=lost, params=ParamStore(**params),
                  clock=SimpleNamespace(sim_time=10.0), outbox=_Outbox(),
                  offboard_loss_no_rc=no_rc)  # fmt: skip
    fs.check_offboard_loss()
    return c.did


def test_offboard_loss_without_rc_follows_the_release() -> None:
    """COM_OBL_RC_ACT 0 (Position): v1.16 switches to POSCTL with no RC; v1.17 takes
    NAV_RCL_ACT's action instead (failsafe.cpp checkModeFallback), Return by default."""
    assert _offboard_loss(False) == [FlightMode.POSCTL]
    assert _offboard_loss(True) == [FlightMode.AUTO_RTL]
    assert _offboard_loss(True, NAV_RCL_ACT=1) == [FlightMode.AUTO_LOITER]
    assert _offboard_loss(True, NAV_RCL_ACT=3) == [FlightMode.AUTO_LAND]
    assert _offboard_loss(True, NAV_RCL_ACT=6) == ["disarm"]
    assert _offboard_loss(True, NAV_RCL_ACT=5) == ["terminate"]
    assert _offboard_loss(True, COM_OBL_RC_ACT=3) == [FlightMode.AUTO_RTL]  # Return: no RC needed
    assert _offboard_loss(True, COM_OBL_RC_ACT=7) == ["disarm"]


@pytest.mark.process
def test_the_command_line_refuses_an_unknown_release_in_one_line() -> None:
    done = subprocess.run([sys.executable, "-m", "sim_bridge", "--px4-version", "1.99"],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "python -m sim_bridge: error: --px4-version: the emulator knows PX4 1.16, 1.17, not '1.99'"
    ]
