"""A user's own policy (docs/policies.md): the loader's forms, bad specs as one line and exit
status 2, the guard (a policy that raises, answers no action or is too slow: its episode ABORT,
not counted, the run going on or stopping as documented), the same loader on every path, and
flights through the wire with ``fly --start-sim`` (those tests are ``network`` + ``process``)."""

from __future__ import annotations

import asyncio
import json
import sys
import threading
import time
import uuid
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.mdp import E_ABORT, ENDING_NAMES, Ending
from agent.user_policy import (
    GuardedPolicy,
    PolicyFaultError,
    check_action,
    episode_seed,
    normalize_observation,
)
from harness.cli.main import main
from harness.config import load_config, with_overrides
from harness.experiments.compare import evaluate
from harness.inprocess.user_policy import (
    PolicySpecError,
    PolicyStoppedError,
    SB3Policy,
    load_user_policy,
    parse_spec,
    probe_state,
    sb3_algo,
)
from harness.runs.store import RunStore
from tests.waiting import wait_for

CFG = load_config(None)
S = CFG.scenario_tuple()
GOAL, ABORT = ENDING_NAMES.index("goal"), E_ABORT

POLICIES = '''
"""Test policies: each fails in a way the tests name."""
import time

calls = {"n": 0}


def to_goal(obs):
    return 0


def numpy_int(obs):
    import numpy
    return numpy.int64(0)


class Counting:
    """Counts its resets; to-goal, except in episode FAIL_AT (set by the test) where it fails
    at its third decision as MODE says."""
    FAIL_AT = -1
    MODE = "raise"

    def __init__(self):
        self.seeds = []
        self.decisions = 0

    def reset(self, seed):
        self.seeds.append(seed)
        self.decisions = 0

    def act(self, obs):
        self.decisions += 1
        episode = len(self.seeds) - 2  # the loader's check resets once first
        if episode == self.FAIL_AT and self.decisions == 3:
            if self.MODE == "raise":
                raise ZeroDivisionError("division by zero")
            if self.MODE == "invalid":
                return 6
            if self.MODE == "slow":
                time.sleep(0.3)  # far over a 50 ms budget
        return 0


class AlwaysRaisesAfterCheck:
    def __init__(self):
        self.checked = False

    def act(self, obs):
        if not self.checked:
            self.checked = True
            return 0
        raise RuntimeError("no rule for this state")


not_callable = 3


def two_args(obs, extra):
    return 0
'''


@pytest.fixture
def pols(tmp_path: Path) -> Path:
    """A fresh file of test policies (its own module: state never leaks between tests)."""
    path = tmp_path / f"pols_{uuid.uuid4().hex[:8]}.py"
    path.write_text(POLICIES)
    return path


def _load(path: Path, name: str, cfg: Any = CFG, **kw: Any) -> GuardedPolicy:
    return load_user_policy(f"{path}:{name}", cfg, **kw)


# -- the spec's forms ------------------------------------------------------------------------


def test_spec_forms() -> None:
    assert parse_spec("fixed-rule").kind == "builtin"
    f = parse_spec("examples/my_policy.py:act")
    assert (f.kind, f.where, f.attr) == ("file", "examples/my_policy.py", "act")
    m = parse_spec("mypkg.rules:Policy")
    assert (m.kind, m.where, m.attr) == ("module", "mypkg.rules", "Policy")
    assert parse_spec("runs/p.npz").kind == "export"
    s = parse_spec("sb3:runs/sb3/ppo-tuned-seed0.zip")
    assert (s.kind, s.where, s.algo) == ("sb3", "runs/sb3/ppo-tuned-seed0.zip", "")
    assert parse_spec("sb3:dqn:m.zip").algo == "dqn"
    for bad, says in (
        ("nonsense", "unknown policy"),
        ("p.py", "name the policy in the file"),
        ("p.py:1x", "not a Python name"),
        ("not a module:act", "neither a .py file nor a module name"),
    ):
        with pytest.raises(PolicySpecError, match=says):
            parse_spec(bad)


