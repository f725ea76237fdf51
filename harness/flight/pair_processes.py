"""``evade fly --pairs P --stations process``: every pair's ground station in a process of its own
(multiprocessing, spawn: MAVSDK's native threads do not survive a fork); this process stores."""

from __future__ import annotations

import asyncio
import contextlib
import multiprocessing as mp
import queue
import signal
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agent.learner import Learner
from common.loop_signals import on_signals
from common.signing import SigningKey
from groundstation.link_types import LinkError
from harness.config import EvadeConfig
from harness.flight.pair import _Collector, _tlog_dir, fly_pair, make_agent
from harness.inprocess.components import (
    make_learner,
    weights_meta,
)

_RESULT_POLL_S = 0.2
"""Wall s between looks at the result queue (and at whether the pair processes live)."""


def _pair_process(
    pair: int,
    cfg_dump: dict[str, Any],
    policy: str,
    weights: str | None,
    tlog_dir: str | None,
    tasks: Any,
    results: Any,
    run_dir: str | None = None,
    key_secret: bytes | None = None,
) -> None:
    """A pair's ground station in a process of its own (multiprocessing, spawn); with the link
    router its own router (a child of this process: only this process's sockets reach it), and
    the run's per-pair signing key as bytes through the spawn pipe (never stored or logged)."""
    cfg = EvadeConfig.model_validate(cfg_dump)
    key = SigningKey(key_secret, "the run's per-pair key") if key_secret is not None else None
    learner = None
    if weights is not None:
        learner = make_learner(cfg)
        learner.load(weights, weights_meta(cfg))
    agent = make_agent(cfg, policy, pair, learner)

    async def main() -> None:
        loop = asyncio.get_running_loop()
        me = asyncio.current_task()
        if me is not None:
            on_signals(loop, {signal.SIGTERM: me.cancel})

        async def next_task() -> tuple[int, tuple[float, ...]] | None:
            while True:  # short waits: a cancelled pair's thread never blocks the exit
                with contextlib.suppress(queue.Empty):
                    return await loop.run_in_executor(None, tasks.get, True, 1.0)

        await fly_pair(
            pair,
            cfg,
            agent,
            next_task,
            lambda i, k, ep, ap: results.put(("episode", i, k, ep, ap)),
            lambda i, t: results.put(("ready", i, t)),
            tlog_dir=Path(tlog_dir) if tlog_dir else None,
            run_dir=Path(run_dir) if run_dir else None,
            key=key,
            on_router=lambda i, stats: results.put(("router", i, stats)),
        )

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent decides: it sends SIGTERM
    try:
        asyncio.run(main())
        results.put(("finished", pair, ""))
    except LinkError as exc:
        results.put(("error", pair, str(exc)))
    except asyncio.CancelledError:
        results.put(("interrupted", pair, ""))
    except Exception as exc:  # reported to the parent as this pair's failure, with its type
        results.put(("error", pair, f"{type(exc).__name__}: {exc}"))


async def _in_processes(
    cfgs: list[EvadeConfig],
    entries: list[tuple[float, ...]],
    policy: str,
    learner: Learner | None,
    collector: _Collector,
    run_dir: Path,
    *,
    keys: list[Any] | None = None,
    stop: Callable[[], bool] | None = None,
    on_router: Callable[[int, dict[str, Any]], None] | None = None,
) -> None:
    """Every pair's ground station in a process of its own; this process stores. ``stop`` is
    asked at every poll of the pairs' results: True cancels the run (each pair holds)."""
    ctx = mp.get_context("spawn")  # MAVSDK's native threads do not survive a fork
    tasks, results = ctx.Queue(), ctx.Queue()

    def hand_out() -> None:  # once every pair is set up, so that they start together
        for k, entry in enumerate(entries):
            tasks.put((k, entry))
        for _ in cfgs:
            tasks.put(None)

    weights = None
    if policy == "learned" and learner is not None:
        weights = str(learner.save(run_dir / "pairs-weights.npz", weights_meta(cfgs[0])))
    procs = [
        ctx.Process(
            target=_pair_process,
            name=f"evade-pair-{i}",
            daemon=True,
            args=(
                i,
                c.model_dump(),
                policy,
                weights,
                str(d) if (d := _tlog_dir(c, run_dir, i)) else None,
                tasks,
                results,
                str(run_dir),
                keys[i].secret if keys and keys[i] is not None else None,
            ),
        )
        for i, c in enumerate(cfgs)
    ]
    for p in procs:
        p.start()
        if p.pid is not None:
            collector.pids["ground_stations"].append(p.pid)
    loop = asyncio.get_running_loop()
    finished: set[int] = set()
    error: str | None = None
    try:
        while len(finished) < len(procs):
            if stop is not None and stop():
                raise asyncio.CancelledError  # the finally below stops (SIGTERM) every pair
            try:
                msg = await loop.run_in_executor(None, results.get, True, _RESULT_POLL_S)
            except queue.Empty:
                dead = [
                    i for i, p in enumerate(procs) if i not in finished and p.exitcode is not None
                ]
                if dead:
                    # its last messages may still be in the pipe: look once more
                    with contextlib.suppress(queue.Empty):
                        while True:
                            _handle(results.get(True, 0.5), collector, finished, procs)
                    lost = [i for i in dead if i not in finished]
                    if lost:
                        raise LinkError(
                            f"pair {lost[0]}'s ground station process ended "
                            f"(exit {procs[lost[0]].exitcode})"
                        ) from None
                continue
            ready = len(collector.ready_at)
            error = _handle(msg, collector, finished, procs) or error
            if error is not None:
                raise LinkError(error)
            if ready < len(procs) == len(collector.ready_at):
                hand_out()
    finally:
        for p in procs:  # SIGTERM: a pair still flying holds its vehicles, then ends
            if p.exitcode is None:
                p.terminate()
        for p in procs:
            await loop.run_in_executor(None, p.join, 10.0)
            if p.exitcode is None:
                p.kill()
                p.join(3.0)
        # what the pairs sent before they ended (their held vehicles' last episodes)
        with contextlib.suppress(queue.Empty, OSError, ValueError):
            while True:
                _handle(results.get_nowait(), collector, finished, procs)


def _handle(
    msg: tuple[Any, ...], collector: _Collector, finished: set[int], procs: list[Any]
) -> str | None:
    """One message of a pair process; an error text if the pair failed."""
    kind, pair = msg[0], msg[1]
    if kind == "router":
        collector.routers[f"pair{pair}"] = msg[2]
    elif kind == "ready":
        collector.ready(pair, msg[2])
    elif kind == "episode":
        _, _, k, ep, ap = msg
        collector.done(pair, k, ep, ap)
    elif kind in ("finished", "interrupted"):
        finished.add(pair)
    elif kind == "error":
        finished.add(pair)
        return str(msg[2])
    return None
