"""The ground station trusts only its vehicle (issue 13, item 4).

* The partner latch (:class:`groundstation.trust.PartnerFilter`): CRC-checked frames, the first
  valid frame of the expected autopilot fixes the address, everything else is dropped, a
  re-latch only after silence and a fresh HEARTBEAT.
* Impossible states and reboots (:class:`groundstation.trust.StateCheck`) under jitter, loss and
  reordering at several speed factors K.
* Entry tolerance and the ABORT ending with the reason.
* End to end: forged GLOBAL_POSITION_INT "from sysid 1", sent from another local port to the
  ground station's port during an emulated run, changes no episode, is never given to MAVSDK
  (not in the tlog), and none of the ground station's bytes reach the forger.
"""

from __future__ import annotations

import asyncio
import random
import socket
from collections.abc import Iterator
from types import SimpleNamespace

import pytest

from agent.episode import EpisodeStats
from agent.mdp import Ending
from common.types import VehicleState
from groundstation.episode_types import (
    EntryError,
    LinkLostError,
    Phase,
    StationSettings,
    Transition,
    WireEpisode,
)
from groundstation.link_types import ImplausibleStateError, LinkError
from groundstation.station import GroundStation
from groundstation.trust import Frame, PartnerFilter, StateCheck, check_frame, decode
from tests.load_aborts import is_load_abort, without_go_arounds

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

common = pytest.importorskip("pymavlink.dialects.v20.common")

PHASES = [Phase.MISSION_LOITER, Phase.OFFBOARD, Phase.DECIDE, Phase.END, Phase.RETURN]
A, B, C = ("127.0.0.1", 40001), ("127.0.0.1", 40002), ("127.0.0.1", 40003)


def _mav(sysid: int = 1, compid: int = 1) -> common.MAVLink:
    return common.MAVLink(None, srcSystem=sysid, srcComponent=compid)


def _heartbeat(sysid: int = 1, compid: int = 1) -> bytes:
    mav = _mav(sysid, compid)
    return mav.heartbeat_encode(1, 12, 0, 0, 4).pack(mav)


def _position(sysid: int = 1, t_ms: int = 1000, lat: int = 473_977_420) -> bytes:
    mav = _mav(sysid)
    return mav.global_position_int_encode(t_ms, lat, 85_455_940, 588_000, 100_000, 1500, 0, 0,
                                          9000).pack(mav)  # fmt: skip


# -- frames and the partner latch -----------------------------------------------------------------


def test_frames_are_crc_checked() -> None:
    hb = _heartbeat()
    fr = check_frame(hb)
    assert isinstance(fr, Frame) and (fr.sysid, fr.compid, fr.msgid) == (1, 1, 0)
    signed = _mav()
    signed.signing.secret_key, signed.signing.sign_outgoing = bytes(32), True
    assert isinstance(check_frame(signed.heartbeat_encode(1, 12, 0, 0, 4).pack(signed)), Frame)
    from pymavlink.dialects.v10 import common as common1

    v1 = common1.MAVLink(None, srcSystem=3, srcComponent=1)
    fr1 = check_frame(v1.heartbeat_encode(1, 12, 0, 0, 4).pack(v1))
    assert isinstance(fr1, Frame) and (fr1.sysid, fr1.msgid) == (3, 0)
    bad = bytearray(hb)
    bad[12] ^= 0xFF
    assert check_frame(bytes(bad)) == "bad CRC"
    assert check_frame(hb[:-1]) == "truncated"
    # the 8-byte datagram of issue 13's hijack: an unknown id, its CRC not checkable here
    hijack = check_frame(b"\xfe\x00\x00\x01\x01\xf0\x00\x00")
    assert isinstance(hijack, Frame) and not hijack.checked
    got = decode(check_frame(_position(t_ms=2500)))  # type: ignore[arg-type]
    assert got is not None and got[0] == "position" and got[1][0] == 2.5
    assert abs(got[1][1] - 47.397742) < 1e-9 and got[1][4] == 15.0


