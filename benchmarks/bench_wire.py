"""Through the wire: emulated PX4 pairs + ground stations over MAVSDK at K = 25, 50, 100.

Two tables (``python -m benchmarks wire``; docs/wire.md, Speed):

* **by K** — one pair (two emulated PX4s in one ``python -m sim_bridge`` process, the ground
  station in this process), ``episodes`` fixed-rule episodes at each K. Reported: the real-time
  factor achieved (autopilot s per wall s, setup excluded), OFFBOARD refusals (the emulators'
  log), decision lateness mean / p95 / max (autopilot s: f's clock at the decision minus when it
  was due; 0.1 s = one telemetry period is the floor), aborted episodes, and how far the
  emulator fell behind K (simulated s it gave up in schedule rebases). K *holds* when every
  episode was counted, nothing was refused and no decision was more than 0.1 s late.
* **by P** — P = 1, 2, 4 pairs at ``pairs_k``, the ground stations in one event loop and one
  process per pair (:mod:`harness.flight.pairs`): episodes per wall second and the same checks.

Each row states the 1-minute load average before and after it: the machine is shared.
"""

from __future__ import annotations

import asyncio
import json
import os
import re
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from common.ports import free_port_base
from harness.config import load_config, with_overrides
from harness.flight.pairs import fly_pairs
from harness.flight.result import summary
from harness.runs.store import RunStore
from sim_bridge.px4emu.emulator import STATS_LINE

LATENESS_LIMIT_S = 0.1
KS = (25.0, 50.0, 100.0)
PAIRS = (1, 2, 4)


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _emulator_stats(run_dir: Path) -> dict[str, Any]:
    """OFFBOARD refusals and the schedule slip, summed over every emulator log of the run."""
    refused, slipped, rebases = 0, 0.0, 0
    for log in run_dir.glob("emulator-*.log"):
        text = log.read_text(errors="replace")
        refused += text.count("OFFBOARD refused")
        for m in re.finditer(rf"^{STATS_LINE} \d+: (.*)$", text, re.M):
            sim = json.loads(m.group(1))["sim"]
            slipped += sim["slipped_ms"] / 1000.0
            rebases += sim["rebases"]
    return {"offboard_refused": refused, "emulator_slipped_s": round(slipped, 1),
            "emulator_rebases": rebases}  # fmt: skip


def one(k: float, episodes: int, pairs: int = 1, stations: str = "loop") -> dict[str, Any]:
    """Fly ``episodes`` fixed-rule episodes with ``pairs`` pairs at K = ``k``; one table row."""
    base = free_port_base()
    cfg = with_overrides(load_config("configs/emulated.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{base}", "link.e.url": f"udpin://127.0.0.1:{base + 1}",
        "link.speed_factor": k, "link.max_aborts": episodes,
        # offboard loss after 0.4 wall s at any K (configs/emulated.yaml's 10 s is 0.4 s at
        # K = 25, 0.1 s at K = 100); PX4 caps COM_OF_LOSS_T at 60 s
        "link.sim_params": {"COM_OF_LOSS_T": min(60.0, 0.4 * k)}})  # fmt: skip
    load0, t0, c0 = _load(), time.monotonic(), os.times()
    row: dict[str, Any] = {"k": k, "pairs": pairs, "stations": stations, "episodes": episodes}
    with tempfile.TemporaryDirectory() as d, RunStore(Path(d) / "s.sqlite") as store:
        try:
            res = asyncio.run(fly_pairs(cfg, policy="fixed-rule", episodes=episodes,
                                        store=store, pairs=pairs, stations=stations))  # fmt: skip
        except Exception as exc:  # a K that breaks the run is a result, not a crash
            return {**row, "held": False, "error": str(exc)[:200], "load": [load0, _load()]}
        emu = _emulator_stats(res.run_dir)
        numbers = sorted(r["episode"] for r in store.episodes(res.run_id))
        stored_once = numbers == list(range(episodes))
    c1, wall = os.times(), time.monotonic() - t0
    cpu_self = c1.user + c1.system - c0.user - c0.system
    cpu_children = c1.children_user + c1.children_system - c0.children_user - c0.children_system
    s = summary(res)
    late = s["decision_lateness_s"] or {"mean": float("nan"), "p95": float("nan"),
                                        "max": float("inf")}  # fmt: skip
    aborts = len(s["not_counted"])
    # CPU s per autopilot s over the episodes (setup excluded): K × this = cores needed
    ap_s = max(res.autopilot_s, 1e-9)
    cpu_per_ap = {name: round(v / ap_s, 4) for name, v in (s["cpu_s"] or {}).items()}
    held = (aborts == 0 and emu["offboard_refused"] == 0 and stored_once
            and late["max"] <= LATENESS_LIMIT_S + 1e-6)  # fmt: skip
    return {
        **row, "held": held, "counted": s["counted"], "aborts": aborts,
        "realtime_factor": round(res.realtime_factor, 1),
        "episodes_per_wall_s": round(res.episodes_per_wall_s, 3),
        "lateness_mean_s": round(late["mean"], 3), "lateness_p95_s": round(late["p95"], 3),
        "lateness_max_s": round(late["max"], 3), **emu,
        "endings": s["endings"], "wall_s_with_setup": round(wall, 1),
        "abort_reasons": [x["reason"][:160] for x in s["not_counted"]],
        "cpu_per_autopilot_s": cpu_per_ap,
        "cpu_this_process": round(cpu_self / wall, 2),
        "cpu_children": round(cpu_children / wall, 2),
        "load": [load0, _load()], "stored_once": stored_once,
    }  # fmt: skip


