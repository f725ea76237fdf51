"""``evade reproduce``: the paper's protocol over several seeds, a wire check, and the report.

Per seed (seeds in a spawn process pool, :func:`harness.experiments.compare.compare`): Sarsa
learning for 14,362 episodes, then 1,200 greedy test episodes each of random, fixed-rule, learned
and to-goal (a control) on the seed's evaluation streams. Then:

* **tracks** — a few test episodes of every policy are flown again with
  :class:`harness.inprocess.batch.WorldRunner` (first seed, its stored weights, the same evaluation
  streams), keeping the first episode of each ending with both UAVs' positions at every control
  step; saved as ``runs/<run-id>/tracks.json`` so ``evade report`` can redraw them;
* **wire check** — the learned policy of the first seed through MAVSDK against two emulated
  PX4s (:func:`harness.flight.fly.emulated_vehicles` + :func:`harness.flight.fly.fly`, on free UDP
  ports, speed factor K), stored as a ``fly`` run and compared with the in-process test of the same
  seed. ``quick`` flies 20 episodes: a *smoke check, not a fidelity test*. ``paper`` is the
  fidelity test: a TOST equivalence test at the margin δ declared in the profile (0.03), with as
  many episodes as 80 % power needs at the in-process goal rate of that seed
  (:func:`wire_budget`, computed and printed before the wire check starts);
* **report** — :func:`harness.report.write_report`.

Profiles: ``quick`` (kinematic, 5 seeds, full episode counts, 20 smoke-check wire episodes at
K = 25; minutes on two cores), ``paper`` (JSBSim, 5 seeds in parallel across cores, the
fidelity test at K = 5; hours), ``period-0.2`` (quick at the 0.2 s decision period) and
``heldout`` (the headline: the default config frozen, on the 10 held-out test seeds of
``configs/protocol.yaml``, no wire check).
"""

from __future__ import annotations

import asyncio
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from agent.learner import Learner
from common.ports import free_port_base
from harness.config import EvadeConfig, with_overrides
from harness.config.protocol import load_protocol, seed_role
from harness.experiments.backends import Backend, PoolBackend
from harness.inprocess.components import POLICIES, make_learner, weights_meta
from harness.report.stats import DEFAULT_MARGIN, tost_sample_size
from harness.report.terminal import make_progress
from harness.runs.store import RunStore


@dataclass(frozen=True)
class Profile:
    """A budget of the protocol: episodes per phase, seeds, wire check (K = speed factor)."""

    name: str
    dynamics: str
    seeds: int
    train_episodes: int = 14362
    eval_episodes: int = 1200
    wire_episodes: int | None = 20  # None: as many as the fidelity test needs (wire_budget)
    speed_factor: float = 25.0
    track_episodes: int = 200  # at most this many test episodes re-flown per policy for tracks
    wire_role: str = "smoke"  # "smoke": shows the path works; "fidelity": the TOST of the margin
    margin: float = DEFAULT_MARGIN  # δ of the fidelity TOST, declared before the run
    abort_allowance: float = 0.05  # extra wire episodes for aborts (counted as failures too)
    overrides: tuple[tuple[str, Any], ...] = ()  # config keys the profile sets
    first_seed: int | None = None  # None: the config's seed; heldout: the first test seed


_SPLIT = load_protocol().seeds
assert _SPLIT.test == list(range(_SPLIT.test[0], _SPLIT.test[0] + len(_SPLIT.test))), (
    "the heldout profile runs consecutive seeds"
)

PROFILES = {
    "quick": Profile("quick", "kinematic", seeds=5),
    # K = 5: measured there (20/20). K = 25 on JSBSim used to fail (the emulator's 2 s
    # catch-up bursts starved its receiver, OFFBOARD was refused); since the 0.1 s chunks it
    # flew 10/10 to-goal episodes at K = 24.9, not yet a full wire check
    "paper": Profile(
        "paper",
        "jsbsim",
        seeds=5,
        speed_factor=5.0,
        track_episodes=40,
        wire_episodes=None,
        wire_role="fidelity",
    ),
    # the decision period that best matches the paper's baseline claims (docs/reproduction.md,
    # "The decision period"): 0.2 s, with γ per decision scaled to keep the default's horizon in
    # seconds (0.99 ** 0.2); kinematic, as quick
    "period-0.2": Profile(
        "period-0.2",
        "kinematic",
        seeds=5,
        overrides=(("episode.decision_period", 0.2), ("sarsa.gamma", 0.99**0.2)),
    ),
    # the headline, measured once on the held-out test seeds of configs/protocol.yaml with
    # every choice frozen (the default config): fresh learners and fresh evaluation entries;
    # in-process only (the wire's fidelity is `evade fidelity`'s)
    "heldout": Profile(
        "heldout",
        "kinematic",
        seeds=len(_SPLIT.test),
        wire_episodes=0,
        first_seed=_SPLIT.test[0],
    ),
}


