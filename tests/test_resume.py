"""Crash-safe, resumable runs (issue 13, item 6): checkpoints committed with every chunk,
``evade train --resume`` bit-identical to an uninterrupted run, runs whose process is gone shown
as interrupted, SIGTERM handled as Ctrl-C."""

from __future__ import annotations

import json
import os
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.config import load_config, with_overrides
from harness.experiments.compare import train
from harness.inprocess.checkpoint import CheckpointError, read_checkpoint
from harness.runs.provenance import owner_alive, process_owner
from harness.runs.store import RunStore
from tests.emulated_config import emulated_config
from tests.store_poll import EPISODES_SQL, poll_store

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

EPISODE_COLUMNS = ("phase", "policy", "seed", "episode", "ending", "steps", "ret", "mean_q",
                   "sim_time")  # fmt: skip


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "harness.cli", *args], capture_output=True,
                          text=True, timeout=timeout)  # fmt: skip


def _rows(store: RunStore, run_id: str) -> list[tuple[Any, ...]]:
    return [tuple(r[c] for c in EPISODE_COLUMNS) for r in store.episodes(run_id)]


def _weights(path: Path) -> dict[str, np.ndarray]:
    with np.load(path, allow_pickle=False) as data:
        return {k: np.array(data[k]) for k in data.files if k != "meta"}


