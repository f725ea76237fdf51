"""Conformance cases over raw pymavlink: modes, offboard rules, mission, params, intervals."""

from __future__ import annotations

import time

import pytest

from common.px4_modes import FlightMode
from tests.conformance.mavclient import Client, M


@pytest.fixture
def gcs(autopilot) -> Client:
    c = Client(autopilot.host, autopilot.port)
    assert c.heartbeat() is not None, "no HEARTBEAT from the autopilot"
    yield c
    c.close()


def test_heartbeat_identity(gcs: Client) -> None:
    hb = gcs.heartbeat()
    assert hb.type == M.MAV_TYPE_FIXED_WING
    assert hb.autopilot == M.MAV_AUTOPILOT_PX4
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


@pytest.mark.parametrize(
    "mode",
    [FlightMode.MANUAL, FlightMode.STABILIZED, FlightMode.ALTCTL, FlightMode.POSCTL,
     FlightMode.AUTO_RTL, FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_LOITER],
    ids=lambda m: m.name,
)  # fmt: skip
def test_mode_switch_acked(gcs: Client, mode: FlightMode) -> None:
    main, sub = mode.value
    ack = gcs.set_mode(int(main), int(sub))
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    if mode is FlightMode.AUTO_TAKEOFF:  # already in the air: PX4 ends takeoff in a loiter
        modes = {mode.custom_mode, FlightMode.AUTO_LOITER.custom_mode}
        assert gcs.wait("HEARTBEAT", 3.0, lambda m: m.custom_mode in modes) is not None
    else:
        assert gcs.mode_is(mode.custom_mode)


def test_unknown_command_unsupported(gcs: Client) -> None:
    ack = gcs.command(31999)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED


def test_offboard_without_setpoints_refuses_arming(gcs: Client) -> None:
    # PX4 v1.16 (UserModeIntention::change): disarmed, every mode change is accepted; arming in
    # OFFBOARD is then refused while no setpoint arrived within COM_OF_LOSS_T
    hb = gcs.heartbeat()
    if hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED:
        pytest.skip("the shared vehicle is already armed (an earlier case flew it)")
    ack = gcs.set_mode(int(FlightMode.OFFBOARD.value[0]))
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    ack = gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_TEMPORARILY_REJECTED
    assert gcs.set_mode(4, 3).result == M.MAV_RESULT_ACCEPTED


def _stream(gcs: Client, seconds: float, mask: int = 7) -> set[int]:
    """Send SET_ATTITUDE_TARGET at ~20 Hz for ``seconds``; the custom modes seen meanwhile."""
    end = time.monotonic() + seconds
    modes = set()
    while time.monotonic() < end:
        gcs.attitude_target(mask=mask)
        t_next = time.monotonic() + 0.05
        while (left := t_next - time.monotonic()) > 0:
            m = gcs.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=left)
            if m is not None and m.get_srcSystem() == gcs.target:
                modes.add(m.custom_mode)
    return modes


def test_offboard_keepalive_and_loss_failsafe(gcs: Client) -> None:
    assert gcs.param_set("COM_OBL_RC_ACT", 5, 6) is not None  # 5 = Hold
    assert gcs.set_mode(4, 2).result == M.MAV_RESULT_ACCEPTED  # AUTO.TAKEOFF
    assert gcs.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1).result == M.MAV_RESULT_ACCEPTED
    _stream(gcs, 1.3)
    ack = gcs.set_mode(int(FlightMode.OFFBOARD.value[0]))
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert _stream(gcs, 2.5) == {FlightMode.OFFBOARD.custom_mode}  # the stream keeps it
    # the stream stops: the failsafe fires after COM_OF_LOSS_T
    t0 = time.monotonic()
    assert gcs.mode_is(FlightMode.AUTO_LOITER.custom_mode, 4.0)
    assert time.monotonic() - t0 >= 0.9  # COM_OF_LOSS_T = 1 s


def test_mission_upload_with_dropped_request(gcs: Client) -> None:
    lat, lon = 473977420, 85455940
    items = [
        (M.MAV_CMD_NAV_WAYPOINT, lat + 9000, lon, 50.0),
        (M.MAV_CMD_NAV_WAYPOINT, lat + 9000, lon + 13000, 50.0),
        (M.MAV_CMD_NAV_LOITER_UNLIM, lat, lon, 50.0),
    ]
    gcs.mav.mission_count_send(1, 1, len(items), 0)
    # PX4 v1.16 requests with MISSION_REQUEST until the partner has used MISSION_ITEM_INT
    kinds = ["MISSION_REQUEST_INT", "MISSION_REQUEST"]
    first = gcs.wait(kinds, 2.0)
    assert first is not None and first.seq == 0
    t_first = time.monotonic()
    again = gcs.wait(kinds, 2.0)  # we ignored the first one
    assert again is not None and again.seq == 0
    assert 0.1 < time.monotonic() - t_first < 1.5
    for seq, (cmd, x, y, z) in enumerate(items):
        if seq > 0:
            req = gcs.wait("MISSION_REQUEST_INT", 2.0, lambda m, s=seq: m.seq == s)
            assert req is not None
        gcs.mav.mission_item_int_send(
            1, 1, seq, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, cmd, 0, 1, 0, 0, 0, 0, x, y, z, 0
        )
    ack = gcs.wait("MISSION_ACK", 2.0)
    assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED
    gcs.mav.mission_request_list_send(1, 1, 0)
    count = gcs.wait("MISSION_COUNT", 2.0)
    assert count is not None and count.count == len(items)
    gcs.mav.mission_request_int_send(1, 1, 2, 0)
    item = gcs.wait("MISSION_ITEM_INT", 2.0)
    assert item is not None and item.command == M.MAV_CMD_NAV_LOITER_UNLIM
    gcs.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, 0)
    ack = gcs.set_mode(4, 4)  # AUTO.MISSION
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("MISSION_CURRENT", 3.0) is not None


def test_param_set_get_round_trip(gcs: Client) -> None:
    pv = gcs.param_set("NAV_LOITER_RAD", 95.0, M.MAV_PARAM_TYPE_REAL32)
    assert pv is not None and pv.param_type == M.MAV_PARAM_TYPE_REAL32
    assert pv.param_value == pytest.approx(95.0)
    gcs.mav.param_request_read_send(1, 1, b"COM_OBL_RC_ACT", -1)
    pv = gcs.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == "COM_OBL_RC_ACT")
    assert pv is not None and pv.param_type == M.MAV_PARAM_TYPE_INT32


def test_set_message_interval(gcs: Client) -> None:
    msg_id = M.MAVLINK_MSG_ID_ALTITUDE
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000)  # 5 Hz
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    gcs.wait("ALTITUDE", 1.0)
    t0 = time.monotonic()
    n = 0
    while time.monotonic() - t0 < 2.0:
        if gcs.wait("ALTITUDE", 0.5) is not None:
            n += 1
    assert 7 <= n <= 13, n
    assert gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1).result == 0
    time.sleep(0.3)
    gcs.conn.recv_match(type="ALTITUDE", blocking=False)
    assert gcs.wait("ALTITUDE", 1.0) is None
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
