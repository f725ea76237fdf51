"""Scenario variants beyond the paper (issue 28, docs/scenarios.md): a pursuing enemy that
attacks, two enemies, and both. Each variant gives the same episodes bit for bit on the compiled
loop and the Python world loop; the paper's scenario stays the default."""

from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from agent.decision import enemy_decision
from agent.mdp import (
    E_COLLISION,
    E_NONE,
    ENEMY_PURSUIT,
    VARIANT_FIELDS,
    Scenario,
    check_ending2,
    nearest_enemy,
    pursue,
    sample_entry,
    sample_entry_e2,
)
from harness.config import ConfigError, load_config, with_overrides
from harness.inprocess.batch import WorldRunner, _fast_batch
from harness.inprocess.components import make_learner, weights_meta
from harness.inprocess.world import Track, spawn_streams
from tests.test_fastloop import _both as _fastloop_both

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(None)
PURSUIT = load_config(ROOT / "configs" / "pursuit.yaml")
TWO = load_config(ROOT / "configs" / "two_enemies.yaml")
BOTH = with_overrides(PURSUIT, {"scenario.n_enemies": 2})
VARIANTS = {"pursuit": PURSUIT, "two_enemies": TWO, "pursuit_two": BOTH}


def _both(cfg, policy, n, learning=False):
    """The compiled and the Python loop on the same streams (seed 11): test_fastloop's."""
    return _fastloop_both(cfg, policy, n, learning, seed=11)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
@pytest.mark.parametrize("policy", ["random", "fixed-rule", "to-goal", "learned"])
def test_compiled_and_python_loops_agree_on_every_variant(variant, policy):
    fast, slow, _, _ = _both(VARIANTS[variant], policy, 12)
    assert fast.ending.tolist() == slow.ending.tolist()
    assert fast.steps.tolist() == slow.steps.tolist()
    assert fast.ret.tolist() == slow.ret.tolist()
    assert fast.sim_time.tolist() == slow.sim_time.tolist()
    np.testing.assert_array_equal(fast.mean_q, slow.mean_q)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_learning_agrees_on_every_variant_including_the_weights(variant):
    cfg = with_overrides(VARIANTS[variant], {"sarsa.epsilon": 0.2})
    fast, slow, la, lb = _both(cfg, "learned", 10, learning=True)
    assert fast.ret.tolist() == slow.ret.tolist()
    assert np.array_equal(la.w, lb.w)


def test_the_default_is_the_papers_scenario():
    s = CFG.scenario_tuple()
    assert s == Scenario()
    assert s.enemy_mode == 0 and s.n_enemies == 1 and not s.enemy_attack
    assert not set(VARIANT_FIELDS) & set(s.mdp())  # the paper's weights fingerprint
    assert set(VARIANT_FIELDS) & set(PURSUIT.scenario_tuple().mdp()) == {
        "enemy_mode",
        "enemy_attack",
    }


def test_variants_change_the_episodes():
    base = _fast_batch(CFG, 40, "to-goal", spawn_streams(2), None, False)
    for cfg in VARIANTS.values():
        other = _fast_batch(cfg, 40, "to-goal", spawn_streams(2), None, False)
        assert other.ret.tolist() != base.ret.tolist()


def test_a_pursuing_attacking_enemy_shoots_f_down_counted_as_collisions():
    """to-goal flies straight at e: against the paper's enemy it collides on some entries;
    against a pursuing, attacking one it is lost (collision or shot) more often."""
    base = _fast_batch(CFG, 200, "to-goal", spawn_streams(4), None, False)
    chase = _fast_batch(PURSUIT, 200, "to-goal", spawn_streams(4), None, False)
    assert (chase.ending == E_COLLISION).sum() > (base.ending == E_COLLISION).sum()


def test_pursue_turns_toward_f_within_its_limits():
    s = PURSUIT.scenario_tuple()
    # e at the East edge heading West (270°), f due North of it: the line e → f is 0°
    speed, heading = pursue(13.0, 270.0, 200.0, 500.0, 400.0, 500.0, s)
    assert heading == pytest.approx(280.0)  # +10° toward 0° (the short way, clockwise)
    assert speed == pytest.approx(14.0)  # +1 m/s toward 16
    speed, heading = pursue(16.0, 355.0, 200.0, 500.0, 400.0, 500.0, s)
    assert heading == pytest.approx(0.0) and speed == pytest.approx(16.0)  # reached, no overshoot


def test_enemy_decision_draws_only_within_range_and_hits_at_close_range():
    s = PURSUIT.scenario_tuple()
    rng = np.random.default_rng(0)
    state = rng.bit_generator.state
    *_, end = enemy_decision(225.0, 300.0, 15.0, 270.0, 225.0, 100.0, s, rng)  # 200 m away
    assert end == E_NONE and rng.bit_generator.state == state
    *_, end = enemy_decision(225.0, 120.0, 15.0, 270.0, 225.0, 100.0, s, rng)  # 20 m: P = 1
    assert end == E_COLLISION and rng.bit_generator.state != state
    paper = Scenario()
    state = rng.bit_generator.state
    assert enemy_decision(225.0, 120.0, 15.0, 270.0, 225.0, 100.0, paper, rng) == (
        15.0,
        270.0,
        E_NONE,
    )
    assert rng.bit_generator.state == state
    assert paper.enemy_mode != ENEMY_PURSUIT