def table(rows: list[dict[str, Any]]) -> str:
    """The rows as docs/wire.md's markdown table."""
    head = ("| K | pairs | stations | held | RTF achieved (per pair) | episodes / wall s | "
            "OFFBOARD refusals | lateness mean / p95 / max (s) | aborts | emulator gave up (s) "
            "| CPU ms per autopilot s: stations / emulators | load before → after |\n"
            "|---|---|---|---|---|---|---|---|---|---|---|---|")  # fmt: skip
    out = [head]
    for r in rows:
        if "error" in r:
            out.append(f"| {r['k']:g} | {r['pairs']} | {r['stations']} | no | error: "
                       f"{r['error']} | | | | | | | {r['load'][0]} → {r['load'][1]} |")  # fmt: skip
            continue
        cpu, nan = r["cpu_per_autopilot_s"], float("nan")
        out.append(
            f"| {r['k']:g} | {r['pairs']} | {r['stations']} | {'yes' if r['held'] else 'no'} | "
            f"{r['realtime_factor']:.1f}× | {r['episodes_per_wall_s']:.3f} | "
            f"{r['offboard_refused']} | {r['lateness_mean_s']:.3f} / {r['lateness_p95_s']:.3f} / "
            f"{r['lateness_max_s']:.3f} | {r['aborts']}/{r['episodes']} | "
            f"{r['emulator_slipped_s']:.0f} | {cpu.get('ground_stations', nan) * 1e3:.0f} / "
            f"{cpu.get('emulators', nan) * 1e3:.0f} | {r['load'][0]} → {r['load'][1]} |"
        )
    return "\n".join(out)


def run(ks: tuple[float, ...] = KS, episodes: int = 6, pairs: tuple[int, ...] = PAIRS,
        pairs_k: float = 25.0, pair_episodes: int = 8,
        stations: tuple[str, ...] = ("loop", "process")) -> dict[str, Any]:  # fmt: skip
    """Both tables; rows printed as they come (stderr)."""
    rows = []
    for k in ks:
        rows.append(one(k, episodes))
        print(json.dumps(rows[-1], default=str), file=sys.stderr, flush=True)
    for p in pairs:
        for st in stations if p > 1 else stations[:1]:
            if p == 1 and pairs_k in ks:
                continue  # the by-K table has this row
            rows.append(one(pairs_k, pair_episodes, p, st))
            print(json.dumps(rows[-1], default=str), file=sys.stderr, flush=True)
    md = table(rows)
    print(md, file=sys.stderr, flush=True)
    return {"rows": rows, "table": md, "cores": os.cpu_count()}


if __name__ == "__main__":
    args = [float(a) for a in sys.argv[1:]]
    print(json.dumps(run(ks=tuple(args) or KS), indent=2, default=str))
