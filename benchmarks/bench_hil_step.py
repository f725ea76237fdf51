"""CPU of evade's HIL simulator per simulated second, without PX4 (issue 29 item 3).

Starts ``python -m sim_bridge --px4 --instances N --speed-factor 0`` (K = 0: as fast as lockstep
lets it go) on free loopback ports and plays PX4 SITL's side of ``simulator_mavlink`` for each
instance from this process: connect, HEARTBEAT, the ``MAV_CMD_SET_MESSAGE_INTERVAL`` of
HIL_STATE_QUATERNION at 5 ms that ``SimulatorMavlink::request_hil_state_quaternion`` sends (so
ground truth goes out every step, as on the real-PX4 path), then one HIL_ACTUATOR_CONTROLS
(armed, lockstep flag, the motor at ``THROTTLE``) per HIL_SENSOR received. The peer walks the
frames by their length bytes only, so it costs little; its CPU is reported beside the
simulator's. The simulator's CPU (utime + stime of ``/proc/<pid>/stat``) is counted from step
``WARMUP`` (boot, the JSBSim model's load and the first session excluded) to the end;
simulated seconds are the HIL_SENSOR steps seen over that window / ``rate_hz``.

``--compare DIR`` measures another source tree (e.g. ``git archive <commit> sim_bridge common
| tar -x -C DIR``) in alternating rounds with this one, so both see the same machine load.

``python -m benchmarks.bench_hil_step [--instances 2] [--steps 5000] [--rounds 3] [--compare DIR]
[--into docs/results/bench_hil_step.json]``; ``make bench`` runs :func:`run` (one round, this
tree). Numbers go with the load (``os.getloadavg``) they were taken under.

``--instances 1 2`` alternates the counts within each round: what a second instance in the
same simulator process costs each aircraft (its thread beside the first, one GIL).
``--fdm`` adds to each run the bare JSBSim step of the same model at the same rate, measured
in this process right after it (:func:`benchmarks.bench_jsbsim.bare_steps_per_s`: ``run()``
alone, no Python between), and its share of the simulator's step: the floor a simulator that
only stepped JSBSim would have. ``--phases`` runs the simulator with
:mod:`benchmarks.hil_phases_site` as its ``sitecustomize`` and adds each phase's thread CPU per
step (µs, every instance's steps): where the step's time goes, measured inside the process (the
wrappers cost about a µs a call: read the shares; the run's own µs per step is then not
comparable with an unwrapped one). ``--floor`` adds, beside each run, :mod:`benchmarks.hil_floor`
in the simulator's place (``floor (threads)``, ``floor (select)``): one send and one answer per
step and JSBSim's step, nothing else — a lower bound for any simulator of this lockstep here.
``--same-core`` adds the simulator with every thread on this peer's core (``this, one core with
its peer``): the cost of the lockstep's hand-overs across cores (docs/px4_sitl.md).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from common.ports import connect_tcp

ROOT = Path(__file__).resolve().parent.parent
RATE_HZ = 250.0
WARMUP = 500
THROTTLE = 0.6
MOTOR = 4  # the default actuator map's motor (sim_bridge/px4sim/actuators.py)
HIL_SENSOR_ID = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
CLK_TCK = os.sysconf("SC_CLK_TCK")


def _free_port_base(n: int) -> int:
    """A base port with n consecutive free loopback TCP ports, away from PX4's 4560+ and
    14540-14600."""
    for base in range(15260, 15900, 10):
        socks = []
        try:
            for i in range(n):
                s = socket.socket()
                socks.append(s)
                s.bind(("127.0.0.1", base + i))
            return base
        except OSError:
            continue
        finally:
            for s in socks:
                s.close()
    raise RuntimeError("no free port range in 15260..15900")


def _cpu_s(pid: int) -> tuple[float, float]:
    """(utime, stime) of a process, s."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return int(fields[11]) / CLK_TCK, int(fields[12]) / CLK_TCK


class _Peer:
    """PX4's side of one instance's TCP link, reduced to the lockstep answer."""

    def __init__(self, port: int, timeout_s: float = 20.0) -> None:
        self.sock = connect_tcp(port, timeout_s=timeout_s)
        mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        controls = [0.0] * 16
        controls[MOTOR] = THROTTLE
        hello = mav.heartbeat_encode(1, 12, 0, 0, 0).pack(mav)
        mav.seq = 1
        hello += mav.command_long_encode(
            0, 0, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 115, 5000, 0, 0, 0, 0, 0
        ).pack(mav)
        mav.seq = 2
        self.answer = mav.hil_actuator_controls_encode(0, controls, 129, 1).pack(mav)
        self.sock.sendall(hello)
        self.buf = b""
        self.sensors = 0

    def on_readable(self) -> None:
        data = self.sock.recv(65536)
        if not data:
            raise ConnectionError("the HIL simulator closed the link")
        buf = self.buf + data
        i, n, answers = 0, len(buf), 0
        while n - i >= 12:
            if buf[i] != 0xFD:
                raise ValueError(f"not a MAVLink 2 frame at byte {i}: {buf[i]:#x}")
            end = i + 12 + buf[i + 1]
            if end > n:
                break
            if buf[i + 7] == HIL_SENSOR_ID and buf[i + 8] == 0 and buf[i + 9] == 0:
                answers += 1
            i = end
        self.buf = buf[i:]
        if answers:
            self.sensors += answers
            self.sock.sendall(self.answer * answers)


