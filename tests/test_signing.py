"""MAVLink 2 signing (issue 13, item 3): the rules, the emulator as PX4 main, the ground station.

Everything on 127.0.0.1, ports from ``free_port_block``. The PX4 v1.16 test (what real PX4 does
with signing: nothing) is in ``tests/test_px4_signing.py``.
"""

from __future__ import annotations

import asyncio
import contextlib
import math
import os
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.signing import (
    BAD_SIGNATURE,
    REPLAYED,
    STALE,
    STALE_NEW_STREAM,
    UNSIGNED,
    Signer,
    SigningKey,
    SigningKeyError,
    Verifier,
    is_signed,
    load_key,
    timestamp_now,
)
from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from tests.conformance.conftest import free_port_block

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

KEY = SigningKey(bytes(range(100, 132)), "test")
OTHER = SigningKey(bytes(range(1, 33)), "other")
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)


def _hb(mav: mavlink.MAVLink = GCS) -> bytes:
    return mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(mav)


# -- the rules ----------------------------------------------------------------------------------


def test_our_signature_is_pymavlinks_and_back() -> None:
    signed = Signer(KEY, link_id=3).sign(_hb())
    assert signed is not None and is_signed(signed) and signed[-13] == 3
    rx = mavlink.MAVLink(None)
    rx.signing.secret_key = KEY.secret
    (msg,) = rx.parse_buffer(signed)
    assert msg.get_type() == "HEARTBEAT" and msg._signed  # pymavlink checks it valid
    tx = mavlink.MAVLink(None, srcSystem=9, srcComponent=1)
    tx.signing.secret_key, tx.signing.sign_outgoing = KEY.secret, True
    tx.signing.timestamp, tx.signing.link_id = timestamp_now(), 1
    assert Verifier(KEY).check(_hb(tx)) is None


def test_unsigned_wrong_key_replay_and_stale_are_refused() -> None:
    v = Verifier(KEY)
    s = Signer(KEY)
    first = s.sign(_hb())
    assert v.check(_hb()) == UNSIGNED
    assert v.check(Signer(OTHER).sign(_hb())) == BAD_SIGNATURE
    garbage = bytearray(first)
    garbage[-6:] = b"\x00" * 6
    assert v.check(bytes(garbage)) == BAD_SIGNATURE
    assert v.check(first) is None
    assert v.check(first) == REPLAYED  # the same frame again
    assert v.check(s.sign(_hb())) is None  # the next one is newer
    old = Signer(KEY, link_id=7, wall=lambda: time.time() - 61.0)  # a new stream, 61 s behind
    assert v.check(old.sign(_hb())) == STALE
    recent = Signer(KEY, link_id=8, wall=lambda: time.time() - 50.0)
    assert v.check(recent.sign(_hb())) is None
    assert STALE_NEW_STREAM == 60 * 100_000


def test_a_forged_frame_does_not_lock_the_real_stream_out() -> None:
    """A wrong signature with a far-future timestamp changes no stream (pymavlink 2.4's
    check_signature stores it first, so the real sender would be refused as a replay)."""
    v = Verifier(KEY)
    s = Signer(KEY)
    assert v.check(s.sign(_hb())) is None
    forger = Signer(OTHER)
    forger.timestamp = 2**48 - 10
    assert v.check(forger.sign(_hb())) == BAD_SIGNATURE
    assert v.check(s.sign(_hb())) is None
    py = mavlink.MAVLink(None)  # what pymavlink does with the same three frames
    py.signing.secret_key = KEY.secret
    py.signing.timestamp = timestamp_now()
    s2, f2 = Signer(KEY, 5), Signer(OTHER, 5)
    f2.timestamp = 2**48 - 10
    py.parse_buffer(s2.sign(_hb()))
    with pytest.raises(mavlink.MAVError):  # the forged one: invalid signature
        py.parse_buffer(f2.sign(_hb()))
    with pytest.raises(mavlink.MAVError):  # and now the real sender is locked out
        py.parse_buffer(s2.sign(_hb()))


