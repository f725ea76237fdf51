"""The link router (groundstation/link_router.py): one process between MAVSDK and the vehicles.

* Its TCP endpoint takes the ground station's own socket only: a connection from another
  process is refused and counted.
* MAVSDK's byte stream is cut into whole frames across any TCP segmentation.
* End to end with no flags (``fly`` as ``evade fly --start-sim`` runs it: router on, per-run
  signing): a local forger — the vehicle's own sysid/compid, from other ports, at a high rate
  during the entry and the decisions, to the router's vehicle side, to the emulators' own
  ports and to MAVSDK's endpoint — gets 0 episodes counted wrongly against the emulator's
  ground truth (harness/flight/truth.py), and the run states how many foreign frames were dropped.
* Faults in the router (groundstation/link_faults.py): the bandwidth limit paces the vehicle's
  datagrams in order and drops beyond its queue, counted in the router's own stats; up faults
  act after signing (a duplicate is the signed datagram twice). Asserted on counts, order and
  the router's stats (the pacing itself on a simulated clock: tests/test_link_faults.py).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import socket
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.signing import Signer, SigningKey
from groundstation.link_faults import DirectionFaults, LinkFaults
from groundstation.link_router import stream_frames
from groundstation.router_client import LinkRouter, RouteSpec
from tests.waiting import wait_for


def _frames(n: int) -> list[bytes]:
    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    return [mav.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(mav) for _ in range(n)] + [
        mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav)
    ]


def test_stream_frames_cuts_whole_frames_across_any_segmentation() -> None:
    frames = _frames(5)
    stream = b"\x00junk" + b"".join(frames)
    for cut in (1, 3, 7, 11, 64):  # any TCP segmentation of the same stream
        buf, got = bytearray(), []
        for i in range(0, len(stream), cut):
            buf += stream[i : i + cut]
            got += stream_frames(buf)
        assert got == frames, cut
        assert not buf


@pytest.mark.network
@pytest.mark.process
def test_only_the_ground_stations_own_socket_may_connect() -> None:
    from common.ports import free_port_base

    port = free_port_base()
    router = LinkRouter([RouteSpec("f", f"udpin://127.0.0.1:{port}", 1)])
    router.start()
    try:
        tcp = router.ports["f"]
        # another local process connects first and writes a frame: refused, never routed
        code = (f"import socket,time; s=socket.create_connection(('127.0.0.1',{tcp}),5); "
                f"s.sendall({_frames(1)[0]!r}); time.sleep(0.5)")  # fmt: skip
        subprocess.run([sys.executable, "-c", code], check=True, timeout=60)
        own = socket.create_connection(("127.0.0.1", tcp), timeout=5)
        try:
            for frame in _frames(3):
                own.sendall(frame)
            second = socket.create_connection(("127.0.0.1", tcp), timeout=5)  # ours, but 2nd
            second.settimeout(30)
            assert second.recv(10) == b""  # closed by the router
            second.close()
        finally:
            stats = router.stop()
            own.close()
    finally:
        router.stop()
    f = stats["f"]
    assert f["connections refused (not the ground station's, or a second one)"] == 2
    assert "faults" not in f  # a route without faults: the plain path
    # our frames reached the router (no vehicle partner yet: counted, not sent anywhere)
    assert f["frames to the vehicle before its partner latched (dropped)"] >= 1


@pytest.mark.network
@pytest.mark.process
def test_a_dead_router_is_seen_at_once() -> None:
    from common.ports import free_port_base

    router = LinkRouter([RouteSpec("f", f"udpin://127.0.0.1:{free_port_base()}", 1)])
    router.start()

    async def main() -> str:
        watch = asyncio.get_running_loop().create_task(router.watch())
        assert router.proc is not None
        # started by common.processes.spawn: a process group of its own (a stop reaches it all)
        assert os.getpgid(router.proc.pid) == router.proc.pid != os.getpgid(0)
        router.proc.kill()
        return await asyncio.wait_for(watch, 60)

    try:
        reason = asyncio.run(main())
    finally:
        router.stop()
    assert reason.startswith("the link router died (exit status -9)")


@pytest.mark.network
@pytest.mark.process
@pytest.mark.slow
def test_a_forger_gets_no_episode_counted_wrongly_with_no_flags(tmp_path) -> None:
    pytest.importorskip("mavsdk.asyncio")
    from common.geodesy import GeoOrigin
    from common.ports import BLOCK_API_BIND, free_port_base
    from groundstation.episode_types import Phase, Transition
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.flight.result import summary
    from harness.flight.truth import judge, tracks
    from harness.runs.store import RunStore
    from sim_bridge.px4emu.state_log import ENV
    from tests.emulated_config import emulated_evade_config

    base = free_port_base()
    cfg = emulated_evade_config(base, speed_factor=10.0, connect_timeout=30.0)
    assert cfg.link.router and cfg.link.signing is None and not cfg.link.tlog  # no flags
    o, s = cfg.link.origin, cfg.scenario
    lat, lon, alt = GeoOrigin(o.lat, o.lon, o.alt).to_global(s.goal_f_x, s.goal_f_y, s.height)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)  # the vehicle's own identity
    forged = [mav.global_position_int_encode(10_000_000 + i, round(lat * 1e7), round(lon * 1e7),
                                             round(alt * 1000), round(s.height * 1000), 0, 0, 0,
                                             0).pack(mav) for i in range(40)]  # fmt: skip
    forged.append(mav.heartbeat_encode(1, 12, 0, 0, 4, 3).pack(mav))
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)  # "the ground station"
    disarm = gcs.command_long_encode(1, 1, 400, 0, 0, 21196, 0, 0, 0, 0, 0).pack(gcs)
    forger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    forger.bind(("127.0.0.1", 0))
    sent = {"n": 0}

    def log(tr: Transition) -> None:
        if tr.phase not in (Phase.OFFBOARD, Phase.DECIDE):
            return
        for frame in forged:  # to the vehicle side: the router's f port (f's udpin://)
            forger.sendto(frame, ("127.0.0.1", base))
        for i in (0, 1):  # to the emulators' own API ports: unsigned commands
            forger.sendto(disarm, ("127.0.0.1", base + BLOCK_API_BIND + i))
        sent["n"] += len(forged) + 2

    truth = tmp_path / "truth"
    os.environ[ENV] = str(truth)
    try:
        with RunStore(tmp_path / "s.sqlite") as store:
            res = asyncio.run(asyncio.wait_for(fly(
                cfg, policy="fixed-rule", episodes=4, store=store, log=log,
                autopilots=lambda run_dir: emulated_vehicles(cfg, run_dir=run_dir, sign=True),
            ), 900))  # fmt: skip
    finally:
        os.environ.pop(ENV, None)
        forger.close()
    f, e = tracks(truth)
    verdicts = judge(res.episodes, f, e, cfg.scenario_tuple(),
                     entry_tolerance=cfg.link.entry_tolerance)  # fmt: skip
    assert sent["n"] > 0
    assert len(verdicts) == 4
    assert [v for v in verdicts if v.wrong is not None] == []  # 0 counted wrongly
    assert sum(v.counted for v in verdicts) >= 1
    for v in verdicts:
        if not v.counted:
            assert v.reason, v  # aborted with its reason, never counted
    summ = summary(res)
    assert summ["autopilot"]["signing"] is True  # --start-sim's per-run key
    rf = summ["router"]["f"]
    assert rf["dropped"]["datagrams from an address other than the partner"] >= sent["n"] // 2
    assert rf["relatches"] == 0 and rf["signing"]


# -- faults in the router -------------------------------------------------------------------------


def _heartbeats(marks: list[int]) -> list[bytes]:
    """The vehicle's (sysid 1, component 1) HEARTBEATs, ``custom_mode`` = each mark."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return [mav.heartbeat_encode(1, 12, 0, m, 4, 3).pack(mav) for m in marks]