def test_the_first_valid_autopilot_frame_latches_the_partner() -> None:
    f = PartnerFilter(sysid=1, silence=3.0, clock=lambda: 0.0)
    assert f.accept(b"\xfe\x00\x00\x01\x01\xf0\x00\x00", A) == []  # garbage does not latch
    assert f.accept(_heartbeat(sysid=2), A) == []  # nor another system
    assert f.accept(_heartbeat(sysid=1, compid=154), A) == []  # nor a gimbal of ours
    assert f.destination() is None  # so nothing is sent anywhere yet
    assert [fr.msgid for fr in f.accept(_heartbeat(), B)] == [0]
    assert f.destination() == B
    assert f.accept(_position(), A) == []  # forged "sysid 1" from another port: dropped
    assert f.accept(_heartbeat(), C) == []
    assert f.destination() == B
    assert f.dropped["datagrams from an address other than the partner"] == 2
    # on the partner's address: only its autopilot's valid frames pass
    bad = bytearray(_position())
    bad[-3] ^= 1
    batch = _position(sysid=77) + _heartbeat(compid=100) + bytes(bad) + _position()
    assert [(fr.sysid, fr.compid, fr.msgid) for fr in f.accept(batch, B)] == [(1, 1, 33)]
    assert f.dropped["frames of sysid 77 (not 1)"] == 1
    assert f.dropped["frames of component 100 (not the autopilot)"] == 1
    assert f.dropped["frames with bad CRC"] == 1
    unknown = b"\xfe\x00\x00\x01\x01\xf0\x00\x00"  # from the partner: MAVSDK's to check
    assert [fr.msgid for fr in f.accept(unknown, B)] == [240] and f.unchecked == 1
    assert f.accept(unknown, A) == []


def test_a_re_latch_needs_silence_and_a_heartbeat_from_the_new_address() -> None:
    now = [0.0]
    f = PartnerFilter(sysid=1, silence=3.0, clock=lambda: now[0])
    f.accept(_heartbeat(), B)
    now[0] = 2.9
    assert f.accept(_heartbeat(), C) == []  # the partner spoke 2.9 s ago: no
    f.accept(_position(), B)
    now[0] = 6.0
    assert f.accept(_position(), C) == []  # silent 3.1 s, but no heartbeat: no
    assert f.accept(_heartbeat(sysid=9), C) == []  # a heartbeat of another system: no
    assert [fr.msgid for fr in f.accept(_heartbeat(), C)] == [0]  # restarted on a new port
    assert f.destination() == C and f.relatches == 1
    assert f.accept(_position(), B) == []  # the old address is now a stranger
    fixed = PartnerFilter(sysid=1, fixed=B, clock=lambda: now[0])  # udpout: the URL's address
    now[0] = 100.0
    assert fixed.accept(_heartbeat(), C) == [] and fixed.destination() == B


def test_without_an_expected_sysid_the_first_autopilot_is_kept() -> None:
    f = PartnerFilter(sysid=None)
    assert len(f.accept(_heartbeat(sysid=5), A)) == 1
    assert f.sysid == 5 and f.accept(_heartbeat(sysid=6), A) == []


# -- impossible states and reboots -----------------------------------------------------------------


def _arrivals(times: list[float], k: float, rng: random.Random, jitter: tuple[float, float],
              loss: float = 0.0, reorder: float = 0.0) -> list[float]:  # fmt: skip
    """Autopilot times in arrival order after wall delays ``jitter`` (s), loss and swaps."""
    kept = [t for t in times if rng.random() >= loss]
    arrive = sorted(kept, key=lambda t: t / k + rng.uniform(*jitter))
    for i in range(len(arrive) - 1):
        if rng.random() < reorder:
            arrive[i], arrive[i + 1] = arrive[i + 1], arrive[i]
    return arrive


@pytest.mark.parametrize("k", [1.0, 5.0, 25.0, 100.0])
def test_jitter_loss_and_reordering_are_no_reboot_and_no_jump(k: float) -> None:
    rng = random.Random(int(k))
    check = StateCheck(max_airspeed=20.0, speed_factor=k)
    times = [0.1 * i for i in range(20, 6000)]  # 2 .. 600 s of ATTITUDE at 10 Hz
    for t in _arrivals(times, k, rng, (0.010, 0.070), loss=0.2, reorder=0.05):
        check.clock(t)
        check.position(t, 18.0 * t, 5.0 * t, 100.0)  # 18.7 m/s, 2 m noise-free
        check.speed(ground=18.7, air=17.0)
    assert check.reboots == 0 and check.violation is None


