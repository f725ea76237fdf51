"""sim_bridge/px4sim/frames.py and step_frames.py: the HIL simulator's fast path sends PX4 the
bytes the pymavlink path sent, and reads PX4's answers as pymavlink's robust parser does.

No sockets: the instances are stepped in-process (``_emit``'s builder, ``_receive``, ``_step``).
"""

from __future__ import annotations

import math
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.autopilot import ActuatorCommand
from sim_bridge.px4sim import Px4SimConfig, Px4SimInstance, frames
from sim_bridge.px4sim.actuators import ActuatorMap
from sim_bridge.px4sim.launcher import LaunchPhase
from sim_bridge.px4sim.sensors import NOISE_BLOCK
from tests import px4sim_reference as reference

SIM_SYSID, SIM_COMPID = 1, 200


def _random_fields(rng: random.Random, cls) -> tuple:
    """Random values for every field of ``cls`` in ``fieldnames`` order (arrays flattened);
    a third of them zero, so MAVLink 2's trailing-zero truncation is exercised."""
    ints = {"B": 8, "H": 16, "I": 32, "Q": 64, "b": -8, "h": -16, "i": -32}
    out: list = []
    types = dict(zip(cls.ordered_fieldnames, _wire_types(cls), strict=True))
    for name, n in zip(cls.fieldnames, cls.array_lengths, strict=True):
        for _ in range(n or 1):
            t = types[name]
            if rng.random() < 0.33:
                out.append(0.0 if t == "f" else 0)
            elif t == "f":
                out.append(rng.uniform(-1e4, 1e4))
            elif ints[t] > 0:
                out.append(rng.randrange(2 ** ints[t]))
            else:
                half = 2 ** (-ints[t] - 1)
                out.append(rng.randrange(-half, half))
    return tuple(out)


def _wire_types(cls) -> list[str]:
    """The struct type letter of each field in wire order (``4f``: one array field)."""
    fmt, i, out = cls.unpacker.format.lstrip("<"), 0, []
    for name in cls.ordered_fieldnames:
        digits = ""
        while fmt[i].isdigit():
            digits += fmt[i]
            i += 1
        assert int(digits or 0) == cls.array_lengths[cls.fieldnames.index(name)]
        out.append(fmt[i])
        i += 1
    return out


def _pymavlink_pack(mav: mavlink.MAVLink, cls, values: tuple) -> bytes:
    args, k = [], 0
    for n in cls.array_lengths:
        if n:
            args.append(list(values[k : k + n]))
            k += n
        else:
            args.append(values[k])
            k += 1
    frame = cls(*args).pack(mav)
    mav.seq = (mav.seq + 1) % 256
    return frame


@pytest.mark.parametrize(
    "fmt,cls",
    [
        (frames.HIL_SENSOR, mavlink.MAVLink_hil_sensor_message),
        (frames.HIL_GPS, mavlink.MAVLink_hil_gps_message),
        (frames.HIL_STATE_QUATERNION, mavlink.MAVLink_hil_state_quaternion_message),
        (frames.HEARTBEAT, mavlink.MAVLink_heartbeat_message),
        (frames.SYSTEM_TIME, mavlink.MAVLink_system_time_message),
    ],
)
def test_frames_equal_pymavlinks_bytes(fmt, cls):
    """The same fields give the same frame, sequence numbers wrapping at 256, truncation and
    all (HEARTBEAT and HIL_GPS are packed in another order than their arguments')."""
    rng = random.Random(cls.id)
    writer = frames.FrameWriter(SIM_SYSID, SIM_COMPID)
    mav = mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    cases = [_random_fields(rng, cls) for _ in range(600)]
    cases.append(tuple(0.0 if t == "f" else 0 for t in _wire_types_flat(cls)))  # all zero
    for values in cases:
        assert writer.frame(fmt, *values) == _pymavlink_pack(mav, cls, values), values
    assert writer.seq == mav.seq == len(cases) % 256


def _wire_types_flat(cls) -> list[str]:
    types = dict(zip(cls.ordered_fieldnames, _wire_types(cls), strict=True))
    return [types[n] for n, k in zip(cls.fieldnames, cls.array_lengths, strict=True)
            for _ in range(k or 1)]  # fmt: skip


