"""The router holds periodic telemetry for the clock (groundstation/link_router.py ClockHold).

* Pure, on a simulated clock: frames that are all HOLDABLE wait; the next batch with anything
  else (an ATTITUDE, a COMMAND_ACK) takes them along first, in order; once the oldest is
  ``hold_s`` old they go alone; ``hold_s`` 0 holds nothing.
* Through the router process: a vehicle's HEARTBEATs and ATTITUDEs reach the ground station's
  end whole and in order, and HEARTBEATs alone (no clock) still get there.
"""

from __future__ import annotations

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.link_router import HOLDABLE, ClockHold
from groundstation.router_client import LinkRouter, RouteSpec
from groundstation.trust import Frame
from tests.waiting import wait_for


def _frame(msgid: int, mark: int = 0) -> Frame:
    return Frame(1, 1, msgid, b"", bytes([mark]))


ATTITUDE, GPI, VFR_HUD, HEARTBEAT, COMMAND_ACK, MISSION_REQUEST_INT = 30, 33, 74, 0, 77, 51


def test_holdable_frames_wait_for_the_next_attitude_and_go_first() -> None:
    hold = ClockHold(0.02)
    assert hold.offer([_frame(GPI, 1)], now=10.0) == []
    assert hold.offer([_frame(VFR_HUD, 2), _frame(HEARTBEAT, 3)], now=10.005) == []
    assert hold.due() == pytest.approx(10.02)  # from the oldest held frame
    out = hold.offer([_frame(ATTITUDE, 4), _frame(GPI, 5)], now=10.01)
    assert [f.raw[0] for f in out] == [1, 2, 3, 4, 5]
    assert hold.due() is None and hold.frames == []


@pytest.mark.parametrize("msgid", [COMMAND_ACK, MISSION_REQUEST_INT, 22, 111])
def test_a_protocol_frame_is_never_held_and_takes_the_held_along(msgid: int) -> None:
    assert msgid not in HOLDABLE  # COMMAND_ACK, MISSION_REQUEST_INT, PARAM_VALUE, TIMESYNC
    hold = ClockHold(0.02)
    hold.offer([_frame(GPI, 1)], now=0.0)
    assert [f.raw[0] for f in hold.offer([_frame(msgid, 2)], now=0.001)] == [1, 2]


def test_held_frames_go_alone_once_the_oldest_is_due() -> None:
    hold = ClockHold(0.02)
    hold.offer([_frame(GPI, 1)], now=5.0)
    hold.offer([_frame(HEARTBEAT, 2)], now=5.015)
    assert hold.release(now=5.019) == []
    assert [f.raw[0] for f in hold.release(now=5.02)] == [1, 2]
    assert hold.due() is None
    assert hold.offer([_frame(GPI, 3)], now=6.0) == []  # a new hold counts from its own frame
    assert hold.due() == pytest.approx(6.02)


def test_no_hold_passes_everything_at_once() -> None:
    hold = ClockHold(0.0)
    assert [f.raw[0] for f in hold.offer([_frame(GPI, 1)], now=0.0)] == [1]
    assert hold.due() is None


def test_the_route_spec_refuses_a_bad_hold() -> None:
    with pytest.raises(ValueError, match="hold_s"):
        RouteSpec("f", "udpin://127.0.0.1:14540", 1, hold_s=float("nan"))
    with pytest.raises(ValueError, match="hold_s"):
        RouteSpec("f", "udpin://127.0.0.1:14540", 1, hold_s=-0.1)


def _vehicle_frames(marks: list[int]) -> list[bytes]:
    """HEARTBEATs (custom_mode = mark) with an ATTITUDE (time_boot_ms = mark) every third."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out = []
    for m in marks:
        if m % 3 == 2:
            out.append(mav.attitude_encode(m, 0, 0, 0, 0, 0, 1.0).pack(mav))  # untrimmed
        else:
            out.append(mav.heartbeat_encode(1, 12, 0, m, 4, 3).pack(mav))
    return out


def _mark_of(raw: bytes) -> int:
    return int.from_bytes(raw[10:14], "little")  # custom_mode / time_boot_ms: first 4 bytes


@pytest.mark.network
@pytest.mark.process
def test_through_the_router_every_frame_arrives_in_order_with_or_without_the_clock() -> None:
    from common.ports import free_port_base
    from tests.test_link_router import _Station, _vehicle

    port = free_port_base()
    router = LinkRouter([RouteSpec("f", f"udpin://127.0.0.1:{port}", 1, hold_s=0.05)])
    router.start()
    vehicle = _vehicle()
    try:
        gs = _Station(router.ports["f"])
        frames = _vehicle_frames(list(range(30)))
        for raw in frames:
            vehicle.sendto(raw, ("127.0.0.1", port))
        got = wait_for(lambda: gs.read(30), 60, "30 frames through the router")
        assert [_mark_of(f) for f in got] == list(range(30))
        # HEARTBEATs alone, no ATTITUDE after them: released once due
        for raw in _vehicle_frames([30, 31]):
            vehicle.sendto(raw, ("127.0.0.1", port))
        got = wait_for(lambda: gs.read(32), 60, "the last two HEARTBEATs, with no clock")
        gs.close()
    finally:
        stats = router.stop()
        vehicle.close()
    assert [_mark_of(f) for f in got] == list(range(32))
    f = stats["f"]
    assert f["frames to MAVSDK"] == 32
    assert f["frames held for the clock"] >= 2  # at least the last two waited
    assert 1 <= f["writes to MAVSDK"] <= 32