def test_keys_load_from_file_or_env_and_errors_never_show_them(tmp_path: Path,
                                                                monkeypatch) -> None:  # fmt: skip
    raw = tmp_path / "raw.key"
    raw.write_bytes(KEY.secret)
    hexf = tmp_path / "hex.key"
    hexf.write_text(KEY.secret.hex() + "\n")
    monkeypatch.setenv("EVADE_TEST_KEY", KEY.secret.hex())
    assert load_key(file=raw) == load_key(file=hexf) == load_key(env="EVADE_TEST_KEY") == KEY
    assert KEY.secret.hex() not in repr(load_key(file=raw)) and "raw.key" in str(load_key(file=raw))
    bad = {"short": KEY.secret.hex()[:-2], "nothex": "zz" * 32, "zero": "00" * 32}
    for name, text in bad.items():
        (tmp_path / name).write_text(text)
        with pytest.raises(SigningKeyError) as err:
            load_key(file=tmp_path / name)
        assert text not in str(err.value) and text[:8] not in str(err.value)
    with pytest.raises(SigningKeyError, match="not set"):
        load_key(env="EVADE_TEST_NO_SUCH_KEY")
    with pytest.raises(SigningKeyError, match="directory"):
        load_key(file=tmp_path)
    with pytest.raises(TypeError):
        import pickle

        pickle.dumps(KEY)


# -- the emulator, as PX4 main's MavlinkSignControl -------------------------------------------


class _Peer:
    """A UDP peer of the emulator's offboard-API link (the ground station's port or another)."""

    def __init__(self, port: int, dest: tuple[str, int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.setblocking(False)
        self.dest = dest
        self.parser = mavlink.MAVLink(None)
        self.parser.robust_parsing = True
        self.raw: list[bytes] = []

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.dest)

    async def recv(self, seconds: float, want=lambda m: True):
        """The first received message ``want`` accepts within ``seconds`` (bounded)."""
        deadline = time.monotonic() + seconds
        for _ in range(200_000):
            if time.monotonic() >= deadline:
                return None
            try:
                data = self.sock.recv(65536)
            except BlockingIOError:
                await asyncio.sleep(0.005)
                continue
            self.raw.append(data)
            for m in self.parser.parse_buffer(data) or []:
                if m.get_type() != "BAD_DATA" and want(m):
                    return m
        return None

    def close(self) -> None:
        self.sock.close()


async def _until(peer: _Peer, cond, seconds: float = 10.0) -> bool:
    """Drain ``peer`` until ``cond()`` holds (True) or ``seconds`` pass (False); bounded."""
    deadline = time.monotonic() + seconds
    while not cond():
        if time.monotonic() >= deadline:
            return False
        await peer.recv(0.05, lambda m: False)
    return True


def _ack_of(cmd: int):
    return lambda m: m.get_type() == "COMMAND_ACK" and m.command == cmd


def _rtl() -> mavlink.MAVLink_message:
    return mavlink.MAVLink_command_long_message(1, 1, 20, 0, *[math.nan] * 7)


async def test_emulator_with_a_key_refuses_foreign_and_garbage_signed_commands() -> None:
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, airborne=True,
                                    params={"MAV_SIGN_CFG": 2}, signing_key=KEY), base)  # fmt: skip
    async with run_vehicles(cfg) as swarm:
        v = swarm.vehicles[0]
        gs = _Peer(base, ("127.0.0.1", base + 40))
        signer = Signer(KEY, link_id=0)
        try:
            gs.send(signer.sign(_hb()))  # latches the ground station's address
            # first telemetry may wait for numba to compile the model (a cold cache, a busy box)
            tel = await gs.recv(90.0, lambda m: m.get_type() == "GLOBAL_POSITION_INT")
            assert tel is not None and tel._signed is False  # pymavlink: no key given
            assert all(is_signed(d) for d in gs.raw)  # every frame the vehicle sent is signed
            mode = v.mode
            # sysid 77's RTL: unsigned, then with a garbage signature, then signed wrongly
            foe = mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
            gs.send(_rtl().pack(foe))
            garbage = bytearray(Signer(KEY).sign(_rtl().pack(foe)))
            garbage[-6:] = os.urandom(6)
            gs.send(bytes(garbage))
            gs.send(Signer(OTHER).sign(_rtl().pack(foe)))
            link = v.links["api"]
            assert await _until(gs, lambda: link.stats.rx_signature_rejected == 3)
            assert await gs.recv(1.0, _ack_of(20)) is None and v.mode == mode
            assert link.signing.rejected == {UNSIGNED: 1, BAD_SIGNATURE: 2}
            # RADIO_STATUS is accepted unsigned (PX4's unsigned_messages)
            frames = link.stats.rx_frames
            gs.send(mavlink.MAVLink_radio_status_message(200, 190, 100, 50, 40, 0, 0).pack(GCS))
            assert await _until(gs, lambda: link.stats.rx_frames == frames + 1)
            # the same RTL signed with the key, from sysid 77: obeyed (signing authenticates
            # the key holder, not a sysid)
            gs.send(signer.sign(_rtl().pack(foe)))
            ack = await gs.recv(10.0, _ack_of(20))
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        finally:
            gs.close()