def _mark(frame: bytes) -> int:
    """A MAVLink 2 HEARTBEAT's ``custom_mode`` (the payload's first 4 bytes)."""
    return int.from_bytes(frame[10:14], "little")


class _Station:
    """The ground station's end of a route: its own TCP connection to the router."""

    def __init__(self, port: int) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port), timeout=5)
        self.sock.settimeout(0.05)
        self.buf = bytearray()
        self.frames: list[bytes] = []

    def read(self, n: int) -> list[bytes] | None:
        """What has come so far, once there are at least ``n`` frames (else None)."""
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            data = b""
        if data:
            self.buf += data
            got = stream_frames(self.buf)
            self.frames += got
        return self.frames if len(self.frames) >= n else None

    def close(self) -> None:
        self.sock.close()


def _vehicle() -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    return sock


@pytest.mark.network
@pytest.mark.process
def test_the_rate_limit_paces_the_vehicles_datagrams_in_order() -> None:
    from common.ports import free_port_base

    port, n, k = free_port_base(), 10, 2.0
    frames = _heartbeats(list(range(n)))
    tx = 0.1  # autopilot s of channel time a datagram: 0.05 wall s at K = 2
    rate = len(frames[0]) * 8 / tx
    faults = LinkFaults(down=DirectionFaults(rate_bps=rate), seed=1)
    spec = RouteSpec("f", f"udpin://127.0.0.1:{port}", 1, faults=faults, speed_factor=k)
    router = LinkRouter([spec])
    router.start()
    vehicle = _vehicle()
    try:
        gs = _Station(router.ports["f"])  # connected before the vehicle's first datagram
        for frame in frames:  # one burst: the channel takes them one after the other
            vehicle.sendto(frame, ("127.0.0.1", port))
        got = wait_for(lambda: gs.read(n), 60, f"{n} heartbeats through the rate limit")
        gs.close()
    finally:
        stats = router.stop()
        vehicle.close()
    assert [_mark(f) for f in got] == list(range(n))  # all of them, in order
    f = stats["f"]
    assert f["frames to MAVSDK"] == n
    down = f["faults"]["down"]
    assert down["received"] == down["sent"] == n
    assert down["overflow"] == down["lost"] == down["unsent"] == 0
    assert down["queued"] >= 1  # a burst: they waited for the channel
    assert len(frames[0]) < down["queued_max_bytes"] <= n * len(frames[0])
    assert f["faults"]["up"] is None and f["faults"]["speed_factor"] == k
    assert f["faults"]["spec"] == f"up none; down rate={rate:g}bps"
    # how long the channel holds each datagram is asserted on a simulated clock
    # (tests/test_link_faults.py); wall-clock timing here would be a bench number


