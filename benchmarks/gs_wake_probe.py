"""Why a ground station's picture goes stale: one flight probed from inside (issue 29 item 3).

Flies :func:`benchmarks.bench_cpu.fly_row` once in this process (``--path px4-sih``,
``px4-jsbsim`` or ``wire``; ``--set KEY=VALUE`` config overrides, e.g.
``--set link.gs_realtime=false``) and records, beside its row:

* **updates**: every telemetry update MAVSDK delivered to each link's inbox
  (``TelemetryInbox.put``), by stream, and the longest gaps between two position updates
  (wall ms, and when: wall s from the first update) — a gap on both links at once is the whole
  process held up;
* **MAVSDK's drops**: its own count of dropped subscription callbacks (the "Dropping
  subscription callbacks (N so far)" lines the native library writes to stderr, read here off
  file descriptor 2 and passed on), the last count of each line series;
* **loop lag**: how late a 5 ms ``asyncio.sleep`` on the ground station's loop wakes
  (median, 90th and 99th percentile, max, wall s; the longest five and when);
* **schedstat**: for every process of the machine, summed over its threads, the CPU time, the
  time runnable but waiting for a CPU and the context switches over the run
  (``/proc/<pid>/task/<tid>/schedstat``, sampled once a wall second), the ground station
  (this process) apart, and each of the ground station's threads with its scheduling policy.

``python -m benchmarks.gs_wake_probe [--path px4-sih] [--k 20] [--episodes 3] [--set K=V ...]
[--json PATH]``. Not part of ``make bench``: it answers "why", the A/Bs
(:mod:`benchmarks.px4_config_ab`) answer "how much".
"""

from __future__ import annotations

import argparse
import asyncio
import collections
import itertools
import json
import os
import re
import threading
import time
from pathlib import Path
from typing import Any

DROP = re.compile(rb"Dropping subscription callbacks \((\d+) so far\)")


class _Stderr:
    """File descriptor 2 through a pipe: every line passed on, MAVSDK's drop counts kept."""

    def __init__(self) -> None:
        self.counts: list[int] = []
        self._r, w = os.pipe()
        self._out = os.dup(2)
        os.dup2(w, 2)
        os.close(w)
        threading.Thread(target=self._read, daemon=True, name="stderr probe").start()

    def _read(self) -> None:
        buf = b""
        while data := os.read(self._r, 65536):
            buf += data
            *lines, buf = buf.split(b"\n")
            for line in lines:
                if m := DROP.search(line):
                    self.counts.append(int(m.group(1)))
                os.write(self._out, line + b"\n")

    def close(self) -> None:
        os.dup2(self._out, 2)


class _Sched:
    """Per-thread schedstat of every process, first and last sample (ns)."""

    def __init__(self) -> None:
        self.seen: dict[str, dict[str, Any]] = {}
        self._stop = threading.Event()
        threading.Thread(target=self._loop, daemon=True, name="schedstat probe").start()

    def _loop(self) -> None:
        while not self._stop.wait(1.0):
            self.sample()

    def sample(self) -> None:
        for pid in filter(str.isdigit, os.listdir("/proc")):
            try:
                name = Path(f"/proc/{pid}/comm").read_text().strip()
                tids = os.listdir(f"/proc/{pid}/task")
            except OSError:
                continue
            for tid in tids:
                try:
                    now = tuple(
                        map(int, Path(f"/proc/{pid}/task/{tid}/schedstat").read_text().split())
                    )
                except (OSError, ValueError):
                    continue
                entry = self.seen.setdefault(tid, {"pid": pid, "name": name, "first": now})
                entry["last"] = now
                if pid == str(os.getpid()):  # the ground station's own: its policy now
                    try:
                        entry["policy"] = os.sched_getscheduler(int(tid)) & 0xFF
                        entry["thread"] = Path(f"/proc/{pid}/task/{tid}/comm").read_text().strip()
                    except OSError:
                        pass

    def table(self, me: int) -> list[dict[str, Any]]:
        self._stop.set()
        self.sample()
        agg: dict[str, list[float]] = collections.defaultdict(lambda: [0.0, 0.0, 0.0])
        for v in self.seen.values():
            key = "ground station (this process)" if v["pid"] == str(me) else v["name"]
            for i in range(3):
                agg[key][i] += v["last"][i] - v["first"][i]
        rows = [
            {"process": k, "cpu_s": a[0] / 1e9, "waiting_s": a[1] / 1e9, "switches": int(a[2])}
            for k, a in agg.items()
        ]
        return sorted(rows, key=lambda r: -r["cpu_s"])[:8]

    def own_threads(self, me: int) -> list[dict[str, Any]]:
        """The ground station's threads: name, scheduling policy when last seen (0 normal,
        2 SCHED_RR), CPU s over the run."""
        return [
            {"thread": v.get("thread", "?"), "policy": v.get("policy"),
             "cpu_s": round((v["last"][0] - v["first"][0]) / 1e9, 2)}
            for v in self.seen.values() if v["pid"] == str(me)
        ]  # fmt: skip