def measure(
    *,
    instances: int = 2,
    steps: int = 5000,
    tree: Path | None = None,
    nice: int = 0,
    warmup: int = WARMUP,
    phases: bool = False,
    floor: str | None = None,
    same_core: bool = False,
) -> dict[str, Any]:
    """One run: the simulator of ``tree`` (default this one) for ``steps`` HIL steps per
    instance, counted from step ``warmup``; its CPU per simulated second (ms, the whole
    process and per aircraft)."""
    tree = (tree or ROOT).resolve()
    base = _free_port_base(instances)
    env = {**os.environ, "PYTHONPATH": str(tree)}
    site = tempfile.TemporaryDirectory(prefix="evade-hil-phases-") if phases else None
    if site is not None:
        shutil.copy(Path(__file__).with_name("hil_phases_site.py"),
                    Path(site.name) / "sitecustomize.py")  # fmt: skip
        env["PYTHONPATH"] = os.pathsep.join((site.name, str(tree)))
        env["EVADE_HIL_PHASES"] = str(Path(site.name) / "phases.json")
    cmd = [sys.executable, "-m", "sim_bridge", "--px4", "--instances", str(instances)]
    cmd += ["--sim-port", str(base), "--speed-factor", "0", "--prearm", "free"]
    if floor is not None:  # the stand-in: the exchange and JSBSim's step only
        cmd = [sys.executable, "-m", "benchmarks.hil_floor", "--instances", str(instances)]
        cmd += ["--port-base", str(base), "--mode", floor, "--fdm"]
    mine = os.sched_getaffinity(0)
    core = min(mine) if same_core else None  # the simulator and this peer on one core

    def on_core() -> None:
        if core is not None:
            os.sched_setaffinity(0, {core})

    proc = subprocess.Popen(
        ["nice", "-n", str(nice), *cmd] if nice else cmd,
        cwd=tree,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=on_core if core is not None else None,
    )
    on_core()
    failed: Exception | None = None
    try:
        peers = [_Peer(base + i) for i in range(instances)]
        by_fd = {p.sock.fileno(): p for p in peers}
        mark: tuple[float, tuple[float, float], int, float] | None = None
        load0 = os.getloadavg()[0]
        self_cpu0 = time.process_time()
        while min(p.sensors for p in peers) < steps:
            ready, _, _ = select.select(list(by_fd), [], [], 10.0)
            if not ready:
                raise TimeoutError("the HIL simulator sent nothing for 10 s")
            for fd in ready:
                by_fd[fd].on_readable()
            if mark is None and min(p.sensors for p in peers) >= warmup:
                sensors0 = sum(p.sensors for p in peers)
                mark = (time.monotonic(), _cpu_s(proc.pid), sensors0, time.process_time())
        wall1, cpu1 = time.monotonic(), _cpu_s(proc.pid)
        sensors1, peer1 = sum(p.sensors for p in peers), time.process_time()
        for p in peers:
            p.sock.close()
    except (OSError, ValueError) as exc:  # the link broke: say why, with the simulator's words
        failed = exc
    finally:
        os.sched_setaffinity(0, mine)
        proc.terminate()
        try:
            _, err = proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            _, err = proc.communicate()
    if failed is not None:
        tail = " | ".join(err.strip().splitlines()[-8:]) or "(nothing on its stderr)"
        why = f"{type(failed).__name__}: {failed}"
        raise RuntimeError(f"{why}; the HIL simulator: {tail}") from failed
    assert mark is not None
    wall0, cpu0, sensors0, peer0 = mark
    sim_s = (sensors1 - sensors0) / RATE_HZ / instances  # simulated s of the world
    user, system = cpu1[0] - cpu0[0], cpu1[1] - cpu0[1]
    cpu = user + system
    stalls = err.count("no HIL_ACTUATOR_CONTROLS")
    respawns = err.count("respawning")
    extra: dict[str, Any] = {}
    if site is not None:
        with site:
            split = json.loads((Path(site.name) / "phases.json").read_text())
        steps_all = max(1, split.get("step", [0.0, 1])[1])
        extra["phases_us_per_step"] = {
            k: round(1e6 * v[0] / steps_all, 1) for k, v in split.items()
        }
    return {
        "tree": (f"floor ({floor})" if floor else "this" if tree == ROOT else str(tree))
        + (", one core with its peer" if same_core else ""),
        "instances": instances,
        "steps": steps,
        "simulated_s": round(sim_s, 2),
        "wall_s": round(wall1 - wall0, 2),
        "speed_x": round(sim_s / (wall1 - wall0), 2),
        "cpu_s": round(cpu, 3),
        "system_cpu_s": round(system, 3),
        "ms_per_simulated_s": round(1e3 * cpu / sim_s, 1),
        "us_per_step_per_aircraft": round(1e6 * cpu / (sim_s * RATE_HZ * instances), 1),
        "peer_ms_per_simulated_s": round(1e3 * (peer1 - peer0) / sim_s, 1),
        "lockstep_stalls": stalls,
        "respawns": respawns,
        "load": [round(load0, 2), round(os.getloadavg()[0], 2)],
        "self_cpu_s": round(time.process_time() - self_cpu0, 3),
        **extra,
    }