def test_a_function_from_a_file_flies_as_the_built_in_it_copies(pols: Path) -> None:
    """A user function that always answers TO_GOAL meets the same entries as the built-in
    to-goal (the Python world loop vs the compiled loop): the same endings, bit for bit."""
    ref = evaluate(CFG, 4, "to-goal", episodes=60)
    for name in ("to_goal", "numpy_int"):
        res = evaluate(CFG, 4, f"{pols}:{name}", episodes=60)
        assert np.array_equal(res.ending, ref.ending) and np.array_equal(res.steps, ref.steps)
        assert np.array_equal(res.ret, ref.ret)


def test_an_object_is_reset_with_reproducible_seeds(pols: Path) -> None:
    pol = _load(pols, "Counting", seed=7)  # a class: made with no arguments
    user = pol.user  # the object behind the guard
    assert len(user.seeds) == 1  # the loader's check: reset, then one act on a starting state
    res = evaluate(CFG, 7, pol, episodes=5)
    assert len(res) == 5 and pol.episodes == 5
    assert user.seeds[1:] == [episode_seed(7, k) for k in range(5)]
    assert len(set(user.seeds[1:])) == 5 and episode_seed(8, 0) != episode_seed(7, 0)
    t = pol.timing.summary()
    assert t["decisions"] == int(res.steps.sum()) and t["budget_ms"] == 1000.0  # 1 s / K = 1
    assert t["max_ms"] >= t["p95_ms"] >= 0.0


