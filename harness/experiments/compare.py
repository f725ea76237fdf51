"""Experiments over the in-process paths: train, evaluate, compare (seeds as backend jobs).

Every experiment writes its run and episodes to the :class:`harness.runs.store.RunStore` chunk by
chunk and its artefacts (weights) to ``runs/<run-id>/``; :func:`train` given a checkpoint folder
writes a :mod:`harness.inprocess.checkpoint` with every chunk and continues from one bit for bit.
Episode speeds are per process and exclude JIT compilation (a one-episode warm-up on throwaway state
runs first).
"""

from __future__ import annotations

import sys
import tempfile
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.learner import Learner
from agent.mdp import E_ABORT, E_LINK_LOST, E_NONE, ENDING_NAMES
from agent.policies import Policy
from harness.config import EvadeConfig, parse_config
from harness.experiments.backends import Backend, Chunk, PoolBackend
from harness.inprocess.batch import BatchResult, FaultCallback, run_episodes
from harness.inprocess.checkpoint import TrainCheckpoint, capture, checkpoint_name, prune, restore
from harness.inprocess.checkpoint import write_checkpoint as _write_checkpoint
from harness.inprocess.components import POLICIES, make_learner, weights_meta
from harness.inprocess.user_policy import is_builtin, load_user_policy
from harness.inprocess.world import EVALUATE, TRAIN, spawn_streams
from harness.report.stats import (
    BASELINES,
    PAIRS,
    paired_comparisons,
    per_seed_metrics,
    summarise,
)
from harness.runs.store import RunStore

Progress = Callable[[str, int], None]  # (task label, episodes just finished)
_GOAL, _ATTACK = ENDING_NAMES.index("goal"), ENDING_NAMES.index("attack")
_COUNTED = [k for k in range(len(ENDING_NAMES)) if k not in (E_NONE, E_LINK_LOST, E_ABORT)]


def _noop(label: str, n: int) -> None:
    pass


def warm_up(cfg: EvadeConfig) -> None:
    """Compile (or load from cache) the kernels so that timings exclude the JIT."""
    if cfg.dynamics.model != "kinematic":
        return
    learner = make_learner(cfg)
    run_episodes(
        cfg,
        n=1,
        policy="learned",
        streams=spawn_streams(0),
        learner=learner,
        learning=True,
    )
    for policy in POLICIES:
        run_episodes(
            cfg,
            n=1,
            policy=policy,
            streams=spawn_streams(0),
            learner=learner if policy == "learned" else None,
        )


class _ShipStore:
    """Stands in for the store in a job that does not share the driver's filesystem: every
    chunk goes to the driver as a :class:`harness.experiments.backends.Chunk`, which writes it."""

    def __init__(self, sink: Any) -> None:
        self.sink = sink

    def add_episodes(self, run_id: str, **fields: Any) -> None:
        """Ship one chunk (the keyword arguments of :meth:`RunStore.add_episodes`)."""
        self.sink.put(Chunk(run_id, fields))


EpisodeStore = RunStore | _ShipStore


def _recorder(
    store: EpisodeStore | None,
    run_id: str | None,
    phase: str,
    policy: str,
    seed: int,
    progress: Progress,
    label: str,
) -> Callable[[int, BatchResult], None]:
    def on_chunk(first: int, part: BatchResult) -> None:
        if store is not None and run_id is not None:
            store.add_episodes(
                run_id,
                phase=phase,
                policy=policy,
                seed=seed,
                first=first,
                ending=part.ending,
                steps=part.steps,
                ret=part.ret,
                mean_q=part.mean_q,
                sim_time=part.sim_time,
            )
        progress(label, len(part))

    return on_chunk


