"""What a report is drawn from: a ``reproduce`` run read back from the run store (its episodes,
summary and config, the ``fly`` run of its wire check) and its artefacts (``tracks.json``)."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from harness.runs.store import RunStore

ENDINGS = ("collision", "goal", "attack", "out", "timeout")  # counted endings, plot order
TEST_FIGURES = {"random": (11, 12), "fixed-rule": (13, 14), "learned": (15, 16)}
TRACKS_FILE = "tracks.json"


@dataclass
class Curves:
    """Per-seed episode arrays of one phase and policy, cut to a common length (episodes)."""

    seeds: list[int]
    ending: np.ndarray  # (seeds, episodes) of ending names (str)
    steps: np.ndarray  # (seeds, episodes) decisions per episode
    mean_q: np.ndarray  # (seeds, episodes) mean Q over the episode's decisions (NaN if none)

    @property
    def episodes(self) -> int:
        """Episodes per seed."""
        return int(self.steps.shape[1]) if self.steps.ndim == 2 else 0


@dataclass
class RunData:
    """What a report is drawn from."""

    run_id: str
    summary: dict[str, Any]
    config: dict[str, Any]
    train: Curves | None
    test: dict[str, Curves] = field(default_factory=dict)
    wire: list[dict[str, Any]] = field(default_factory=list)  # episode rows of the fly run
    tracks: list[dict[str, Any]] = field(default_factory=list)


def _curves(rows: list[tuple[Any, ...]]) -> Curves | None:
    """Rows (seed, ending, steps, mean_q) ordered by seed, episode → per-seed arrays."""
    if not rows:
        return None
    by_seed: dict[int, list[tuple[Any, ...]]] = {}
    for r in rows:
        by_seed.setdefault(int(r[0]), []).append(r)
    seeds = sorted(by_seed)
    n = min(len(v) for v in by_seed.values())
    ending = np.array([[r[1] for r in by_seed[s][:n]] for s in seeds], dtype=object)
    steps = np.array([[r[2] for r in by_seed[s][:n]] for s in seeds], dtype=float)
    q = np.array(
        [[np.nan if r[3] is None else r[3] for r in by_seed[s][:n]] for s in seeds], dtype=float
    )
    return Curves(seeds, ending, steps, q)


def load_run(store: RunStore, run_id: str) -> RunData:
    """Read a ``reproduce`` run (and its wire-check ``fly`` run) from the store."""
    info = store.run(run_id)
    summary = info.summary or {}
    q = (
        "SELECT seed, ending, steps, mean_q FROM episodes WHERE run_id = ? AND phase = ?"
        " AND policy = ? ORDER BY seed, episode"
    )
    train = _curves(store.fetchall(q, (run_id, "train", "sarsa")))
    test = {}
    for (policy,) in store.fetchall(
        "SELECT DISTINCT policy FROM episodes WHERE run_id = ? AND phase = 'test'", (run_id,)
    ):
        c = _curves(store.fetchall(q, (run_id, "test", policy)))
        if c is not None:
            test[policy] = c
    wire_rows: list[dict[str, Any]] = []
    wire_id = (summary.get("wire") or {}).get("run_id")
    if wire_id:
        wire_rows = store.episodes(wire_id)
    tracks: list[dict[str, Any]] = []
    path = store.run_dir(run_id) / TRACKS_FILE  # a crafted run id: StoreError, no path
    if path.exists():
        tracks = json.loads(path.read_text())
    return RunData(run_id, summary, info.config, train, test, wire_rows, tracks)
