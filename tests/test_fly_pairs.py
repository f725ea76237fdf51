"""``evade fly --pairs P``: several emulated vehicle pairs share one run's episodes.

Through the CLI, as a user runs it: a P = 1 run and a P = 2 run of the same seed. Both pairs
fly, on separate port blocks; the store has every episode of the P = 2 run exactly once, and
episode k of either run started from the same drawn entry.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from harness.runs.store import RunStore
from tests.emulated_config import emulated_config

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pytest.importorskip("mavsdk.asyncio")

ROOT = Path(__file__).resolve().parents[1]
EPISODES = 4


def _config(tmp_path: Path) -> Path:
    # this test is about pairs, entries and the store, not link loss: a loaded machine can
    # starve a ground station for seconds, which the default 3 s would call a lost link
    return emulated_config(tmp_path / "pairs.yaml", connect_timeout=30.0, link_timeout=15.0)


def _fly(tmp_path: Path, config: Path, *extra: str) -> dict:
    cmd = [sys.executable, "-m", "harness.cli", "fly", "--config", str(config), "--start-sim",
           "--policy", "fixed-rule", "--episodes", str(EPISODES), "--speed-factor", "10",
           "--store", str(tmp_path / "s.sqlite"), "--json", "--tolerate", str(EPISODES),
           *extra]  # fmt: skip
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    out = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=600)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout)


def _entries(tmp_path: Path, run_id: str) -> list[dict]:
    return json.loads((tmp_path / run_id / "entries.json").read_text())


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    """The P = 1 run (``fly`` without --pairs): its folder, config and summary."""
    tmp = tmp_path_factory.mktemp("single")
    config = _config(tmp)
    return tmp, config, _fly(tmp, config)


@pytest.mark.parametrize("stations", ["process", "loop"])
def test_two_pairs_fly_every_episode_once_from_the_same_entries(single, stations):
    tmp_path, config, one = single
    two = _fly(tmp_path, config, "--pairs", "2", "--stations", stations)
    assert one["pairs"] == 1 and two["pairs"] == 2 and two["stations"] == stations
    assert two["episodes"] == EPISODES
    ports = two["autopilot"]["ports"]
    assert len(set(ports)) == 2  # each pair on its own port block
    with RunStore(tmp_path / "s.sqlite") as store:
        rows = store.episodes(two["run_id"])
    assert sorted(r["episode"] for r in rows) == list(range(EPISODES))  # each once
    assert {r["via"] for r in rows} == {"mavlink"}
    e1, e2 = _entries(tmp_path, one["run_id"]), _entries(tmp_path, two["run_id"])
    assert {r["pair"] for r in e2} == {0, 1}  # both pairs flew
    assert [r["episode"] for r in e1] == [r["episode"] for r in e2] == list(range(EPISODES))
    # episode k started from entry k, whichever pair flew it
    assert [r["entry"] for r in e2] == [r["entry"] for r in e1]
    assert all(r["entry"] is not None for r in e1)
    # trust by default for pairs too: each pair's links through its own router, signed
    assert set(two["router"]) == {"pair0", "pair1"} and two["autopilot"]["signing"] is True
    assert all(two["router"][p]["f"]["signing"] for p in ("pair0", "pair1"))


def test_two_pairs_train_one_learner(tmp_path):
    """``--pairs 2 --stations loop --train``: both pairs learn into one Sarsa learner; every
    episode is stored once (phase train, policy sarsa) and the weights are saved."""
    config = _config(tmp_path)
    two = _fly(tmp_path, config, "--pairs", "2", "--stations", "loop", "--train")
    assert two["pairs"] == 2 and two["episodes"] == EPISODES
    with RunStore(tmp_path / "s.sqlite") as store:
        rows = store.episodes(two["run_id"])
    assert sorted(r["episode"] for r in rows) == list(range(EPISODES))
    assert {(r["phase"], r["policy"]) for r in rows} == {("train", "sarsa")}
    assert two["weights"] and Path(two["weights"]).stat().st_size > 0
    assert {r["pair"] for r in _entries(tmp_path, two["run_id"])} == {0, 1}


def test_pairs_need_start_sim_and_test_episodes(tmp_path):
    config = _config(tmp_path)
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    for extra, says in ((["--pairs", "2"], "--start-sim"),
                        (["--pairs", "2", "--start-sim", "--train"], "--train")):  # fmt: skip
        out = subprocess.run(
            [sys.executable, "-m", "harness.cli", "fly", "--config", str(config), *extra,
             "--store", str(tmp_path / "s.sqlite")],
            cwd=ROOT, env=env, capture_output=True, text=True, timeout=120,
        )  # fmt: skip
        assert out.returncode == 2 and says in out.stderr and "Traceback" not in out.stderr