@pytest.mark.network
@pytest.mark.process
def test_the_rate_limit_drops_beyond_its_queue_and_counts_it() -> None:
    from common.ports import free_port_base

    port, n, k = free_port_base(), 10, 2.0
    frames = _heartbeats(list(range(n)))
    tx = 0.5  # autopilot s a datagram (0.25 wall s); a queue of 1.5 autopilot s holds 3
    faults = LinkFaults(down=DirectionFaults(rate_bps=len(frames[0]) * 8 / tx, queue_s=3 * tx))
    spec = RouteSpec("f", f"udpin://127.0.0.1:{port}", 1, faults=faults, speed_factor=k)
    router = LinkRouter([spec])
    router.start()
    vehicle = _vehicle()
    try:
        gs = _Station(router.ports["f"])
        for frame in frames:  # a burst far quicker than the channel
            vehicle.sendto(frame, ("127.0.0.1", port))
        wait_for(lambda: gs.read(3), 60, "the first 3 heartbeats (the queue's worth)")
        # the queue has drained: a last heartbeat goes through, and every one is accounted for
        vehicle.sendto(_heartbeats([99])[0], ("127.0.0.1", port))
        got = wait_for(lambda: (fr := gs.read(1)) and _mark(fr[-1]) == 99 and fr, 60, "the last")
        gs.close()
    finally:
        stats = router.stop()
        vehicle.close()
    marks = [_mark(f) for f in got]
    assert marks[:3] == [0, 1, 2] and marks[-1] == 99
    assert marks == sorted(marks)  # FIFO: order kept
    down = stats["f"]["faults"]["down"]
    assert down["received"] == n + 1 and down["sent"] == len(got) == stats["f"]["frames to MAVSDK"]
    assert down["overflow"] == n + 1 - len(got) >= 1
    assert down["unsent"] == 0


@pytest.mark.network
@pytest.mark.process
def test_up_faults_act_on_the_wire_after_signing() -> None:
    from common.ports import free_port_base

    port, m = free_port_base(), 5
    key = SigningKey(os.urandom(32), "test")
    faults = LinkFaults(up=DirectionFaults(dup=1.0, delay=0.02), seed=3)
    router = LinkRouter([RouteSpec("f", f"udpin://127.0.0.1:{port}", 1, key=key, faults=faults)])
    router.start()
    vehicle = _vehicle()
    vehicle.settimeout(0.05)
    signer = Signer(key, link_id=1)
    got: list[bytes] = []

    def heard() -> bool:  # the vehicle's signed HEARTBEAT, until the station has one
        signed = signer.sign(_heartbeats([7])[0])
        assert signed is not None
        vehicle.sendto(signed, ("127.0.0.1", port))
        return gs.read(1) is not None

    def received() -> bool:
        with contextlib.suppress(TimeoutError):
            got.append(vehicle.recv(65535))
        return len(got) >= 2 * m

    try:
        gs = _Station(router.ports["f"])
        wait_for(heard, 60, "the vehicle's heartbeat at the station (partner latched)", 0.1)
        for frame in _frames(m - 1):  # m frames, as MAVSDK would send them
            gs.sock.sendall(frame)
        wait_for(received, 60, f"{2 * m} datagrams at the vehicle")
        gs.close()
    finally:
        stats = router.stop()
        vehicle.close()
    assert len(got) == 2 * m
    for first, copy in zip(got[::2], got[1::2], strict=True):
        assert first == copy  # the signed datagram twice: the copy is the wire's, not re-signed
        assert first[2] & 1 and len(first) == 12 + first[1] + 13  # one signed frame a datagram
    assert len({g[-6:] for g in got}) == m  # m signing timestamps
    up = stats["f"]["faults"]["up"]
    assert up["received"] == up["duplicated"] == up["delayed"] == m and up["sent"] == 2 * m
    assert stats["f"]["faults"]["down"] is None
    assert stats["f"]["frames to the vehicle"] == 2 * m
