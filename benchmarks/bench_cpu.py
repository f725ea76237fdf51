"""CPU seconds per autopilot second for each process of a run, on the wire and with real PX4
(issue 29 item 1): ``python -m benchmarks cpu``, or with options
``python -m benchmarks.bench_cpu [--quick] [--write-docs] [--json PATH] [--no-px4]
[--paths wire,px4-jsbsim,px4-sih]`` (``--paths``: run only those, the other rows of the JSON
written to are kept).

Each row is one ``fly`` run as the command line starts it: the wire path is ``evade fly
--start-sim`` (one pair: two emulated PX4s in one process, the ground station in this process,
the link router), the real-PX4 path ``evade fly --start-px4`` with PX4 v1.16 SITL on evade's
JSBSim HIL simulator (``--simulator jsbsim``) and on PX4's own SIH (``--simulator sih``).
Fixed-rule episodes, the run's seed as configured. For every process of the run
(:mod:`benchmarks.proc_cpu`: each PX4 instance, the HIL simulator, each emulator, the ground
station, the link router) its CPU seconds (user + system, reaped children included) over the
episodes' autopilot seconds: episodes 2..N, from the end of the first to the end of the last
(the setup before the first — boot, launch, climb-out — is excluded).

From those: Σ (ms of CPU per autopilot s, all processes), the machine's limit ``cores / Σ``
(the K at which the run would use every core), the one-core limit of the busiest Python process
(``1000 / its ms``: one GIL, so one core at a time, whatever the machine has), PX4's share of Σ
and the PX4-only limit
``cores / Σ PX4`` (no evade at all), evade's share beside PX4's (``(Σ − Σ PX4) / Σ PX4``, issue
29 item 3 asks ≤ 0.3), the K asked and achieved (autopilot s per wall s over the same window),
and ``achieved / limit`` — the share of the machine's cores the run kept busy (1: CPU-bound;
well below: the run waits on something else, e.g. lockstep or pacing).

CPU time, unlike wall time, is little changed by a busy machine, but a loaded machine slows the
achieved K: every row states the 1-minute load average before and after it.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from benchmarks.proc_cpu import PX4, EpisodeWindow

LATENESS_LIMIT_S = 0.1
WIRE_KS = (25.0, 50.0, 100.0, 200.0)
"""K asked on the wire: 200 shows what one pair achieves past 100 (issue 29 item 2)."""
PX4_KS = (5.0, 10.0, 20.0)
SIH_KS = (5.0, 10.0, 20.0)
"""SIH as the JSBSim HIL path: pinned (``link.px4_pin_cores: all``), two SIH PX4s fly K = 20
here (unpinned, at 5 and above they failed the ground station's setup on a loaded 2-core
machine: mission upload and SET_MESSAGE_INTERVAL timeouts)."""
PATHS = ("wire", "wire-split", "px4-jsbsim", "px4-sih")
RESULTS = Path(__file__).resolve().parents[1] / "docs" / "results" / "bench_cpu.json"
COMMAND = "python -m benchmarks.bench_cpu --write-docs"


def cores() -> int:
    """Cores this process may run on (the machine's limit)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _utc() -> str:
    return time.strftime("%Y-%m-%dT%H:%MZ", time.gmtime())


def _load() -> float:
    return round(os.getloadavg()[0], 2)


def _wire_config(k: float, episodes: int) -> Any:
    from common.ports import free_port_base
    from harness.config import load_config, with_overrides

    base = free_port_base()
    return with_overrides(load_config("configs/emulated.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{base}", "link.e.url": f"udpin://127.0.0.1:{base + 1}",
        "link.speed_factor": k, "link.max_aborts": episodes,
        # offboard loss after 0.4 wall s at any K, as benchmarks/bench_wire.py (PX4 caps
        # COM_OF_LOSS_T at 60 s)
        "link.sim_params": {"COM_OF_LOSS_T": min(60.0, 0.4 * k)}})  # fmt: skip


def _px4_ports_free(i: int) -> bool:
    """Whether PX4 SITL instances i and i + 1 can bind their ports (harness/autopilots/sitl.py
    ``_check_ports``: 14540 + i, 14580 + i, 18570 + i, 14280 + i, 13030 + i, SIH 19450 + i; TCP
    4560 + i the simulator's)."""
    from harness.autopilots.ports import port_free, tcp_listening

    for j in (i, i + 1):
        for port in (14540 + j, 14580 + j, 18570 + j, 14280 + j, 13030 + j, 19450 + j):
            if not port_free(port, socket.SOCK_DGRAM):
                return False
        if tcp_listening(4560 + j):
            return False
    return True


def px4_instance_base() -> int | None:
    """``EVADE_PX4_INSTANCE_BASE``, else the first even i in 0..8 whose instances i, i + 1 are
    free (others may fly PX4 on this machine); None when none is."""
    if "EVADE_PX4_INSTANCE_BASE" in os.environ:
        return int(os.environ["EVADE_PX4_INSTANCE_BASE"])
    return next((i for i in range(0, 9, 2) if _px4_ports_free(i)), None)


def _px4_config(k: float, episodes: int, base: int) -> Any:
    from harness.config import load_config, with_overrides

    return with_overrides(load_config("configs/px4_sitl.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{14540 + base}", "link.f.sysid": base + 1,
        "link.e.url": f"udpin://127.0.0.1:{14541 + base}", "link.e.sysid": base + 2,
        "link.speed_factor": k, "link.max_aborts": episodes})  # fmt: skip


def _names(cpu: dict[str, float]) -> dict[str, float]:
    """PX4 instances as ``PX4 f`` and ``PX4 e`` (the lower instance number is f's), one
    emulator process per vehicle (``link.sim_processes: vehicle``) as ``emulator f`` and
    ``emulator e``, one HIL simulator process per PX4 instance (``link.hil_processes:
    instance``) as ``HIL simulator f`` and ``HIL simulator e``
    (:class:`~benchmarks.proc_cpu.ProcessSet` numbers them in pid order, and f's is started
    first)."""
    px4 = sorted((n for n in cpu if n.startswith(PX4 + " ")), key=lambda n: int(n.split()[1]))
    rename = dict(zip(px4, (f"{PX4} f", f"{PX4} e"), strict=False))
    emus = sorted((n for n in cpu if n.startswith("emulator ")), key=lambda n: int(n.split()[1]))
    if len(emus) == 2:
        rename |= dict(zip(emus, ("emulator f", "emulator e"), strict=True))
    hils = sorted(
        (n for n in cpu if n.startswith("HIL simulator ")), key=lambda n: int(n.split()[2])
    )
    if len(hils) == 2:
        rename |= dict(zip(hils, ("HIL simulator f", "HIL simulator e"), strict=True))
    return {rename.get(n, n): v for n, v in cpu.items()}


def fly_row(
    path: str,
    k: float,
    episodes: int,
    simulator: str = "jsbsim",
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """One run (``path``: ``wire`` or ``px4``) of ``episodes`` fixed-rule episodes at K = ``k``;
    its row. ``overrides``: dotted config keys on top of the path's config (e.g.
    ``{"link.px4_pin_cores": "off"}``). A run that fails is a row with ``error``."""
    from benchmarks.host_speed import probe_ms
    from common import gc_pauses
    from harness.config import with_overrides
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles, px4_sitl_vehicles
    from harness.flight.result import summary
    from harness.runs.store import RunStore

    name = path if path.startswith("wire") else f"px4-{simulator}"
    gc_pauses.enable()  # as the `evade` command does in its own process (this one is the bench's)
    row: dict[str, Any] = {"path": name, "k_asked": k, "episodes": episodes}
    row["host_probe_ms"] = probe_ms()  # how fast the host runs Python now (host_speed.py)
    if path.startswith("wire"):
        cfg = _wire_config(k, episodes)
        if path == "wire-split":  # one emulator process per vehicle, on shared steps
            cfg = with_overrides(cfg, {"link.sim_processes": "vehicle"})
        autopilots: Any = lambda run_dir: emulated_vehicles(  # noqa: E731 (as harness/cli/commands/fly.py)
            cfg, run_dir=run_dir, sign=cfg.link.router
        )
    else:
        base = px4_instance_base()
        if base is None:
            return {**row, "error": "no two free PX4 SITL instances (0..9) on this machine"}
        cfg = _px4_config(k, episodes, base)
        if overrides:
            cfg = with_overrides(cfg, overrides)
        autopilots = px4_sitl_vehicles(cfg, simulator=simulator)
    window = EpisodeWindow()
    load0, t0 = _load(), time.monotonic()
    with tempfile.TemporaryDirectory() as d, RunStore(Path(d) / "s.sqlite") as store:
        try:
            res = asyncio.run(fly(cfg, policy="fixed-rule", episodes=episodes, store=store,
                                  autopilots=autopilots, on_episode=window.on_episode))  # fmt: skip
        except Exception as exc:  # a K that breaks the run is a result, not a crash
            return {**row, "error": f"{type(exc).__name__}: {str(exc)[:200]}",
                    "load": [load0, _load()]}  # fmt: skip
        s = summary(res)
    per_ap = window.per_autopilot_s()
    if per_ap is None:
        return {**row, "error": "fewer than two episodes ended", "load": [load0, _load()]}
    ms = {n: round(v * 1e3, 2) for n, v in sorted(_names(per_ap).items())}
    total = sum(ms.values())
    px4 = sum(v for n, v in ms.items() if n.startswith(PX4))
    n = cores()
    ap, wall = window.autopilot_s(), window.wall_s()
    achieved = ap / wall if wall > 0 else 0.0
    limit = n * 1e3 / total if total > 0 else float("inf")
    # a Python process runs on one core at a time (one GIL): the busiest one caps K by itself
    python = {k: v for k, v in ms.items() if not k.startswith(PX4)}
    busiest = max(python, key=lambda k: python[k]) if python else None
    late = s["decision_lateness_s"] or {}
    return {
        **row,
        "counted": s["counted"],
        "not_counted": [f"{x['ending']}: {x['reason'][:160]}" for x in s["not_counted"]],
        "window": {"episodes": window.episodes - 1, "autopilot_s": round(ap, 1),
                   "wall_s": round(wall, 1)},
        "cpu_ms_per_autopilot_s": ms,
        "emulator_processes": sum(1 for k in ms if k == "emulator" or k.startswith("emulator ")),
        "total_ms": round(total, 2),
        "px4_ms": round(px4, 2) if px4 else None,
        "px4_share": round(px4 / total, 3) if px4 else None,
        "evade_over_px4": round((total - px4) / px4, 3) if px4 else None,
        "cores": n,
        "limit_k": round(limit, 1),
        "px4_only_limit_k": round(n * 1e3 / px4, 1) if px4 else None,
        "busiest_python": busiest,
        "busiest_python_limit_k": round(1e3 / python[busiest], 1) if busiest else None,
        "k_achieved": round(achieved, 2),
        "achieved_over_limit": round(achieved / limit, 3),
        "k_achieved_run": round(res.realtime_factor, 2),
        "lateness_p95_s": round(late["p95"], 3) if "p95" in late else None,
        "lateness_max_s": round(late["max"], 3) if "max" in late else None,
        "wall_s_with_setup": round(time.monotonic() - t0, 1),
        "load": [load0, _load()],
    }  # fmt: skip


def complete(row: dict[str, Any]) -> dict[str, Any]:
    """``row`` with the busiest Python process and its one-core limit (for rows measured
    before they were part of a row; the same rule as :func:`fly_row`)."""
    ms = row.get("cpu_ms_per_autopilot_s")
    if not ms or "busiest_python" in row:
        return row
    python = {k: v for k, v in ms.items() if not k.startswith(PX4)}
    busiest = max(python, key=lambda k: python[k]) if python else None
    limit = round(1e3 / python[busiest], 1) if busiest else None
    return {**row, "busiest_python": busiest, "busiest_python_limit_k": limit}


def run(
    quick: bool = False,
    px4: bool = True,
    wire_episodes: int | None = None,
    px4_episodes: int | None = None,
    paths: tuple[str, ...] = PATHS,
) -> dict[str, Any]:
    """Every row of ``paths`` (printed to stderr as it comes) and the markdown table;
    ``quick``: fewer K and episodes (a few minutes)."""
    quick_ks = ((25.0, 100.0), (10.0,), (10.0,))
    wire_ks, px4_ks, sih_ks = quick_ks if quick else (WIRE_KS, PX4_KS, SIH_KS)
    we = wire_episodes or (3 if quick else 6)
    pe = px4_episodes or (2 if quick else 3)
    plan = [(w, k, we, "jsbsim") for w in ("wire", "wire-split") if w in paths for k in wire_ks]
    if px4 and any(p.startswith("px4") for p in paths):
        from harness.autopilots.locate import Px4NotFoundError, require_px4

        try:
            require_px4()
            if "px4-jsbsim" in paths:
                plan += [("px4", k, pe, "jsbsim") for k in px4_ks]
            if "px4-sih" in paths:
                plan += [("px4", k, pe, "sih") for k in sih_ks]
        except Px4NotFoundError as exc:
            print(f"px4: skipped ({exc})", file=sys.stderr)
    rows = []
    for path, k, episodes, sim in plan:
        rows.append({**fly_row(path, k, episodes, sim), "measured": _utc()})
        print(json.dumps(rows[-1], default=str), file=sys.stderr, flush=True)
    from benchmarks.bench_cpu_docs import table

    return {
        "command": COMMAND + (" --quick" if quick else ""),
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "cores": cores(),
        "rows": rows,
        "table": table(rows),
    }


def merge(old: dict[str, Any], new: dict[str, Any], paths: tuple[str, ...]) -> dict[str, Any]:
    """``new``'s rows (of ``paths``) beside ``old``'s rows of the other paths, in path order
    (a path's rows in the order they were run), and the table of them all."""
    from benchmarks.bench_cpu_docs import table

    rows = [r for r in old.get("rows", []) if r.get("path") not in paths] + new["rows"]
    rows = sorted(rows, key=lambda r: PATHS.index(r["path"]))  # stable: K order kept
    command = COMMAND + " --paths " + ",".join(sorted({r["path"] for r in rows}, key=PATHS.index))
    return {**new, "rows": rows, "table": table(rows), "command": command}


def main(argv: list[str] | None = None) -> int:
    """The command line: run, print the table, optionally write the JSON and the docs."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_cpu", description=__doc__)
    p.add_argument("--quick", action="store_true", help="fewer K and episodes (minutes)")
    p.add_argument("--no-px4", action="store_true", help="the wire path only")
    p.add_argument(
        "--paths",
        default=",".join(PATHS),
        help=f"comma-separated, of {', '.join(PATHS)}: run only these (rows of the others in "
        "the JSON written to are kept)",
    )
    p.add_argument("--json", type=Path, default=None, help=f"write the results (default with "
                   f"--write-docs: {RESULTS.relative_to(RESULTS.parents[2])})")  # fmt: skip
    p.add_argument(
        "--write-docs",
        action="store_true",
        help="write the JSON and render its table into README.md and docs/performance.md",
    )
    p.add_argument(
        "--from-json",
        type=Path,
        default=None,
        help="no runs: render the docs from this results JSON (with --write-docs)",
    )
    a = p.parse_args(argv)
    paths = tuple(x.strip() for x in a.paths.split(",") if x.strip())
    if not paths or any(x not in PATHS for x in paths):
        print(f"error: --paths takes {', '.join(PATHS)}, got {a.paths!r}", file=sys.stderr)
        return 2
    from benchmarks.bench_cpu_docs import DocsError, write_docs

    if a.from_json is not None:
        try:
            data = json.loads(a.from_json.read_text())
        except (OSError, ValueError) as exc:
            print(f"error: cannot read {a.from_json}: {exc}", file=sys.stderr)
            return 2
        from benchmarks.bench_cpu_docs import table

        data["rows"] = [complete(r) for r in data["rows"]]
        data["table"] = table(data["rows"])
        if a.json is not None:
            a.json.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    else:
        data = run(quick=a.quick, px4=not a.no_px4, paths=paths)
        out = a.json or (RESULTS if a.write_docs else None)
        if out is not None:
            try:  # the profile (benchmarks/profile_wire.py --into) is kept
                old = json.loads(out.read_text()) if out.exists() else {}
            except ValueError:
                old = {}
            for key in ("profile", "profile_px4", "profile_gil", "profile_px4_gil"):
                if old.get(key) is not None:
                    data[key] = old[key]
            if set(paths) != set(PATHS):
                data = merge(old, data, paths)
            out.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
            print(f"wrote {out}", file=sys.stderr)
    print(data["table"])
    if a.write_docs:
        try:
            for f in write_docs(data):
                print(f"rendered {f}", file=sys.stderr)
        except DocsError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