def train(
    cfg: EvadeConfig,
    seed: int,
    *,
    episodes: int | None = None,
    store: EpisodeStore | None = None,
    run_id: str | None = None,
    progress: Progress = _noop,
    checkpoint_dir: Path | None = None,
    resume: TrainCheckpoint | None = None,
    checkpoint_meta: dict[str, Any] | None = None,
) -> tuple[Learner, BatchResult]:
    """Sarsa learning from zero weights for ``episodes`` (default: the config's count).

    ``checkpoint_dir`` (with a :class:`RunStore` and ``run_id``): after every chunk a checkpoint
    is written there atomically and committed with the chunk's episodes (the store's pointer to
    it and the episodes in one transaction; older checkpoint files are then removed).
    ``resume``: start from that checkpoint instead of zero weights — its episode count, total
    and generator states; the result then holds only the episodes run here, and the run ends
    bit-identical to one never interrupted. ``checkpoint_meta`` is stored in every checkpoint.
    """
    learner = make_learner(cfg)
    n = episodes or cfg.train.episodes
    streams = spawn_streams(seed, TRAIN)
    start = 0
    if resume is not None:
        if resume.seed != seed or resume.total != n:
            raise ValueError(
                f"checkpoint of seed {resume.seed}, {resume.total} episodes; asked for seed "
                f"{seed}, {n} episodes"
            )
        restore(resume, learner, streams)
        start = resume.episodes
    record = _recorder(store, run_id, "train", "sarsa", seed, progress, f"seed {seed} train")
    ckpt_dir = checkpoint_dir if isinstance(store, RunStore) and run_id is not None else None

    def on_chunk(first: int, part: BatchResult) -> None:
        if ckpt_dir is None or not isinstance(store, RunStore) or run_id is None:
            record(start + first, part)
            return
        done = start + first + len(part)
        name = checkpoint_name(done)
        ckpt = capture(learner, streams, episodes=done, total=n, seed=seed, meta=checkpoint_meta)
        _write_checkpoint(ckpt_dir / name, ckpt)  # before the transaction that names it
        store.add_episodes(
            run_id,
            phase="train",
            policy="sarsa",
            seed=seed,
            first=start + first,
            ending=part.ending,
            steps=part.steps,
            ret=part.ret,
            mean_q=part.mean_q,
            sim_time=part.sim_time,
            checkpoint={"episodes": done, "file": name},
        )
        prune(ckpt_dir, keep=name)
        progress(f"seed {seed} train", len(part))

    res = run_episodes(
        cfg,
        n=n - start,
        policy="learned",
        streams=streams,
        learner=learner,
        learning=True,
        on_chunk=on_chunk,
    )
    return learner, res


def evaluate(
    cfg: EvadeConfig,
    seed: int,
    policy: str | Policy,
    *,
    episodes: int | None = None,
    learner: Learner | None = None,
    store: EpisodeStore | None = None,
    run_id: str | None = None,
    progress: Progress = _noop,
    on_fault: FaultCallback | None = None,
) -> BatchResult:
    """Test one policy greedily (no learning) on the evaluation streams of ``seed``.

    ``policy``: a built-in's name, a user policy's ``--policy`` text (loaded here by
    :func:`harness.inprocess.user_policy.load_user_policy`, its resets seeded by ``seed``) or an
    already loaded policy object (stored under its ``name``). A user policy runs through the
    Python world loop; its faults abort episodes (ABORT, not counted; ``on_fault(episode,
    message)``) and more than ``link.max_aborts`` in a row raise
    :class:`harness.inprocess.user_policy.PolicyStoppedError`.
    """
    n = episodes or cfg.evaluate.episodes
    if isinstance(policy, str) and not is_builtin(policy):
        policy = load_user_policy(policy, cfg, seed=seed)
    name = policy if isinstance(policy, str) else policy.name
    if policy == "learned" and learner is not None:  # the IHT grows on encode: test on a copy
        learner = learner.with_coder_copy()
    learned = policy == "learned"
    return run_episodes(
        cfg,
        n=n,
        policy=policy,
        streams=spawn_streams(seed, EVALUATE),
        learner=learner if learned else None,
        on_chunk=_recorder(store, run_id, "test", name, seed, progress, f"seed {seed} {name}"),
        on_fault=on_fault,
    )


@dataclass
class SeedOutcome:
    """What one seed of a comparison produced (merged from its jobs)."""

    seed: int
    metrics: dict[str, dict[str, float]] = field(default_factory=dict)
    endings: dict[str, np.ndarray] = field(default_factory=dict)  # policy → code per entry
    train_eps: float = 0.0
    eval_episodes: int = 0
    eval_wall: float = 0.0
    weights: str = ""
    weights_npz: bytes = b""  # a job that ships its results: the weights file, for the driver
    point: int = 0  # which config of :func:`compare_many`
    aborted: dict[str, int] = field(default_factory=dict)  # policy → episodes not counted

    @property
    def eval_eps(self) -> float:
        """Test episodes per second of wall time, over every policy of this seed."""
        return self.eval_episodes / max(self.eval_wall, 1e-9)

    def merge(self, other: SeedOutcome) -> None:
        """Fold in what another job of the same seed produced."""
        self.metrics |= other.metrics
        self.endings |= other.endings
        self.aborted |= other.aborted
        self.train_eps = self.train_eps or other.train_eps
        self.weights = self.weights or other.weights
        self.weights_npz = self.weights_npz or other.weights_npz
        self.eval_episodes += other.eval_episodes
        self.eval_wall += other.eval_wall