def fdm_us_per_step(seconds: float = 40.0) -> float:
    """The bare JSBSim step of the HIL's model at :data:`RATE_HZ`, µs of CPU (this process)."""
    from benchmarks.bench_jsbsim import bare_steps_per_s

    return 1e6 / bare_steps_per_s(seconds, RATE_HZ)


def run(instances: int = 2, steps: int = 5000) -> dict[str, Any]:
    """``make bench``: one run of this tree."""
    return measure(instances=instances, steps=steps)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.bench_hil_step", description=__doc__)
    p.add_argument("--instances", type=int, nargs="+", default=[2],
                   help="instances per run; several alternate within each round")  # fmt: skip
    p.add_argument("--fdm", action="store_true", help="the bare JSBSim step beside each run")
    p.add_argument("--phases", action="store_true", help="each phase's CPU per step (wrapped)")
    p.add_argument("--floor", action="store_true",
                   help="beside each run: benchmarks.hil_floor, threads and select")  # fmt: skip
    p.add_argument("--same-core", action="store_true",
                   help="beside each run: the simulator on this peer's core")  # fmt: skip
    p.add_argument("--steps", type=int, default=5000, help="HIL steps per instance and run")
    p.add_argument("--rounds", type=int, default=1)
    p.add_argument("--compare", type=Path, default=None, metavar="DIR", help="another tree")
    p.add_argument("--label", default=None, help="the compared tree's name (e.g. a commit)")
    p.add_argument("--into", type=Path, default=None, help="write the results to this JSON")
    a = p.parse_args(argv)
    if min(a.instances) < 1 or a.steps <= WARMUP or a.rounds < 1:
        p.error(f"--instances >= 1, --steps > {WARMUP}, --rounds >= 1")
    if a.compare is not None and not (a.compare / "sim_bridge" / "__main__.py").is_file():
        p.error(f"--compare {a.compare}: no sim_bridge/__main__.py there")
    runs = []
    for r in range(a.rounds):
        for n in a.instances:
            for tree in [None] if a.compare is None else [a.compare, None]:
                res = measure(instances=n, steps=a.steps, tree=tree, phases=a.phases)
                res["round"] = r
                if tree is not None and a.label:
                    res["tree"] = a.label
                if a.fdm:
                    fdm = fdm_us_per_step()
                    res["fdm_us_per_step"] = round(fdm, 2)
                    res["fdm_share"] = round(fdm / res["us_per_step_per_aircraft"], 3)
                print(json.dumps(res), flush=True)
                runs.append(res)
            if a.same_core:
                res = measure(instances=n, steps=a.steps, same_core=True)
                res["round"] = r
                print(json.dumps(res), flush=True)
                runs.append(res)
            for mode in ("threads", "select") if a.floor else ():
                res = measure(instances=n, steps=a.steps, floor=mode)
                res["round"] = r
                print(json.dumps(res), flush=True)
                runs.append(res)
    out = {
        "command": "python -m benchmarks.bench_hil_step " + " ".join(argv or sys.argv[1:]),
        "date": time.strftime("%Y-%m-%d", time.gmtime()),
        "cpus": os.cpu_count(),
        "runs": runs,
    }
    if a.into is not None:
        try:  # the py-spy profiles recorded beside the runs (docs/performance.md) are kept
            old = json.loads(a.into.read_text()) if a.into.exists() else {}
        except ValueError:
            old = {}
        if "profiles" in old:
            out["profiles"] = old["profiles"]
        a.into.write_text(json.dumps(out, indent=2) + "\n")
        print(f"wrote {a.into}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
