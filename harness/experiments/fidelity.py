"""Is the wire as good as in-process? Two measurements (``evade fidelity``):

* :func:`verdict` — a fresh wire check against the in-process test of the same weights and
  seed, as an equivalence test: Wilson 95 % intervals of both goal fractions and the TOST at a
  margin declared before the run (:func:`harness.report.stats.fidelity_verdict`), aborted episodes
  excluded and counted as failures;
* :func:`paired_with_inprocess` — an existing ``fly`` run (emulator, PX4 SITL, a Pixhawk) read
  from the store — its config, seed, policy, endings and which autopilot flew it — against the
  same policy flown in-process on the same seed's evaluation entries (episode i of both meets
  entry i: the ground station draws its matched entries from the same stream,
  ``harness.inprocess.world.spawn_streams(seed, EVALUATE).entry``), with the same weights for
  ``learned``: each side's goal fraction (Wilson 95 %), the paired difference wire −
  in-process with Newcombe's paired 95 % interval and McNemar's exact p, twice (aborted wire
  episodes excluded, their pairs dropped; counted as failures).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from agent.mdp import Ending
from harness.config import EvadeConfig, with_overrides
from harness.experiments.compare import evaluate
from harness.inprocess.components import make_learner, weights_meta
from harness.report.stats import (
    REPORTED,
    fidelity_verdict,
    mcnemar,
    newcombe_paired,
    paired_table,
    wilson,
)
from harness.runs.store import RunStore


class FidelityError(Exception):
    """The comparison cannot be made (a missing run or weights): one line for the user."""


def verdict(
    inproc: dict[str, float], wire_rows: list[dict[str, Any]], margin: float, wire: dict[str, Any]
) -> dict[str, Any]:
    """The in-process reference (:func:`harness.report.stats.per_seed_metrics` of its test) against
    the wire check's stored episode rows (``wire``:
    :func:`harness.experiments.reproduce.wire_check`'s facts): Wilson 95 % intervals of both goal
    fractions, the TOST at ``margin``."""
    n_ref = int(inproc["episodes"])
    x_ref = round(inproc["goal"] * n_ref)
    endings = [r["ending"] for r in wire_rows]
    counted = [r for r in wire_rows if r["ending"] in REPORTED]
    n = len(counted)
    goal_wire = sum(r["ending"] == "goal" for r in counted) / max(n, 1)
    ci_in = wilson(inproc["goal"], n_ref)
    ci_wire = wilson(goal_wire, n)
    return {
        "inprocess": {
            "goal": inproc["goal"],
            "ci95": ci_in,
            "episodes": inproc["episodes"],
            "mean_steps": inproc["mean_steps"],
        },
        "mavlink": {
            "goal": goal_wire,
            "ci95": ci_wire,
            "episodes": n,
            "aborted": len(wire_rows) - n,
            "endings": {e: endings.count(e) for e in sorted(set(endings))},
            "mean_steps": sum(r["steps"] for r in counted) / max(n, 1),
            "realtime_factor": wire.get("realtime_factor"),
        },
        "cis_overlap": ci_in[0] <= ci_wire[1] and ci_wire[0] <= ci_in[1],
        "tost": fidelity_verdict(endings, x_ref, n_ref, margin),
        "wire": {k: v for k, v in wire.items() if k != "traceback"},
    }


NOT_COUNTED = ("link_lost", "abort")


def paired_with_inprocess(
    store_path: str, run_id: str | None, weights: str | None, dynamics: str | None
) -> dict[str, Any]:
    """The paired comparison of one ``fly`` run (default: the newest in the store) with the
    same policy in-process on the same seed's evaluation entries (module docstring).

    Raises:
        FidelityError: no fly run, an unknown run id, or a learned run without its weights.
    """
    with RunStore(store_path) as store:
        runs = [r for r in store.runs() if r.kind == "fly"]
        if not runs:
            raise FidelityError(f"{store_path}: no fly run")
        try:
            info = store.run(run_id) if run_id else runs[0]
        except KeyError as exc:
            raise FidelityError(str(exc.args[0])) from None
        if info.kind != "fly":
            raise FidelityError(f"run {info.run_id} is a {info.kind} run, not a fly run")
        rows = store.episodes(info.run_id)
    if not rows:
        raise FidelityError(f"run {info.run_id} has no episodes")
    cfg = EvadeConfig.model_validate(info.config)
    if dynamics:
        cfg = with_overrides(cfg, {"dynamics.model": dynamics})
    policy = rows[0]["policy"]
    wire = [r["ending"] for r in sorted(rows, key=lambda r: r["episode"])]
    learner = None
    if policy == "learned":
        if not weights:
            raise FidelityError("the run flew the learned policy: give its --weights")
        learner = make_learner(cfg)
        learner.load(weights, weights_meta(cfg))  # ConfigMismatchError: exit 2
    res = evaluate(cfg, info.seed or 0, policy, episodes=len(wire), learner=learner)
    inproc = [str(_name(e)) for e in res.ending]
    counted = np.array([w not in NOT_COUNTED for w in wire])
    goal_w = np.array([w == "goal" for w in wire])
    goal_i = np.array([e == "goal" for e in inproc])
    out = {
        "run": info.run_id,
        "autopilot": info.autopilot,
        "policy": policy,
        "seed": info.seed,
        "speed_factor": cfg.link.speed_factor,
        "inprocess_dynamics": cfg.dynamics.model,
        "entries": len(wire),
        "aborted": int((~counted).sum()),
        "wire_endings": {k: wire.count(k) for k in sorted(set(wire))},
        "inprocess_endings": {k: inproc.count(k) for k in sorted(set(inproc))},
    }
    for name, mask in (("excluded", counted), ("as_failures", np.ones_like(counted))):
        a, b, c, d = paired_table(goal_w[mask], goal_i[mask])
        n = a + b + c + d
        diff, lo, hi = newcombe_paired(a, b, c, d)
        pw, pi = (a + b) / max(n, 1), (a + c) / max(n, 1)
        out[name] = {
            "pairs": n,
            "wire_goal": pw,
            "wire_ci95": wilson(pw, n),
            "inprocess_goal": pi,
            "inprocess_ci95": wilson(pi, n),
            "diff": diff,
            "diff_ci95": [lo, hi],
            "table": [a, b, c, d],
            **mcnemar(b, c),
        }
    return out


def _name(ending: int) -> str:
    return Ending(int(ending)).name.lower()
