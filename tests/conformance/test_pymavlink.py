"""Conformance cases over raw pymavlink: modes, offboard rules, mission, params, intervals."""

from __future__ import annotations

import itertools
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
    """The asked interval holds in autopilot time (ALTITUDE's own ``time_usec``), whatever the
    wall clock does on a loaded machine; −1 stops the stream for good, 0 restores it."""
    msg_id = M.MAVLINK_MSG_ID_ALTITUDE
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 200_000)  # 5 Hz
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    assert gcs.wait("ALTITUDE", 5.0) is not None
    stamps = []
    for _ in range(9):
        msg = gcs.wait("ALTITUDE", 10.0)
        assert msg is not None, f"ALTITUDE stopped after {len(stamps)}"
        stamps.append(msg.time_usec)
    gaps = sorted((b - a) * 1e-6 for a, b in itertools.pairwise(stamps))
    assert 0.15 <= gaps[len(gaps) // 2] <= 0.25, gaps  # median gap, autopilot s
    ack = gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
    # the autopilot's clock at the ACK (ATTITUDE's time_boot_ms), then 1.5 s more of it: an
    # ALTITUDE stamped after the ACK + one old period means the stream did not stop
    att = gcs.wait("ATTITUDE", 5.0)
    assert att is not None
    t_off = att.time_boot_ms * 1e-3
    late = []
    deadline = time.monotonic() + 60.0  # wall bound; the window itself is autopilot time
    while time.monotonic() < deadline:
        msg = gcs.wait(["ALTITUDE", "ATTITUDE"], 5.0)
        assert msg is not None, "the autopilot went silent"
        if msg.get_type() == "ALTITUDE":
            if msg.time_usec * 1e-6 > t_off + 0.25:
                late.append(msg.time_usec * 1e-6)
        elif msg.time_boot_ms * 1e-3 >= t_off + 1.5:
            break
    else:
        raise AssertionError("1.5 s of autopilot time did not pass")
    assert not late, f"ALTITUDE after the stop at {t_off:.2f} s: {late}"
    gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 0)
    assert gcs.wait("ALTITUDE", 10.0) is not None  # 0: the default rate again