def _assert_same_weights(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert sorted(a) == sorted(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == b[k].tobytes(), f"{k} differs"  # bit for bit, NaN-safe


CKPT_SQL = (
    "SELECT MAX(CAST(json_extract(checkpoint, '$.episodes') AS INTEGER)) FROM runs"
    " WHERE status = 'running'"
)


def test_checkpoint_resume_in_process_is_bit_identical(tmp_path: Path) -> None:
    """Joint tilings (the IHT) and every stream: killed between a checkpoint file and its
    transaction, the orphan file is ignored and the run resumes from the committed one."""
    cfg = with_overrides(load_config(None), {"tiles.joint": [["d_fe", "om_e"]],
                                             "train.episodes": 2000})  # fmt: skip
    with RunStore(tmp_path / "s.sqlite") as store:
        ref_id = store.start_run("train", cfg.model_dump(), 5)
        l_ref, _ = train(cfg, 5, store=store, run_id=ref_id,
                         checkpoint_dir=store.artefact_dir(ref_id))  # fmt: skip
        run_id = store.start_run("train", cfg.model_dump(), 5)
        folder = store.artefact_dir(run_id)
        real_add = store.add_episodes
        calls = {"n": 0}

        def dying_add(*a: Any, **k: Any) -> None:
            calls["n"] += 1
            if calls["n"] == 3:  # the third chunk's checkpoint is written, its commit never is
                raise KeyboardInterrupt
            real_add(*a, **k)

        store.add_episodes = dying_add  # type: ignore[method-assign]
        with pytest.raises(KeyboardInterrupt):
            train(cfg, 5, store=store, run_id=run_id, checkpoint_dir=folder)
        store.add_episodes = real_add  # type: ignore[method-assign]
        info = store.run(run_id)
        assert info.checkpoint == {"episodes": 1000, "file": "checkpoint_000001000.npz"}
        assert len(store.episodes(run_id)) == 1000
        assert (folder / "checkpoint_000001500.npz").exists()  # the orphan
        ckpt = read_checkpoint(folder / info.checkpoint["file"])
        assert ckpt.episodes == 1000 and len(ckpt.iht_keys) > 0
        learner, res = train(cfg, 5, store=store, run_id=run_id, checkpoint_dir=folder,
                             resume=ckpt)  # fmt: skip
        assert len(res) == 1000
        assert np.array_equal(learner.w, l_ref.w) and learner.w.tobytes() == l_ref.w.tobytes()
        for mine, ref in zip(learner.coder.iht_arrays(), l_ref.coder.iht_arrays(), strict=True):
            assert np.array_equal(mine, ref)
        assert np.array_equal(learner.coder.stats, l_ref.coder.stats)
        assert _rows(store, run_id) == _rows(store, ref_id)
        assert sorted(p.name for p in folder.glob("checkpoint_*")) == ["checkpoint_000002000.npz"]


def test_resume_on_jsbsim_is_bit_identical(tmp_path: Path) -> None:
    """The Python world loop on JSBSim (a fresh FDM per episode, seeded from f's and e's
    streams): interrupted after its first chunk, resumed, the same as uninterrupted."""
    pytest.importorskip("jsbsim")
    from harness.inprocess.batch import WORLD_CHUNK

    cfg = with_overrides(
        load_config(None), {"dynamics.model": "jsbsim", "train.episodes": 2 * WORLD_CHUNK}
    )

    def stop(label: str, n: int) -> None:
        raise KeyboardInterrupt  # after the first chunk's commit

    with RunStore(tmp_path / "s.sqlite") as store:
        ref = store.start_run("train", cfg.model_dump(), 2)
        l_ref, _ = train(cfg, 2, store=store, run_id=ref,
                         checkpoint_dir=store.artefact_dir(ref))  # fmt: skip
        rid = store.start_run("train", cfg.model_dump(), 2)
        folder = store.artefact_dir(rid)
        with pytest.raises(KeyboardInterrupt):
            train(cfg, 2, store=store, run_id=rid, checkpoint_dir=folder, progress=stop)
        ckpt = read_checkpoint(folder / store.run(rid).checkpoint["file"])
        assert ckpt.episodes == WORLD_CHUNK
        learner, _ = train(cfg, 2, store=store, run_id=rid, checkpoint_dir=folder,
                           resume=ckpt)  # fmt: skip
        assert learner.w.tobytes() == l_ref.w.tobytes()
        assert _rows(store, rid) == _rows(store, ref)


def test_kill9_then_resume_ends_bit_identical(tmp_path: Path) -> None:
    store = tmp_path / "s.sqlite"
    n = "3000"
    ref = _cli("train", "--episodes", n, "--seed", "11", "--store", str(store))
    assert ref.returncode == 0, ref.stderr
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "train", "--episodes", n, "--seed", "11",
         "--store", str(store)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    try:
        got = poll_store(store, CKPT_SQL, 1000, 120, proc)
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    if proc.returncode == 0:
        pytest.fail("the run finished before it could be killed; raise the episode count")
    assert got >= 1000, "no checkpoint in time"
    with RunStore(store) as st:
        by_status = {r.status: r for r in st.runs()}
        assert sorted(by_status) == ["done", "interrupted"]  # the killed run's pid is gone
        killed, done = by_status["interrupted"], by_status["done"]
        k = killed.checkpoint["episodes"]
        assert 1000 <= k < 3000 and len(st.episodes(killed.run_id)) >= k
    listed = json.loads(_cli("runs", "--json", "--store", str(store)).stdout)
    assert {r["run_id"]: r["status"] for r in listed}[killed.run_id] == "interrupted"
    res = _cli("train", "--resume", killed.run_id, "--store", str(store))
    assert res.returncode == 0, res.stderr
    assert f"resumed at episode {k}" in res.stdout
    with RunStore(store) as st:
        assert st.run(killed.run_id).status == "done"
        assert _rows(st, killed.run_id) == _rows(st, done.run_id)
        assert len(st.episodes(killed.run_id)) == 3000
        w_ref = Path(st.run(done.run_id).summary["weights"])
        w_res = Path(st.run(killed.run_id).summary["weights"])
    _assert_same_weights(_weights(w_res), _weights(w_ref))
    again = _cli("train", "--resume", killed.run_id, "--store", str(store))
    assert again.returncode == 2 and "is done" in again.stderr and "Traceback" not in again.stderr


def test_a_resumed_run_killed_again_still_ends_bit_identical(tmp_path: Path) -> None:
    """kill -9, resume, kill -9 the resumed process, resume again: the same as uninterrupted."""
    store = tmp_path / "s.sqlite"
    args = ["--episodes", "4000", "--seed", "23", "--store", str(store)]
    ref = _cli("train", *args)
    assert ref.returncode == 0, ref.stderr
    cmd = [sys.executable, "-m", "harness.cli", "train"]
    run_id = None
    for extra, at in ((args, 1000), (None, 2500)):
        if extra is None:  # resume the killed run, then kill it again
            extra = ["--resume", str(run_id), "--store", str(store)]
        proc = subprocess.Popen(cmd + extra, stdout=subprocess.DEVNULL,
                                stderr=subprocess.DEVNULL)  # fmt: skip
        try:
            got = poll_store(store, CKPT_SQL, at, 120, proc)
        finally:
            proc.send_signal(signal.SIGKILL)
            proc.wait(timeout=30)
        assert proc.returncode == -signal.SIGKILL and got >= at, (proc.returncode, got)
        with RunStore(store) as st:
            (killed,) = [r for r in st.runs() if r.status == "interrupted"]
            run_id = killed.run_id
    res = _cli("train", "--resume", str(run_id), "--store", str(store))
    assert res.returncode == 0, res.stderr
    with RunStore(store) as st:
        (done,) = [r for r in st.runs() if r.run_id != run_id]
        assert _rows(st, run_id) == _rows(st, done.run_id) and len(_rows(st, run_id)) == 4000
        w_ref = _weights(Path(st.run(done.run_id).summary["weights"]))
        w_res = _weights(Path(st.run(run_id).summary["weights"]))
    _assert_same_weights(w_res, w_ref)


def _default_sigint() -> None:
    signal.signal(signal.SIGINT, signal.SIG_DFL)


@pytest.mark.parametrize(
    ("sig", "code", "says"), [(signal.SIGTERM, 143, "SIGTERM"), (signal.SIGINT, 130, "interrupted")]
)
def test_sigterm_train_marks_interrupted_and_exits_143(
    tmp_path: Path, sig: signal.Signals, code: int, says: str
) -> None:
    """SIGTERM as Ctrl-C: the run marked interrupted, its checkpoint matching the episodes."""
    store = tmp_path / "s.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "train", "--episodes", "5000000", "--store",
         str(store)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        # SIGINT as a terminal sends it: a suite started in the background (`make test &`, a
        # CI runner without job control) passes SIGINT on ignored, and Python then installs
        # no KeyboardInterrupt handler — the child would train on, as any program would
        preexec_fn=_default_sigint,
    )  # fmt: skip
    try:
        got = poll_store(store, CKPT_SQL, 500, 120, proc)
        assert got >= 500, "no checkpoint in time"
        proc.send_signal(sig)
        _, stderr = proc.communicate(timeout=60)  # a bound for a hang (2 s here)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == code, stderr
    assert "Traceback" not in stderr and says in stderr
    with RunStore(store) as st:
        (run,) = st.runs()
        assert run.status == "interrupted"
        rows = st.episodes(run.run_id)
        assert len(rows) >= run.checkpoint["episodes"] >= 500
        assert [r["episode"] for r in rows] == list(range(len(rows)))
        folder = st.artefact_dir(run.run_id)
        assert read_checkpoint(folder / run.checkpoint["file"]).episodes == len(rows)


def test_a_run_whose_process_is_gone_is_interrupted(tmp_path: Path) -> None:
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait(timeout=30)
    mine = process_owner()
    assert owner_alive(mine) is True
    assert owner_alive({**mine, "pid": dead.pid}) is False
    assert owner_alive({**mine, "start": (mine["start"] or 0) + 1}) is False  # pid reused
    assert owner_alive({**mine, "host": socket.gethostname() + "-elsewhere"}) is None
    assert owner_alive(None) is None
    path = tmp_path / "s.sqlite"
    with RunStore(path) as st:
        alive = st.start_run("train", {}, 0)
        gone = st.start_run("train", {}, 1)
        other = st.start_run("train", {}, 2)
        st.db.execute("UPDATE runs SET owner = ? WHERE run_id = ?",
                      (json.dumps({**mine, "pid": dead.pid}), gone))  # fmt: skip
        st.db.execute("UPDATE runs SET owner = ? WHERE run_id = ?",
                      (json.dumps({**mine, "host": "another-host"}), other))  # fmt: skip
        st.db.commit()
        status = {r.run_id: r.status for r in st.runs()}
        assert status == {alive: "running", gone: "interrupted", other: "running"}
    with sqlite3.connect(path) as db:  # marked in the store too
        assert db.execute("SELECT status FROM runs WHERE run_id = ?", (gone,)).fetchone() == (
            "interrupted",
        )
    r = _cli("train", "--resume", alive, "--store", str(path))
    assert r.returncode == 2 and "still running" in r.stderr and "Traceback" not in r.stderr


def test_an_old_store_gains_the_columns(tmp_path: Path) -> None:
    path = tmp_path / "old.sqlite"
    with sqlite3.connect(path) as db:
        db.execute("CREATE TABLE runs (run_id TEXT PRIMARY KEY, kind TEXT NOT NULL, created TEXT"
                   " NOT NULL, seed INTEGER, config TEXT NOT NULL, git_rev TEXT, versions TEXT"
                   " NOT NULL, via TEXT NOT NULL DEFAULT 'inprocess', status TEXT NOT NULL"
                   " DEFAULT 'running', summary TEXT)")  # fmt: skip
        db.execute("INSERT INTO runs (run_id, kind, created, config, versions) VALUES "
                   "('r', 'train', '2026', '{}', '{}')")  # fmt: skip
    with RunStore(path) as st:
        (run,) = st.runs()
        assert run.status == "running" and run.owner is None and run.checkpoint is None


def test_a_bad_checkpoint_is_one_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "checkpoint_000000500.npz"
    bad.write_bytes(b"PK\x03\x04 truncated")
    with pytest.raises(CheckpointError, match="not a usable checkpoint"):
        read_checkpoint(bad)
    cfg = load_config(None)
    with RunStore(tmp_path / "s.sqlite") as st:
        rid = st.start_run("train", cfg.model_dump(), 0)
        st.set_checkpoint(rid, {"episodes": 500, "file": bad.name})
        st.finish_run(rid, "interrupted")
        os.replace(bad, st.artefact_dir(rid) / bad.name)
    r = _cli("train", "--resume", rid, "--store", str(tmp_path / "s.sqlite"))
    assert r.returncode == 2 and "not a usable checkpoint" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr


def test_sigterm_fly_holds_and_marks_interrupted(tmp_path: Path) -> None:
    """``evade fly --start-sim`` against the emulator on free ports, SIGTERM mid-run."""
    pytest.importorskip("mavsdk.asyncio")
    config = emulated_config(tmp_path / "c.yaml", speed_factor=10.0)
    store = tmp_path / "runs" / "s.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "fly", "--config", str(config),
         "--start-sim", "--episodes", "50", "--store", str(store), "--tlog"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        got = poll_store(store, EPISODES_SQL, 1, 240, proc)
        assert got >= 1, f"no episode in time: {proc.poll()}"
        t_term = time.time()
        proc.send_signal(signal.SIGTERM)
        _, stderr = proc.communicate(timeout=90)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=30)
    assert proc.returncode == 143, stderr[-2000:]
    assert "Traceback" not in stderr and "interrupted after" in stderr
    with RunStore(store) as st:
        (run,) = st.runs()
        assert run.status == "interrupted" and run.summary["status"] == "interrupted"
        assert len(st.episodes(run.run_id)) >= 1
        folder = st.artefact_dir(run.run_id)
    mavutil = pytest.importorskip("pymavlink.mavutil")
    for name, sysid in (("f", 1), ("e", 2)):  # each vehicle was told to hold after the signal
        log = mavutil.mavlink_connection(str(folder / f"{name}.tlog"))
        holds = 0
        for _ in range(2_000_000):  # bounded: a tlog of a short run is far smaller
            m = log.recv_match(type="COMMAND_LONG")
            if m is None:
                break
            if (
                m.get_srcSystem() != sysid
                and m.command == 176
                and m._timestamp >= t_term - 1
                and (int(m.param2), int(m.param3)) == (4, 3)
            ):  # AUTO.LOITER (Hold)
                holds += 1
        assert holds >= 1, f"no hold sent to {name} after SIGTERM"
