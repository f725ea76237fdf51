"""Faults as a feature (issue 13, item 5): the seeded fault proxy, its configuration, the
picture-age check of the ground station and the truth an emulated run is judged against.

* Each fault kind on a simulated clock (no sockets, no sleeping): exact counts and order for a
  fixed seed, the same on every run, different for another seed.
* The proxy on real sockets (127.0.0.1): what it says it sent is what arrives, both ways.
* ``--faults`` / ``link.faults``: bad values are one line and exit 2.
* An emulated fly run through the proxy with loss, jitter and reordering: every episode is
  counted rightly (judged against the emulator's own state log) or aborted with a reason.
"""

from __future__ import annotations

import asyncio
import heapq
import itertools
import os
import random
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from agent.mdp import Scenario
from common.types import VehicleState
from groundstation.freshness import Freshness, StalePictureError
from harness.config.faults import (
    REORDER_HOLD_MAX,
    DirectionFaults,
    FaultsConfig,
    FaultSpecError,
    merge_spec,
    parse_spec,
)
from harness.flight.fault_proxy import FaultProxy, ProxyRunner, _Direction

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

# -- each fault on a simulated clock ----------------------------------------------------------


class FakeLoop:
    """``time()`` and ``call_later`` on a simulated clock, run in time order."""

    def __init__(self) -> None:
        self.now = 0.0
        self._q: list[tuple[float, int, object, tuple]] = []
        self._n = 0

    def time(self) -> float:
        return self.now

    def call_later(self, delay: float, cb, *args) -> None:
        self._n += 1
        heapq.heappush(self._q, (self.now + delay, self._n, cb, args))

    def run_until(self, t: float) -> None:
        while self._q and self._q[0][0] <= t:
            when, _, cb, args = heapq.heappop(self._q)
            self.now = when
            cb(*args)  # type: ignore[operator]
        self.now = max(self.now, t)


def through(spec: str, n: int = 2000, seed: int = 7, spacing: float = 0.001,
            direction: str = "down") -> tuple[list[int], _Direction]:  # fmt: skip
    """Push datagrams 0..n-1 ``spacing`` s apart through one direction; what came out."""
    loop = FakeLoop()
    out: list[int] = []
    faults = getattr(merge_spec(FaultsConfig(), spec), direction)
    proxy = FaultProxy("f", ("127.0.0.1", 0), ("127.0.0.1", 0), FaultsConfig(), seed)
    d = _Direction(faults, proxy.rng(direction), loop,  # type: ignore[arg-type]
                   lambda b: out.append(int.from_bytes(b, "big")), t0=0.0)  # fmt: skip
    for i in range(n):
        loop.run_until((i + 0.5) * spacing)  # mid-step: no datagram on a boundary
        d.push(i.to_bytes(4, "big"))
    loop.run_until(n * spacing + 20.0)
    return out, d


def test_no_faults_pass_everything_in_order() -> None:
    out, d = through("loss=0")
    assert out == list(range(2000)) and d.stats.sent == 2000 and d.stats.lost == 0


def test_loss_drops_the_drawn_share_exactly_and_reproducibly() -> None:
    out, d = through("loss=0.2")
    assert d.stats.lost == 2000 - len(out)
    assert 340 <= d.stats.lost <= 460  # 20 % of 2000 ± 3 σ
    assert out == sorted(out) and len(set(out)) == len(out)  # nothing else changed
    again, _ = through("loss=0.2")
    assert again == out  # same seed: the same datagrams lost
    other, _ = through("loss=0.2", seed=8)
    assert other != out
    # the fate of the n-th datagram is its draw: recomputed from the same stream
    rng = FaultProxy("f", ("h", 0), ("h", 0), FaultsConfig(), 7).rng("down")
    draws = [[rng.random() for _ in range(4)] for _ in range(2000)]
    kept = [i for i in range(2000) if draws[i][0] >= 0.2]
    assert kept == out


def test_duplication_sends_the_copy_right_behind() -> None:
    out, d = through("dup=5%")
    assert len(out) == 2000 + d.stats.duplicated and 60 <= d.stats.duplicated <= 140
    twice = [i for i in range(2000) if out.count(i) == 2]
    assert len(twice) == d.stats.duplicated
    for i in twice:
        k = out.index(i)
        assert out[k + 1] == i


def test_reorder_swaps_a_datagram_with_its_successor() -> None:
    out, d = through("reorder=5%")
    assert sorted(out) == list(range(2000)) and 60 <= d.stats.reordered <= 140
    late, top = [], -1
    for x in out:  # a held datagram comes out after a later one: its successor
        if x < top:
            late.append(x)
        top = max(top, x)
    assert len(late) == d.stats.reordered
    pos = {v: k for k, v in enumerate(out)}
    held = set(late)
    for x in late:  # ... right behind the first datagram after it that was not held
        nxt = next(j for j in range(x + 1, 2000) if j not in held)
        assert pos[x] > pos[nxt] and pos[x] - pos[nxt] <= sum(1 for j in held if x >= j > nxt - 10)