async def test_setup_signing_only_from_the_partner_then_unsigned_frames_refused() -> None:
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, airborne=True,
                                    params={"MAV_SIGN_CFG": 2}), base)  # fmt: skip
    async with run_vehicles(cfg) as swarm:
        v = swarm.vehicles[0]
        link = v.links["api"]
        dest = ("127.0.0.1", base + 40)
        gs, foe = _Peer(base, dest), _Peer(0, dest)
        setup = mavlink.MAVLink_setup_signing_message(1, 1, list(KEY.secret), timestamp_now())
        try:
            gs.send(_hb())  # no key yet: unsigned accepted, the partner latched
            assert await gs.recv(90.0, lambda m: m.get_type() == "HEARTBEAT") is not None
            foe.send(mavlink.MAVLink_setup_signing_message(1, 1, list(OTHER.secret),
                                                           timestamp_now()).pack(GCS))  # fmt: skip
            assert await _until(gs, lambda: sum(link.signing.rejected.values()) == 1)
            assert not link.signing.active  # not from the partner: refused
            gs.send(setup.pack(GCS))
            assert await _until(gs, lambda: link.signing.active)
            assert link.signing.key == KEY
            assert not v.links["gcs"].signing.active  # only the link it was sent on
            gs.send(_rtl().pack(GCS))  # unsigned now: refused
            assert await gs.recv(1.0, _ack_of(20)) is None
            # an unsigned SETUP_SIGNING cannot turn it off, a signed one can
            gs.send(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0).pack(GCS))
            assert await _until(gs, lambda: link.stats.rx_signature_rejected == 3)
            assert link.signing.active
            signer = Signer(KEY)
            gs.send(signer.sign(mavlink.MAVLink_setup_signing_message(1, 1, [0] * 32, 0)
                                .pack(GCS)))  # fmt: skip
            assert await _until(gs, lambda: not link.signing.active)
            gs.send(_rtl().pack(GCS))  # signing off again: obeyed unsigned
            assert await gs.recv(10.0, _ack_of(20)) is not None
            assert link.stats.rx_setup_signing == 2
        finally:
            gs.close()
            foe.close()


# -- the ground station: signs what it sends, verifies what it gets ------------------------------


def test_partner_filter_drops_unsigned_and_wrongly_signed_telemetry() -> None:
    from groundstation.trust import PartnerFilter

    pf = PartnerFilter(1, verifier=Verifier(KEY))
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    good = Signer(KEY, link_id=1)
    addr = ("127.0.0.1", 5000)

    def gpi(i: int) -> bytes:
        return mavlink.MAVLink_global_position_int_message(i, 1, 2, 3, 4, 0, 0, 0, 0).pack(vehicle)

    assert pf.accept(gpi(1), addr) == []  # unsigned: no latch
    assert pf.partner is None
    assert len(pf.accept(good.sign(gpi(2)), addr)) == 1 and pf.partner == addr
    forged = [gpi(3), Signer(OTHER, link_id=1).sign(gpi(4))]
    garbage = bytearray(good.sign(gpi(5)))
    garbage[-1] ^= 0xFF
    forged.append(bytes(garbage))
    replay = good.sign(gpi(6))
    assert len(pf.accept(replay, addr)) == 1
    forged.append(replay)
    for data in forged:  # from the latched partner's own address
        assert pf.accept(data, addr) == []
    assert pf.dropped["frames with no signature"] == 1  # the one after the latch
    assert pf.dropped["frames with bad signature"] == 2
    assert pf.dropped[f"frames with {REPLAYED}"] == 1
    assert len(pf.accept(good.sign(gpi(7)), addr)) == 1


