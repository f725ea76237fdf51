"""The link router (groundstation/link_router.py): one process between MAVSDK and the vehicles.

* Its TCP endpoint takes the ground station's own socket only: a connection from another
  process is refused and counted.
* MAVSDK's byte stream is cut into whole frames across any TCP segmentation.
* End to end with no flags (``fly`` as ``evade fly --start-sim`` runs it: router on, per-run
  signing): a local forger — the vehicle's own sysid/compid, from other ports, at a high rate
  during the entry and the decisions, to the router's vehicle side, to the emulators' own
  ports and to MAVSDK's endpoint — gets 0 episodes counted wrongly against the emulator's
  ground truth (harness/flight/truth.py), and the run states how many foreign frames were dropped.
"""

from __future__ import annotations

import asyncio
import os
import socket
import subprocess
import sys

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.link_router import stream_frames
from groundstation.router_client import LinkRouter, RouteSpec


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
    from groundstation.station import Phase, Transition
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