def test_two_enemies_the_nearest_is_observed_and_either_collides():
    s = TWO.scenario_tuple()
    assert nearest_enemy(0.0, 0.0, 100.0, 0.0, 50.0, 0.0, 2) == 1
    assert nearest_enemy(0.0, 0.0, 100.0, 0.0, 50.0, 0.0, 1) == 0
    assert nearest_enemy(0.0, 0.0, 50.0, 0.0, 0.0, 50.0, 2) == 0  # a tie: the first
    # f in the middle, e1 far, e2 within r_c: a collision; with one enemy e2 is not there
    assert check_ending2(225.0, 100.0, 225.0, 550.0, 245.0, 100.0, 2, s) == E_COLLISION
    assert check_ending2(225.0, 100.0, 225.0, 550.0, 245.0, 100.0, 1, s) == E_NONE


def test_the_second_enemy_enters_from_north_or_south_and_crosses():
    s = TWO.scenario_tuple()
    rng = np.random.default_rng(3)
    sides = set()
    for _ in range(50):
        sample_entry(rng, s)
        x, y, heading, speed = sample_entry_e2(rng, s)
        sides.add(x > 0.5 * s.width)
        assert abs(y - s.entry_e2_y) <= s.entry_lateral_e2
        assert heading == pytest.approx(180.0 if x > 0.5 * s.width else 0.0)
        assert s.enemy_speed_min <= speed <= s.enemy_speed_max
    assert sides == {True, False}


def test_the_world_tracks_both_enemies():
    runner = WorldRunner(TWO, spawn_streams(1))
    tracks: list[Track] = []
    runner.batch(2, "to-goal", None, False, tracks)
    assert all(len(t.e2) == len(t.e) == len(t.f) > 0 for t in tracks)


def test_weights_of_a_variant_are_refused_for_the_paper_and_back(tmp_path):
    from agent.sarsa import ConfigMismatchError

    learner = make_learner(PURSUIT)
    path = learner.save(tmp_path / "w.npz", weights_meta(PURSUIT))
    l2 = make_learner(CFG)
    with pytest.raises(ConfigMismatchError):
        l2.load(path, weights_meta(CFG))
    l3 = make_learner(PURSUIT)
    l3.load(path, weights_meta(PURSUIT))


@pytest.mark.parametrize(
    ("key", "value", "needle"),
    [
        ("scenario.n_enemies", 3, "scenario.n_enemies"),
        ("scenario.enemy_mode", "chase", "scenario.enemy_mode"),
        ("scenario.enemy_attack_range", -1.0, "scenario.enemy_attack_range"),
    ],
)
def test_bad_variant_values_are_one_line_errors(key, value, needle):
    with pytest.raises(ConfigError) as exc:
        with_overrides(CFG, {key: value})
    assert needle in str(exc.value) and "\n" not in str(exc.value)


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_the_gymnasium_env_runs_every_variant_the_same_for_the_same_seed(variant):
    from gymnasium.utils.env_checker import check_env

    import harness.rl.gym_env  # noqa: F401

    env = gym.make("evade/EnemyAvoidance-v0", config=VARIANTS[variant]).unwrapped
    check_env(env, skip_render_check=True)

    def rollout() -> list[float]:
        env.reset(seed=9)
        out = []
        for k in range(40):
            _obs, r, term, trunc, _ = env.step(k % 6)
            out.append(r)
            if term or trunc:
                break
        return out

    assert rollout() == rollout()
    env.close()


@pytest.mark.parametrize(
    "argv",
    [
        # evade fly flies the variants (tests/test_fly_enemies.py); --pairs is refused there
        ["fidelity", "--config", "configs/two_enemies.yaml"],
        ["reproduce", "--config", "configs/pursuit.yaml", "--profile", "quick", "--seeds", "1"],
    ],
)
def test_the_wire_refuses_a_variant_in_one_line_before_starting_anything(argv, capsys):
    from harness.cli.main import main

    assert main(argv) == 2
    msg = capsys.readouterr().err.strip()
    assert "paper's scenario only" in msg and len(msg.splitlines()) == 1


def test_the_scenarios_experiment_pairs_learned_and_baselines_on_the_test_entries(tmp_path):
    from harness.experiments.scenarios import run_scenarios, scenario_figure, scenario_tables

    snap = run_scenarios(["two_enemies"], train_episodes=60, eval_episodes=15, n_seeds=2)
    v = snap["scenarios"]["two_enemies"]
    assert snap["train_seeds"] == [0, 1] and snap["test_seeds"] == [100, 101]
    assert {len(e) for p in v["endings"] for e in v["endings"][p]} == {15}
    # the baselines met the test seeds' entries: the same as evaluating them directly
    from harness.experiments.compare import evaluate

    direct = evaluate(TWO, 101, "to-goal", episodes=15)
    letters = {1: "c", 2: "g", 3: "a", 4: "o", 5: "t"}
    assert v["endings"]["to-goal"][1] == "".join(letters[int(c)] for c in direct.ending)
    tables = scenario_tables(snap)
    assert "learned vs to-goal" in tables["scenarios-paired"]
    assert "| two_enemies | learned |" in tables["scenarios-results"]
    assert scenario_figure(snap, tmp_path / "s.png").stat().st_size > 1000


@pytest.mark.parametrize("variant", sorted(VARIANTS))
def test_a_policy_object_on_the_compiled_flight_agrees_with_the_python_flight(variant):
    """A user policy's world loop flies each period compiled (one enemy) or in Python (two):
    the same episodes as a built-in's Python world loop."""
    from agent.policies import ToGoalPolicy

    cfg = VARIANTS[variant]
    obj = WorldRunner(cfg, spawn_streams(5)).batch(8, ToGoalPolicy(), None, False)
    name = WorldRunner(cfg, spawn_streams(5)).batch(8, "to-goal", None, False)
    assert obj.ret.tolist() == name.ret.tolist()
    assert obj.sim_time.tolist() == name.sim_time.tolist()