def wire_budget(profile: Profile, goals: int, episodes: int) -> dict[str, Any]:
    """Wire episodes of ``profile``'s check given the in-process reference (``goals`` of
    ``episodes`` on the same seed): the profile's count, or for a fidelity check the episodes
    80 % TOST power needs at the reference rate, plus the abort allowance."""
    needed = tost_sample_size(goals / max(episodes, 1), episodes, profile.margin)
    if profile.wire_episodes is not None:
        n = profile.wire_episodes
    elif needed is None:
        n = 2000  # the margin is out of reach: fly a large check and report the power
    else:
        n = max(20, math.ceil(needed * (1 + profile.abort_allowance)))
    return {
        "episodes": n,
        "needed_for_80": needed,
        "margin": profile.margin,
        "role": profile.wire_role,
    }


@dataclass
class Outcome:
    """What a reproduction produced."""

    run_id: str
    report: str
    summary: dict[str, Any] = field(default_factory=dict)


Advance = Callable[[str, int], None]  # (bar name, episodes just finished)


def load_weights(cfg: EvadeConfig, path: str) -> Learner:
    """A learner with the weights of ``path`` (written by the seed's training)."""
    learner = make_learner(cfg)
    learner.load(path, weights_meta(cfg))  # joint tilings: restore the index hash table
    return learner


def record_tracks(
    cfg: EvadeConfig,
    seed: int,
    learner: Learner,
    *,
    max_episodes: int,
    stored: dict[str, list[str]] | None = None,
    advance: Advance | None = None,
) -> list[dict[str, Any]]:
    """Re-fly test episodes of every policy; the first episode of each ending, with tracks.

    Uses the seed's evaluation streams, so episode i is test episode i of the run (the
    compiled kinematic loop and the Python world give the same episodes bit for bit);
    ``stored`` (policy → stored endings) marks whether each re-flown ending matches the store.
    Positions in m (x North, y East) at every control step.
    """
    from agent.mdp import ENDING_NAMES
    from harness.inprocess.batch import WorldRunner
    from harness.inprocess.world import EVALUATE, Track, spawn_streams

    out: list[dict[str, Any]] = []
    chunk = 10 if cfg.dynamics.model == "kinematic" else 2
    for policy in POLICIES:
        runner = WorldRunner(cfg, spawn_streams(seed, EVALUATE))
        c = learner.with_coder_copy() if policy == "learned" else None
        seen: set[str] = set()
        done = 0
        while done < max_episodes and len(seen) < 4:
            tracks: list[Track] = []
            k = min(chunk, max_episodes - done)
            res = runner.batch(k, policy, c, False, tracks)
            for j, (code, tr) in enumerate(zip(res.ending, tracks, strict=True)):
                name = ENDING_NAMES[int(code)]
                if name in seen:
                    continue
                seen.add(name)
                ref = (stored or {}).get(policy, [])
                i = done + j
                out.append(
                    {
                        "policy": policy,
                        "seed": seed,
                        "episode": i,
                        "ending": name,
                        "steps": int(res.steps[j]),
                        "matches_store": ref[i] == name if i < len(ref) else None,
                        "f": [[round(x, 2), round(y, 2)] for x, y in tr.f],
                        "e": [[round(x, 2), round(y, 2)] for x, y in tr.e],
                    }
                )
            done += k
            if advance is not None:
                advance("tracks", k)
        if advance is not None:
            advance("tracks", max_episodes - done)  # the bar counts budgeted episodes
    return out


