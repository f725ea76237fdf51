"""Real PX4 in the loop: the highest speed factor two PX4 v1.16 SITL instances plus evade's
JSBSim simulator hold on this machine (issue 12, item 5).

For each K in ``ks`` (ascending): ``fly --start-px4`` with ``episodes`` fixed-rule episodes
(every K is run, so a failure at one K under load does not hide the others).
K *holds* when every episode ended in an MDP ending (none aborted), no decision was more than
0.1 s of autopilot time late, and PX4 never fell back to stepping without lockstep (the
simulator's "no HIL_ACTUATOR_CONTROLS" stalls, read from its log). Reported per K: the achieved
real-time factor, episodes per wall minute (setup excluded: boot, launch and climb-out are paid
once per run), lateness, stalls; then the highest K that held. Runs at PX4 instances
``EVADE_PX4_INSTANCE_BASE`` (default 0) and +1. Skipped (reported) without a PX4 build.
"""

from __future__ import annotations

import asyncio
import os
import tempfile
from pathlib import Path
from typing import Any

from harness.config import load_config, with_overrides
from harness.flight.fly import fly
from harness.flight.provision import px4_sitl_vehicles
from harness.flight.result import summary
from harness.runs.store import RunStore

LATENESS_LIMIT_S = 0.1


def _one(k: float, episodes: int, base: int) -> dict[str, Any]:
    cfg = with_overrides(load_config("configs/px4_sitl.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{14540 + base}", "link.f.sysid": base + 1,
        "link.e.url": f"udpin://127.0.0.1:{14541 + base}", "link.e.sysid": base + 2,
        "link.speed_factor": k, "link.max_aborts": 0})  # fmt: skip
    with tempfile.TemporaryDirectory() as d, RunStore(Path(d) / "s.sqlite") as store:
        try:
            res = asyncio.run(fly(cfg, policy="fixed-rule", episodes=episodes, store=store,
                                  autopilots=px4_sitl_vehicles(cfg)))  # fmt: skip
            error = None
        except Exception as exc:  # a K that breaks the run is a result, not a crash
            return {"speed_factor": k, "held": False, "error": str(exc)[:200]}
        s = summary(res)
        sim_log = next(Path(d).glob("*/sim.log")).read_text()
    late = s["decision_lateness_s"] or {"max": float("inf"), "mean": float("inf")}
    stalls = sim_log.count("no HIL_ACTUATOR_CONTROLS")
    # episodes per wall minute over the episodes themselves (the run's wall clock starts after
    # setup: see harness/flight/fly.py)
    per_min = len(res.episodes) / max(res.wall_s, 1e-9) * 60.0
    held = (s["counted"] == episodes and late["max"] <= LATENESS_LIMIT_S + 1e-6
            and stalls == 0 and error is None)  # fmt: skip
    return {
        "speed_factor": k, "held": held, "episodes": len(res.episodes),
        "counted": s["counted"], "realtime_factor": round(res.realtime_factor, 2),
        "episodes_per_wall_min": round(per_min, 2),
        "lateness_max_s": late["max"], "lateness_mean_s": round(late["mean"], 4),
        "lockstep_stalls": stalls, "endings": s["endings"],
    }  # fmt: skip


def run(ks: tuple[float, ...] = (2.0, 5.0, 10.0, 20.0), episodes: int = 3) -> dict[str, Any]:
    """Each K in turn; the highest K up to which every K held, and its episode rate."""
    from harness.autopilots.locate import Px4NotFoundError, Px4Places, require_px4

    try:
        require_px4(places=Px4Places.from_environ(os.environ))
    except Px4NotFoundError as exc:
        return {"skipped": str(exc)}
    base = int(os.environ.get("EVADE_PX4_INSTANCE_BASE", "0"))
    rows = []
    for k in ks:
        row = _one(k, episodes, base)
        rows.append(row)
        print(row, flush=True)
    best = None
    for r in rows:  # ascending K: the last of the unbroken run of K that held
        if not r["held"]:
            break
        best = r
    return {
        "rows": rows, "cores": os.cpu_count(),
        "highest_k_held": best["speed_factor"] if best else None,
        "episodes_per_wall_min_at_best": best["episodes_per_wall_min"] if best else None,
    }  # fmt: skip
