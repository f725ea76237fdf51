"""``evade compare`` on the process pool vs on Ray (a two-node local Ray cluster).

The same 5-seed compare as `make run`'s (``EPISODES`` learning, ``EVAL`` test episodes per policy),
run as the command a user types, once with ``--backend pool --workers 2`` and once with
``--backend ray --ray-address`` against a cluster of two 1-CPU nodes started on this machine
(:func:`harness.experiments.backends.local_cluster`; its start-up is timed apart). Wall times
include process start, JIT warm-up and writing the store; the numbers must be equal. Skipped when
Ray is not installed.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

SEEDS, EPISODES, EVAL = 5, 14_362, 1_200  # the quick profile's budget (make run)
SAME = ("policies", "paired", "per_seed", "seeds")


def _compare(store: Path, *backend: str) -> tuple[float, dict[str, Any]]:
    evade = str(Path(sys.executable).with_name("evade"))
    cmd = ["nice", "-n", "15", evade, "compare", "--seeds", str(SEEDS), "--episodes",
           str(EPISODES), "--eval-episodes", str(EVAL), "--store", str(store), "--json",
           *backend]  # fmt: skip
    t0 = time.perf_counter()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=1800, check=True)
    return time.perf_counter() - t0, json.loads(res.stdout)


def run() -> dict[str, Any]:
    """Time both backends on the same compare; check that their numbers are the same."""
    if importlib.util.find_spec("ray") is None:
        return {"skipped": "Ray not installed (pip install -e '.[ray]')"}
    from harness.experiments.backends import local_cluster

    out: dict[str, Any] = {"seeds": SEEDS, "train_episodes": EPISODES, "eval_episodes": EVAL}
    with tempfile.TemporaryDirectory(prefix="evade-bench-") as tmp:
        store = Path(tmp) / "s.sqlite"
        out["pool_s"], pool = _compare(store, "--backend", "pool", "--workers", "2")
        t0 = time.perf_counter()
        with local_cluster(2) as address:
            out["ray_cluster_start_s"] = time.perf_counter() - t0
            out["ray_s"], ray = _compare(store, "--backend", "ray", "--ray-address", address)
            out["ray_backend"] = ray.get("backend")
            t1 = time.perf_counter()
        out["ray_cluster_stop_s"] = time.perf_counter() - t1
    out["pool_backend"] = pool.get("backend")
    out["same_numbers"] = all(pool[k] == ray[k] for k in SAME)
    out["ray_over_pool"] = out["ray_s"] / out["pool_s"]
    return out


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
