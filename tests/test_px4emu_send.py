"""The emulator's send path (sim_bridge/px4emu/udp_link.py): frames signed in pymavlink's one
pass are byte for byte what packing unsigned and then signing (common/signing.Signer) gives."""

from __future__ import annotations

import math
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from common.signing import Signer, SigningKey
from sim_bridge.px4emu import telemetry
from sim_bridge.px4emu.signing import LinkSigning
from sim_bridge.px4emu.udp_link import MavlinkLink

M = mavlink
KEY = SigningKey(bytes(range(1, 33)))
T0 = 1_766_000_000.0  # a fixed wall clock, Unix s


class _Transport:
    def __init__(self) -> None:
        self.sent: list[bytes] = []

    def sendto(self, data: bytes, addr: Any) -> None:
        self.sent.append(bytes(data))

    def close(self) -> None:
        pass


def _snapshot() -> telemetry.Snapshot:
    return telemetry.Snapshot(
        123456, 47.39, 8.54, 530.0, 120.0, -40.0, 42.0, 17.0, -3.0, 0.5, 18.0, 12.0, 3.0,
        271.0, 0.0, 0.0, 4.0, 0.55, True, True, (47.39, 8.545, 488.0), (0.0, 0.0, 0.0),
        (10.0, 2.0, 270.0, 0.5),
    )  # fmt: skip


def _link(signing: LinkSigning | None) -> tuple[MavlinkLink, _Transport]:
    link = MavlinkLink("api", sysid=2, compid=1, bind=("127.0.0.1", 0),
                       remote=("127.0.0.1", 1), signing=signing)  # fmt: skip
    tr = _Transport()
    link._transport = tr  # type: ignore[assignment]
    return link, tr


def test_signed_frames_equal_pack_then_sign() -> None:
    signing = LinkSigning(KEY, link_id=3)
    assert signing._signer is not None
    signing._signer._wall = lambda: T0  # every frame: last timestamp + 1
    start = signing._signer.timestamp
    link, tr = _link(signing)
    msgs = [telemetry.build(n, _snapshot()) for n in telemetry.STREAMS]
    msgs.append(M.MAVLink_statustext_message(6, b"takeoff", 0, 0))
    for m in msgs:
        link.send(m)
    reference = Signer(KEY, link_id=3, wall=lambda: T0)
    reference.timestamp = start
    mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
    expected = []
    for m in msgs:
        expected.append(reference.sign(m.pack(mav)))
        mav.seq = (mav.seq + 1) % 256  # as pymavlink's send() and PX4 (one counter per link)
    assert tr.sent == expected
    assert link.stats.tx_frames == len(msgs)
    assert signing._signer.signed == len(msgs)
    assert signing._signer.timestamp == reference.timestamp
    # and the link's verifier knows its own last timestamp (a replay of it would be refused)
    assert signing._verifier is not None and signing._verifier.timestamp >= reference.timestamp


def test_clamped_frame_is_signed_with_one_timestamp() -> None:
    signing = LinkSigning(KEY, link_id=0)
    assert signing._signer is not None
    signing._signer._wall = lambda: T0
    start = signing._signer.timestamp
    link, tr = _link(signing)
    link.send(M.MAVLink_local_position_ned_message(2**40, math.inf, 0.0, 1.0, 0.0, 0.0, 0.0))
    assert link.stats.tx_clamped == 1 and len(tr.sent) == 1
    assert signing._signer.timestamp == start + 1
    assert tr.sent[0][2] & 0x01  # the signed flag


def test_unsigned_link_and_blank_key_send_unsigned() -> None:
    for signing in (None, LinkSigning(None, link_id=0)):
        link, tr = _link(signing)
        link.send(M.MAVLink_heartbeat_message(1, 12, 0, 0, 3, 3))
        mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
        assert tr.sent == [M.MAVLink_heartbeat_message(1, 12, 0, 0, 3, 3).pack(mav)]


def test_each_link_numbers_its_frames_in_sequence() -> None:
    """MAVLink's packet sequence (byte 4 of a v2 frame) counts up per link and wraps at 256, as
    PX4's ``mavlink_finalize_message_chan`` numbers each channel's frames (a ground station
    counts lost frames by it); it stood at 0 on every frame before."""
    link, tr = _link(None)
    other, tr2 = _link(None)
    for _ in range(300):
        link.send(M.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3))
    other.send(M.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3))
    assert [f[4] for f in tr.sent] == [i % 256 for i in range(300)]
    assert tr2.sent[0][4] == 0