def wire_check(
    cfg: EvadeConfig,
    seed: int,
    learner: Learner,
    store: RunStore,
    *,
    episodes: int,
    speed_factor: float,
    log_path: str | None = None,
    advance: Advance | None = None,
    port_base: int | None = None,
) -> dict[str, Any]:
    """The learned policy through MAVSDK against two emulated PX4s; the ``fly`` run's facts.

    The emulators' UDP port block starts at ``port_base`` (f's offboard link on it, e's on the
    next; :mod:`common.ports`), default a free block from :func:`common.ports.free_port_base`.
    """
    from groundstation.link_types import LinkError
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.flight.result import summary as fly_summary

    base = free_port_base() if port_base is None else port_base
    wcfg = with_overrides(
        cfg,
        {
            "seed": seed,
            "link.speed_factor": speed_factor,
            "link.f.url": f"udpin://127.0.0.1:{base}",
            "link.e.url": f"udpin://127.0.0.1:{base + 1}",
            "link.f.sysid": 1,
            "link.e.sysid": 2,
        },
    )
    out: dict[str, Any] = {
        "seed": seed,
        "speed_factor": speed_factor,
        "episodes": episodes,
        "port_base": base,
        "status": "failed",
        "error": None,
    }
    seen = [0]

    def on_episode(res: Any) -> None:
        out["run_id"] = res.run_id
        if advance is not None:
            advance("wire", len(res.episodes) - seen[0])
        seen[0] = len(res.episodes)

    watchdog = 120.0 + episodes * 60.0 * 25.0 / max(speed_factor, 1.0)  # wall s
    try:
        with emulated_vehicles(wcfg, log_path=log_path):
            res = asyncio.run(
                asyncio.wait_for(
                    fly(
                        wcfg,
                        policy="learned",
                        episodes=episodes,
                        store=store,
                        learner=learner.with_coder_copy(),
                        on_episode=on_episode,
                    ),
                    watchdog,
                )
            )
        facts = fly_summary(res)
        out.update(
            run_id=res.run_id,
            status=res.status,
            realtime_factor=res.realtime_factor,
            wall_s=res.wall_s,
            decision_lateness_s=facts["decision_lateness_s"],
            not_counted=facts["not_counted"],
        )
    except (LinkError, RuntimeError, TimeoutError, OSError) as exc:
        out["error"] = f"{type(exc).__name__}: {exc}"
    except Exception as exc:  # a bug on the wire path must not cost the in-process results
        import traceback

        out["error"] = f"{type(exc).__name__}: {exc}"
        out["traceback"] = traceback.format_exc()
    if "run_id" not in out:  # no episode finished: find the fly run by its config
        for info in store.runs():
            if info.kind == "fly" and info.config.get("link", {}).get("f", {}).get("url") == (
                wcfg.link.f.url
            ):
                out["run_id"] = info.run_id
                break
    return out


