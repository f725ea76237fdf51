"""In-process vs through the wire: the same learned weights and seed, N test episodes each.

    .venv/bin/python scripts/fidelity.py --episodes 300 [--speed-factor 25] [--out F.json]

Trains Sarsa in-process (kinematic, configs/default.yaml, seed 0), then tests the greedy policy
in-process and through MAVSDK against two emulated PX4s flying the kinematic model, and prints
both goal rates with their 95 % Wilson intervals and whether they overlap.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

from harness.config import load_config, with_overrides  # noqa: E402
from harness.experiments import evaluate, train  # noqa: E402
from harness.fly import emulated_vehicles, fly  # noqa: E402
from harness.stats import per_seed_metrics, wilson  # noqa: E402
from harness.store import RunStore  # noqa: E402


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--episodes", type=int, default=300)
    ap.add_argument("--speed-factor", type=float, default=25.0)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", help="write the JSON here too")
    a = ap.parse_args()
    cfg = with_overrides(
        load_config(ROOT / "configs" / "emulated.yaml"),
        {
            "seed": a.seed,
            "link.speed_factor": a.speed_factor,
            "link.f.url": "udpin://127.0.0.1:27540",
            "link.e.url": "udpin://127.0.0.1:27541",
        },
    )
    coder, learner, _ = train(cfg, a.seed)
    res = evaluate(cfg, a.seed, "learned", episodes=a.episodes, coder=coder, learner=learner)
    inproc = per_seed_metrics(res.ending, res.steps)
    with tempfile.TemporaryDirectory() as d, emulated_vehicles(cfg), \
            RunStore(Path(d) / "s.sqlite") as store:  # fmt: skip
        wire = asyncio.run(
            fly(
                cfg,
                policy="learned",
                episodes=a.episodes,
                store=store,
                coder=coder,
                learner=learner,
            )
        )
    counted = [ep for ep in wire.episodes if ep.stats.ending.terminated
               or ep.stats.ending.name == "TIMEOUT"]  # fmt: skip
    n = len(counted)
    goal_wire = sum(ep.stats.ending.name == "GOAL" for ep in counted) / max(n, 1)
    ci_in = wilson(inproc["goal"], int(inproc["episodes"]))
    ci_wire = wilson(goal_wire, n)
    out = {
        "inprocess": {"goal": inproc["goal"], "ci95": ci_in, "episodes": inproc["episodes"],
                      "mean_steps": inproc["mean_steps"]},
        "mavlink": {"goal": goal_wire, "ci95": ci_wire, "episodes": n,
                    "aborted": len(wire.episodes) - n, "endings": dict(wire.endings()),
                    "mean_steps": sum(ep.stats.steps for ep in counted) / max(n, 1),
                    "realtime_factor": wire.realtime_factor},
        "cis_overlap": ci_in[0] <= ci_wire[1] and ci_wire[0] <= ci_in[1],
    }  # fmt: skip
    text = json.dumps(out, indent=2)
    print(text)
    if a.out:
        Path(a.out).write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