@pytest.mark.parametrize("k", [1.0, 25.0, 100.0])
def test_a_reboot_is_seen_once_under_jitter_and_reordering(k: float) -> None:
    rng = random.Random(7)
    check = StateCheck(speed_factor=k)
    before = [0.1 * i for i in range(10, 3000)]
    after = [0.05 + 0.1 * i for i in range(0, 300)]  # the clock restarts near zero
    for t in _arrivals(before, k, rng, (0.010, 0.070), reorder=0.05):
        check.clock(t)
    epoch = check.epoch
    for t in _arrivals(after, k, rng, (0.010, 0.070), reorder=0.05):
        check.clock(t)
    assert check.reboots == 1 and check.violation is None and check.epoch == epoch + 1


def test_one_stray_sample_near_zero_is_no_reboot() -> None:
    check = StateCheck(speed_factor=25.0)
    for t in (100.0, 100.1, 0.2, 100.2, 100.3):  # a lone corrupted / ancient sample
        check.clock(t)
    assert check.reboots == 0 and check.violation is None


def test_the_clock_going_back_far_from_zero_is_impossible() -> None:
    check = StateCheck(speed_factor=5.0)  # tolerance 3.5 s
    for t in (500.0, 500.1, 400.0, 400.1):
        check.clock(t)
    assert check.reboots == 0
    reason = check.take_violation()
    assert reason is not None and "went back from 500.1 s to 400.1 s" in reason
    check.clock(400.2)  # the new clock is followed: one violation, not one per sample
    assert check.violation is None


def test_position_height_and_speed_jumps_are_impossible() -> None:
    check = StateCheck(max_airspeed=20.0)
    check.position(10.0, 0.0, 0.0, 100.0)
    check.position(11.0, 20.0, 0.0, 100.0)
    check.position(10.5, 10.0, 0.0, 100.0)  # reordered older sample: ignored
    check.position(31.0, 420.0, 0.0, 100.0)  # 20 s lost: 400 m is possible
    assert check.violation is None
    check.position(31.1, 2420.0, 0.0, 100.0)  # 2 km in 0.1 s
    reason = check.take_violation()
    assert reason is not None and "position jumped 2000 m in 0.10 s" in reason
    check.position(31.2, 2422.0, 0.0, 300.0)
    assert "height jumped 200 m" in (check.take_violation() or "")
    check.speed(ground=55.0, air=30.0)
    assert check.violation is None
    check.speed(ground=70.0)
    assert "ground speed 70 m/s" in (check.take_violation() or "")
    check.speed(air=float("inf"))  # not finite: not a measurement
    assert check.violation is None


# -- the episode ends ABORT, not counted, with the reason ----------------------------------------


class _Stream:
    error: BaseException | None = None
    link = SimpleNamespace(where=lambda: "vehicle f")

    async def stop(self) -> None:
        return None


def _station(tolerance: float = 30.0) -> GroundStation:
    gs = GroundStation.__new__(GroundStation)
    gs.settings = StationSettings(entry_tolerance=tolerance)
    gs.transitions, gs.log, gs._episode, gs._reboots = [], None, None, {}
    gs.observer, gs.agent = None, None
    gs.stream_f = gs.stream_e = _Stream()  # type: ignore[assignment]

    def link(name: str, x: float, y: float) -> SimpleNamespace:
        return SimpleNamespace(
            settings=SimpleNamespace(name=name), tel=SimpleNamespace(time=1.0),
            state=lambda: VehicleState(x, y, 100.0, 15.0, 0.0, 1.0), reboots=0,
            check=StateCheck(), silent_for=lambda: 0.0, where=lambda: f"vehicle {name}",
            raise_failure=lambda: None,
        )  # fmt: skip

    gs.f, gs.e = link("f", 200.0, 20.0), link("e", 260.0, 600.0)  # type: ignore[assignment]
    gs._drawn = {id(gs.f): (200.0, 30.0), id(gs.e): (215.0, 600.0)}
    return gs


