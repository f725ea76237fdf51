"""Faults as a feature of the link router: their configuration, the picture-age check of the
ground station and the truth an emulated run is judged against (each fault on a simulated clock:
tests/test_link_faults.py; the router applying them: tests/test_link_router.py).

* ``--faults`` / ``link.faults``: bad values are one line and exit 2; faults without the router
  are refused.
* An emulated fly run through the router with loss, jitter, reordering and duplication: every
  episode is counted rightly (judged against the emulator's own state log) or aborted with a
  reason, and the router's counters show the faults happened both ways.
"""

from __future__ import annotations

import asyncio
import os
import subprocess
import sys
from pathlib import Path

import pytest

from agent.mdp import Scenario
from common.types import VehicleState
from groundstation.freshness import Freshness, StalePictureError
from harness.config.faults import (
    DirectionFaults,
    FaultsConfig,
    FaultSpecError,
    merge_spec,
    parse_spec,
)

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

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
    r = merge_spec(FaultsConfig(), "rate=57.6kbps,down.queue=500ms")
    assert r.up.rate == r.down.rate == 57600.0 and r.down.queue == 0.5 and r.up.queue == 2.0
    assert r.describe() == "up rate=57600bps; down rate=57600bps"
    lf = r.link_faults(run_seed=9)
    assert lf.seed == 9 and lf.down.rate_bps == 57600.0 and lf.down.queue_s == 0.5
    for bad, says in (("loss=1.5", "up.loss"), ("foo=1", "unknown fault"),
                      ("rate=fast", "not a rate"),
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
    r = _cli("fly", "--no-router", "--faults", "loss=0.1", "--store",
             str(tmp_path / "s.sqlite"), cwd=tmp_path)  # fmt: skip
    assert r.returncode == 2 and "applied by the link router" in r.stderr
    assert r.stderr.strip().count("\n") == 0 and "Traceback" not in r.stderr


# -- the picture's age ---------------------------------------------------------------------------


class Tel:
    def __init__(self, t: float, pos_t: float) -> None:
        self.time, self.pos_time = t, pos_t


def _st(x: float, y: float) -> VehicleState:
    return VehicleState(x, y, 100.0, 20.0, 0.0, 0.0)


class Wall:
    """A wall clock for :class:`Freshness` that advances ``step`` s each time it is read."""

    def __init__(self, step: float) -> None:
        self.t, self.step = 0.0, step

    def __call__(self) -> float:
        self.t += self.step
        return self.t


def test_an_old_picture_is_not_judged_near_an_ending_boundary() -> None:
    s = Scenario()
    fr = Freshness(s, max_age=0.25, wall=Wall(0.1))  # max_defer 1.0 s; K = 1: 0.1 wall s a sample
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
    # f's samples did not come for 2 s, near the goal radius, and f's picture is fresh again:
    # judged here, the gap swept by the ground station (tests/test_gap_sweep.py)
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    gx, gy = s.goal_f_x, s.goal_f_y
    assert fr.check(Tel(12.0, 12.0), Tel(52.0, 52.0), _st(gx - 105, gy), _st(0, 0))
    assert fr.near_now and fr.judged_at == 12.0


def test_a_late_enemy_at_a_high_speed_factor_is_waited_for_not_aborted() -> None:
    """At K = 100 one autopilot second is 10 wall ms, a stall of a busy host: past max_defer
    the deferral goes on while the wait is shorter than ``max_defer_wall`` wall s, and the
    episode is aborted only past both."""
    s = Scenario()
    fr = Freshness(s, max_age=0.25, max_defer_wall=0.05, wall=Wall(0.001))  # 1 wall ms a sample
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    for k in range(1, 40):  # e stuck 3.9 s of autopilot time (37 samples deferred, 37 wall ms)
        judged = fr.check(Tel(10.0 + 0.1 * k, 10.0 + 0.1 * k), Tel(50.0, 50.0), _st(200, 300),
                          _st(200, 345))  # fmt: skip
        assert judged == (k <= 2)  # 0.1 and 0.2 s behind: fresh; then deferred
    # e catches up: its picture fresh again, judged (the gap swept by the ground station)
    assert fr.check(Tel(14.0, 14.0), Tel(54.0, 54.0), _st(200, 300), _st(200, 345))
    assert fr.judged_at == 14.0
    # stuck for longer than the wait: aborted
    fr.start(Tel(20.0, 20.0), Tel(60.0, 60.0))
    with pytest.raises(StalePictureError, match="collision radius"):
        for k in range(1, 100):
            fr.check(Tel(20.0 + 0.1 * k, 20.0 + 0.1 * k), Tel(60.0, 60.0), _st(200, 300),
                     _st(200, 345))  # fmt: skip
    assert fr.deferred == 50  # the wait: 50 samples of 1 wall ms, e 5 s of autopilot time old


def test_the_clocks_offset_is_the_median_of_recent_arrivals() -> None:
    """One arrival's readings at the phase's start are off by the streams' phase and the
    moment's delay; the reference is the median over the recent arrivals."""
    from groundstation.gap_sweep import clock_offset

    # f's clock 5 s ahead of e's; e's arrivals each 0.05 wall s after f's, but the last one
    # (the phase starts there) came 0.6 s late
    f_log = [(0.1 * k, 105.0 + 0.1 * k) for k in range(30)]
    e_log = [(0.1 * k + 0.05, 100.0 + 0.1 * k) for k in range(29)] + [(2.95, 103.5)]
    off = clock_offset(f_log, e_log)
    assert off is not None and abs(off - 5.0) <= 0.1
    newest_now = f_log[-1][1] - e_log[-1][1]
    assert abs(newest_now - 5.0) > 0.5  # what one reading would have taken
    assert clock_offset(f_log, []) is None
    fr = Freshness(Scenario(), max_age=0.25)
    fr.start(Tel(107.9, 107.9), Tel(103.5, 103.5), off)
    assert fr.offset == off
    # e's sample 0.1 s after: a fresh picture with the median, 0.7 s old with the one reading
    lag_e = fr.lags(Tel(108.0, 108.0), Tel(103.0, 103.0))[1]
    assert lag_e <= 0.15


def test_e_clock_behind_does_not_hide_f_reaching_the_goal() -> None:
    """Issue 26's PX4 finding: two PX4 instances stepping at different paces put e's clock
    0.5 s behind f's. f's own picture is fresh, so the goal radius (which depends on f alone)
    is judged on every sample; the collision radius (f's and e's) still waits."""
    s = Scenario()
    gx, gy = s.goal_f_x, s.goal_f_y
    fr = Freshness(s, max_age=0.25)
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    far_e = _st(gx - 900, gy - 900)
    for k in range(1, 30):  # f flies 2 m a sample through the goal radius, e lags 0.5 s
        x = gx - s.goal_radius - 30 + 2 * k
        t = 10.0 + 0.1 * k
        assert fr.check(Tel(t, t), Tel(50.0 + 0.1 * k - 0.5, 50.0 + 0.1 * k - 0.5), _st(x, gy),
                        far_e)  # fmt: skip
    assert fr.deferred == 0
    # the same lag near the collision radius is waited for
    fr.start(Tel(10.0, 10.0), Tel(50.0, 50.0))
    assert not fr.check(Tel(10.1, 10.1), Tel(49.6, 49.6), _st(200, 300), _st(200, 345))


# -- truth ---------------------------------------------------------------------------------------


def test_judge_finds_an_ending_the_ground_station_got_wrong() -> None:
    import numpy as np

    from agent.episode import EpisodeStats
    from agent.mdp import Ending
    from groundstation.episode_types import Phase, Transition, WireEpisode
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
    px = s["faults"]  # the router's counters per link
    for name in ("f", "e"):  # the faults really happened, both ways
        assert px[name]["down"]["lost"] > 0 and px[name]["down"]["reordered"] > 0
        assert px[name]["up"]["received"] > 0
        assert "loss=0.1" in px[name]["spec"] and "jitter=20ms" in px[name]["spec"]


def test_the_wall_wait_is_the_configs_and_reaches_every_enemys_freshness() -> None:
    from types import SimpleNamespace

    import numpy as np

    from groundstation.freshness import DEFER_WALL_S
    from groundstation.guidance import GuidanceParams
    from groundstation.station import GroundStation
    from groundstation.trust import StateCheck
    from harness.config import ConfigError, load_config, with_overrides
    from harness.flight.fly import station_settings

    cfg = load_config(None)
    assert cfg.link.max_defer_wall == DEFER_WALL_S == station_settings(cfg).max_defer_wall
    settings = station_settings(with_overrides(cfg, {"link.max_defer_wall": 0.4}))
    links = [SimpleNamespace(check=StateCheck()) for _ in range(3)]
    gs = GroundStation(Scenario(n_enemies=2), links[0], links[1], enemies=[links[2]],  # type: ignore[arg-type]
                       guidance_f=GuidanceParams(), guidance_e=GuidanceParams(),
                       settings=settings, rng=np.random.default_rng(0))  # fmt: skip
    assert [fr.max_defer_wall for fr in gs.freshes] == [0.4, 0.4]
    with pytest.raises(ConfigError, match="max_defer_wall"):
        with_overrides(cfg, {"link.max_defer_wall": -1.0})
