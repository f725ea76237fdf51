"""What a vehicle sent on its link, message by message, from a tlog (issue 29's stream count).

``python -m benchmarks.tlog_streams RUN/f.tlog [--label L] [--json OUT]``: the frames and bytes
per autopilot second of each message the vehicle sent (its own sysid: the most frequent source
of ATTITUDE), over the span of its ATTITUDE ``time_boot_ms``; the ground station's frames are
left out. A tlog comes from ``evade fly --tlog`` (the link router writes what MAVSDK was given).
With ``--json`` the result is added under ``--label`` to OUT (other labels kept).
"""

from __future__ import annotations

import argparse
import json
import sys
from collections import Counter
from pathlib import Path
from typing import Any


def count(tlog: Path) -> dict[str, Any]:
    """Per-message frames and bytes per autopilot s of the vehicle's side of ``tlog``."""
    from pymavlink import mavutil

    conn = mavutil.mavlink_connection(str(tlog))
    frames: Counter[tuple[int, str]] = Counter()
    size: Counter[tuple[int, str]] = Counter()
    boot: dict[int, list[int]] = {}
    while (msg := conn.recv_match()) is not None:
        raw = msg.get_msgbuf()
        # a message id pymavlink's dialect lacks comes back as UNKNOWN_<id>, source 0
        key = (msg.get_srcSystem(), msg.get_type())
        frames[key] += 1
        size[key] += len(raw)
        if msg.get_type() == "ATTITUDE":
            boot.setdefault(msg.get_srcSystem(), []).append(msg.time_boot_ms)
    if not boot:
        raise SystemExit(f"{tlog}: no ATTITUDE in it: no autopilot clock to count against")
    sysid = max(boot, key=lambda s: len(boot[s]))
    span = (max(boot[sysid]) - min(boot[sysid])) / 1000.0
    if span <= 0:
        raise SystemExit(f"{tlog}: ATTITUDE spans no autopilot time")
    mine = {k: v for k, v in frames.items() if k[0] in (sysid, 0)}
    per = {
        name: {
            "frames_per_s": round(n / span, 2),
            "bytes_per_s": round(size[(src, name)] / span, 1),
        }
        for (src, name), n in sorted(mine.items(), key=lambda kv: -kv[1])
    }
    return {
        "tlog": str(tlog),
        "sysid": sysid,
        "autopilot_s": round(span, 1),
        "frames_per_s": round(sum(mine.values()) / span, 1),
        "bytes_per_s": round(sum(size[k] for k in mine) / span, 1),
        "messages": per,
    }


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring)."""
    ap = argparse.ArgumentParser(prog="python -m benchmarks.tlog_streams", description=__doc__)
    ap.add_argument("tlog", type=Path)
    ap.add_argument("--label", default="run")
    ap.add_argument("--json", type=Path)
    args = ap.parse_args(argv)
    if not args.tlog.is_file():
        print(f"tlog_streams: no such file: {args.tlog}", file=sys.stderr)
        return 2
    res = count(args.tlog)
    print(f"{args.label}: {res['frames_per_s']} frames, {res['bytes_per_s']} B per autopilot s")
    for name, m in list(res["messages"].items())[:12]:
        print(f"  {name:28s} {m['frames_per_s']:7.2f} /s {m['bytes_per_s']:9.1f} B/s")
    if args.json is not None:
        old = json.loads(args.json.read_text()) if args.json.exists() else {}
        old[args.label] = res
        args.json.write_text(json.dumps(old, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