def test_an_entry_beyond_the_tolerance_is_not_counted() -> None:
    gs = _station(tolerance=30.0)
    assert gs.entry_offsets() == {"f": 10.0, "e": 45.0}
    with pytest.raises(EntryError, match=r"^e entered 45 m from the drawn entry"):
        gs._check_entry()
    _station(tolerance=50.0)._check_entry()  # within: no error
    assert issubclass(EntryError, LinkError) and not issubclass(EntryError, LinkLostError)

    async def fly(agent: object, ep: WireEpisode) -> None:
        gs._check_entry()

    gs._fly = fly  # type: ignore[method-assign]
    ep = asyncio.run(gs.run_episode(None))  # type: ignore[arg-type]
    assert ep.stats.ending is Ending.ABORT and isinstance(ep.stats, EpisodeStats)
    assert ep.transitions[-1].phase is Phase.ABORT
    assert "e entered 45 m from the drawn entry" in ep.transitions[-1].detail


def test_an_impossible_state_aborts_the_episode_with_its_reason() -> None:
    gs = _station()
    gs.e.check.speed(ground=500.0)

    async def fly(agent: object, ep: WireEpisode) -> None:
        gs._check_links()

    gs._fly = fly  # type: ignore[method-assign]
    ep = asyncio.run(gs.run_episode(None))  # type: ignore[arg-type]
    assert ep.stats.ending is Ending.ABORT  # not LINK_LOST, not counted
    assert "vehicle e: impossible state: ground speed 500 m/s" in ep.transitions[-1].detail
    assert issubclass(ImplausibleStateError, LinkError)
    gs._check_links()  # reported once


def test_a_position_step_during_setup_is_the_baseline_and_one_after_it_aborts() -> None:
    """From the arming to the loiter circles PX4's estimator may step (a failed catapult launch
    retried on the rail: EKF2 resets to GPS 7 s later, after the takeoff wait): logged, not
    raised, and the picture at the end of setup is the baseline. A step after setup is raised."""
    gs = _station()
    gs.s = SimpleNamespace(height=100.0, loiter_radius=80.0)

    async def nothing(*args: object) -> None:
        return None

    for link in gs.links:
        link.set_rates = link.wait_telemetry = link.upload_loiter = nothing
    gs._loiter_of = lambda link: (0.0, 0.0)  # type: ignore[method-assign]
    check = gs.f.check
    check.position(1.0, 0.0, 0.0, 100.0)

    async def launch_all() -> None:  # the takeoff done; PX4's estimate then steps 206 m
        check.position(2.1, 206.0, 0.0, 100.0)
        gs._check_links()

    async def to_loiter() -> None:
        gs._check_links()  # the return to the circles samples the links too
        check.position(3.0, 210.0, 0.0, 100.0)

    gs._launch_all, gs.return_to_loiter = launch_all, to_loiter  # type: ignore[method-assign]
    asyncio.run(gs.setup())  # no ImplausibleStateError
    assert check.violation is None and not gs._launching
    check.position(4.1, 416.0, 0.0, 100.0)  # in an episode: the same step is impossible
    with pytest.raises(ImplausibleStateError, match="position jumped 206 m"):
        gs._check_links()


def test_a_failed_setpoint_stream_or_telemetry_task_aborts_the_episode_with_its_cause() -> None:
    """Errors are routed, never dropped: the station raises them at its next wait."""
    gs = _station()
    gs.stream_f = _Stream()  # type: ignore[assignment]
    gs.stream_f.error = OSError("sendto failed")

    async def fly(agent: object, ep: WireEpisode) -> None:
        gs._check_links()

    gs._fly = fly  # type: ignore[method-assign]
    ep = asyncio.run(gs.run_episode(None))  # type: ignore[arg-type]
    assert ep.stats.ending is Ending.LINK_LOST
    assert "setpoint stream failed: OSError: sendto failed" in ep.transitions[-1].detail

    gs = _station()
    boom = LinkError("vehicle e: telemetry e_position failed: RuntimeError: gone")

    def raise_failure() -> None:
        raise boom

    gs.e.raise_failure = raise_failure  # type: ignore[attr-defined]
    gs._fly = fly  # type: ignore[method-assign]
    ep = asyncio.run(gs.run_episode(None))  # type: ignore[arg-type]
    assert not ep.stats.ending.counted
    assert "telemetry e_position failed" in ep.transitions[-1].detail


# -- end to end: forged telemetry from another local port ----------------------------------------


