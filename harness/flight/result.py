"""What a ``fly`` run produced (:class:`FlyResult`), its summary for the store and the console,
and ``<run>/entries.json`` (each flown episode's drawn start)."""

from __future__ import annotations

import json
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agent.mdp import Ending
from groundstation.episode_types import WireEpisode
from harness.runs.store import RunStore


@dataclass
class FlyResult:
    """What a ``fly`` run produced."""

    run_id: str
    episodes: list[WireEpisode] = field(default_factory=list)
    autopilot_s: float = 0.0
    wall_s: float = 0.0
    weights: str | None = None
    status: str = "done"
    autopilot: dict[str, Any] = field(default_factory=dict)
    run_dir: Path | None = None
    faults: dict[str, Any] | None = (
        None  # the link router's fault counters per link (groundstation/link_faults.py)
    )
    pairs: int = 1
    """Vehicle pairs that flew the run (``evade fly --pairs``)."""
    stations: str = "loop"
    """Where the pairs' ground stations ran: one event loop, or one process per pair."""
    indices: list[int] = field(default_factory=list)
    """Episode number of each entry of ``episodes`` (with several pairs they finish out of
    order; episode k always started from the k-th drawn entry)."""
    pair_of: list[int] = field(default_factory=list)
    """Which pair flew each entry of ``episodes``."""
    router: dict[str, Any] | None = None
    """The link router's final counters per vehicle (groundstation/link_router.py), with
    ``foreign_dropped``: frames of senders other than the latched partner, dropped."""
    policy: dict[str, Any] | None = None
    """A user policy's wall time per decision (:meth:`agent.user_policy.DecisionTiming.summary`)
    with its ``name`` and how many ``faults`` it had; None for the built-ins."""
    cpu_s: dict[str, float] = field(default_factory=dict)
    """CPU seconds spent while the episodes were flown (after setup), by ``ground_stations``
    and ``emulators``, and ``routers`` over their whole life (``evade fly --pairs``; Linux
    /proc)."""

    @property
    def realtime_factor(self) -> float:
        """Autopilot seconds per wall second over the run, per vehicle pair."""
        return self.autopilot_s / self.wall_s / self.pairs if self.wall_s > 0 else 0.0

    @property
    def episodes_per_wall_s(self) -> float:
        """Episodes finished per wall second (setup excluded), all pairs together."""
        return len(self.episodes) / self.wall_s if self.wall_s > 0 else 0.0

    def endings(self) -> Counter[str]:
        """Ending names counted over the episodes."""
        return Counter(ep.stats.ending.name.lower() for ep in self.episodes)


def write_entries(run_dir: Path, result: FlyResult) -> Path:
    """``<run>/entries.json``: each flown episode's number, pair and drawn start
    (:func:`groundstation.episode_types.draw_entry`), in episode order."""

    r = result
    index = r.indices if len(r.indices) == len(r.episodes) else range(len(r.episodes))
    pair = r.pair_of if len(r.pair_of) == len(r.episodes) else [0] * len(r.episodes)
    rows = [
        {"episode": k, "pair": p, "entry": list(ep.entry) if ep.entry else None}
        for k, p, ep in sorted(zip(index, pair, r.episodes, strict=True), key=lambda x: x[0])
    ]
    path = run_dir / "entries.json"
    path.write_text(json.dumps(rows, indent=1))
    return path


def summary(result: FlyResult) -> dict[str, Any]:
    """The run's summary for the store and the console."""
    counted = [ep for ep in result.episodes if ep.stats.ending.counted]
    n = max(len(counted), 1)
    late = np.array([x for ep in result.episodes for x in ep.decision_lateness])
    index = result.indices if len(result.indices) == len(result.episodes) else None
    lateness = (
        {
            "mean": float(late.mean()),
            "p95": float(np.percentile(late, 95)),
            "max": float(late.max()),
            "decisions": int(late.size),
        }
        if late.size
        else None
    )
    return {
        "episodes": len(result.episodes),
        "counted": len(counted),
        "endings": {k: v for k, v in result.endings().items()},
        "fractions": {
            ending.name.lower(): sum(ep.stats.ending == ending for ep in counted) / n
            for ending in (Ending.GOAL, Ending.COLLISION, Ending.ATTACK, Ending.OUT, Ending.TIMEOUT)
        },
        "realtime_factor": result.realtime_factor,
        "autopilot_s": result.autopilot_s,
        "wall_s": result.wall_s,
        "weights": result.weights,
        "status": result.status,
        "autopilot": result.autopilot,
        "decision_lateness_s": lateness,
        **({"router": result.router} if result.router else {}),
        **({"faults": result.faults} if result.faults else {}),
        "pairs": result.pairs,
        "stations": result.stations,
        "episodes_per_wall_s": result.episodes_per_wall_s,
        "cpu_s": result.cpu_s or None,
        **({"policy": result.policy} if result.policy else {}),
        "not_counted": [
            {
                "episode": index[i] if index else i,
                "ending": ep.stats.ending.name.lower(),
                "reason": ep.policy_fault or (ep.transitions[-1].detail if ep.transitions else ""),
            }
            for i, ep in enumerate(result.episodes)
            if not ep.stats.ending.counted
        ],
    }


def add_episode(
    store: RunStore,
    result: FlyResult,
    *,
    phase: str,
    policy: str,
    seed: int,
    k: int,
    pair: int,
    ep: WireEpisode,
) -> None:
    """Store wire episode ``k`` (flown by ``pair``) under its number, ``via = mavlink``, and add
    it to ``result``."""
    st = ep.stats
    store.add_episodes(
        result.run_id,
        phase=phase,
        policy=policy,
        seed=seed,
        first=k,
        ending=np.array([int(st.ending)]),
        steps=np.array([st.steps]),
        ret=np.array([st.ret]),
        mean_q=np.array([st.mean_q]),
        sim_time=np.array([st.sim_time]),
        via="mavlink",
    )
    result.episodes.append(ep)
    result.indices.append(k)
    result.pair_of.append(pair)
