"""The scheduling backends: the pool and Ray give the same results and the same store.

The Ray tests start a two-node Ray cluster on this machine (``ray start --head`` and
``ray start --address``, 1 CPU each, 127.0.0.1 only, each ``--block``ed in its own process group
so the fixture ends exactly what it started) and skip when Ray is not installed (it is an
optional extra: ``pip install -e '.[ray]'``).
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from harness.config import load_config, with_overrides
from harness.experiments.backends import (
    Chunk,
    PoolBackend,
    RayNotInstalledError,
    local_cluster,
    make_backend,
)
from harness.experiments.compare import compare, compare_many
from harness.runs.store import RunStore

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

HAVE_RAY = importlib.util.find_spec("ray") is not None
needs_ray = pytest.mark.skipif(not HAVE_RAY, reason="Ray not installed (pip install '.[ray]')")
KW: dict[str, Any] = {"train_episodes": 120, "eval_episodes": 30}
SEEDS = [0, 1]
SAME = ("policies", "paired", "paired_attack", "per_seed", "seeds")


def _job(x: int, sink: Any) -> int:
    sink.put(("job", x))
    sink.put(Chunk("r", {"x": x}))
    return x * x


def test_pool_backend_maps_in_job_order_and_relays_messages() -> None:
    """Inline (one worker): results in job order, every message reaches the driver."""
    got: list[Any] = []
    with PoolBackend(1) as b:
        assert b.map(_job, [(3,), (1,), (2,)], got.append) == [9, 1, 4]
    assert [m for m in got if isinstance(m, tuple)] == [("job", 3), ("job", 1), ("job", 2)]
    assert [m.fields["x"] for m in got if isinstance(m, Chunk)] == [3, 1, 2]


def test_make_backend_names() -> None:
    """``pool`` is always there; ``ray`` without Ray is a clear error; others are rejected."""
    assert make_backend("pool", workers=3).describe() == "pool (3 workers)"
    if not HAVE_RAY:
        with pytest.raises(RayNotInstalledError, match=r"evade\[ray\]"):
            make_backend("ray")
    with pytest.raises(ValueError, match="unknown backend"):
        make_backend("slurm")


def _episodes(store: Path, run_id: str) -> list[tuple[Any, ...]]:
    with RunStore(store) as st:
        rows = st.episodes(run_id)
    keys = ("phase", "policy", "seed", "episode", "ending", "steps", "ret", "mean_q", "sim_time")
    return sorted(tuple(r[k] for k in keys) for r in rows)


@pytest.fixture(scope="module")
def ray_address() -> Iterator[str]:
    """A two-node local Ray cluster for this module's Ray tests."""
    if not HAVE_RAY:
        pytest.skip("Ray not installed (pip install '.[ray]')")
    with local_cluster(2) as address:
        yield address


@needs_ray
def test_compare_on_a_two_node_ray_cluster_equals_the_pool(tmp_path: Path, ray_address: str):
    """Same seeds → the same summaries, the same stored episodes (written by the driver from
    the chunks the Ray tasks ship) and the same weights as the process pool; the tasks ran on
    both nodes."""
    from harness.experiments.backends import RayBackend

    cfg = load_config(None)
    store = tmp_path / "s.sqlite"
    with RunStore(store) as st:
        run_pool, run_ray = (st.start_run("compare", cfg.model_dump(), 0) for _ in range(2))
    pool = compare(cfg, SEEDS, workers=2, store_path=store, run_id=run_pool, **KW)
    seen: list[tuple[str, int]] = []
    with RayBackend(ray_address) as backend:
        ray = compare(cfg, SEEDS, backend=backend, store_path=store, run_id=run_ray,
                      progress=lambda label, n: seen.append((label, n)), **KW)  # fmt: skip
        where = backend.describe()
    assert "2 nodes" in where and "2 CPUs" in where
    for key in SAME:
        assert ray[key] == pool[key], key
    assert sum(n for label, n in seen if label.endswith("train")) == KW["train_episodes"] * 2
    assert sum(n for label, n in seen if not label.endswith("train")) == 4 * 30 * 2
    a, b = _episodes(store, run_pool), _episodes(store, run_ray)
    assert len(a) == 2 * (120 + 4 * 30) and a == b
    for wp, wr in zip(pool["weights"], ray["weights"], strict=True):
        assert Path(wr).parent.name == run_ray
        with np.load(wp) as x, np.load(wr) as y:
            assert np.array_equal(x["w"], y["w"])


@needs_ray
def test_sweep_on_ray_equals_pool(ray_address: str) -> None:
    """A two-point sweep in one map: each point's result is its own compare's, on both
    backends."""
    from harness.experiments.backends import RayBackend

    cfg = load_config(None)
    cfgs = [with_overrides(cfg, {"episode.decision_period": p}) for p in (0.5, 1.0)]
    kw = {"train_episodes": 60, "eval_episodes": 20}
    pool = compare_many(cfgs, [0], backend=PoolBackend(2), **kw)
    with RayBackend(ray_address) as backend:
        ray = compare_many(cfgs, [0], backend=backend, **kw)
    for p, r in zip(pool, ray, strict=True):
        for key in SAME:
            assert p[key] == r[key], key
    assert pool[0]["policies"] != pool[1]["policies"]  # the points differ
    alone = compare(cfgs[1], [0], workers=1, **kw)
    assert alone["policies"] == pool[1]["policies"]


def test_sweep_cli_grid_and_table(tmp_path: Path) -> None:
    """``evade sweep`` on the pool: a run per grid point in the store, a row per point."""
    store = tmp_path / "s.sqlite"
    cmd = [str(Path(sys.executable).with_name("evade")), "sweep", "--grid",
           "episode.decision_period=0.5,1.0", "--seeds", "1", "--episodes", "60",
           "--eval-episodes", "20", "--workers", "1", "--store", str(store), "--json"]  # fmt: skip
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=240)
    assert res.returncode == 0, res.stderr
    import json

    out = json.loads(res.stdout)
    assert [p["overrides"] for p in out["points"]] == [
        {"episode.decision_period": 0.5},
        {"episode.decision_period": 1.0},
    ]
    with RunStore(store) as st:
        runs = {r.run_id: r for r in st.runs()}
        assert {p["run_id"] for p in out["points"]} == set(runs)
        assert all(r.kind == "sweep" and r.status == "done" for r in runs.values())
        assert all(len(st.episodes(rid)) == 60 + 4 * 20 for rid in runs)
    bad = subprocess.run([*cmd[:3], "nokey", "--store", str(store)], capture_output=True,
                         text=True, timeout=60)  # fmt: skip
    assert bad.returncode == 2 and "expected KEY=V1" in bad.stderr
