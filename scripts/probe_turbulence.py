"""Probe: the vertical gusts of e's JSBSim turbulence and what the guidance law does in them.

A diagnostic of the PX4 ladder rung's entry 150 (docs/ladder.md, the record run): e sank from
91 m to the ground over 40 s with the ground station's guidance at its 15° pitch limit. Two
measurements, in-process, on the JSBSim vehicle every path flies (``sim_bridge.dynamics``) with
e's weather (configs/default.yaml: Dryden, severity 3, 7.6 m/s at 20 ft):

1. the vertical gust (JSBSim ``atmosphere/turb-down-fps``) over ``--seeds`` flights of 300 s in
   straight level flight at 100 m, 15 m/s: its standard deviation, largest magnitude and
   autocorrelation at 1, 5 and 10 s, and the height JSBSim's turbulence model sees
   (``position/h-agl-ft``);
2. ``--seeds`` flights of 300 s from 90 m, 14 m/s under the guidance law
   (``groundstation.guidance.guide``) asked for 100 m at e's speed U(13, 17) m/s, a 90° turn
   every 30 s: the lowest height, lowest airspeed and largest angle of attack of each.

    python scripts/probe_turbulence.py [--seeds 4] [--json runs/probe_turbulence.json]

Frames: heights m above the local origin, speeds m/s, angles degrees.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from common.types import DesiredAttitude
from groundstation.guidance import guide
from sim_bridge.dynamics import FT, JSBSimVehicle
from sim_bridge.weather import Weather

E_WEATHER = Weather(turbulence="dryden", severity=3)


def gusts(seeds: int, origin_alt_m: float | None = None) -> dict[str, float]:
    """Statistics of the vertical gust in level flight at 100 m, 15 m/s (m/s; autocorrelation),
    over the vehicle's default origin (PX4's home, 488 m AMSL) or one ``origin_alt_m`` AMSL."""
    ws, agl = [], []
    where = {} if origin_alt_m is None else {"origin_alt_m": origin_alt_m}
    for seed in range(seeds):
        v = JSBSimVehicle(weather=E_WEATHER, **where)
        v.reset(x=0, y=0, height=100, speed=15, heading=0, rng=np.random.default_rng(seed))
        d = DesiredAttitude(15.0, 0.0, 100.0)
        for _ in range(3000):
            v.step(guide(d, v.state()), 0.1)
            ws.append(v.property("atmosphere/turb-down-fps") * FT)
            agl.append(v.property("position/h-agl-ft") * FT)
    w = np.array(ws)
    x = w - w.mean()
    ac = {
        f"autocorr_{lag // 10}s": float(np.corrcoef(x[:-lag], x[lag:])[0, 1])
        for lag in (10, 50, 100)
    }
    return {"sd_mps": float(w.std()), "max_abs_mps": float(abs(w).max()),
            "agl_seen_m": float(np.mean(agl)), **ac}  # fmt: skip


def guided(seeds: int) -> list[dict[str, float]]:
    """Per flight: e's desired speed, lowest height, lowest airspeed, largest angle of attack."""
    out = []
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        vd = float(rng.uniform(13, 17))
        v = JSBSimVehicle(weather=E_WEATHER)
        v.reset(x=0, y=0, height=90, speed=14, heading=0, rng=np.random.default_rng(seed))
        hmin, vmin, amax = 1e9, 1e9, -1e9
        for k in range(3000):
            d = DesiredAttitude(vd, (k // 300) * 90.0 % 360, 100.0)
            v.step(guide(d, v.state()), 0.1)
            s = v.state()
            hmin, vmin = min(hmin, s.height), min(vmin, s.speed)
            amax = max(amax, v.property("aero/alpha-deg"))
        out.append({"seed": seed, "desired_speed_mps": vd, "min_height_m": hmin,
                    "min_airspeed_mps": vmin, "max_alpha_deg": amax})  # fmt: skip
        print(json.dumps(out[-1]), file=sys.stderr, flush=True)
    return out


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=4)
    p.add_argument("--json", default="runs/probe_turbulence.json")
    p.add_argument(
        "--origins",
        type=float,
        nargs="+",
        metavar="M",
        help="only the gusts, at 100 m over origins this many m AMSL each (JSBSim "
        "1.3's Milspec turbulence takes its intensity at the altitude above "
        "sea level, src/models/FGWinds.cpp Run: Turbulence(in.AltitudeASL))",
    )
    a = p.parse_args(argv)
    res: dict[str, object] = {
        "command": "python scripts/probe_turbulence.py " + " ".join(argv or sys.argv[1:])
    }
    if a.origins:
        res["gusts_by_origin_alt_m"] = {}
        for alt in a.origins:
            g = gusts(a.seeds, alt)
            res["gusts_by_origin_alt_m"][f"{alt:g}"] = g  # type: ignore[index]
            print(f"origin {alt:g} m AMSL: vertical gust SD {g['sd_mps']:.2f} m/s", flush=True)
    else:
        res.update(gusts=gusts(a.seeds), guided=guided(a.seeds))
    Path(a.json).parent.mkdir(parents=True, exist_ok=True)
    Path(a.json).write_text(json.dumps(res, indent=2))
    if "gusts" in res:
        print(json.dumps(res["gusts"], indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
