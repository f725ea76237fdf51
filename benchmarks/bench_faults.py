"""Faults as a feature: episodes through the link router's faults, judged against the truth.

For each fault level and speed factor K: two emulated PX4s (``--start-sim``) writing their true
states (:mod:`sim_bridge.px4emu.state_log`), the ground station flying fixed-rule episodes
through the link router applying the faults (:mod:`groundstation.link_faults`), every episode
judged by :mod:`harness.flight.truth`: flown, counted, aborted (with the reasons), **wrongly
counted** (see :mod:`harness.flight.truth`), and the router's CPU seconds. Also alone::

    python -m benchmarks.bench_faults [--k 5 25] [--episodes 6] [--levels none loss5 ...]
        [--policies fixed-rule learned --weights W] [--json runs/faults.json] [--markdown]

``--policies``: every cell is flown once per policy, on the same entries (the run's seed):
the built-ins or a user policy's ``--policy`` text; ``learned`` needs ``--weights`` (from
``evade train``).
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path
from typing import Any

from common.ports import free_port_base
from groundstation.link_types import LinkError
from harness.cli.commands.common import load_learner
from harness.config import load_config, with_overrides
from harness.config.faults import FaultsConfig, merge_spec
from harness.flight.fly import fly
from harness.flight.provision import emulated_vehicles
from harness.flight.result import summary
from harness.flight.truth import judge, tracks
from harness.runs.store import RunStore
from sim_bridge.px4emu.state_log import ENV

LEVELS: dict[str, str] = {
    "none": "",
    "loss 5 %": "loss=5%",
    "loss 20 %": "loss=20%",
    "jitter 10 ms": "jitter=10ms",
    "jitter 40 ms": "jitter=40ms",
    "dup 5 %": "dup=5%",
    "reorder 5 %": "reorder=5%",
    "cut 2 s": "cut=2s@20s/40s",
    "radio 57600 bps": "rate=57600bps",
}
"""Fault level → ``--faults`` text (both directions). The cut repeats every 40 s wall from 20 s
after the router starts, so every run of a few episodes meets some. The radio is serialised
bytes per autopilot second with a 2 s queue (a SiK radio at 57600 baud)."""


def cell(level: str, k: float, episodes: int, seed: int = 0,
         keep: list[Any] | None = None, max_picture_age: float | None = None,
         policy: str = "fixed-rule", weights: str | None = None,
         ) -> dict[str, Any]:  # fmt: skip
    """Fly ``episodes`` episodes of ``policy`` at K = ``k`` through the faults of ``level``
    (``keep``: gets the episodes, the tracks and the verdicts appended, for inspection;
    ``max_picture_age``: ``link.max_picture_age``, 60 = the picture-age check off;
    ``weights``: the learner's weights for ``policy="learned"``)."""
    spec = LEVELS[level]
    base = free_port_base()
    cfg = with_overrides(load_config("configs/emulated.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{base}", "link.e.url": f"udpin://127.0.0.1:{base + 1}",
        "link.speed_factor": k, "seed": seed, "link.max_aborts": episodes})  # fmt: skip
    if max_picture_age is not None:
        cfg = with_overrides(cfg, {"link.max_picture_age": max_picture_age})
    if spec:
        faults = merge_spec(FaultsConfig(), spec)
        cfg = with_overrides(cfg, {"link.faults": faults.model_dump()})
    with tempfile.TemporaryDirectory() as d:
        truth_dir = Path(d) / "truth"
        old = os.environ.get(ENV)
        os.environ[ENV] = str(truth_dir)  # the emulator child inherits it
        try:
            seen: list[Any] = []
            stopped = None
            t = time.monotonic()
            with emulated_vehicles(cfg), RunStore(Path(d) / "s.sqlite") as store:
                try:
                    learner = load_learner(cfg, weights) if policy == "learned" else None
                    res = asyncio.run(fly(cfg, policy=policy, episodes=episodes, store=store,
                                          learner=learner, on_episode=seen.append))  # fmt: skip
                except LinkError as exc:  # the run itself stopped (a recovery failed)
                    if not seen:
                        raise
                    res, stopped = seen[-1], str(exc)
            wall = time.monotonic() - t
        finally:
            if old is None:
                os.environ.pop(ENV, None)
            else:
                os.environ[ENV] = old
        f, e = tracks(truth_dir)
        verdicts = judge(res.episodes, f, e, cfg.scenario_tuple(),
                         entry_tolerance=cfg.link.entry_tolerance)  # fmt: skip
        if keep is not None:
            keep.append((res, f, e, verdicts, cfg))
    s = summary(res)
    counted = [v for v in verdicts if v.counted]
    wrong = [v for v in counted if v.wrong]
    aborted = [v for v in verdicts if not v.counted]
    router = s.get("router") or {}
    offsets = [d for v in counted for d in v.entry_offsets.values()]
    row = {
        "level": level, "faults": spec or "none", "k": k, "policy": policy, "seed": seed,
        "flown": len(verdicts),
        "counted": len(counted), "aborted": len(aborted), "wrongly_counted": len(wrong),
        "endings": dict(Counter(v.ending.lower() for v in verdicts)),
        "abort_reasons": [v.reason for v in aborted],
        "wrong": [v.wrong for v in wrong],
        "max_true_entry_offset_m": max(offsets, default=None),
        "router_cpu_s": router.get("cpu_s"), "faults_counters": s.get("faults"),
        "lateness_s": s.get("decision_lateness_s"),
        "realtime_factor": res.realtime_factor, "wall_s": wall, "run_stopped": stopped,
    }  # fmt: skip
    return row


def markdown(rows: list[dict[str, Any]]) -> str:
    """The fault table of docs/faults.md (:func:`harness.report.fault_pages.cell_table`: per
    level, K and policy the episodes flown, counted, aborted with their reasons grouped, wrongly
    counted, why the run stopped, the decisions' lateness and the router's CPU)."""
    from harness.report.fault_pages import cell_table

    return cell_table(rows)


def run(ks: tuple[float, ...] = (5.0, 25.0), episodes: int = 6,
        levels: tuple[str, ...] = tuple(LEVELS),
        max_picture_age: float | None = None,
        out: str | None = None, policies: tuple[str, ...] = ("fixed-rule",),
        weights: str | None = None, seed: int = 0,
        command: str | None = None) -> dict[str, Any]:  # fmt: skip
    """Every level at every K for every policy; rows and the load average before and after
    (``out``: the JSON is rewritten there after every cell, so a stopped benchmark keeps what
    it measured)."""
    load0 = os.getloadavg()
    rows: list[dict[str, Any]] = []
    n, done = len(ks) * len(levels) * len(policies), 0
    for k in ks:
        for level in levels:
            for policy in policies:
                row = cell(level, k, episodes, seed=seed, max_picture_age=max_picture_age,
                           policy=policy, weights=weights)  # fmt: skip
                row["loadavg"] = os.getloadavg()
                rows.append(row)
                done += 1
                if out:
                    Path(out).parent.mkdir(parents=True, exist_ok=True)
                    Path(out).write_text(json.dumps(
                        {"rows": rows, "command": command}, indent=2, default=str))  # fmt: skip
                print(f"faults {done}/{n} {level} K={k:g} {policy}: {row['flown']} flown, "
                      f"{row['counted']} counted, {row['aborted']} aborted, "
                      f"{row['wrongly_counted']} wrongly counted ({row['wall_s']:.0f} s wall)",
                      file=sys.stderr, flush=True)  # fmt: skip
    return {"rows": rows, "loadavg_before": load0, "command": command,
            "loadavg_after": os.getloadavg(), "policies": list(policies), "weights": weights,
            "wrongly_counted": sum(r["wrongly_counted"] for r in rows)}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--k", type=float, nargs="+", default=[5.0, 25.0])
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--levels", nargs="+", choices=list(LEVELS), default=list(LEVELS))
    p.add_argument("--max-picture-age", type=float, default=None,
                   help="link.max_picture_age (autopilot s); 60 turns the check off")  # fmt: skip
    p.add_argument(
        "--policies",
        nargs="+",
        default=["fixed-rule"],
        help="policies flown in every cell, on the same entries (default fixed-rule)",
    )
    p.add_argument("--weights", help="weights of --policies learned (from evade train)")
    p.add_argument("--seed", type=int, default=0, help="the run's seed (its entries)")
    p.add_argument("--json", help="write the result here")
    p.add_argument("--markdown", action="store_true", help="print the table of docs/faults.md")
    a = p.parse_args(argv)
    if "learned" in a.policies and not a.weights:
        p.error("--policies learned needs --weights W (from evade train)")
    command = "python -m benchmarks.bench_faults " + " ".join(argv if argv is not None
                                                               else sys.argv[1:])  # fmt: skip
    res = run(tuple(a.k), a.episodes, tuple(a.levels), a.max_picture_age, a.json,
              tuple(a.policies), a.weights, a.seed, command)  # fmt: skip
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps(res, indent=2, default=str))
    print(markdown(res["rows"]) if a.markdown else json.dumps(res, indent=2, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
