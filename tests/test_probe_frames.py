"""harness/autopilots/probe.py: a booting PX4's frames are filtered by id before pymavlink
parses them (keep_frames), so the start probe keeps up with PX4's streams at a high K."""

from __future__ import annotations

from pymavlink.dialects.v20 import common as mavlink

from harness.autopilots.probe import frame_msgid, keep_frames


def _mav() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, srcSystem=1, srcComponent=1)


def test_the_ids_of_v1_and_v2_frames_are_read_from_the_header() -> None:
    m2 = _mav()
    att = m2.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(m2)
    pv = m2.param_value_encode(b"FW_AIRSPD_MIN", 10.0, 9, 1, 0).pack(m2)
    assert frame_msgid(att) == mavlink.MAVLINK_MSG_ID_ATTITUDE
    assert frame_msgid(pv) == mavlink.MAVLINK_MSG_ID_PARAM_VALUE
    hb1 = bytes([0xFE, 9, 0, 1, 1, 0]) + bytes(9) + b"\x00\x00"  # a v1 HEARTBEAT's layout
    assert frame_msgid(hb1) == 0
    assert frame_msgid(b"\x00\x01") is None


def test_only_the_wanted_frames_of_a_packed_datagram_are_kept_in_order() -> None:
    m = _mav()
    a1 = m.attitude_encode(1, 0, 0, 0, 0, 0, 0).pack(m)
    pv = m.param_value_encode(b"FW_AIRSPD_MIN", 10.0, 9, 1, 0).pack(m)
    a2 = m.attitude_encode(2, 0, 0, 0, 0, 0, 0).pack(m)
    st = m.statustext_encode(4, b"Preflight Fail: x").pack(m)
    wanted = frozenset({mavlink.MAVLINK_MSG_ID_PARAM_VALUE, mavlink.MAVLINK_MSG_ID_STATUSTEXT})
    assert keep_frames(a1 + pv + a2 + st, wanted) == pv + st
    assert keep_frames(a1 + a2, wanted) == b""
    # what pymavlink then parses is the wanted message itself
    parser = _mav()
    msgs = parser.parse_buffer(keep_frames(a1 + pv + a2, wanted))
    assert [x.get_type() for x in msgs] == ["PARAM_VALUE"]
    assert msgs[0].param_id == "FW_AIRSPD_MIN"