@dataclass(frozen=True)
class SeedJob:
    """One unit of a comparison: ``policy=None`` trains seed ``seed`` and tests the learned
    policy; a baseline policy's test needs no training, so it is a job of its own and runs in
    parallel with the training runs (the pool does not wait for a seed's training)."""

    seed: int
    policy: str | None = None


def _seed_job(
    cfg_data: dict[str, Any],
    job: SeedJob,
    train_episodes: int,
    eval_episodes: int,
    store_path: str | None,
    run_id: str | None,
    ship: bool,
    point: int,
    queue: Any,
) -> SeedOutcome:
    """One job of :func:`compare_many` (a backend runs it; ``queue`` is the backend's sink).

    ``ship``: the job may not reach the store (a Ray node): its chunks go through ``queue``
    and its weights come back in :attr:`SeedOutcome.weights_npz`; the driver writes both.
    """

    def progress(label: str, n: int) -> None:
        if queue is not None:
            queue.put((label, n))

    cfg = parse_config(cfg_data, "<run config>")  # plain data crosses process boundaries
    warm_up(cfg)
    store: EpisodeStore | None = None
    if store_path and run_id:
        store = _ShipStore(queue) if ship else RunStore(store_path)
    seed = job.seed
    out = SeedOutcome(seed, point=point)
    try:
        learner = None
        if job.policy is None:
            learner, tr = train(
                cfg, seed, episodes=train_episodes, store=store, run_id=run_id, progress=progress
            )
            out.train_eps = len(tr) / max(tr.wall, 1e-9)
            if isinstance(store, RunStore) and run_id is not None:
                path = store.artefact_dir(run_id) / f"weights_seed{seed}.npz"
                out.weights = str(learner.save(path, weights_meta(cfg)))
            elif store is not None:
                with tempfile.TemporaryDirectory(prefix="evade-weights-") as tmp:
                    saved = learner.save(Path(tmp) / "w.npz", weights_meta(cfg))
                    out.weights_npz = saved.read_bytes()
        policy = job.policy or "learned"
        res = evaluate(
            cfg,
            seed,
            policy,
            episodes=eval_episodes,
            learner=learner,
            store=store,
            run_id=run_id,
            progress=progress,
            on_fault=_print_fault(seed),
        )
        out.metrics[policy] = per_seed_metrics(res.ending, res.steps)
        out.endings[policy] = np.asarray(res.ending, dtype=np.int8)
        out.aborted[policy] = int(np.sum(~np.isin(res.ending, _COUNTED)))
        out.eval_episodes, out.eval_wall = len(res), res.wall
        return out
    finally:
        if isinstance(store, RunStore):
            store.close()


def _print_fault(seed: int) -> Callable[[int, str], None]:
    """``on_fault`` of a comparison's job: one line on stderr per aborted episode."""

    def on_fault(episode: int, message: str) -> None:
        print(f"seed {seed}, episode {episode}: {message}; aborted, not counted", file=sys.stderr)

    return on_fault


def seed_jobs(seeds: list[int], user: Sequence[str] = ()) -> list[SeedJob]:
    """The jobs of a comparison, longest first: every seed's training, then the baselines and
    the user policies ``user`` (``--policy`` texts, loaded in the job)."""
    baselines = [p for p in POLICIES if p != "learned"] + list(user)
    return [SeedJob(s) for s in seeds] + [SeedJob(s, p) for s in seeds for p in baselines]


def compare(
    cfg: EvadeConfig,
    seeds: list[int],
    *,
    train_episodes: int | None = None,
    eval_episodes: int | None = None,
    store_path: str | Path | None = None,
    run_id: str | None = None,
    workers: int = 1,
    backend: Backend | None = None,
    progress: Progress = _noop,
    user: Sequence[str] = (),
) -> dict[str, Any]:
    """Train a learner per seed, test every policy, summarise with 95 % intervals.

    ``user``: user policies (``--policy`` texts, :mod:`harness.inprocess.user_policy`) tested
    beside the built-ins on the same entries, pooled over seeds like the baselines and paired
    with every built-in.

    Baselines are pooled over seeds (Wilson), the learned policy is summarised over seeds
    (t-interval, min and max seed); ``paired`` holds McNemar's test and Newcombe's paired
    interval of every pair of policies on the same entries (:func:`harness.report.stats.
    paired_comparisons`).

    The jobs of :func:`seed_jobs` run on ``backend`` (default: a spawn process pool of
    ``workers`` processes, :class:`harness.experiments.backends.PoolBackend`); the results are the
    same on every backend and with any number of workers (each job draws from its own seed's
    streams).
    """
    return compare_many(
        [cfg],
        seeds,
        train_episodes=train_episodes,
        eval_episodes=eval_episodes,
        store_path=store_path,
        run_ids=[run_id],
        backend=backend or PoolBackend(workers),
        progress=progress,
        user=user,
    )[0]


