"""Full garbage collections on the wire, with the heaps frozen (common/gc_pauses.py) and without.

``python -m benchmarks.wire_gc_pauses [--k 100] [--reps 4] [--episodes 8] --json PATH``

Each repetition runs ``evade fly --start-sim`` (fixed rule, ``configs/emulated.yaml`` on a free
port block, ``COM_OF_LOSS_T`` at 0.4 wall s as :func:`benchmarks.bench_cpu._wire_config`) twice:
with ``EVADE_GC_FREEZE=0`` and as it is (frozen), the order swapped on odd repetitions. Every
Python process of the run loads :mod:`benchmarks.gc_probe_site`, which logs each full
(generation 2) collection's pause. A row per run and process role (ground station, emulator,
link router): the full collections while episodes were flown (from the start of the first
episode to the end of the last, by the run's own lines), the longest pause and their sum (wall
ms), and the run's counted episodes and real-time factor (its summary line).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.results_file import write_results

ROOT = Path(__file__).resolve().parents[1]
ROLES = (("ground station", "fly"), ("emulator", "sim_bridge"), ("link router", "link_router"))


def _role(argv: list[str]) -> str:
    text = " ".join(argv)
    if "link_router" in text:
        return "link router"
    if "sim_bridge" in text:
        return "emulator"
    return "ground station"


_DONE = re.compile(rb"fly (\d+)/(\d+) ")
_RUN = re.compile(rb"\((\d+) counted\), ([0-9.]+)\xc3\x97 real time")


def run_once(k: float, episodes: int, frozen: bool) -> list[dict[str, Any]]:
    """One ``evade fly --start-sim`` run; one row per Python process of it. The span counted:
    from the start of the first episode (its first ``mission_loiter`` line) to the end of the
    last (the progress line), wall times by ``time.monotonic`` as the probe's: the vehicles'
    start-up and the set-up are left out."""
    import yaml

    from benchmarks.bench_cpu import _wire_config

    cfg = _wire_config(k, episodes)
    with tempfile.TemporaryDirectory(prefix="evade-gc-") as d:
        site, probes = Path(d) / "site", Path(d) / "probes"
        site.mkdir()
        probes.mkdir()
        shutil.copy(Path(__file__).with_name("gc_probe_site.py"), site / "sitecustomize.py")
        (Path(d) / "wire.yaml").write_text(yaml.safe_dump(cfg.model_dump(mode="json")))
        env = {**os.environ, "PYTHONPATH": os.pathsep.join((str(site), str(ROOT))),
               "EVADE_GC_PROBE_DIR": str(probes),
               "EVADE_GC_FREEZE": "1" if frozen else "0"}  # fmt: skip
        evade = str(Path(sys.executable).with_name("evade"))
        cmd = [evade, "fly", "--config", str(Path(d) / "wire.yaml"), "--start-sim",
               "--episodes", str(episodes), "--store", str(Path(d) / "s.sqlite"),
               "--verbose"]  # fmt: skip
        first = last = None
        output = b""
        proc = subprocess.Popen(cmd, cwd=ROOT, env=env, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT)  # fmt: skip
        assert proc.stdout is not None
        deadline = time.monotonic() + 900.0
        for line in proc.stdout:  # bounded: the run ends (its own timeouts) or is killed below
            output += line
            if first is None and b"  mission_loiter" in line:  # the first episode begins
                first = time.monotonic()
            if (m := _DONE.search(line)) is not None and m.group(1) == m.group(2):
                last = last or time.monotonic()
            if time.monotonic() > deadline:
                proc.kill()
                break
        proc.wait(60)
        runs = _RUN.findall(output)
        counted, rtf = (int(runs[-1][0]), float(runs[-1][1])) if runs else (None, None)
        aborts = [ln.split(b"  abort ", 1)[1].strip().decode(errors="replace")[:160]
                  for ln in output.splitlines() if b"  abort " in ln]  # fmt: skip
        rows = []
        for f in sorted(probes.glob("*.jsonl")):
            lines = [json.loads(x) for x in f.read_text().splitlines() if x.strip()]
            if not lines or "argv" not in lines[0] or first is None or last is None:
                continue
            pauses = [x["pause_ms"] for x in lines[1:] if first <= x["t"] <= last]
            rows.append({
                "frozen": frozen, "process": _role(lines[0]["argv"]), "k_asked": k,
                "episodes": episodes, "counted": counted, "k_achieved": rtf,
                "span_wall_s": round(last - first, 2),
                "full_collections": len(pauses),
                "longest_ms": round(max(pauses), 1) if pauses else 0.0,
                "sum_ms": round(sum(pauses), 1),
                "aborts": aborts if _role(lines[0]["argv"]) == "ground station" else [],
            })  # fmt: skip
        return rows


def main(argv: list[str] | None = None) -> int:
    """The command line: the runs, their rows into ``--json``."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.wire_gc_pauses", description=__doc__)
    p.add_argument("--k", type=float, default=100.0)
    p.add_argument("--reps", type=int, default=4)
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--json", type=Path, required=True)
    a = p.parse_args(argv)
    rows: list[dict[str, Any]] = []
    for rep in range(a.reps):
        for frozen in (False, True) if rep % 2 == 0 else (True, False):
            for row in run_once(a.k, a.episodes, frozen):
                rows.append({"rep": rep, **row})
                print(json.dumps(rows[-1]), flush=True)
    command = (f"python -m benchmarks.wire_gc_pauses --k {a.k:g} --reps {a.reps} "
               f"--episodes {a.episodes} --json {a.json}")  # fmt: skip
    write_results(a.json, command, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
