"""Scenario variants through the wire (issue 28 item 3): a second enemy as a third emulated PX4
(sysid 3 on P + 2), the pursuing, attacking enemy's decisions on the ground station, and the
config's enemy links refused in one line when they do not fit."""

from __future__ import annotations

import asyncio
import math
from types import SimpleNamespace

import numpy as np
import pytest

from agent.decision import enemy_decision
from agent.mdp import ENEMY_PURSUIT, Ending, Scenario, sample_entry, sample_entry_e2
from common.types import DesiredAttitude, VehicleState
from groundstation.enemies import Enemies, e2_goal, e2_loiter
from groundstation.episode_types import Phase, draw_entry
from harness.config import ConfigError, with_overrides
from harness.config.enemy_links import enemy_links, fly_scenario_problem
from tests.emulated_config import emulated_evade_config
from tests.load_aborts import without_go_arounds

TWO = {"scenario.n_enemies": 2}
PURSUIT = {"scenario.enemy_mode": "pursuit", "scenario.enemy_attack": True}


# -- the pieces, without a wire ----------------------------------------------------------------


def test_a_wire_entry_with_two_enemies_draws_e2_after_f_and_e_as_in_process():
    s = Scenario(n_enemies=2)
    entry = draw_entry(np.random.default_rng(7), s, "matched")
    rng = np.random.default_rng(7)
    assert entry == (*sample_entry(rng, s), *sample_entry_e2(rng, s))  # World.reset's draws
    assert len(draw_entry(np.random.default_rng(7), Scenario(), "matched")) == 7  # the paper's
    x, y = entry[7], entry[8]
    gx, gy = e2_goal(s, x, y)
    assert gy == y and abs(gx - x) == pytest.approx(s.width - s.goal_e2_inset)  # across
    cx, _ = e2_loiter(s, x > 0.5 * s.width)
    assert (cx > s.width) == (x > 0.5 * s.width) and abs(cx - x) == pytest.approx(100.0, abs=1e-5)


class _Link:
    def __init__(self, name: str, x: float, y: float) -> None:
        self.settings = SimpleNamespace(name=name)
        self.st = VehicleState(x, y, 100.0, 15.0, 0.0, 10.0)

    def state(self) -> VehicleState:
        return self.st


def _enemies(s: Scenario, f: tuple[float, float], *es: tuple[float, float]) -> Enemies:
    gs = Enemies.__new__(Enemies)
    gs.s = s
    gs.f = _Link("f", *f)
    links = [_Link("e" if k == 0 else f"e{k + 1}", *p) for k, p in enumerate(es)]
    gs.e, gs._more = links[0], links[1:]
    streams = [SimpleNamespace(desired=None) for _ in es]
    gs.stream_e, gs._more_streams = streams[0], streams[1:]
    gs.des_e = [DesiredAttitude(15.0, 270.0, 100.0) for _ in es]
    gs.agent = SimpleNamespace(rng=np.random.default_rng(3))
    return gs


def test_the_pursuing_enemies_decide_on_the_station_with_the_in_process_function():
    s = Scenario(n_enemies=2, enemy_mode=ENEMY_PURSUIT)
    gs = _enemies(s, (225.0, 100.0), (225.0, 500.0), (450.0, 300.0))
    assert gs._enemies_decide() == Ending.NONE
    rng = np.random.default_rng(3)
    for k, (ex, ey) in enumerate([(225.0, 500.0), (450.0, 300.0)]):
        speed, heading, _ = enemy_decision(ex, ey, 15.0, 270.0, 225.0, 100.0, s, rng)
        assert gs.des_e[k] == DesiredAttitude(speed, heading, 100.0)
        assert gs.streams_e[k].desired(None) == gs.des_e[k]  # sent as its offboard setpoint
    assert gs.des_e[1].heading != 270.0  # e2 turned toward f


def test_an_enemy_hit_ends_the_step_as_collision_and_the_paper_draws_nothing():
    s = Scenario(enemy_attack=True)
    gs = _enemies(s, (225.0, 100.0), (225.0, 120.0))  # 20 m: P = min(1, e^(1 - 20/30)) = 1
    assert gs._enemies_decide() == Ending.COLLISION
    paper = _enemies(Scenario(), (225.0, 100.0), (225.0, 120.0))
    before = paper.agent.rng.bit_generator.state
    assert paper._enemies_decide() == Ending.NONE
    assert paper.agent.rng.bit_generator.state == before and paper.streams_e[0].desired is None


def test_f_observes_the_nearest_enemy_and_collides_with_any():
    s = Scenario(n_enemies=2)
    gs = _enemies(s, (225.0, 300.0), (225.0, 500.0), (250.0, 300.0))  # e2 25 m from f
    assert gs.nearest() == gs.es[1].state()
    assert gs.ending_now() == Ending.COLLISION
    gs.es[1].st = VehicleState(450.0, 300.0, 100.0, 15.0, 180.0, 10.0)
    assert gs.nearest() == gs.es[0].state() and gs.ending_now() == Ending.NONE


# -- the config's enemy links --------------------------------------------------------------


def test_e2s_link_is_the_next_px4_instance_unless_named():
    cfg = with_overrides(emulated_evade_config(17000), TWO)
    (e2,) = enemy_links(cfg)
    assert (e2.url, e2.sysid) == ("udpin://127.0.0.1:17002", 3)  # 14540 + i, sysid i + 1
    named = with_overrides(cfg, {"link.enemies": [{"url": "udpin://127.0.0.1:17009", "sysid": 7}]})
    assert [(v.url, v.sysid) for v in enemy_links(named)] == [("udpin://127.0.0.1:17009", 7)]
    assert enemy_links(emulated_evade_config(17000)) == []  # the paper's one enemy
    assert fly_scenario_problem(cfg) is None