def test_reorder_with_nothing_following_is_released_after_the_hold() -> None:
    out, d = through("reorder=100%", n=1, spacing=1.0)
    assert out == [0] and d.stats.reordered == 1  # released after REORDER_HOLD_MAX
    assert REORDER_HOLD_MAX < 1.0


def test_delay_keeps_order_jitter_reorders_within_its_span() -> None:
    out, d = through("delay=50ms", spacing=0.001)
    assert out == list(range(2000)) and d.stats.delayed == 2000
    out, d = through("jitter=40ms", spacing=0.001)
    assert sorted(out) == list(range(2000))
    inversions = sum(b < a for a, b in itertools.pairwise(out))
    assert inversions > 100  # 1 ms apart, up to 40 ms of jitter: they overtake each other
    pos = {v: k for k, v in enumerate(out)}
    assert max(abs(pos[i] - i) for i in range(2000)) <= 45  # but never by more than 40 ms
    slow, _ = through("jitter=40ms", spacing=0.1)
    assert slow == list(range(2000))  # 100 ms apart: 40 ms of jitter cannot reorder


def test_cut_drops_everything_for_its_duration_then_repeats() -> None:
    out, d = through("cut=0.5s@0.3s", n=2000, spacing=0.001)  # datagrams at 0..2 s
    assert d.stats.cut == 500 and out == [i for i in range(2000) if not 300 <= i < 800]
    out, d = through("cut=0.2s@0.1s/1s", n=2000, spacing=0.001)
    assert d.stats.cut == 400
    assert out == [i for i in range(2000) if not (100 <= i < 300 or 1100 <= i < 1300)]


def test_directions_are_independent_streams() -> None:
    _, du = through("up.loss=0.3", direction="up")
    down, dd = through("up.loss=0.3", direction="down")
    assert du.stats.lost > 0 and dd.stats.lost == 0 and down == list(range(2000))


# -- the proxy on sockets ------------------------------------------------------------------------


