"""The run store and the CLI: rows, JSON shape, clear errors, crash-safe writes."""

import json
import os
import signal
import sqlite3
import subprocess
import sys

import numpy as np
import pytest

from harness.cli.main import main
from harness.runs.store import RunStore
from tests.store_poll import EPISODES_SQL, poll_store

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py


def run_cli(*args):
    return subprocess.run(
        [sys.executable, "-m", "harness.cli", *args], capture_output=True, text=True, timeout=300
    )


def test_store_round_trip_and_rollback(tmp_path):
    with RunStore(tmp_path / "s.sqlite") as st:
        rid = st.start_run("train", {"a": 1}, 3)
        z = np.zeros(4)
        st.add_episodes(
            rid,
            phase="train",
            policy="sarsa",
            seed=3,
            first=0,
            ending=np.array([1, 2, 3, 4]),
            steps=np.array([5, 6, 7, 8]),
            ret=z,
            mean_q=np.full(4, np.nan),
            sim_time=z,
        )
        with pytest.raises(sqlite3.IntegrityError):  # the same episodes again: whole chunk refused
            st.add_episodes(
                rid,
                phase="train",
                policy="sarsa",
                seed=3,
                first=3,
                ending=np.array([1, 2]),
                steps=np.array([1, 1]),
                ret=z[:2],
                mean_q=z[:2],
                sim_time=z[:2],
            )
        rows = st.episodes(rid)
        assert [r["ending"] for r in rows] == ["collision", "goal", "attack", "out"]
        assert rows[0]["mean_q"] is None and len(rows) == 4
        st.finish_run(rid, "done", {"x": 1})
        info = st.run(rid)
        assert info.status == "done" and info.seed == 3 and info.config == {"a": 1}
        assert info.summary == {"x": 1}


def test_train_evaluate_compare(tmp_path):
    store = str(tmp_path / "s.sqlite")
    w = tmp_path / "w.npz"
    assert main(["train", "--episodes", "300", "--store", store, "--out", str(w)]) == 0
    assert w.exists()
    assert main(["evaluate", "--episodes", "50", "--store", store, "--weights", str(w)]) == 0
    with RunStore(store) as st:
        runs = {r.kind: r for r in st.runs()}
        assert runs["train"].status == "done" and len(st.episodes(runs["train"].run_id)) == 300
        rows = st.episodes(runs["evaluate"].run_id, phase="test")
        assert {r["policy"] for r in rows} == {"random", "fixed-rule", "to-goal", "learned"}
        assert len(rows) == 200
    r = run_cli(
        "compare",
        "--seeds",
        "2",
        "--episodes",
        "200",
        "--eval-episodes",
        "40",
        "--store",
        store,
        "--json",
        "--workers",
        "1",
    )
    assert r.returncode == 0, r.stderr
    out = json.loads(r.stdout)
    for name in ("random", "fixed-rule", "to-goal", "learned"):
        m = out["policies"][name]
        fr = [m[k] for k in ("goal", "collision", "attack", "out", "timeout")]
        assert all(0.0 <= v <= 1.0 for v in fr) and sum(fr) == pytest.approx(1.0)
        assert set(m["ci95"]) >= {"goal", "collision", "mean_steps"}
        assert m["ci95"]["goal"][0] <= m["goal"] <= m["ci95"]["goal"][1]
    assert out["episodes_per_second"]["train"] > 0 and out["episodes_per_second"]["evaluate"] > 0


def test_bad_input_gives_a_clear_error_not_a_traceback(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("sarsa: {gamma: 3}\n")
    r = run_cli("train", "--config", str(bad), "--store", str(tmp_path / "s.sqlite"))
    assert r.returncode == 2 and "sarsa.gamma" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("train", "--episodes", "-4")
    assert r.returncode == 2 and "must be ≥ 1" in r.stderr and "Traceback" not in r.stderr
    r = run_cli("evaluate", "--policy", "learned", "--store", str(tmp_path / "s.sqlite"))
    assert r.returncode == 2 and "needs --weights" in r.stderr


def test_weights_from_another_config_are_refused(tmp_path):
    store = str(tmp_path / "s.sqlite")
    w = tmp_path / "w.npz"
    assert main(["train", "--episodes", "20", "--store", store, "--out", str(w)]) == 0
    other = tmp_path / "other.yaml"
    other.write_text("tiles: {n_tilings: 16}\n")
    r = run_cli("evaluate", "--config", str(other), "--weights", str(w), "--store", store)
    assert r.returncode == 2 and "tiles.n_tilings" in r.stderr and "Traceback" not in r.stderr


def test_a_killed_run_leaves_every_committed_episode_readable(tmp_path):
    store = tmp_path / "s.sqlite"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "harness.cli",
            "train",
            "--episodes",
            "5000000",
            "--store",
            str(store),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        env={**os.environ},
    )
    try:
        n = poll_store(store, EPISODES_SQL, 1000, 120, proc, interval=0.2)
        assert n >= 1000, "training wrote no episodes in time"
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    with RunStore(store) as st:
        (run,) = st.runs()
        assert run.status == "interrupted"  # it never finished; its process is gone
        rows = st.episodes(run.run_id)
        assert len(rows) % 500 == 0 and len(rows) >= 1000  # whole chunks only
        assert [r["episode"] for r in rows] == list(range(len(rows)))


def test_compare_pool_gives_the_single_process_result(tmp_path):
    """Training and baseline tests are separate pool jobs; the merged result must not depend
    on how they were scheduled."""
    from harness.config import load_config
    from harness.experiments.compare import compare, seed_jobs

    assert [(j.seed, j.policy) for j in seed_jobs([0, 1])][:2] == [(0, None), (1, None)]
    cfg = load_config(None)
    kw = dict(train_episodes=120, eval_episodes=30)
    one = compare(cfg, [0, 1], workers=1, **kw)
    two = compare(cfg, [0, 1], workers=2, store_path=tmp_path / "s.sqlite", run_id=None, **kw)
    assert one["policies"] == two["policies"] and one["seeds"] == two["seeds"] == [0, 1]