def compare_many(
    cfgs: Sequence[EvadeConfig],
    seeds: list[int],
    *,
    train_episodes: int | None = None,
    eval_episodes: int | None = None,
    store_path: str | Path | None = None,
    run_ids: Sequence[str | None] | None = None,
    backend: Backend | None = None,
    progress: Progress = _noop,
    user: Sequence[str] = (),
) -> list[dict[str, Any]]:
    """:func:`compare` for several configs (a sweep) in one map of the backend: every config's
    trainings first, then the baselines, so no config waits for another's stragglers.

    ``run_ids[i]`` is the run of ``cfgs[i]`` in the store at ``store_path`` (``None``: not
    stored). On a backend without a shared store (Ray) the jobs ship their episodes and
    weights, and this process writes them, chunk by chunk, as they arrive.
    """
    backend = backend or PoolBackend(1)
    ids = list(run_ids) if run_ids is not None else [None] * len(cfgs)
    store_arg = str(store_path) if store_path else None
    ship = not backend.shared_store
    jobs: list[tuple[Any, ...]] = []
    for j in seed_jobs(seeds, user):  # longest first, over every config
        for i, cfg in enumerate(cfgs):
            n_train = train_episodes or cfg.train.episodes
            n_eval = eval_episodes or cfg.evaluate.episodes
            jobs.append((cfg.model_dump(), j, n_train, n_eval, store_arg, ids[i], ship, i))
    store = RunStore(store_arg) if ship and store_arg else None

    def on_message(msg: Any) -> None:
        if isinstance(msg, Chunk):
            if store is not None:
                store.add_episodes(msg.run_id, **msg.fields)
        else:
            progress(*msg)

    try:
        done = backend.map(_seed_job, jobs, on_message)
        results = []
        for i, cfg in enumerate(cfgs):
            parts = [p for p in done if p.point == i]
            outcomes = _merge(parts)
            if store is not None and ids[i] is not None:
                for o in outcomes:
                    if o.weights_npz:
                        path = store.artefact_dir(ids[i]) / f"weights_seed{o.seed}.npz"
                        path.write_bytes(o.weights_npz)
                        o.weights, o.weights_npz = str(path), b""
            n_train = train_episodes or cfg.train.episodes
            results.append(
                _summary(outcomes, n_train, eval_episodes or cfg.evaluate.episodes, user)
            )
        return results
    finally:
        if store is not None:
            store.close()


def _merge(parts: list[SeedOutcome]) -> list[SeedOutcome]:
    by_seed: dict[int, SeedOutcome] = {}
    for part in parts:
        by_seed.setdefault(part.seed, SeedOutcome(part.seed, point=part.point)).merge(part)
    return [by_seed[s] for s in sorted(by_seed)]


def _summary(
    outcomes: list[SeedOutcome], n_train: int, n_eval: int, user: Sequence[str] = ()
) -> dict[str, Any]:
    names = (*POLICIES, *user)
    pooled = (*BASELINES, *user)
    pairs = PAIRS + tuple((u, p) for u in user for p in POLICIES)
    out = {
        "policies": {
            p: summarise([o.metrics[p] for o in outcomes], pooled=p in pooled) for p in names
        },
        "paired": paired_comparisons(
            {p: [o.endings[p] == _GOAL for o in outcomes] for p in names}, pairs
        ),
        "paired_attack": paired_comparisons(
            {p: [o.endings[p] == _ATTACK for o in outcomes] for p in POLICIES},
            (("fixed-rule", "random"),),
        ),
        "per_seed": {p: [o.metrics[p] for o in outcomes] for p in names},
        "episodes_per_second": {
            "train": float(np.mean([o.train_eps for o in outcomes])),
            "evaluate": float(np.mean([o.eval_eps for o in outcomes])),
        },
        "seeds": [o.seed for o in outcomes],
        "train_episodes": n_train,
        "eval_episodes": n_eval,
        "weights": [o.weights for o in outcomes],
    }
    if user:
        out["aborted"] = {p: sum(o.aborted.get(p, 0) for o in outcomes) for p in user}
    return out


# -- the decision period, an open choice ---------------------------------------------------------
