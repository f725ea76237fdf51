"""Where the wire's CPU goes: the ground station, the emulator and the link router of one
``evade fly --start-sim`` run, sampled with py-spy once the first episode has ended.

``python -m benchmarks.profile_wire [--k 25 50] [--episodes 8] [--into RESULTS.json]``

For each K: the run is started as the command line starts it (fixed-rule, a free port block);
when its progress shows the first episode ended, one ``py-spy record --nonblocking`` per process
(:mod:`benchmarks.proc_cpu` names them) samples its Python stacks until the progress shows the
last one ended (the teardown — ULog copies, stopping PX4 — is left out); beside it
each process's threads' CPU (``/proc/<pid>/task/<tid>/stat``, thread names: MAVSDK's native
threads have no Python stack for py-spy to see). Reported per process: its CPU seconds over the
sampled span and how it splits between threads, then the top functions by *self* samples and by
*inclusive* samples among evade's own code (a sample is 1/rate s of a thread running Python;
idle threads are not sampled). py-spy is not a dependency of the project: ``pip install
py-spy`` (it reads the processes' memory: root, or ptrace allowed).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from collections import Counter
from pathlib import Path
from typing import Any

from benchmarks.proc_cpu import EMULATOR, GROUND_STATION, HIL, ROUTER, ProcessSet

ROOT = Path(__file__).resolve().parents[1]
OWN = ("groundstation/", "sim_bridge/", "harness/", "agent/", "common/")
PROFILED = (GROUND_STATION, EMULATOR, ROUTER, HIL)
_TICK = os.sysconf("SC_CLK_TCK")


def threads(pid: int) -> dict[int, tuple[str, int]]:
    """tid → (thread name, utime + stime ticks) of a live process; {} once it has gone."""
    out: dict[int, tuple[str, int]] = {}
    try:
        tids = os.listdir(f"/proc/{pid}/task")
    except OSError:
        return out
    for tid in tids:
        try:
            text = Path(f"/proc/{pid}/task/{tid}/stat").read_text(errors="replace")
        except OSError:
            continue
        name = text[text.index("(") + 1 : text.rindex(")")]
        f = text.rsplit(")", 1)[1].split()
        out[int(tid)] = (name, int(f[11]) + int(f[12]))
    return out


def parse_raw(path: Path) -> tuple[Counter[str], Counter[str], int]:
    """py-spy's raw (collapsed) stacks: self samples by leaf function, inclusive samples by
    function of evade's own code, and the sample count."""
    own_self: Counter[str] = Counter()
    inclusive: Counter[str] = Counter()
    total = 0
    if not path.exists():
        return own_self, inclusive, 0
    for line in path.read_text(errors="replace").splitlines():
        stack, _, n = line.rpartition(" ")
        if not stack or not n.isdigit():
            continue
        frames = [f for f in stack.split(";") if not f.startswith(("process ", "thread "))]
        if not frames:
            continue
        count = int(n)
        total += count
        own_self[frames[-1]] += count
        for fr in set(frames):
            if any(o in fr for o in OWN):
                inclusive[fr] += count
    return own_self, inclusive, total


def _wait_for(proc: subprocess.Popen[bytes], text: bytes, timeout: float, buf: bytearray) -> bool:
    """Read the run's output into ``buf`` until ``text`` appears (True), it ends or ``timeout``
    wall s pass; the rest of the output is drained into ``buf`` by a thread."""
    seen = threading.Event()

    def read() -> None:
        assert proc.stdout is not None
        for chunk in iter(lambda: proc.stdout.read1(4096), b""):  # type: ignore[union-attr]
            buf.extend(chunk)
            if text in buf:
                seen.set()
        seen.set()

    threading.Thread(target=read, daemon=True).start()
    return seen.wait(timeout) and text in buf


def _command(k: float, episodes: int, out_dir: Path, px4: bool) -> list[str]:
    """``evade fly`` as a user runs it: ``--start-sim`` on a free port block, or ``--start-px4``
    (JSBSim HIL) on the first free pair of PX4 instances (a config written for them)."""
    from common.ports import free_port_base

    evade = str(Path(sys.executable).with_name("evade"))
    common = ["--policy", "fixed-rule", "--episodes", str(episodes), "--speed-factor", f"{k:g}",
              "--store", str(out_dir / f"k{k:g}.sqlite")]  # fmt: skip
    if not px4:
        cfg = ["--config", "configs/emulated.yaml", "--start-sim"]
        return [evade, "fly", *cfg, *common, "--port-base", str(free_port_base())]
    import yaml

    from benchmarks.bench_cpu import _px4_config, px4_instance_base

    base = px4_instance_base()
    if base is None:
        raise SystemExit("error: no two free PX4 SITL instances (0..9) on this machine")
    path = out_dir / f"px4-k{k:g}.yaml"
    path.write_text(yaml.safe_dump(_px4_config(k, episodes, base).model_dump(mode="json")))
    return [evade, "fly", "--config", str(path), "--start-px4", *common]