def _pct(xs: list[float], q: float) -> float:
    return sorted(xs)[min(len(xs) - 1, int(q * len(xs)))] if xs else float("nan")


def probe(path: str, k: float, episodes: int, overrides: dict[str, Any]) -> dict[str, Any]:
    """One probed flight: its :func:`fly_row` row and what the module doc lists."""
    import harness.flight.fly as flymod
    from benchmarks.bench_cpu import fly_row
    from groundstation import telemetry_inbox

    puts: list[tuple[float, int, str]] = []
    put = telemetry_inbox.TelemetryInbox.put

    def counted_put(self: Any, stream: str, handler: Any, data: Any) -> None:
        puts.append((time.monotonic(), id(self), stream))
        put(self, stream, handler, data)

    lags: list[tuple[float, float]] = []  # (when, how late), wall s

    async def lag_monitor() -> None:
        while True:
            t = time.monotonic()
            await asyncio.sleep(0.005)
            lags.append((t, time.monotonic() - t - 0.005))

    fly = flymod.fly

    async def probed_fly(*args: Any, **kwargs: Any) -> Any:
        task = asyncio.ensure_future(lag_monitor())
        try:
            return await fly(*args, **kwargs)
        finally:
            task.cancel()

    stderr, sched = _Stderr(), _Sched()
    telemetry_inbox.TelemetryInbox.put = counted_put  # type: ignore[method-assign]
    flymod.fly = probed_fly  # type: ignore[assignment]
    try:
        sim = path.split("-", 1)[1] if path.startswith("px4-") else "jsbsim"
        row = fly_row("px4" if path.startswith("px4-") else path, k, episodes, sim, overrides)
    finally:
        telemetry_inbox.TelemetryInbox.put = put  # type: ignore[method-assign]
        flymod.fly = fly  # type: ignore[assignment]
        stderr.close()
    links = sorted({i for _, i, _ in puts})
    t0 = puts[0][0] if puts else 0.0
    per_link = []
    for n, link in enumerate(links):
        mine = [(t, s) for t, i, s in puts if i == link]
        pos = [t for t, s in mine if s == "position"]
        gaps = sorted(((b - a, a) for a, b in itertools.pairwise(pos)), reverse=True)
        per_link.append({
            "link": n, "updates": dict(collections.Counter(s for _, s in mine)),
            "longest_position_gaps": [
                {"wall_ms": round(g * 1e3), "at_s": round(a - t0, 2)} for g, a in gaps[:5]
            ],
        })  # fmt: skip
    late = [x for _, x in lags]
    return {
        "row": row,
        "links": per_link,
        "mavsdk_dropped_last": stderr.counts[-2:],
        "loop_lag_s": {
            "p50": _pct(late, 0.5),
            "p90": _pct(late, 0.9),
            "p99": _pct(late, 0.99),
            "max": max(late, default=float("nan")),
            "n": len(late),
        },
        "longest_loop_lags": [
            {"wall_ms": round(x * 1e3), "at_s": round(t - t0, 2)}
            for t, x in sorted(lags, key=lambda v: -v[1])[:5]
        ],
        "schedstat": sched.table(os.getpid()),
        "ground_station_threads": sched.own_threads(os.getpid()),
    }


def _override(text: str) -> tuple[str, Any]:
    key, _, value = text.partition("=")
    from benchmarks.px4_config_ab import _scalar

    return key, _scalar(value)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--path", choices=("px4-sih", "px4-jsbsim", "wire"), default="px4-sih")
    p.add_argument("--k", type=float, default=20.0)
    p.add_argument("--episodes", type=int, default=3)
    p.add_argument("--set", action="append", default=[], type=_override, metavar="KEY=VALUE")
    p.add_argument("--json", type=Path, default=None)
    a = p.parse_args(argv)
    out = probe(a.path, a.k, a.episodes, dict(a.set))
    r = out["row"]
    print(json.dumps({k: r.get(k) for k in ("counted", "not_counted", "k_achieved", "error")}))
    print("MAVSDK dropped (last counts):", out["mavsdk_dropped_last"])
    print("loop lag s:", {k: round(v, 4) for k, v in out["loop_lag_s"].items()})
    for link in out["links"]:
        print(f"link {link['link']}:", link["updates"], link["longest_position_gaps"])
    print("longest loop lags (at s from the first update):", out["longest_loop_lags"])
    for s in out["schedstat"]:
        print(f"  {s['process']:<32} cpu {s['cpu_s']:7.1f} s  waiting {s['waiting_s']:7.1f} s"
              f"  switches {s['switches']}")  # fmt: skip
    if a.json:
        a.json.write_text(json.dumps(out, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