def _px4_stream(rng: random.Random, count: int) -> tuple[bytes, int]:
    """PX4's side of the link: HIL_ACTUATOR_CONTROLS (some with trailing zeros truncated),
    interleaved with other messages, MAVLink 1 frames, signed-flag frames, bad checksums and
    garbage; and how many intact HIL_ACTUATOR_CONTROLS it holds."""
    v2 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    out, good = bytearray(), 0
    for i in range(count):
        kind = rng.randrange(8)
        controls = [rng.uniform(-1, 1) if rng.random() < 0.5 else 0.0 for _ in range(16)]
        act = mavlink.MAVLink_hil_actuator_controls_message(
            i * 4000, controls, rng.choice((1, 129)), rng.choice((0, 1))
        )
        if kind == 0:
            out += bytes(rng.randrange(256) for _ in range(rng.randrange(1, 40)))
        elif kind == 1:
            out += v2.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0).pack(v2)
        elif kind == 2:
            out += v2.heartbeat_encode(1, 12, 0, 0, 0).pack(v2, force_mavlink1=True)
        elif kind == 3:
            frame = bytearray(act.pack(v2))
            frame[-1] ^= 0x5A  # a bad checksum: dropped
            out += frame
        elif kind == 4:
            frame = bytearray(act.pack(v2))
            frame[2] = frames.IFLAG_SIGNED  # flagged signed without a signature
            out += frame
        else:
            out += act.pack(v2)
            good += 1
        v2.seq = (v2.seq + 1) % 256
    return bytes(out), good


def _summary(msg) -> tuple:
    kind = msg.get_type()
    if kind == "HIL_ACTUATOR_CONTROLS":
        return (kind, msg.time_usec, msg.flags, tuple(msg.controls), msg.mode)
    if kind == "BAD_DATA":
        return (kind,)
    return (kind, tuple(msg.to_dict().items()))


def test_actuator_reader_reads_what_pymavlinks_robust_parser_reads():
    """Whatever the stream holds and however it is split into reads, the messages (kind,
    fields, order) are those of pymavlink's robust parser alone; intact HIL_ACTUATOR_CONTROLS
    at a read's start are decoded without it."""
    rng = random.Random(29)
    stream, good = _px4_stream(rng, 3000)
    for trial in range(4):
        reader = frames.ActuatorReader()
        plain = mavlink.MAVLink(None)
        plain.robust_parsing = True
        got, want, i = [], [], 0
        while i < len(stream):
            n = rng.randrange(1, 400) if trial else 93  # trial 0: one HIL frame a read
            chunk = stream[i : i + n]
            i += n
            got += [_summary(m) for m in reader.parse(chunk)]
            want += [_summary(m) for m in plain.parse_buffer(chunk) or []]
        acts = [m for m in want if m[0] == "HIL_ACTUATOR_CONTROLS"]
        assert got == want
        # garbage with a magic byte, a signed flag without signature swallow what follows
        assert good / 2 < len(acts) <= good + 50
        assert reader.buf_len() == plain.buf_len()


def test_actuator_reader_decodes_px4s_answers_itself():
    """PX4's answers, one frame a read (as lockstep has them): every one decoded without
    pymavlink, the same fields; after garbage pymavlink takes over until its buffer is empty,
    then the fast path again."""
    px4 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    reader = frames.ActuatorReader()
    rng = random.Random(5)
    sent = []
    for i in range(300):
        f32 = struct.unpack("<8f", struct.pack("<8f", *(rng.uniform(-1, 1) for _ in range(8))))
        controls = list(f32) + [0.0] * 8  # float32 values, as they arrive
        msg = mavlink.MAVLink_hil_actuator_controls_message(i, controls, 129, 1)
        data = msg.pack(px4)
        px4.seq = (px4.seq + 1) % 256
        if i == 150:
            data = b"\x01\x02\xfd\x05" + data  # garbage with a magic byte before it
        sent.append((i, 1, tuple(msg.controls), 129))
        got = reader.parse(data)
        if i in (150, 151):
            continue  # pymavlink's resync may lose them
        assert [(m.time_usec, m.flags, tuple(m.controls), m.mode) for m in got] == [sent[-1]]
    assert reader.fast >= 290 and reader.buf_len() == 0


