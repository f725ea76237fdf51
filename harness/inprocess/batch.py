"""Run batches of in-process episodes: the compiled loop on the kinematic model, the Python
world loop on any other model. Both return the same :class:`BatchResult`."""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from agent.episode import EpisodeAgent
from agent.learner import Learner
from agent.policies import POLICY_IDS, Policy, fixed_rule_params
from common import interrupts
from harness.config import EvadeConfig
from harness.inprocess.components import (
    extra_enemies,
    guidance_params,
    kinematic_params,
    make_policy,
    make_vehicles,
)
from harness.inprocess.fastloop import run_batch
from harness.inprocess.user_policy import PolicyStoppedError, stop_message
from harness.inprocess.world import Streams, Track, World


@dataclass
class BatchResult:
    """Per-episode outcomes of a batch (arrays of equal length) and its wall time (s)."""

    ending: np.ndarray
    steps: np.ndarray
    ret: np.ndarray
    mean_q: np.ndarray
    sim_time: np.ndarray
    wall: float = 0.0

    def __len__(self) -> int:
        return int(self.ending.shape[0])

    @staticmethod
    def concat(parts: list[BatchResult]) -> BatchResult:
        """One result from consecutive batches."""
        if not parts:
            return BatchResult(*(np.empty(0) for _ in range(5)))
        cols = [
            np.concatenate([getattr(p, k) for p in parts])
            for k in ("ending", "steps", "ret", "mean_q", "sim_time")
        ]
        return BatchResult(*cols, wall=sum(p.wall for p in parts))


ChunkCallback = Callable[[int, BatchResult], None]
FaultCallback = Callable[[int, str], None]
"""``on_fault(episode, message)``: a user policy's fault ended episode ``episode`` (ABORT)."""


def _fast_batch(
    cfg: EvadeConfig,
    n: int,
    policy: str,
    streams: Streams,
    learner: Learner | None,
    learning: bool,
) -> BatchResult:
    s = cfg.scenario_tuple()
    kf, ke = kinematic_params(cfg)
    gf, ge = guidance_params(cfg)
    ep, fr = cfg.episode, cfg.fixed_rule
    n_control = round(ep.decision_period / ep.control_period)
    has_q = learner is not None
    if not has_q:  # placeholders of the right types; never read
        from harness.inprocess.components import make_learner

        learner = make_learner(
            cfg.model_copy(update={"tiles": cfg.tiles.model_copy(update={"n_tilings": 1})})
        )
    frv = fixed_rule_params(
        relative_bearings=s.relative_bearings,
        near=fr.near,
        cooldown=fr.cooldown,
        cone=fr.cone,
        turn=fr.turn,
    )
    out = [
        np.empty(n, dtype=np.int64),
        np.empty(n, dtype=np.int64),
        np.empty(n),
        np.empty(n),
        np.empty(n),
    ]
    c = learner.config
    t0 = time.perf_counter()
    interrupts.hold()  # a Ctrl-C or SIGTERM raised inside numba's unboxing crashes it
    try:
        run_batch(
            n,
            s,
            kf,
            ke,
            gf,
            ge,
            n_control,
            ep.control_period,
            ep.max_steps,
            POLICY_IDS[policy],
            learning,
            has_q,
            c.gamma,
            c.epsilon,
            learner.alpha_eff,
            c.lam,
            frv,
            learner.w,
            learner.z,
            learner.coder.kernel_args(),
            streams.entry,
            streams.f,
            streams.e,
            streams.policy,
            *out,
        )
    finally:
        interrupts.release()  # raises what arrived meanwhile
    wall = time.perf_counter() - t0
    mean_q = (
        np.where(out[1] > 0, out[3] / np.maximum(out[1], 1), np.nan)
        if has_q
        else np.full(n, np.nan)
    )
    return BatchResult(out[0], out[1], out[2], mean_q, out[4], wall)


