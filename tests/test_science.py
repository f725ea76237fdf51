"""Tests that protect the science: the claims and the ending rules the results rest on.

* a small seeded end-to-end run in which the learned policy beats every baseline on the same
  entries by a paired test (McNemar);
* every policy meets the same entries on a seed (what makes the comparisons paired);
* the endings, in both :mod:`agent.mdp` and the compiled loop :mod:`harness.inprocess.fastloop` (and
the
  Python world loop): collision > out > goal inside one control step, the step cap ends the
  episode as TIMEOUT, and TIMEOUT is truncated (Sarsa bootstraps) not terminal. Each test is
  built so that a mutation of the rule (order of the checks, ``<`` → ``<=`` in the terminal
  test, the step-cap comparison) changes its outcome.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from agent.mdp import (
    E_COLLISION,
    E_GOAL,
    E_NONE,
    E_OUT,
    E_TIMEOUT,
    ENDING_NAMES,
    Ending,
    Scenario,
    check_ending,
    sample_entry,
)
from harness.config import EvadeConfig, load_config, with_overrides
from harness.experiments.compare import evaluate, train
from harness.inprocess.batch import WorldRunner, _fast_batch
from harness.inprocess.components import make_learner
from harness.inprocess.world import EVALUATE, spawn_streams
from harness.report.stats import paired_comparison

CFG = load_config(None)
GOAL = ENDING_NAMES.index("goal")


# -- the claim ----------------------------------------------------------------------------------


def test_learned_beats_every_baseline_on_the_same_entries():
    """Seed 0, 4,000 learning episodes (about a second), 400 test entries per policy."""
    learner, _ = train(CFG, 0, episodes=4000)
    goals = {}
    for policy in ("random", "fixed-rule", "to-goal", "learned"):
        res = evaluate(CFG, 0, policy, episodes=400, learner=learner)
        goals[policy] = res.ending == GOAL
    for baseline in ("random", "fixed-rule", "to-goal"):
        c = paired_comparison([goals["learned"]], [goals[baseline]], over_seeds=False)
        assert c["diff"] > 0.3 and c["ci95"][0] > 0.2, (baseline, c)
        assert c["p_exact"] < 1e-6, (baseline, c)


def test_every_policy_of_a_comparison_meets_the_same_entries(monkeypatch: pytest.MonkeyPatch):
    """What makes :func:`harness.experiments.compare.compare`'s comparisons paired: in its test
    phase every policy starts from the same entry stream and draws entry i from the same point of it
    (exactly :func:`agent.mdp.sample_entry`'s four draws per episode), so entry i is the same
    start of f and e and the same enemy speed for every policy. The entry stream's state is
    recorded before the first and after every test episode of each policy, through the real
    job path (``compare`` → ``_seed_job`` → ``evaluate``); a seed offset for one policy, a
    different stream, or a policy that draws more or fewer entries than four per episode fails
    it."""
    import harness.experiments.compare as ex

    n_eval, seed = 40, 3
    states: dict[str, list[dict]] = {}
    real = ex.run_episodes

    def spy(cfg, *, n, policy, streams, learning=False, on_chunk=None, **kw):
        if learning or n != n_eval:  # training and the warm-up are not the test phase
            return real(cfg, n=n, policy=policy, streams=streams, learning=learning,
                        on_chunk=on_chunk, **kw)  # fmt: skip
        seen = states.setdefault(policy, [streams.entry.bit_generator.state])

        def after_each(first: int, part) -> None:
            seen.append(streams.entry.bit_generator.state)
            if on_chunk is not None:
                on_chunk(first, part)

        return real(cfg, n=n, policy=policy, streams=streams, chunk=1, on_chunk=after_each, **kw)

    monkeypatch.setattr(ex, "run_episodes", spy)
    res = ex.compare(CFG, [seed], train_episodes=300, eval_episodes=n_eval, workers=1)
    assert sorted(states) == sorted(("random", "fixed-rule", "to-goal", "learned"))
    ref = spawn_streams(seed, EVALUATE).entry  # the documented entries of this seed
    expected = [ref.bit_generator.state]
    entries = []
    for _ in range(n_eval):
        entries.append(sample_entry(ref, CFG.scenario_tuple()))
        expected.append(ref.bit_generator.state)
    assert len(set(entries)) == n_eval  # 40 different starts, not one repeated
    for policy, seen in states.items():
        assert len(seen) == n_eval + 1, policy
        for i, (got, want) in enumerate(zip(seen, expected, strict=True)):
            assert got == want, f"{policy}: the entry stream differs before entry {i}"
    pairs = res["paired"]
    assert all(c["entries"] == n_eval for c in pairs.values())
    assert any(c["b"] + c["c"] > 0 for c in pairs.values())  # the policies do fly differently


# -- the ending rules in agent.mdp ---------------------------------------------------------------

S = Scenario()._replace(goal_f_y=550.0)  # goal circle reaches 50 m past the East edge


@pytest.mark.parametrize(
    ("f", "e", "expected"),
    [
        ((-5.0, 300.0), (-5.0, 320.0), E_COLLISION),  # out and collision → collision
        ((225.0, 520.0), (225.0, 540.0), E_COLLISION),  # goal and collision → collision
        ((225.0, 605.0), (0.0, 0.0), E_OUT),  # out, inside the goal circle → out
        ((225.0, 605.0), (225.0, 620.0), E_COLLISION),  # all three → collision
        ((225.0, 520.0), (0.0, 0.0), E_GOAL),
        ((225.0, 300.0), (0.0, 0.0), E_NONE),
    ],
)
def test_check_ending_precedence_collision_out_goal(f, e, expected):
    assert check_ending(f[0], f[1], e[0], e[1], S) == expected


def test_timeout_is_truncated_and_the_mdp_endings_terminal():
    assert [e.name for e in Ending if e.terminated] == ["COLLISION", "GOAL", "ATTACK", "OUT"]
    assert [e.name for e in Ending if e.truncated] == ["TIMEOUT", "LINK_LOST", "ABORT"]


# -- the same rules in the compiled loop and the Python world loop ------------------------------


@pytest.fixture
def scenario(monkeypatch: pytest.MonkeyPatch) -> Iterator[list[Scenario]]:
    """Set ``holder[0]`` to the Scenario both loops should fly (config ranges stay intact)."""
    holder = [CFG.scenario_tuple()]
    monkeypatch.setattr(EvadeConfig, "scenario_tuple", lambda self: holder[0])
    yield holder


def _both_loops(cfg: EvadeConfig, policy: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    fast = _fast_batch(cfg, n, policy, spawn_streams(2), None, False)
    slow = WorldRunner(cfg, spawn_streams(2)).batch(n, policy, None, False)
    assert fast.ending.tolist() == slow.ending.tolist()
    assert fast.steps.tolist() == slow.steps.tolist()
    return fast.ending, fast.steps


_BASE = Scenario(entry_lead=0.0, entry_lateral_f=0.0, entry_lateral_e=0.0)
_WEST = _BASE._replace(goal_f_y=-500.0)  # f's goal lies West: it leaves the region at once


@pytest.mark.parametrize(
    ("scen", "expected"),
    [
        (_WEST._replace(collision_radius=5000.0), E_COLLISION),  # out + collision
        (_WEST._replace(goal_radius=5000.0), E_OUT),  # out + goal
        (_WEST._replace(goal_radius=5000.0, collision_radius=5000.0), E_COLLISION),
        (_BASE._replace(goal_radius=5000.0), E_GOAL),  # goal alone
    ],
)
def test_both_loops_apply_the_precedence_at_the_first_control_step(scenario, scen, expected):
    scenario[0] = scen
    ending, steps = _both_loops(CFG, "to-goal", 4)
    assert ending.tolist() == [expected] * 4 and steps.tolist() == [1] * 4


@pytest.mark.parametrize("cap", [1, 2, 5])
def test_both_loops_end_at_the_step_cap_with_timeout(cap):
    cfg = with_overrides(CFG, {"episode.max_steps": cap})
    ending, steps = _both_loops(cfg, "to-goal", 10)
    assert ending.tolist() == [E_TIMEOUT] * 10  # nothing else can end within 5 s
    assert steps.tolist() == [cap] * 10


def _learn_with_cap(cfg: EvadeConfig, fast: bool) -> np.ndarray:
    learner = make_learner(cfg)
    if fast:
        res = _fast_batch(cfg, 150, "learned", spawn_streams(4), learner, True)
    else:
        res = WorldRunner(cfg, spawn_streams(4)).batch(150, "learned", learner, True)
    assert set(res.ending.tolist()) == {E_TIMEOUT}
    return res.mean_q


@pytest.mark.parametrize("fast", [True, False], ids=["fastloop", "world"])
def test_timeout_bootstraps_instead_of_ending_the_value(fast):
    """One decision per episode, every episode truncated. Bootstrapping keeps Q near
    r + γ Q ≈ −1 + 0.99 · 400; treating TIMEOUT as terminal would pull it toward −1."""
    cfg = with_overrides(CFG, {"episode.max_steps": 1, "sarsa.alpha": 1.0})
    q = _learn_with_cap(cfg, fast)
    assert q[-20:].min() > 300.0, q[-20:]


@pytest.mark.process
def test_compare_json_carries_the_paired_comparisons(tmp_path, capsys):
    import json

    from harness.cli.main import main

    rc = main(["compare", "--seeds", "2", "--episodes", "300", "--eval-episodes", "60",
               "--workers", "1", "--json", "--store", str(tmp_path / "s.sqlite")])  # fmt: skip
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    pair = out["paired"]["fixed-rule vs random"]
    a, b, c, d = pair["table"]
    assert a + b + c + d == 120 and pair["diff"] == pytest.approx((b - c) / 120)
    assert 0.0 <= pair["p_midp"] <= pair["p_exact"] <= 1.0
    assert len(out["paired"]["learned vs random"]["per_seed_diff"]) == 2
    assert out["policies"]["random"]["method"].startswith("pooled")
    assert out["policies"]["learned"]["min"]["goal"] <= out["policies"]["learned"]["goal"]
