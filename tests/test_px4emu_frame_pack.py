"""sim_bridge/px4emu/frame_pack.py: frames byte for byte as pymavlink's own pack gives them, for
every message of the common dialect (random field values, zero payloads), signed and unsigned."""

from __future__ import annotations

import math
import random
import struct
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu import telemetry
from sim_bridge.px4emu.frame_pack import frame, payload_of

M = mavlink
KEY = bytes(range(1, 33))
_INT = {"int8_t": (-128, 127), "uint8_t": (0, 255), "int16_t": (-(2**15), 2**15 - 1),
        "uint16_t": (0, 2**16 - 1), "int32_t": (-(2**31), 2**31 - 1), "uint32_t": (0, 2**32 - 1),
        "int64_t": (-(2**63), 2**63 - 1), "uint64_t": (0, 2**64 - 1)}  # fmt: skip


def _value(ftype: str, n: int, rnd: random.Random, zero: bool) -> Any:
    if ftype == "char":
        return b"" if zero else bytes(rnd.randrange(32, 127) for _ in range(rnd.randrange(n + 1)))

    def one() -> Any:
        if zero:
            return 0
        if ftype in ("float", "double"):
            return rnd.uniform(-1e6, 1e6)
        lo, hi = _INT[ftype]
        return rnd.randint(lo, hi)

    return [one() for _ in range(n)] if n else one()


def _message(cls: type, rnd: random.Random, zero: bool) -> Any:
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    fields = zip(cls.fieldnames, cls.fieldtypes, strict=True)
    args = [_value(t, lengths[f], rnd, zero) for f, t in fields]
    return cls(*args)


def _pymavlink(msg: Any, seq: int, signature: tuple[bytes, int, int] | None) -> bytes:
    mav = M.MAVLink(None, srcSystem=2, srcComponent=1)
    mav.seq = seq
    if signature is not None:
        mav.signing.secret_key, mav.signing.link_id, mav.signing.timestamp = signature
        mav.signing.sign_outgoing = True
    return msg.pack(mav)


def _ours(msg: Any, seq: int, signature: tuple[bytes, int, int] | None) -> bytes:
    payload, extra = payload_of(msg)
    return frame(msg.get_msgId(), payload, extra, seq=seq, sysid=2, compid=1, signature=signature)


CLASSES = sorted(M.mavlink_map.values(), key=lambda c: c.id)


@pytest.mark.parametrize("signed", [False, True])
def test_every_common_message_packs_as_pymavlink(signed: bool) -> None:
    rnd = random.Random(29)
    checked = 0
    for cls in CLASSES:
        for zero in (False, True):
            msg = _message(cls, rnd, zero)
            seq = rnd.randrange(256)
            sig = (KEY, rnd.randrange(256), rnd.randrange(2**48)) if signed else None
            assert _ours(msg, seq, sig) == _pymavlink(msg, seq, sig), cls.msgname
            checked += 1
    assert checked == 2 * len(CLASSES) > 300


def test_the_emulators_streams_and_a_statustext_with_its_id_field() -> None:
    snap = telemetry.Snapshot(
        123456, 47.39, 8.54, 530.0, 120.0, -40.0, 42.0, 17.0, -3.0, 0.5, 18.0, 12.0, 3.0,
        271.0, 0.0, 0.0, 4.0, 0.55, True, True, (47.39, 8.545, 488.0), (0.0, 0.0, 0.0),
        (10.0, 2.0, 270.0, 0.5),
    )  # fmt: skip
    msgs = [telemetry.build(n, snap) for n in telemetry.STREAMS]
    msgs.append(M.MAVLink_statustext_message(6, b"takeoff", 7, 1))  # a field named "id"
    for i, msg in enumerate(msgs):
        for sig in (None, (KEY, 1, 10**12 + i)):
            ours = _ours(msg, i, sig)
            assert ours == _pymavlink(msg, i, sig), msg.get_type()
            assert ours[7] | ours[8] << 8 | ours[9] << 16 == type(msg).id


def test_a_field_that_does_not_fit_raises_as_pymavlink_and_leaves_the_message_as_it_was() -> None:
    msg = M.MAVLink_local_position_ned_message(2**40, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0)
    with pytest.raises(struct.error):
        payload_of(msg)
    assert "_pack" not in vars(msg)  # pymavlink's own pack still works on it
    msg.time_boot_ms = 5
    assert _ours(msg, 0, None) == _pymavlink(msg, 0, None)


def test_every_stream_packs_without_its_message_as_with_it() -> None:
    """telemetry.build_payload: the payload of build()'s message, field for field, for random
    snapshots of every stream; None (the message path) where a value must be mended."""
    rnd = random.Random(5)
    for _ in range(200):
        snap = telemetry.Snapshot(
            rnd.randrange(2**31), rnd.uniform(-89, 89), rnd.uniform(-179, 179),
            rnd.uniform(-100, 4000), *(rnd.uniform(-5e3, 5e3) for _ in range(3)),
            *(rnd.uniform(-40, 40) for _ in range(3)), rnd.uniform(0, 40),
            rnd.uniform(-180, 180), rnd.uniform(-90, 90), rnd.uniform(0, 720),
            *(rnd.uniform(-3, 3) for _ in range(3)), rnd.random(), rnd.random() < 0.5,
            rnd.random() < 0.5, (rnd.uniform(-89, 89), rnd.uniform(-179, 179), 400.0),
            (rnd.uniform(-50, 50), rnd.uniform(-50, 50), 0.0),
            (rnd.uniform(-40, 40), rnd.uniform(-20, 20), rnd.uniform(0, 360), rnd.random()),
        )  # fmt: skip
        for name in telemetry.STREAMS:
            msg = telemetry.build(name, snap)
            payload, extra = payload_of(msg)
            assert telemetry.build_payload(name, snap) == (type(msg).id, payload, extra), name
    bad = telemetry.Snapshot(**{**vars(snap), "lat": math.nan})
    assert telemetry.build_payload("GLOBAL_POSITION_INT", bad) is None  # int(nan): mended
    far = telemetry.Snapshot(**{**vars(snap), "time_boot_ms": 2**40})
    assert telemetry.build_payload("ATTITUDE", far) is None  # uint32 overflow: clamped


def test_a_packer_matches_pymavlink_for_every_common_message_without_strings() -> None:
    from sim_bridge.px4emu.frame_pack import payload_packer

    rnd = random.Random(7)
    packed = 0
    for cls in CLASSES:
        pack = payload_packer(cls)
        if pack is None:
            assert "char" in cls.fieldtypes, cls.msgname
            continue
        msg = _message(cls, rnd, False)
        args = [getattr(msg, f) for f in cls.fieldnames]
        assert pack(*args) == payload_of(msg)[0], cls.msgname
        packed += 1
    assert packed > 150