def _pair(**changes) -> tuple[Px4SimInstance, Px4SimInstance]:
    cfg = Px4SimConfig(speed_factor=0.0, **changes)
    new, old = Px4SimInstance(cfg, 0), Px4SimInstance(cfg, 0)
    old.gps.utc_epoch_usec = new.gps.utc_epoch_usec
    for inst in (new, old):
        inst._reset()
    return new, old


def _controls(t: float, throttle: float) -> list[float]:
    """PX4 outputs flying gentle sine surfaces at ``throttle``."""
    command = ActuatorCommand(
        0.3 * math.sin(0.7 * t), 0.15 * math.sin(0.4 * t), 0.1 * math.cos(0.3 * t), throttle
    )
    return ActuatorMap().controls_for(command)


@pytest.mark.parametrize("prearm", ["launcher", "hold"])
def test_step_bytes_equal_the_pymavlink_path(prearm):
    """The frames of every step equal those the simulator built with pymavlink and
    ``vehicle.property`` (tests/px4sim_reference.py): on the rail, through the catapult's
    stroke and flying on PX4's outputs (launcher), or held level then armed (hold); with
    HIL_STATE_QUATERNION every step as PX4 asks, the GPS, heartbeat and noise (the noise
    drawn a block at a time here, 11 a sample there)."""
    new, old = _pair(prearm=prearm)
    mav = mavlink.MAVLink(None, srcSystem=SIM_SYSID, srcComponent=SIM_COMPID)
    px4 = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    ask = px4.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0).pack(px4)
    phases = set()
    steps = 3 * NOISE_BLOCK + 400
    for n in range(steps):
        t = n / 250.0
        assert new.time_usec == old.time_usec
        got = new._frames.step(new.sensed, new.step_index, new.time_usec, new._state_every)
        want = reference.emit(old, mav)
        assert got == want, f"step {n} ({new.phase})"
        armed = prearm == "launcher" or t > 1.0
        controls = _controls(t, 0.8 if t < 3.0 else 0.55)
        act = px4.hil_actuator_controls_encode(n, controls, 129 if armed else 1, 1).pack(px4)
        for inst in (new, old):
            inst._receive(ask + act if n == 0 else act)
            inst._step()
        phases.add(new.phase)
    assert new.sensors.rng.bit_generator.state != old.sensors.rng.bit_generator.state  # ahead
    assert new._state_every == 1
    if prearm == "launcher":
        assert {LaunchPhase.REST, LaunchPhase.STROKE, LaunchPhase.FLYING} <= phases
        assert new.stats.launches >= 1  # a dive right after the release is retried


def test_noise_stream_is_the_per_sample_stream():
    """Drawn a block at a time, the deviates are the ones 11 draws a sample give (NumPy's
    Generator), across block boundaries."""
    import numpy as np

    from sim_bridge.px4sim.sensors import SensorModel

    model = SensorModel(rng=np.random.default_rng(7))
    plain = np.random.default_rng(7)
    for _ in range(2 * NOISE_BLOCK + 5):
        block, i = model._deviates()
        assert block[i : i + 11] == plain.standard_normal(11).tolist()


def test_actuator_command_is_the_weighted_sum_clamped():
    """``ActuatorMap.command`` gives what ``sum(w * c[i])`` clamped gives, to the sign of a
    zero, for NaN and infinite outputs too, on the default map and a parsed one."""

    def by_sum(amap: ActuatorMap, c: list[float]) -> list[float]:
        out = []
        for name, low in (("aileron", -1.0), ("elevator", -1.0), ("rudder", -1.0),
                          ("throttle", 0.0)):  # fmt: skip
            v = sum(w * c[i] for w, i in getattr(amap, name))
            out.append(max(low, min(1.0, v)) if v == v else 0.0)
        return out

    rng = random.Random(11)
    special = [0.0, -0.0, math.nan, math.inf, -math.inf]
    maps = [ActuatorMap(), ActuatorMap.parse("aileron=-1*5;elevator=-0.5*7+0.5*1;rudder=2+3")]
    for _ in range(3000):
        c = [rng.choice(special) if rng.random() < 0.3 else rng.uniform(-2, 2) for _ in range(16)]
        for amap in maps:
            got = list(amap.command(c))
            want = by_sum(amap, c)
            assert [math.copysign(1.0, v) for v in got] == [math.copysign(1.0, v) for v in want]
            assert got == want
