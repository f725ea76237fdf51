"""Training checkpoints: everything a Sarsa training run needs to continue bit for bit.

A checkpoint holds, after ``episodes`` episodes of a run:

- the learner's weights ``w`` and traces ``z`` (:class:`agent.sarsa.SarsaLearner`);
- the tile coder's index hash table (joint tilings; keys and indices in insertion order) and
  its counters ``[entries used, collisions]`` (:class:`agent.tiles.TileCoder`);
- the state of every random generator of the run (``bit_generator.state`` of the four streams
  of :func:`harness.inprocess.world.spawn_streams`: entry, f, e, policy).

That is all the state there is between two batches: the compiled loop
(:func:`harness.inprocess.fastloop.run_batch`) keeps nothing across calls besides these arrays and
Generators (its per-episode variables are reset at every episode's start), and the Python world
loop builds its agent afresh every batch.

Files are written atomically into the run's folder (a temporary file in the same folder,
fsync, ``os.replace``, fsync of the folder) under a name carrying the episode count
(``checkpoint_<episodes>.npz``), *before* the transaction that commits the chunk's episodes
together with the pointer to the file (:meth:`harness.runs.store.RunStore.add_episodes`). So after
a kill -9 at any moment the store names a checkpoint consistent with its episode prefix; a
file written for a chunk whose transaction never committed is an orphan, removed on resume.
"""

from __future__ import annotations

import json
import os
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.learner import Learner
from harness.config import ConfigError
from harness.inprocess.world import Streams

STREAMS = ("entry", "f", "e", "policy")
"""The fields of :class:`harness.inprocess.world.Streams`, in the order they are spawned."""

FORMAT = 1
"""Checkpoint format version (in the file's meta)."""


class CheckpointError(ConfigError):
    """A checkpoint cannot be used; one line naming the file and why (CLI: exit 2)."""


@dataclass
class TrainCheckpoint:
    """The state of a training run after ``episodes`` episodes (see the module docstring)."""

    episodes: int
    total: int
    seed: int
    w: np.ndarray
    z: np.ndarray
    iht_keys: np.ndarray
    iht_values: np.ndarray
    iht_stats: np.ndarray
    streams: dict[str, dict[str, Any]]
    meta: dict[str, Any] = field(default_factory=dict)
    """Anything else the run wants back (weights meta, the ``--out`` path)."""


def checkpoint_name(episodes: int) -> str:
    """The file name of the checkpoint after ``episodes`` episodes."""
    return f"checkpoint_{episodes:09d}.npz"


def capture(
    learner: Learner,
    streams: Streams,
    *,
    episodes: int,
    total: int,
    seed: int,
    meta: dict[str, Any] | None = None,
) -> TrainCheckpoint:
    """A checkpoint of the current state (copies: later learning does not change it)."""
    keys, values = learner.coder.iht_arrays()
    return TrainCheckpoint(
        episodes=episodes,
        total=total,
        seed=seed,
        w=learner.w.copy(),
        z=learner.z.copy(),
        iht_keys=keys,
        iht_values=values,
        iht_stats=learner.coder.stats.copy(),
        streams={name: getattr(streams, name).bit_generator.state for name in STREAMS},
        meta=dict(meta or {}),
    )


def restore(ckpt: TrainCheckpoint, learner: Learner, streams: Streams) -> None:
    """Put the checkpoint's state into ``learner`` (weights, traces, its coder's index hash
    table) and ``streams`` (in place: the compiled loop keeps using the same arrays and Generators).

    Raises:
        CheckpointError: the arrays do not fit this learner (another configuration).
    """
    if ckpt.w.shape != learner.w.shape or ckpt.z.shape != learner.z.shape:
        raise CheckpointError(
            f"checkpoint weights {ckpt.w.shape} / traces {ckpt.z.shape} do not fit the run's "
            f"learner {learner.w.shape} / {learner.z.shape}"
        )
    learner.w[:] = ckpt.w
    learner.z[:] = ckpt.z
    learner.coder.restore_iht(ckpt.iht_keys, ckpt.iht_values)
    learner.coder.stats[:] = ckpt.iht_stats
    for name in STREAMS:
        getattr(streams, name).bit_generator.state = ckpt.streams[name]


def _fsync_dir(folder: Path) -> None:
    """fsync a directory so that a rename in it survives a power cut (best effort)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_checkpoint(path: str | Path, ckpt: TrainCheckpoint) -> Path:
    """Write ``ckpt`` to ``path`` atomically: temp file, fsync, ``os.replace``, fsync folder."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    head = {
        "format": FORMAT,
        "episodes": ckpt.episodes,
        "total": ckpt.total,
        "seed": ckpt.seed,
        "streams": ckpt.streams,
        "meta": ckpt.meta,
    }
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            np.savez(
                fh,
                w=ckpt.w,
                z=ckpt.z,
                iht_keys=ckpt.iht_keys,
                iht_values=ckpt.iht_values,
                iht_stats=ckpt.iht_stats,
                head=np.array(json.dumps(head, sort_keys=True)),
            )
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    _fsync_dir(path.parent)
    return path


def read_checkpoint(path: str | Path) -> TrainCheckpoint:
    """Read a checkpoint written by :func:`write_checkpoint`.

    Raises:
        CheckpointError: missing, truncated, not a checkpoint, or non-finite weights.
    """
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            head = json.loads(str(data["head"]))
            arrays = {
                k: np.array(data[k]) for k in ("w", "z", "iht_keys", "iht_values", "iht_stats")
            }
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        reason = str(exc) or type(exc).__name__
        raise CheckpointError(f"{path}: not a usable checkpoint ({reason})") from None
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise CheckpointError(f"{path}: not an evade checkpoint of format {FORMAT}")
    if not (np.isfinite(arrays["w"]).all() and np.isfinite(arrays["z"]).all()):
        raise CheckpointError(f"{path}: non-finite weights or traces; refusing to use them")
    streams = head.get("streams")
    if not isinstance(streams, dict) or set(streams) != set(STREAMS):
        raise CheckpointError(f"{path}: the random generators' states are missing")
    return TrainCheckpoint(
        episodes=int(head["episodes"]),
        total=int(head["total"]),
        seed=int(head["seed"]),
        streams=streams,
        meta=dict(head.get("meta") or {}),
        **arrays,
    )


def prune(folder: Path, keep: str | None) -> None:
    """Remove every checkpoint file (and leftover temporary file) in ``folder`` but ``keep``."""
    for p in list(folder.glob("checkpoint_*.npz")) + list(folder.glob(".checkpoint_*.npz.tmp-*")):
        if p.name != keep:
            p.unlink(missing_ok=True)