def test_a_module_from_the_current_folder(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    pkg = f"userpkg_{uuid.uuid4().hex[:8]}"
    (tmp_path / pkg).mkdir()
    (tmp_path / pkg / "__init__.py").write_text("")
    (tmp_path / pkg / "rules.py").write_text(
        "class Policy:\n    def act(self, obs):\n        return 3 if obs[6] < 100 else 0\n"
    )
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(sys, "path", list(sys.path))  # the loader may add the folder
    pol = load_user_policy(f"{pkg}.rules:Policy", CFG)
    assert pol.decide(probe_state(S)) == 0
    near = probe_state(S).copy()
    near[6] = 50.0
    assert pol.decide(near) == 3 and pol.name == f"{pkg}.rules:Policy"


def test_an_exported_policy_file(tmp_path: Path, capsys: Any) -> None:
    from agent.policy_file import load_policy, reference_states
    from harness.inprocess.components import make_learner, weights_meta

    learner = make_learner(CFG)
    learner.w[:] = np.random.default_rng(3).normal(size=learner.w.shape)
    weights = learner.save(tmp_path / "w.npz", weights_meta(CFG))
    exported = tmp_path / "policy.npz"
    assert main(["export", str(weights), "--out", str(exported)]) == 0
    pol = load_user_policy(str(exported), CFG)
    ref = load_policy(exported)
    states = reference_states(ref.meta["scenario"], 12)
    assert [pol.decide(s) for s in states] == [ref.decide(s) for s in states]
    other = with_overrides(CFG, {"scenario.relative_bearings": False})
    with pytest.raises(PolicySpecError, match=r"learned for another MDP.*relative_bearings"):
        load_user_policy(str(exported), other)


@pytest.mark.parametrize(
    "spec, says",
    [
        ("{dir}/missing.py:act", "missing.py: no such file"),
        ("{pols}:nope", "has no 'nope'; it defines AlwaysRaisesAfterCheck, Counting"),
        ("{pols}:not_callable", "not_callable is neither a function nor an object with act"),
        ("{pols}:two_args", "must take one argument"),
        ("{bad}:act", "bad.py:2: syntax error"),
        ("{raising}:act", "importing it raised KeyError"),
        ("{pols}:AlwaysRaisesAfterCheck", None),  # fine at load: it fails in the episodes
        ("no_such_pkg_xyz.mod:act", "no module named 'no_such_pkg_xyz'"),
        ("{dir}/missing.npz", "missing.npz: no such file"),
        ("sb3:{dir}/missing.zip", "missing.zip: no such file"),
        ("unknown-policy", "unknown policy 'unknown-policy'"),
    ],
)
def test_bad_specs_are_one_line_and_exit_status_2(
    tmp_path: Path, pols: Path, capsys: Any, spec: str, says: str | None
) -> None:
    (tmp_path / "bad.py").write_text("def act(obs):\n    return (0\n")
    (tmp_path / "raising.py").write_text("CONFIG = {}\nLIMIT = CONFIG['limit']\n")
    text = spec.format(dir=tmp_path, pols=pols, bad=tmp_path / "bad.py",
                       raising=tmp_path / "raising.py")  # fmt: skip
    store = str(tmp_path / "s.sqlite")
    if says is None:
        _load(pols, "AlwaysRaisesAfterCheck")
        return
    for argv in (
        ["evaluate", "--policy", text, "--episodes", "1", "--store", store],
        ["fly", "--policy", text, "--episodes", "1", "--store", store],  # before any vehicle
    ):
        assert main(argv) == 2
        cap = capsys.readouterr()
        lines = cap.err.strip().splitlines()
        assert len(lines) == 1 and "Traceback" not in cap.err, cap.err
        assert lines[0].startswith(f"evade {argv[0]}: error: --policy {text}") and says in lines[0]
    assert not Path(store).exists()  # nothing ran


def test_a_policy_that_fails_its_check_on_a_starting_state(tmp_path: Path, capsys: Any) -> None:
    (tmp_path / "p.py").write_text("def act(obs):\n    return 'left'\n")
    argv = ["evaluate", "--policy", f"{tmp_path}/p.py:act", "--store", str(tmp_path / "s")]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "on a starting state, act() returned 'left' (str), not an action: an int 0..5" in err


# -- the guard -------------------------------------------------------------------------------


def test_answers_that_are_not_actions() -> None:
    assert check_action(np.int32(5)) == 5 and check_action(np.array(2)) == 2
    for bad, says in ((6, "returned 6"), (-1, "returned -1"), (2.0, "(float)"),
                      (None, "(NoneType)"), (True, "a bool"), ("0", "(str)")):  # fmt: skip
        with pytest.raises(PolicyFaultError, match=says) as exc:
            check_action(bad)
        assert exc.value.kind == "invalid"


def test_a_fault_is_one_line_and_names_the_policy() -> None:
    def act(obs: np.ndarray) -> int:
        raise ValueError("bad\nstate\n  here")

    pol = GuardedPolicy(act, name="mine.py:act", budget_s=1.0)
    with pytest.raises(PolicyFaultError) as exc:
        pol.decide(probe_state(S))
    msg = str(exc.value)
    assert "\n" not in msg and exc.value.kind == "raised"
    assert msg.startswith("policy mine.py:act: act() raised ValueError: bad state here (")
    assert pol.faults == [msg]


def test_too_slow_inline_faults_when_it_returns() -> None:
    def act(obs: np.ndarray) -> int:
        time.sleep(0.02)  # far over the 1 ms budget
        return 0

    pol = GuardedPolicy(act, name="slow", budget_s=0.001)
    with pytest.raises(PolicyFaultError, match="over the decision budget of 1 ms") as exc:
        pol.decide(probe_state(S))
    assert exc.value.kind == "slow"


def test_threaded_guard_stops_waiting_for_a_policy_that_does_not_return() -> None:
    """The wire's guard: the ground station gets the fault at the budget (it can hold the
    vehicles); later decisions fail at once while the call still runs; once it returns the
    policy answers again."""
    release = threading.Event()
    entered = threading.Event()

    def act(obs: np.ndarray) -> int:
        if not release.is_set():
            entered.set()
            release.wait(60.0)
        return 1

    pol = GuardedPolicy(act, name="hangs", budget_s=0.05, threaded=True)
    with pytest.raises(PolicyFaultError, match="had not returned after 50 ms") as exc:
        pol.decide(probe_state(S))
    assert exc.value.kind == "slow" and entered.is_set()
    with pytest.raises(PolicyFaultError, match="has not returned; no new decision") as exc:
        pol.decide(probe_state(S))
    assert exc.value.kind == "stuck"
    release.set()
    worker = pol._worker
    assert worker is not None
    wait_for(lambda: worker.busy is not None and worker.busy.done.is_set(), 10.0, "the call")
    assert pol.decide(probe_state(S)) == 1


def test_threaded_guard_reports_what_the_policy_raised() -> None:
    def act(obs: np.ndarray) -> int:
        return {}["key"]

    pol = GuardedPolicy(act, name="p", budget_s=5.0, threaded=True)
    with pytest.raises(PolicyFaultError, match="act\\(\\) raised KeyError: 'key'"):
        pol.decide(probe_state(S))


# -- in-process: the episode aborted, the run going on or stopping --------------------------


@pytest.mark.parametrize(
    "mode, says",
    [
        ("raise", "act() raised ZeroDivisionError: division by zero (pols_"),
        ("invalid", "act() returned 6, not an action: an int 0..5"),
        ("slow", "act() took"),
    ],
)
def test_a_failed_decision_aborts_its_episode_and_the_run_goes_on(
    pols: Path, mode: str, says: str
) -> None:
    cfg = with_overrides(CFG, {"link.speed_factor": 20.0})  # budget 1 s / 20 = 50 ms
    pol = _load(pols, "Counting", cfg)
    user = pol.user
    user.FAIL_AT, user.MODE = 2, mode
    ref = evaluate(CFG, 0, "to-goal", episodes=6)
    faults: list[tuple[int, str]] = []
    res = evaluate(cfg, 0, pol, episodes=6, on_fault=lambda k, m: faults.append((k, m)))
    assert len(faults) == 1 and faults[0][0] == 2 and says in faults[0][1]
    assert "\n" not in faults[0][1]
    assert res.ending[2] == ABORT and not Ending(int(res.ending[2])).counted
    keep = np.arange(6) != 2
    assert np.array_equal(res.ending[keep], ref.ending[keep])  # the others: as to-goal's


@pytest.mark.process  # the run store records the git revision (a child process)
def test_more_than_max_aborts_in_a_row_stop_the_run(pols: Path, tmp_path: Path) -> None:
    pol = _load(pols, "AlwaysRaisesAfterCheck")
    with RunStore(tmp_path / "s.sqlite") as store:
        run = store.start_run("evaluate", CFG.model_dump(), 0)
        with pytest.raises(PolicyStoppedError, match="stopped after 4 episodes in a row") as exc:
            evaluate(CFG, 0, pol, episodes=20, store=store, run_id=run)
        rows = store.episodes(run)
    assert "no rule for this state" in str(exc.value) and "\n" not in str(exc.value)
    assert [r["ending"] for r in rows] == ["abort"] * 4  # stored, then stopped


@pytest.mark.process  # the run store records the git revision (a child process)
def test_evaluate_command_reports_timing_faults_and_exit_status(
    pols: Path, tmp_path: Path, capsys: Any
) -> None:
    store = str(tmp_path / "s.sqlite")
    argv = ["evaluate", "--policy", f"{pols}:to_goal", "--policy", "to-goal", "--episodes",
            "20", "--json", "--store", store]  # fmt: skip
    assert main(argv) == 0
    cap = capsys.readouterr()
    out = json.loads(cap.out)["policies"]
    user = out[f"{pols}:to_goal"]
    assert user["goal"] == out["to-goal"]["goal"] and user["aborted"] == 0
    assert user["decision_wall_ms"]["decisions"] > 20 and "decision_wall_ms" not in out["to-goal"]
    assert f"{pols}:to_goal: " in cap.err and "wall time per decision mean" in cap.err
    # a policy that always fails: one line per aborted episode, then the run stops (exit 2)
    argv = ["evaluate", "--policy", f"{pols}:AlwaysRaisesAfterCheck", "--episodes", "20",
            "--store", store]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    lines = [x for x in err.splitlines() if x.startswith("evade evaluate: ")]
    assert len(lines) == 5 and all("aborted, not counted" in x for x in lines[:4])
    assert lines[0].startswith("evade evaluate: episode 0: policy ")
    assert lines[4].startswith("evade evaluate: error: stopped after 4 episodes in a row")


@pytest.mark.process  # the run store records the git revision (a child process)
def test_evaluate_exit_status_1_unless_tolerated(pols: Path, tmp_path: Path, capsys: Any) -> None:
    src = pols.read_text().replace("FAIL_AT = -1", "FAIL_AT = 1")
    path = tmp_path / f"fails_once_{uuid.uuid4().hex[:6]}.py"
    path.write_text(src)
    for tolerate, status in ((0, 1), (1, 0)):
        argv = ["evaluate", "--policy", f"{path}:Counting", "--episodes", "4", "--tolerate",
                str(tolerate), "--store", str(tmp_path / "s.sqlite")]  # fmt: skip
        assert main(argv) == status
        cap = capsys.readouterr()
        assert cap.err.count("episode 1: policy ") == 1 and "1 of 4 episodes aborted" in cap.out
        assert ("exit status 1" in cap.err) == (status == 1)


def test_the_env_evaluation_takes_the_same_specs(pols: Path) -> None:
    from harness.rl.env_eval import run_policy_on_entries

    ref = evaluate(CFG, 2, f"{pols}:to_goal", episodes=30)
    e, st = run_policy_on_entries(f"{pols}:to_goal", 2, 30, cfg=CFG)
    assert np.array_equal(e, ref.ending) and np.array_equal(st, ref.steps)
    e2, _ = run_policy_on_entries("fixed-rule", 2, 30, cfg=CFG)
    assert np.array_equal(e2, evaluate(CFG, 2, "fixed-rule", episodes=30).ending)
    pol = _load(pols, "Counting", seed=2)
    pol.user.FAIL_AT = 3
    faults: list[int] = []
    e3, _ = run_policy_on_entries(pol, 2, 6, cfg=CFG, on_fault=lambda k, m: faults.append(k))
    assert faults == [3] and e3[3] == ABORT and np.array_equal(e3[:3], ref.ending[:3])


@pytest.mark.process  # the run store records the git revision (a child process)
def test_compare_tests_a_user_policy_beside_the_built_ins(
    pols: Path, tmp_path: Path, capsys: Any
) -> None:
    spec = f"{pols}:to_goal"
    argv = ["compare", "--seeds", "1", "--episodes", "40", "--eval-episodes", "30", "--workers",
            "1", "--policy", spec, "--json", "--store", str(tmp_path / "s.sqlite")]  # fmt: skip
    assert main(argv) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["policies"][spec]["goal"] == res["policies"]["to-goal"]["goal"]
    assert res["paired"][f"{spec} vs to-goal"]["b"] == 0 == res["paired"][f"{spec} vs to-goal"]["c"]
    assert res["aborted"] == {spec: 0}


# -- stable-baselines3 -----------------------------------------------------------------------


class FakeModel:
    """What the loader needs of an SB3 model: its spaces and ``predict``."""

    def __init__(self, normalized: bool = True, n_actions: int = 6) -> None:
        import gymnasium as gym

        self.observation_space = (
            gym.spaces.Box(-1.0, 1.0, (8,), dtype=np.float32)
            if normalized
            else gym.spaces.Box(0.0, 800.0, (8,), dtype=np.float64)
        )
        self.action_space = gym.spaces.Discrete(n_actions)
        self.seen: list[np.ndarray] = []

    def predict(self, obs: np.ndarray, deterministic: bool = False) -> tuple[Any, None]:
        assert deterministic
        self.seen.append(np.array(obs))
        return np.array(4), None


def test_sb3_policy_scales_observations_as_the_env_did() -> None:
    raw = probe_state(S)
    model = FakeModel()
    pol = SB3Policy(model, S)
    assert pol.scaled and pol(raw) == 4
    assert np.array_equal(model.seen[0], normalize_observation(raw, S))
    raw_model = FakeModel(normalized=False)
    assert not SB3Policy(raw_model, S).scaled
    SB3Policy(raw_model, S)(raw)
    assert np.array_equal(raw_model.seen[0], raw)
    with pytest.raises(PolicySpecError, match="Discrete\\(6\\)"):
        SB3Policy(FakeModel(n_actions=4), S)


def test_sb3_loader_through_the_guard(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    import harness.inprocess.user_policy as up

    model = FakeModel()
    zipped = tmp_path / "anything.zip"
    zipped.write_bytes(b"")
    monkeypatch.setattr(up, "load_sb3_model", lambda spec: model)
    pol = load_user_policy(f"sb3:{zipped}", CFG)
    res = evaluate(CFG, 0, pol, episodes=3)
    assert len(res) == 3 and len(model.seen) == 1 + int(res.steps.sum())  # the check + decisions


def test_sb3_algorithm_and_a_missing_extra(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    def model_zip(name: str, module: str) -> Path:
        path = tmp_path / name
        with zipfile.ZipFile(path, "w") as z:
            z.writestr("data", json.dumps({"policy_class": {"__module__": module}}))
        return path

    assert sb3_algo(parse_spec(f"sb3:{model_zip('ppo-tuned-seed0.zip', 'x')}")) == "ppo"
    dqn = model_zip("model.zip", "stable_baselines3.dqn.policies")
    assert sb3_algo(parse_spec(f"sb3:{dqn}")) == "dqn"
    assert sb3_algo(parse_spec(f"sb3:a2c:{dqn}")) == "a2c"
    ac = model_zip("other.zip", "stable_baselines3.common.policies")
    assert sb3_algo(parse_spec(f"sb3:{ac}")) == "ppo"
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # as if not installed
    with pytest.raises(PolicySpecError, match="stable_baselines3 is not installed: --policy sb3"):
        load_user_policy(f"sb3:{dqn}", CFG)
    assert main(["evaluate", "--policy", f"sb3:{dqn}", "--store", str(tmp_path / "s")]) == 2


@pytest.mark.process  # starts a child process
def test_a_real_sb3_model_plays_as_the_env_played_it(tmp_path: Path) -> None:
    """With the extra installed: an (untrained) PPO saved and loaded through ``sb3:`` ends every
    entry as ``play_model`` (the env's own normalised observations) does."""
    pytest.importorskip("stable_baselines3")
    from stable_baselines3 import PPO

    from harness.experiments.sb3_baselines import play_model
    from harness.rl.env_eval import run_policy_on_entries
    from harness.rl.gym_env import EvadeEnv

    model = PPO("MlpPolicy", EvadeEnv(CFG), seed=0, device="cpu", n_steps=64, batch_size=32)
    model.save(tmp_path / "ppo-test.zip")
    e1, s1 = play_model(PPO.load(tmp_path / "ppo-test.zip", device="cpu"), 0, 8, CFG)
    e2, s2 = run_policy_on_entries(f"sb3:{tmp_path / 'ppo-test.zip'}", 0, 8, cfg=CFG)
    assert np.array_equal(e1, e2) and np.array_equal(s1, s2)


# -- through the wire ------------------------------------------------------------------------


@pytest.mark.network
@pytest.mark.process
def test_fly_start_sim_flies_a_user_policy(pols: Path, tmp_path: Path, capsys: Any) -> None:
    pytest.importorskip("mavsdk.asyncio")
    from tests.emulated_config import emulated_config

    config = emulated_config(tmp_path / "emulated.yaml", speed_factor=10.0)
    argv = ["fly", "--config", str(config), "--start-sim", "--policy", f"{pols}:Counting",
            "--episodes", "2", "--json", "--store", str(tmp_path / "s.sqlite")]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    s = json.loads(capsys.readouterr().out)
    assert s["episodes"] == 2 and s["counted"] == 2
    pol = s["policy"]
    assert pol["name"] == f"{pols}:Counting" and pol["faults"] == 0
    assert pol["decisions"] >= 2 and pol["budget_ms"] == pytest.approx(100.0)  # 1 s / K = 10
    with RunStore(tmp_path / "s.sqlite") as store:
        assert {r["policy"] for r in store.episodes(s["run_id"])} == {f"{pols}:Counting"}


@pytest.mark.network
@pytest.mark.process
def test_a_fault_on_the_wire_holds_both_vehicles_and_the_run_goes_on(
    pols: Path, tmp_path: Path
) -> None:
    pytest.importorskip("mavsdk.asyncio")
    from groundstation.episode_types import Phase
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from tests.emulated_config import emulated_evade_config

    cfg = emulated_evade_config(speed_factor=10.0, connect_timeout=20.0)
    pol = _load(pols, "Counting", cfg, threaded=True)
    pol.user.FAIL_AT = 0  # raises at the third decision of the first episode
    with emulated_vehicles(cfg), RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(asyncio.wait_for(fly(cfg, policy=pol, episodes=2, store=store), 300))
    first, second = res.episodes
    assert first.stats.ending == Ending.ABORT and first.stats.steps == 2
    assert first.policy_fault is not None and "ZeroDivisionError" in first.policy_fault
    assert [t.phase for t in first.transitions][-1] == Phase.ABORT
    held = {v: mode for v, ph, mode in first.modes if ph == "hold"}
    assert set(held) == {"f", "e"} and "OFFBOARD" not in held.values(), first.modes
    assert second.stats.ending.counted, second.transitions  # the run went on
    assert res.policy is not None and res.policy["faults"] == 1