@pytest.mark.parametrize(
    "over, kw, words",
    [
        ({"link.enemies": [{"url": "udpin://127.0.0.1:17009", "sysid": 7}] * 2}, {}, "needs 1"),
        ({"link.entry": "loiter"}, {}, "link.entry matched"),
        ({}, {"pairs": 2}, "--pairs"),
    ],
)
def test_what_fly_cannot_fly_of_two_enemies_is_one_line(over, kw, words):
    cfg = with_overrides(emulated_evade_config(17000), {**TWO, **over})
    why = fly_scenario_problem(cfg, **kw)
    assert why is not None and words in why and len(why.splitlines()) == 1
    if "link.enemies" in over:
        with pytest.raises(ConfigError, match="needs 1"):
            enemy_links(cfg)


def test_fly_refuses_two_enemies_with_pairs_in_one_line_before_starting_anything(capsys):
    from harness.cli.main import main

    argv = ["fly", "--config", "configs/two_enemies.yaml", "--start-sim", "--pairs", "2"]
    assert main([*argv, "--episodes", "2"]) == 2
    msg = capsys.readouterr().err.strip()
    assert "--pairs" in msg and len(msg.splitlines()) == 1


# -- through the wire ----------------------------------------------------------------------


def _stale(ep) -> bool:
    """Aborted for a picture too old near a boundary (a loaded machine; stored, not counted),
    or for a matched entry that missed its draw by more than ``entry_tolerance`` (the departure
    timing's known miss, up to ~180 m on a clean link: harness/config's link.entry_tolerance;
    three departures on a starved machine can add up past it)."""
    detail = ep.transitions[-1].detail
    return ep.stats.ending.name == "ABORT" and (
        "cannot be told" in detail or "from the drawn entry" in detail
    )


def _fly(over: dict, episodes: int, tmp_path):
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.runs.store import RunStore

    pytest.importorskip("mavsdk.asyncio")
    # a loaded machine can starve the station for seconds: not what these tests are about
    cfg = emulated_evade_config(
        speed_factor=5.0, connect_timeout=30.0, link_timeout=15.0, max_aborts=episodes
    )
    cfg = with_overrides(cfg, over)
    with RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(
            asyncio.wait_for(
                fly(
                    cfg,
                    policy="fixed-rule",
                    episodes=episodes,
                    store=store,
                    autopilots=lambda run_dir: emulated_vehicles(cfg, run_dir=run_dir, sign=True),
                ),
                900,
            )
        )
        rows = store.episodes(res.run_id)
    assert res.status == "done" and len(rows) == len(res.episodes) == episodes
    flown = [ep for ep in res.episodes if not _stale(ep)]
    assert flown, [ep.transitions[-1].detail for ep in res.episodes]  # one at least
    return cfg, res, flown


@pytest.mark.network
@pytest.mark.process
def test_two_enemies_fly_as_three_emulated_px4s_through_the_station(tmp_path):
    cfg, res, flown = _fly(TWO, 3, tmp_path)
    s = cfg.scenario_tuple()
    for ep in flown:
        assert ep.stats.ending.counted, ep.transitions[-1].detail
        flown_tr = without_go_arounds(ep.transitions)
        phases = [t.phase for t in flown_tr if t.phase != Phase.MISSION_LOITER]
        assert phases == [Phase.OFFBOARD, Phase.DECIDE, Phase.END, Phase.RETURN]
        assert {v for v, _, _ in ep.modes} == {"f", "e", "e2"}  # every vehicle's modes
        for vehicle, ph, mode in ep.modes:
            want = "MISSION" if ph in ("mission_loiter", "return") else "OFFBOARD"
            assert mode == want, (vehicle, ph, mode)
        assert len(ep.entry) == 11 and set(ep.drawn) == {"f", "e", "e2"}
        x2, y2 = ep.drawn["e2"]
        assert (x2, y2) == (ep.entry[7], ep.entry[8])
        assert min(abs(x2), abs(x2 - s.width)) < 1e-3  # on the North or South edge
        assert ep.stats.steps >= 1 and math.isfinite(ep.stats.sim_time)
    assert res.autopilot["kind"] == "emulated"
    assert set(res.router) >= {"f", "e", "e2"}  # each vehicle through the link router


@pytest.mark.network
@pytest.mark.process
def test_the_pursuing_attacking_enemy_flies_through_the_station(tmp_path):
    _, _, flown = _fly(PURSUIT, 2, tmp_path)
    for ep in flown:
        assert ep.stats.ending.counted, ep.transitions[-1].detail
        assert [t.phase for t in ep.transitions][-3:] == [Phase.DECIDE, Phase.END, Phase.RETURN]


def test_start_sim_refuses_an_enemy_link_off_the_px4_layout_before_starting_anything():
    from groundstation.link_types import LinkError
    from harness.flight.provision import emulated_vehicles

    cfg = with_overrides(
        emulated_evade_config(17000),
        {**TWO, "link.enemies": [{"url": "udpin://127.0.0.1:17009", "sysid": 3}]},
    )
    with pytest.raises(LinkError) as err, emulated_vehicles(cfg):
        pass
    msg = str(err.value)
    assert "not PX4 SITL instance 2" in msg and "17002" in msg and len(msg.splitlines()) == 1