def profile(
    k: float, episodes: int, rate: int, out_dir: Path, top: int, px4: bool = False,
    gil: bool = False,
) -> dict[str, Any]:  # fmt: skip
    """One profiled run at K = ``k`` (``px4``: PX4 SITL with the JSBSim HIL simulator, whose
    Python process is profiled beside the ground station and the router); its summary."""
    spy = shutil.which("py-spy") or str(Path(sys.executable).with_name("py-spy"))
    if not Path(spy).exists():
        raise SystemExit("error: py-spy is not installed (pip install py-spy)")
    cmd = _command(k, episodes, out_dir, px4)
    load0 = round(os.getloadavg()[0], 2)
    run = subprocess.Popen(cmd, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    try:
        output = bytearray()
        if not _wait_for(run, b"fly 1/", 900.0 if px4 else 300.0, output):
            raise SystemExit(f"error: the K = {k:g} run ended before its first episode did")
        procs = ProcessSet.find(run.pid)
        pids = {n: p for p, n in procs.names.items() if n in PROFILED}
        spies = {
            n: subprocess.Popen(
                [
                    spy,
                    "record",
                    "-p",
                    str(p),
                    "-F",
                    "--nonblocking",
                    *(["--gil"] if gil else []),
                    "-r",
                    str(rate),
                    "-f",
                    "raw",
                    "-o",
                    str(out_dir / f"k{k:g}-{n.replace(' ', '_')}.txt"),
                ],
                stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL,
            )
            for n, p in pids.items()
        }
        first = {n: threads(p) for n, p in pids.items()}
        last = dict(first)
        whole0 = whole = procs.sample()
        t0 = t1 = time.monotonic()
        done = f"fly {episodes}/{episodes}".encode()  # the last episode's progress line
        while run.poll() is None and done not in output:  # the teardown is not sampled
            for n, p in pids.items():  # per thread: one that ended keeps its last look
                last[n] = {**last[n], **threads(p)}
            whole = {**whole, **procs.sample()}
            t1 = time.monotonic()
            time.sleep(0.25)
        for s in spies.values():  # py-spy writes what it has on SIGINT
            if s.poll() is None:
                s.send_signal(signal.SIGINT)
        for s in spies.values():
            s.wait(30)
        with contextlib.suppress(subprocess.TimeoutExpired):  # its own teardown, then its summary
            run.wait(600)
    finally:
        if run.poll() is None:
            run.terminate()
            run.wait(30)
    span = t1 - t0
    # the run's own last line: "N episodes through MAVLink (...), R× real time" (setup excluded)
    rtfs = re.findall(rb"([0-9.]+)\xc3\x97 real time", bytes(output))
    rtf = float(rtfs[-1]) if rtfs else None
    out: dict[str, Any] = {"k": k, "episodes": episodes, "sampled_wall_s": round(span, 1),
                           "k_achieved_run": rtf,
                           "rate_hz": rate, "load": [load0, round(os.getloadavg()[0], 2)],
                           "processes": {}}  # fmt: skip
    for n in pids:
        by_thread: Counter[str] = Counter()
        for tid, (name, ticks) in last[n].items():
            if tid in first[n]:
                label = "main" if tid == pids[n] else f"other ({name})"
                by_thread[label] += (ticks - first[n][tid][1]) / _TICK
        self_s, incl, total = parse_raw(out_dir / f"k{k:g}-{n.replace(' ', '_')}.txt")
        cpu = sum(by_thread.values())
        out["processes"][n] = {
            "cpu_s": round(cpu, 2),
            # ≈: the run's RTF over all its episodes, the span from the end of the first
            "ms_per_autopilot_s": round(cpu * 1e3 / (rtf * span), 1) if rtf else None,
            "cpu_s_process": round(whole.get(n, 0.0) - whole0.get(n, 0.0), 2),
            "cpu_share_of_a_core": round(cpu / span, 3) if span > 0 else None,
            "threads_cpu_s": {t: round(v, 2) for t, v in by_thread.most_common(6)},
            "samples": total,
            "self": [[f, round(c / max(total, 1), 3)] for f, c in self_s.most_common(top)],
            "inclusive": [[f, round(c / max(total, 1), 3)] for f, c in incl.most_common(top)],
        }
    return out


def main(argv: list[str] | None = None) -> int:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.profile_wire", description=__doc__)
    p.add_argument("--k", type=float, nargs="+", default=[25.0, 50.0])
    p.add_argument("--episodes", type=int, default=8)
    p.add_argument("--rate", type=int, default=50, help="py-spy samples per wall s")
    p.add_argument("--top", type=int, default=12)
    p.add_argument("--px4", action="store_true",
                   help="PX4 SITL with evade's JSBSim HIL instead of the wire (its key: "
                   "'profile_px4')")  # fmt: skip
    p.add_argument("--gil", action="store_true",
                   help="only samples that hold the GIL (Python's own work, no waits in C); "
                   "key 'profile_px4_gil' with --px4, else 'profile_gil'")  # fmt: skip
    p.add_argument("--into", type=Path, default=None,
                   help="a results JSON to store the profile in (its 'profile' key)")  # fmt: skip
    a = p.parse_args(argv)
    if a.episodes < 2 or any(k <= 0 for k in a.k):
        print("error: --episodes must be >= 2 and every --k > 0", file=sys.stderr)
        return 2
    with tempfile.TemporaryDirectory() as d:
        runs = [profile(k, a.episodes, a.rate, Path(d), a.top, a.px4, a.gil) for k in a.k]
    data = {"command": "python -m benchmarks.profile_wire " + " ".join(argv or sys.argv[1:]),
            "date": time.strftime("%Y-%m-%d", time.gmtime()), "runs": runs}  # fmt: skip
    print(json.dumps(data, indent=1))
    if a.into is not None:
        try:
            results = json.loads(a.into.read_text()) if a.into.exists() else {}
        except ValueError as exc:
            print(f"error: {a.into} is not JSON: {exc}", file=sys.stderr)
            return 2
        results[("profile_px4" if a.px4 else "profile") + ("_gil" if a.gil else "")] = data
        a.into.write_text(json.dumps(results, indent=1, allow_nan=False) + "\n")
        print(f"wrote {a.into}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