def test_the_router_signs_what_mavsdk_sends_and_passes_only_signed_frames() -> None:
    """The link router (the ground station's side of signing since the in-process tap went):
    the vehicle's signed frames reach MAVSDK's TCP end; an unsigned frame and one signed with
    another key, from the latched partner's own address, do not (counted); MAVSDK's frames go
    out signed, and a MAVLink 1 frame, which cannot be signed, is dropped and counted."""
    from groundstation.link_router import stream_frames
    from groundstation.router_client import LinkRouter, RouteSpec
    from tests.waiting import wait_for

    port = free_port_block()
    router = LinkRouter([RouteSpec("f", f"udpin://127.0.0.1:{port}", 1, key=KEY)])
    router.start()
    vehicle_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    vehicle_sock.bind(("127.0.0.1", 0))
    vehicle_sock.settimeout(30.0)
    vehicle = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    signer = Signer(KEY, link_id=1)
    dest = ("127.0.0.1", port)
    station = socket.create_connection(("127.0.0.1", router.ports["f"]), timeout=5)
    station.settimeout(0.05)
    buf, got = bytearray(), []

    def station_has(n: int) -> bool:
        with contextlib.suppress(TimeoutError):
            buf.extend(station.recv(65536))
        got.extend(stream_frames(buf))
        return len(got) >= n

    def types(frames: list[bytes]) -> list[str]:
        return [mavlink.MAVLink(None).parse_buffer(fr)[0].get_type() for fr in frames]

    def heard() -> bool:  # sent again until the router has accepted the station
        vehicle_sock.sendto(signer.sign(_hb(vehicle)), dest)
        return station_has(1)

    try:
        wait_for(heard, 60, "the vehicle's signed HEARTBEAT at MAVSDK's end", 0.1)
        assert is_signed(got[0])
        forged = mavlink.MAVLink_global_position_int_message(9, 1, 2, 3, 4, 0, 0, 0, 4242)
        vehicle_sock.sendto(forged.pack(vehicle), dest)  # unsigned, from the partner itself
        vehicle_sock.sendto(Signer(OTHER, 1).sign(forged.pack(vehicle)), dest)
        mark = mavlink.MAVLink_system_time_message(77, 77).pack(vehicle)
        vehicle_sock.sendto(signer.sign(mark), dest)  # a good frame after them
        wait_for(lambda: station_has(1) and "SYSTEM_TIME" in types(got), 60, "the good frame")
        # one socket, in order: everything sent before the good frame has come by now, and
        # neither forged one is among it (no wait for "nothing else came")
        assert "GLOBAL_POSITION_INT" not in types(got)
        station.sendall(_hb(GCS))  # what MAVSDK would send: goes out signed
        data, _ = vehicle_sock.recvfrom(65536)
        assert is_signed(data) and Verifier(KEY).check(data) is None
        v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(GCS, force_mavlink1=True)
        station.sendall(v1)  # MAVLink 1 cannot be signed: never sent
        station.sendall(mavlink.MAVLink_ping_message(1, 2, 0, 0).pack(GCS))  # then a v2 frame
        data, _ = vehicle_sock.recvfrom(65536)  # the next datagram out is the signed PING
        assert is_signed(data) and Verifier(KEY).check(data) is None
        assert types([data]) == ["PING"]
    finally:
        stats = router.stop()
        station.close()
        vehicle_sock.close()
    f = stats["f"]
    assert f["signing"] and f["frames MAVSDK sent that cannot be signed (dropped)"] == 1
    assert f["dropped"] == {"frames with no signature": 1, "frames with bad signature": 1}


def test_signing_config_needs_one_key_source_and_never_stores_the_key(tmp_path: Path) -> None:
    from harness.config import ConfigError, parse_config

    for bad in ({}, {"key_file": "a", "key_env": "B"}, {"key_env": "not a name"}):
        with pytest.raises(ConfigError):
            parse_config({"link": {"signing": bad}})
    cfg = parse_config({"link": {"signing": {"key_file": str(tmp_path / "none")}}})
    with pytest.raises(ConfigError, match="cannot read"):
        cfg.link.signing.load()
    (tmp_path / "k").write_text(KEY.secret.hex())
    cfg = parse_config({"link": {"signing": {"key_file": str(tmp_path / "k")}}})
    assert cfg.link.signing.load() == KEY
    assert KEY.secret.hex() not in str(cfg.model_dump())