def _bars(console: Console, quiet: bool) -> Progress:
    return make_progress(
        TextColumn("{task.description:<7}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        TimeRemainingColumn(),
        console=console,
        disable=quiet,
    )


def reproduce(
    cfg: EvadeConfig,
    profile: Profile,
    *,
    store_path: str,
    workers: int,
    backend: Backend | None = None,
    command: str = "evade reproduce",
    console: Console | None = None,
    quiet: bool = False,
    port_base: int | None = None,
) -> Outcome:
    """Run the whole protocol with ``profile``'s budget; returns the run id and report path.

    The first seed is ``profile.first_seed`` (else ``cfg.seed``); seeds are ``first … first +
    profile.seeds − 1``. The summary records the declared split (``configs/protocol.yaml``) and
    which set the run's seeds are (``measured_on``: tuning, test or other).
    The seeds' jobs run on ``backend`` (default: a process pool of ``workers``; Ray through
    :class:`harness.experiments.backends.RayBackend`). ``port_base``: the wire check's UDP ports
    (:func:`wire_check`).
    """
    from harness.experiments.compare import compare
    from harness.report import write_report

    console = console or Console(stderr=True)
    over = {"dynamics.model": profile.dynamics, **dict(profile.overrides)}
    if profile.first_seed is not None:
        over["seed"] = profile.first_seed
    cfg = with_overrides(cfg, over)
    seeds = [cfg.seed + i for i in range(profile.seeds)]
    p = profile
    times: dict[str, float] = {}
    with RunStore(store_path) as store:
        run_id = store.start_run("reproduce", cfg.model_dump(), cfg.seed)
        summary: dict[str, Any] = {
            "profile": p.name,
            "dynamics": p.dynamics,
            "seeds": seeds,
            "split": _SPLIT.as_dict(),
            "measured_on": seed_role(seeds),
            "train_episodes": p.train_episodes,
            "eval_episodes": p.eval_episodes,
            "command": command,
            "workers": workers,
            "backend": backend.describe() if backend else f"pool ({min(workers, len(seeds))})",
        }
        try:
            with _bars(console, quiet) as bar:
                n_test = p.eval_episodes * len(POLICIES) * len(seeds)
                tasks = {
                    "train": bar.add_task("train", total=p.train_episodes * len(seeds)),
                    "test": bar.add_task("test", total=n_test),
                    "tracks": bar.add_task("tracks", total=p.track_episodes * len(POLICIES)),
                    "wire": bar.add_task("wire", total=p.wire_episodes or 0),
                    "report": bar.add_task("report", total=1),
                }

                def advance(name: str, n: int) -> None:
                    bar.advance(tasks[name], n)

                def on_seed(label: str, n: int) -> None:
                    advance("train" if label.endswith("train") else "test", n)

                t0 = time.perf_counter()
                load = {"start": os.getloadavg()[0]}  # the machine's 1-min load beside the times
                res = compare(
                    cfg,
                    seeds,
                    train_episodes=p.train_episodes,
                    eval_episodes=p.eval_episodes,
                    store_path=store_path,
                    run_id=run_id,
                    backend=backend or PoolBackend(min(workers, len(seeds))),
                    progress=on_seed,
                )
                times["seeds"] = time.perf_counter() - t0
                summary["load_1min"] = load | {"end": os.getloadavg()[0]}
                summary.update(
                    policies=res["policies"],
                    weights=res["weights"],
                    episodes_per_second=res["episodes_per_second"],
                )
                learner = load_weights(cfg, res["weights"][0])
                t0 = time.perf_counter()
                if p.track_episodes > 0:
                    stored = {
                        pol: [
                            r["ending"]
                            for r in store.episodes(run_id, phase="test", policy=pol)
                            if r["seed"] == seeds[0]
                        ]
                        for pol in POLICIES
                    }
                    tracks = record_tracks(
                        cfg,
                        seeds[0],
                        learner,
                        max_episodes=p.track_episodes,
                        stored=stored,
                        advance=advance,
                    )
                    import json

                    from harness.report import TRACKS_FILE

                    (store.artefact_dir(run_id) / TRACKS_FILE).write_text(json.dumps(tracks))
                    summary["tracks"] = TRACKS_FILE
                times["tracks"] = time.perf_counter() - t0
                t0 = time.perf_counter()
                if p.wire_episodes is None or p.wire_episodes > 0:
                    ref = [
                        r["ending"]
                        for r in store.episodes(run_id, phase="test", policy="learned")
                        if r["seed"] == seeds[0]
                    ]
                    budget = wire_budget(p, sum(e == "goal" for e in ref), len(ref))
                    bar.update(tasks["wire"], total=budget["episodes"])
                    console.print(budget_text(budget, len(ref)), markup=False, highlight=False)
                    summary["wire"] = wire_check(
                        cfg,
                        seeds[0],
                        learner,
                        store,
                        episodes=budget["episodes"],
                        speed_factor=p.speed_factor,
                        log_path=str(store.artefact_dir(run_id) / "wire_emulator.log"),
                        advance=advance,
                        port_base=port_base,
                    )
                    summary["wire"].update(
                        role=budget["role"],
                        margin=budget["margin"],
                        needed_for_80=budget["needed_for_80"],
                    )
                times["wire"] = time.perf_counter() - t0
                summary["wall_s"] = times
                status = (
                    "done"
                    if summary.get("wire", {}).get("status", "done") == "done"
                    else ("failed")
                )
                store.finish_run(run_id, status, summary)
                t0 = time.perf_counter()
                report = write_report(store, run_id)
                times["report"] = time.perf_counter() - t0
                advance("report", 1)
        except KeyboardInterrupt:
            store.finish_run(run_id, "interrupted", summary)
            raise
        except BaseException:
            store.finish_run(run_id, "failed", summary)
            raise
        store.finish_run(run_id, status, summary)
    return Outcome(run_id, str(report), summary)


def budget_text(budget: dict[str, Any], n_ref: int) -> str:
    """The line printed before a wire check (:func:`wire_budget`): its role, its episodes and
    the power they give against the ``n_ref`` in-process reference episodes."""
    needed, margin = budget["needed_for_80"], budget["margin"]
    power = (
        f"{needed} wire episodes give 80 % power for equivalence at δ = {margin:g} against the "
        f"{n_ref} in-process episodes of the seed"
        if needed is not None
        else f"no wire budget below 5,000 episodes reaches 80 % power at δ = {margin:g}"
    )
    if budget["role"] == "fidelity":
        return f"wire check: fidelity test (TOST), {budget['episodes']} episodes; {power}"
    return (
        f"wire check: smoke check, not a fidelity test ({budget['episodes']} episodes); "
        f"{power} (evade reproduce --profile paper)"
    )


def profile_with(profile: Profile, **changes: Any) -> Profile:
    """``profile`` with the given fields replaced (None values are ignored)."""
    return replace(profile, **{k: v for k, v in changes.items() if v is not None})
