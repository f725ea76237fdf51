"""Through the wire: two emulated PX4s + the ground station over MAVSDK at K = 25.

Reports the real-time factor (autopilot seconds per wall second) over ≥ 20 fixed-rule episodes
(issue 5 target: ≥ 25×; PX4's own CI runs SITL at 10×) and the wall time per episode.
"""

from __future__ import annotations

import asyncio
import tempfile
from pathlib import Path

from harness.config import load_config, with_overrides
from harness.fly import emulated_vehicles, fly
from harness.store import RunStore

BASE = 26540


def run(k: float = 25.0, episodes: int = 20) -> dict[str, float]:
    """Fly ``episodes`` fixed-rule episodes at speed factor ``k``; the measured speeds."""
    cfg = with_overrides(load_config("configs/emulated.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{BASE}", "link.e.url": f"udpin://127.0.0.1:{BASE + 1}",
        "link.speed_factor": k})  # fmt: skip
    with tempfile.TemporaryDirectory() as d, emulated_vehicles(cfg), \
            RunStore(Path(d) / "s.sqlite") as store:  # fmt: skip
        res = asyncio.run(fly(cfg, policy="fixed-rule", episodes=episodes, store=store))
    decide = sum(ep.stats.sim_time for ep in res.episodes)
    return {
        "speed_factor_asked": k,
        "episodes": len(res.episodes),
        "realtime_factor": res.realtime_factor,
        "autopilot_s": res.autopilot_s,
        "wall_s": res.wall_s,
        "wall_s_per_episode": res.wall_s / max(len(res.episodes), 1),
        "decide_phase_share": decide / max(res.autopilot_s, 1e-9),
        "endings": dict(res.endings()),
    }