@pytest.mark.slow
def test_an_emulated_episode_flies_signed_and_the_key_is_nowhere(tmp_path: Path) -> None:
    """``evade fly --start-sim --tlog`` with ``link.signing`` from an environment variable:
    the episodes fly, every frame in both tlogs is signed and verifies, and the key's bytes
    (raw, hex, HEX) are in no file the run wrote, nor in its output."""
    pytest.importorskip("mavsdk.asyncio")
    import json
    import subprocess
    import sys

    from tests.emulated_config import emulated_config

    # K = 5: the signing tap hands frames to MAVSDK from a Python thread, ~0.2 s wall late at
    # worst on this machine, i.e. up to ~1 s of autopilot time; the picture-freshness check
    # (groundstation/freshness.py) then rightly aborts an episode whose ending it cannot tell,
    # and the assertions below accept exactly that abort (K = 2 would avoid it at 2.5x the time)
    config = emulated_config(tmp_path / "c.yaml", speed_factor=5.0,
                             signing={"key_env": "EVADE_TEST_SIGNING_KEY"})  # fmt: skip
    store = tmp_path / "runs" / "s.sqlite"
    env = dict(os.environ, EVADE_TEST_SIGNING_KEY=KEY.secret.hex())
    r = subprocess.run(
        [sys.executable, "-m", "harness.cli", "fly", "--config", str(config),
         "--start-sim", "--episodes", "1", "--store", str(store), "--tlog", "--json",
         "--policy", "fixed-rule", "--tolerate", "1"],
        capture_output=True, text=True, env=env, timeout=500,
    )  # fmt: skip
    assert r.returncode == 0, r.stderr[-3000:]
    s = json.loads(r.stdout)
    # flown to its end, signed. Known (issue 13): through the signing tap the picture arrives
    # in bursts, and groundstation/freshness.py may abort the episode as not tellable near a
    # boundary; it is then stored as ABORT with that reason, never counted wrongly
    assert s["episodes"] == 1, s
    assert s["counted"] == 1 or "cannot be told" in s["not_counted"][0]["reason"], s
    needles = [KEY.secret, KEY.secret.hex().encode(), KEY.secret.hex().upper().encode()]
    for text in (r.stdout, r.stderr):
        assert not any(n in text.encode() for n in needles)
    files = [p for p in tmp_path.rglob("*") if p.is_file()]
    tlogs = [p for p in files if p.suffix == ".tlog"]
    assert len(tlogs) == 2 and any(p.name.startswith("s.sqlite") for p in files)
    for p in files:
        data = p.read_bytes()
        assert not any(n in data for n in needles), p
    for p in tlogs:  # every frame both ways signed with the key, none replayed
        data = p.read_bytes()
        frames, i = [], 0
        while i + 11 < len(data):  # 8-byte time stamp, then one frame (its size by its header)
            size = 12 + data[i + 9] + (13 if data[i + 10] & 1 else 0)
            assert data[i + 8] == 0xFD  # MAVLink 2 only
            frames.append(data[i + 8 : i + 8 + size])
            i += 8 + size
        assert len(frames) > 500
        verifier = Verifier(KEY)
        verifier.timestamp = 0  # checked after the run: the 60 s rule is for live frames
        assert all(is_signed(f) for f in frames)
        assert [f for f in frames if verifier.check(f) is not None] == []
    assert "EVADE_TEST_SIGNING_KEY" in store.with_suffix(".sqlite").read_bytes().decode("latin1")


def test_the_emulator_childs_config_file_never_holds_the_key() -> None:
    cfg = EmulatorConfig(vehicles=1, signing_key=KEY)
    text = cfg.to_json()
    assert KEY.secret.hex() not in text and "signing_key" not in text
    assert EmulatorConfig.from_json(text).signing_key is None  # the child takes it from its env
    assert KEY.secret.hex() not in repr(cfg)


def test_sim_bridge_takes_a_key_from_a_file_or_a_variable(tmp_path: Path, monkeypatch,
                                                          capsys) -> None:  # fmt: skip
    from sim_bridge.__main__ import parse_args

    monkeypatch.setenv("EVADE_TEST_KEY", KEY.secret.hex())
    cfg = parse_args(["--vehicles", "1", "--signing-key-env", "EVADE_TEST_KEY"])
    assert cfg.signing_key == KEY and cfg.params["MAV_SIGN_CFG"] == 2.0
    (tmp_path / "k").write_bytes(KEY.secret)
    cfg = parse_args(["--signing-key-file", str(tmp_path / "k"), "--param", "MAV_SIGN_CFG=0"])
    assert cfg.signing_key == KEY and cfg.params["MAV_SIGN_CFG"] == 0.0
    (tmp_path / "bad").write_text(KEY.secret.hex()[:20])
    with pytest.raises(SystemExit) as exit_:
        parse_args(["--signing-key-file", str(tmp_path / "bad")])
    err = capsys.readouterr().err
    assert exit_.value.code == 2 and len(err.strip().splitlines()) == 1
    assert KEY.secret.hex()[:20] not in err


def test_a_setup_signing_timestamp_beyond_48_bits_is_refused_and_nothing_overflows() -> None:
    """SETUP_SIGNING's initial_timestamp is a uint64 for a 48-bit value: 2**64 - 1 accepted
    would overflow every frame's signature block and silence the link."""
    from sim_bridge.px4emu.signing import LinkSigning

    ls = LinkSigning(None, 1)
    assert ls.setup(KEY.secret, 2**64 - 1, signed=False, from_partner=True) is not None
    assert not ls.active
    assert ls.setup(KEY.secret, 2**48 - 3, signed=False, from_partner=True) is None
    frames = [ls.sign(_hb()) for _ in range(5)]  # at the 48-bit maximum: no overflow
    assert all(is_signed(f) for f in frames)
    assert int.from_bytes(frames[-1][-12:-6], "little") == 2**48 - 1