class WorldRunner:
    """Keeps one :class:`World` (and its vehicle models) across batches."""

    def __init__(self, cfg: EvadeConfig, streams: Streams) -> None:
        self.faults_in_a_row = 0  # episodes in a row a user policy's fault aborted
        self.stopped: str | None = None  # why the last batch stopped early (PolicyStoppedError)
        gf, ge = guidance_params(cfg)
        f, e = make_vehicles(cfg)
        self.cfg = cfg
        self.world = World(
            cfg.scenario_tuple(),
            f,
            e,
            streams,
            guidance_f=gf,
            guidance_e=ge,
            decision_period=cfg.episode.decision_period,
            control_period=cfg.episode.control_period,
            extra_enemies=extra_enemies(cfg),
        )

    def batch(
        self,
        n: int,
        policy: str | Policy,
        learner: Learner | None,
        learning: bool,
        tracks: list[Track] | None = None,
        *,
        first: int = 0,
        on_fault: FaultCallback | None = None,
    ) -> BatchResult:
        """``n`` episodes (numbered from ``first``) of a built-in policy's name or a policy
        object (a user's :class:`agent.user_policy.GuardedPolicy`); appends each episode's track
        to ``tracks`` when given.

        An episode a user policy's fault ended is ABORT (``on_fault(episode, message)`` is
        called); after more than ``link.max_aborts`` in a row the batch stops early, returns
        the episodes run and sets :attr:`stopped` to the one-line reason.
        """
        cfg = self.cfg
        self.stopped = None
        builtin = isinstance(policy, str)
        if learning:
            pol = None
        elif isinstance(policy, str):
            pol = make_policy(policy, cfg, learner)
        else:
            pol = policy
        agent = EpisodeAgent(
            cfg.scenario_tuple(),
            self.world.streams.policy,
            max_steps=cfg.episode.max_steps,
            policy=pol,
            learner=learner,
            learning=learning,
        )
        cols: list[list[float]] = [[], [], [], [], []]
        t0 = time.perf_counter()
        for i in range(n):
            track = Track() if tracks is not None else None
            st = self.world.run_episode(agent, track, compiled=pol is not None and not builtin)
            if tracks is not None:
                tracks.append(track)
            for col, v in zip(
                cols, (int(st.ending), st.steps, st.ret, st.mean_q, st.sim_time), strict=True
            ):
                col.append(v)
            fault = self.world.last_fault
            if fault is None:
                self.faults_in_a_row = 0
                continue
            self.faults_in_a_row += 1
            if on_fault is not None:
                on_fault(first + i, fault)
            if self.faults_in_a_row > cfg.link.max_aborts:
                self.stopped = stop_message(self.faults_in_a_row, fault)
                break
        return BatchResult(
            np.array(cols[0], dtype=np.int64),
            np.array(cols[1], dtype=np.int64),
            np.array(cols[2]),
            np.array(cols[3]),
            np.array(cols[4]),
            time.perf_counter() - t0,
        )


FAST_CHUNK = 500
"""Episodes per chunk (one store transaction, one training checkpoint) of the compiled loop."""
WORLD_CHUNK = 50
"""Episodes per chunk of the world loop: ~2 s of JSBSim learning; a chunk's checkpoint and
commit cost ~7 ms of CPU, ~1.5 % of 10 JSBSim episodes (the chunk until issue 17)."""


def run_episodes(
    cfg: EvadeConfig,
    *,
    n: int,
    policy: str | Policy,
    streams: Streams,
    learner: Learner | None = None,
    learning: bool = False,
    chunk: int = 0,
    on_chunk: ChunkCallback | None = None,
    on_fault: FaultCallback | None = None,
) -> BatchResult:
    """Run ``n`` episodes of ``policy`` (or Sarsa learning) and report them chunk by chunk.

    ``policy``: a built-in policy's name, or a policy object (a user's
    :class:`agent.user_policy.GuardedPolicy`). Built-in policies on the kinematic model run
    compiled; everything else runs through :class:`WorldRunner` (the Python world loop).
    ``on_chunk(first_episode_index, result)`` is called after every chunk (store, progress);
    ``on_fault(episode, message)`` after every episode a user policy's fault aborted.

    Raises:
        PolicyStoppedError: more than ``link.max_aborts`` episodes in a row aborted by policy
            faults; the chunk up to there was reported through ``on_chunk`` first.
    """
    fast = cfg.dynamics.model == "kinematic" and isinstance(policy, str)
    chunk = chunk or (FAST_CHUNK if fast else WORLD_CHUNK)
    runner = None if fast else WorldRunner(cfg, streams)
    parts: list[BatchResult] = []
    done = 0
    while done < n:
        k = min(chunk, n - done)
        if runner is None:
            assert isinstance(policy, str)  # fast: a built-in's name
            part = _fast_batch(cfg, k, policy, streams, learner, learning)
        else:
            part = runner.batch(k, policy, learner, learning, first=done, on_fault=on_fault)
        if on_chunk is not None:
            on_chunk(done, part)
        parts.append(part)
        done += len(part)
        if runner is not None and runner.stopped is not None:
            raise PolicyStoppedError(runner.stopped)
    return BatchResult.concat(parts)