def _sock() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.settimeout(2.0)
    return s


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(cond, timeout: float = 10.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "timed out"
        time.sleep(0.001)


def test_proxy_forwards_both_ways_with_the_counts_it_reports() -> None:
    vehicle, gs = _sock(), _sock()
    port = _free_port()
    faults = merge_spec(FaultsConfig(), "down.loss=0.25,down.dup=0.1,up.loss=0.5")
    proxy = FaultProxy("f", ("127.0.0.1", port), gs.getsockname(), faults, seed=3)
    got_gs: list[int] = []
    got_vehicle: list[int] = []
    source = None
    with ProxyRunner([proxy]) as runner:
        for i in range(300):  # in bursts the sockets' buffers hold
            vehicle.sendto(i.to_bytes(4, "big"), ("127.0.0.1", port))
            if i % 20 == 19:
                _wait(lambda i=i: proxy.down.stats.received == i + 1)  # type: ignore[union-attr]
                while len(got_gs) < proxy.down.stats.sent:  # type: ignore[union-attr]
                    data, source = gs.recvfrom(64)
                    got_gs.append(int.from_bytes(data, "big"))
        assert source is not None and source != ("127.0.0.1", port)
        for i in range(100):  # the ground station answers to where the telemetry came from
            gs.sendto(i.to_bytes(4, "big"), source)
            _wait(lambda i=i: proxy.up.stats.received == i + 1)  # type: ignore[union-attr]
        while len(got_vehicle) < proxy.up.stats.sent:  # type: ignore[union-attr]
            got_vehicle.append(int.from_bytes(vehicle.recv(64), "big"))
        intruder = _sock()
        intruder.sendto(b"x", ("127.0.0.1", port))
        _wait(lambda: proxy.foreign == 1)
    st = runner.stats()["links"]["f"]
    down, up = st["down"], st["up"]
    assert down["received"] == 300 and down["sent"] == 300 - down["lost"] + down["duplicated"]
    assert len(got_gs) == down["sent"] and 40 <= down["lost"] <= 110
    assert up["received"] == 100 and len(got_vehicle) == up["sent"] == 100 - up["lost"]
    assert st["foreign"] == 1  # the vehicle's address was latched: others are dropped
    assert runner.stats()["cpu_us_per_datagram"] is not None
    for s in (vehicle, gs, intruder):
        s.close()


def test_a_taken_port_is_one_clear_error() -> None:
    taken = _sock()
    proxy = FaultProxy("f", taken.getsockname(), ("127.0.0.1", 9), FaultsConfig(), 0)
    with pytest.raises(OSError), ProxyRunner([proxy]):
        pass
    taken.close()


# -- configuration -------------------------------------------------------------------------------


def test_spec_syntax() -> None:
    assert parse_spec("loss=0.2,jitter=30ms") == {
        "up": {"loss": 0.2, "jitter": 0.03}, "down": {"loss": 0.2, "jitter": 0.03}}  # fmt: skip
    f = merge_spec(FaultsConfig(), "up.loss=10%,down.delay=50ms,cut=2s@10s/30s,seed=4")
    assert f.up.loss == 0.1 and f.down.loss == 0.0 and f.down.delay == 0.05
    assert (f.up.cut, f.up.cut_at, f.up.cut_every) == (2.0, 10.0, 30.0) and f.seed == 4
    assert f.describe() == "up loss=0.1,cut=2s@10s/30s; down delay=50ms,cut=2s@10s/30s"
    base = FaultsConfig(up=DirectionFaults(loss=0.3))
    assert merge_spec(base, "down.dup=0.01").up.loss == 0.3  # the flag goes on top
    for bad, says in (("loss=1.5", "up.loss"), ("foo=1", "unknown fault"),
                      ("loss", "KEY=VALUE"), ("jitter=abc", "not a duration"),
                      ("side.loss=1", "up or down"), ("cut=2s@0s/1s", "longer than the cut"),
                      ("", "empty"), ("loss=-1", "not a probability"),
                      ("seed=x", "whole number")):  # fmt: skip
        with pytest.raises(FaultSpecError, match=says) as exc:
            merge_spec(FaultsConfig(), bad)
        assert "\n" not in str(exc.value)


def _cli(*args: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=120)  # fmt: skip


def test_bad_faults_are_one_line_and_exit_2(tmp_path: Path) -> None:
    r = _cli("fly", "--faults", "loss=2", "--store", str(tmp_path / "s.sqlite"), cwd=tmp_path)
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "--faults: up.loss" in r.stderr
    cfg = tmp_path / "c.yaml"
    cfg.write_text("link:\n  faults:\n    up: {jitter: .inf}\n")
    r = _cli("fly", "--config", str(cfg), "--store", str(tmp_path / "s.sqlite"), cwd=tmp_path)
    assert r.returncode == 2 and "link.faults.up.jitter" in r.stderr and "Traceback" not in r.stderr
    cfg.write_text("link:\n  f: {url: 'tcpout://127.0.0.1:5760', sysid: 1}\n")
    r = _cli("fly", "--config", str(cfg), "--faults", "loss=0.1", "--store",
             str(tmp_path / "s.sqlite"), cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2 and "faults need a udpin:// or udpout:// link" in r.stderr


# -- the picture's age ---------------------------------------------------------------------------


class Tel:
    def __init__(self, t: float, pos_t: float) -> None:
        self.time, self.pos_time = t, pos_t


def _st(x: float, y: float) -> VehicleState:
    return VehicleState(x, y, 100.0, 20.0, 0.0, 0.0)


def test_an_old_picture_is_not_judged_near_an_ending_boundary() -> None:
    s = Scenario()
    fr = Freshness(s, max_age=0.25)  # max_defer 1.0 s
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    assert fr.check(Tel(10.1, 10.1), Tel(50.1, 50.1), _st(200, 300), _st(200, 345))  # fresh
    # e's position 0.6 s old (its clock went on, its positions did not): u = 20 × 0.1 + 20 × 0.6
    assert not fr.check(Tel(10.2, 10.2), Tel(50.2, 49.6), _st(200, 300), _st(200, 345))
    assert fr.deferred == 1  # 45 m apart ± 14 m: a collision cannot be told; wait
    # a fresh picture after it, far from the radius: judged (nothing crossed in between)
    assert fr.check(Tel(10.3, 10.3), Tel(50.3, 50.3), _st(200, 300), _st(200, 400))
    # far from every boundary an old picture is judged as it is
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    assert fr.check(Tel(10.2, 10.2), Tel(50.2, 49.4), _st(200, 300), _st(200, 450))
    # e's clock itself stopped (all of e's telemetry late) while f's went on: aborted once the
    # picture is older than max_defer and still near the collision radius
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    with pytest.raises(StalePictureError, match=r"e 1\.\d\d s.*collision radius"):
        for k in range(1, 20):
            fr.check(Tel(10.0 + 0.1 * k, 10.0 + 0.1 * k), Tel(50.0, 50.0), _st(200, 300),
                     _st(200, 345))  # fmt: skip
    assert fr.deferred >= 5
    # a 2 s gap in f's samples, near the goal radius
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    gx, gy = s.goal_f_x, s.goal_f_y
    with pytest.raises(StalePictureError, match="goal radius"):
        fr.check(Tel(12.0, 12.0), Tel(52.0, 52.0), _st(gx - 105, gy), _st(0, 0))


# -- truth ---------------------------------------------------------------------------------------


def test_judge_finds_an_ending_the_ground_station_got_wrong() -> None:
    import numpy as np

    from agent.episode import EpisodeStats
    from agent.mdp import Ending
    from groundstation.station import Phase, Transition, WireEpisode
    from harness.flight.truth import DTYPE, Track, judge

    s = Scenario()
    t = np.arange(0.0, 20.0, 0.01)
    f = np.zeros(len(t), DTYPE)
    e = np.zeros(len(t), DTYPE)
    f["wall"] = e["wall"] = 1000.0 + t / 10.0
    f["t"], e["t"] = t, t + 3.0  # e's clock 3 s ahead: mapped through the wall clock
    f["x"], f["y"] = 200.0, 20.0 * t  # f flies east at 20 m/s
    e["x"], e["y"] = 200.0, 600.0 - 20.0 * t  # e flies west: they meet at t = 15 s
    ep = WireEpisode(EpisodeStats(), start_time=1.0, drawn={"f": (200.0, 20.0),
                                                           "e": (200.0, 580.0)})  # fmt: skip
    ep.transitions = [Transition(1.0, 1000.1, Phase.DECIDE)]
    ep.stats.ending, ep.stats.sim_time = Ending.COLLISION, 13.0  # at f's t = 14.0: d = 40 m
    (v,) = judge([ep], Track(f), Track(e), s, entry_tolerance=250.0)
    assert v.counted and v.wrong is None and v.true_ending == "COLLISION"  # within the margin
    ep.stats.ending, ep.stats.sim_time = Ending.TIMEOUT, 16.0  # the collision was missed
    (v,) = judge([ep], Track(f), Track(e), s, entry_tolerance=250.0)
    assert v.wrong is not None and "collision" in v.wrong
    ep.stats.ending, ep.stats.sim_time = Ending.ATTACK, 5.0  # an attack before it: right
    (v,) = judge([ep], Track(f), Track(e), s, entry_tolerance=250.0)
    assert v.wrong is None
    ep.drawn = {"f": (200.0, 400.0)}  # drawn 380 m from where f really was
    (v,) = judge([ep], Track(f), Track(e), s, entry_tolerance=250.0)
    assert v.wrong is not None and "off the drawn entry" in v.wrong


# -- end to end ----------------------------------------------------------------------------------


def test_an_emulated_run_through_faults_counts_rightly_or_aborts_with_a_reason(
    tmp_path: Path,
) -> None:
    pytest.importorskip("mavsdk.asyncio")
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.flight.result import summary
    from harness.flight.truth import judge, tracks
    from harness.runs.store import RunStore
    from sim_bridge.px4emu.state_log import ENV
    from tests.emulated_config import emulated_evade_config

    faults = merge_spec(FaultsConfig(), "loss=10%,jitter=20ms,reorder=5%,dup=2%,seed=1")
    cfg = emulated_evade_config(speed_factor=10.0, max_aborts=4, faults=faults.model_dump())
    truth = tmp_path / "truth"
    os.environ[ENV] = str(truth)
    try:
        with emulated_vehicles(cfg), RunStore(tmp_path / "s.sqlite") as store:
            res = asyncio.run(asyncio.wait_for(
                fly(cfg, policy="fixed-rule", episodes=3, store=store), 600))  # fmt: skip
    finally:
        os.environ.pop(ENV, None)
    f, e = tracks(truth)
    verdicts = judge(res.episodes, f, e, cfg.scenario_tuple(),
                     entry_tolerance=cfg.link.entry_tolerance)  # fmt: skip
    assert len(verdicts) == 3
    for v in verdicts:
        assert v.wrong is None, v
        if not v.counted:
            assert v.reason, v  # aborted, with the reason
    s = summary(res)
    px = s["faults"]["links"]
    for name in ("f", "e"):  # the faults really happened, both ways
        assert px[name]["down"]["lost"] > 0 and px[name]["down"]["reordered"] > 0
        assert px[name]["up"]["received"] > 0
    assert s["faults"]["faults"] == "loss=0.1,dup=0.02,reorder=0.05,jitter=20ms"


def test_seeded_streams_do_not_depend_on_the_process() -> None:
    a = FaultProxy("e", ("h", 0), ("h", 0), FaultsConfig(), 11).rng("up").random()
    b = random.Random("evade-faults:11:e:up").random()
    assert a == b
    assert threading.current_thread() is threading.main_thread()