@pytest.fixture()
def forger() -> Iterator[socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    yield sock
    sock.close()


# Marks the forged frames in the tlog: a heading no autopilot sends (PX4 and the emulator send
# 0..35999 cdeg, UINT16_MAX when unknown). The first marker, 4242, is a real heading (42.42 deg):
# a loaded run's long loiters crossed it and the check failed on a genuine frame (CI, stop 35).
FORGED_HDG = 54321


def test_forged_telemetry_from_another_port_changes_nothing(
    tmp_path, forger: socket.socket, caplog: pytest.LogCaptureFixture
) -> None:
    pytest.importorskip("mavsdk.asyncio")
    from common.geodesy import GeoOrigin
    from common.ports import free_port_base
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.runs.store import RunStore
    from tests.emulated_config import emulated_evade_config

    base = free_port_base()  # the forger sends to f's port
    cfg = emulated_evade_config(
        base,
        speed_factor=10.0,
        connect_timeout=20.0,
        tlog=True,  # the link router records what MAVSDK was given
        # The filter re-latches a partner silent for link_timeout (a restarted PX4, as PX4
        # itself does): on a starved machine the emulator went quiet for 3 s and the forger's
        # heartbeats took over (a run on a loaded machine). That is the documented restart
        # rule, tested in its own test; here the partner never goes quiet that long.
        link_timeout=30.0,
    )
    o, s = cfg.link.origin, cfg.scenario
    lat, lon, alt = GeoOrigin(o.lat, o.lon, o.alt).to_global(s.goal_f_x, s.goal_f_y, s.height)
    mav = _mav(sysid=1)
    forged = [mav.global_position_int_encode(10_000_000 + i, round(lat * 1e7), round(lon * 1e7),
                                             round(alt * 1000), round(s.height * 1000), 0, 0, 0,
                                             FORGED_HDG).pack(mav) for i in range(47)]  # fmt: skip
    sent = {"n": 0}

    def log(tr: Transition) -> None:
        if tr.phase in (Phase.OFFBOARD, Phase.DECIDE):  # during entry and decisions
            for frame in forged:
                forger.sendto(frame, ("127.0.0.1", base))
                forger.sendto(_heartbeat(), ("127.0.0.1", base))
            sent["n"] += 2 * len(forged)

    caplog.set_level("WARNING", logger="evade.trust")
    with emulated_vehicles(cfg), RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(
            asyncio.wait_for(fly(cfg, policy="fixed-rule", episodes=3, store=store, log=log), 300)
        )
    assert res.status == "done"
    for ep in res.episodes:  # every episode flown as without the forger
        if is_load_abort(ep.stats.ending.name, ep.transitions[-1].detail):
            continue  # the ground station fell behind (a loaded machine): not counted
        assert [t.phase for t in without_go_arounds(ep.transitions)] == PHASES, ep.transitions
        assert ep.stats.ending.name in ("GOAL", "COLLISION", "ATTACK", "OUT", "TIMEOUT")
        assert not (ep.stats.ending is Ending.GOAL and ep.stats.steps <= 3)  # the forged goal
    phases = [t.phase for ep in res.episodes for t in ep.transitions]
    both = sum(ph in (Phase.OFFBOARD, Phase.DECIDE) for ph in phases)
    assert sent["n"] == both * 2 * len(forged) and both >= 2 * len(res.episodes) - 1
    assert res.router is not None and res.router["f"]["relatches"] == 0  # never went quiet
    # MAVSDK was never given a forged frame: the tlog holds what it was given
    mavutil = pytest.importorskip("pymavlink.mavutil")
    tlog = mavutil.mavlink_connection(str(res.run_dir / "f.tlog"))
    positions = 0
    while (m := tlog.recv_match(type="GLOBAL_POSITION_INT")) is not None:
        positions += 1
        assert m.hdg != FORGED_HDG
    assert positions > 50
    # the drops were counted by the router (every forged datagram came from another port)
    dropped = res.router["f"]["dropped"]["datagrams from an address other than the partner"]
    assert dropped == sent["n"]
    # and not one byte of setpoints, commands or heartbeats went to the forger
    forger.setblocking(False)
    got = 0
    for _ in range(10_000):
        try:
            got += len(forger.recv(65535))
        except BlockingIOError:
            break
    assert got == 0
