"""Run real PX4 SITL instances — with evade's JSBSim simulator (airframe 1033) or PX4's SIH.

In the spirit of PX4's own test runner (PX4 v1.16.0 ``test/mavsdk_tests/integration_test_runner/
process_helper.py``, ``Px4Runner``): one process per instance with its own working directory and
log, started headless (``px4 -d -i i -w <workdir> <etc>``), stopped with SIGTERM then SIGKILL.

Per instance i (PX4 v1.16.0 ``ROMFS/px4fmu_common/init.d-posix/rcS``, ``px4-rc.mavlink``,
``px4-rc.simulator``): MAV_SYS_ID i+1; the offboard-API link is bound on UDP 14580+i and sends to
127.0.0.1:14540+i; the GCS link is bound on 18570+i and sends to 14550; with airframe 1033 PX4
connects to a simulator on TCP 4560+i, with SIH (10041) it simulates itself.

Ready means, in this order, within ``boot_timeout`` wall seconds:

1. ``px4.log`` shows ``Startup script returned successfully`` (the end of ``rcS``);
2. a HEARTBEAT from sysid i+1 arrives on 127.0.0.1:14540+i, while this module sends a GCS
   heartbeat at 1 Hz there (PX4 refuses to arm without a GCS: "Preflight Fail: No connection to
   the ground control station");
3. every parameter of ``params`` is set with PARAM_SET and confirmed by its PARAM_VALUE echo
   (PX4 v1.16.0 ``src/modules/mavlink/mavlink_parameters.cpp``: types must match exactly,
   ints are sent byte-wise in the float field);
4. SYS_STATUS has MAV_SYS_STATUS_PREARM_CHECK in ``onboard_control_sensors_health`` — PX4 sets
   it when arming is allowed in the current mode (``src/modules/mavlink/streams/SYS_STATUS.hpp``:
   ``health_report.can_arm_mode_flags & (1u << status.nav_state)``);
5. AUTOPILOT_VERSION (asked with MAV_CMD_REQUEST_MESSAGE) gives the version, e.g. ``v1.16.0``
   from ``flight_sw_version`` 0x011000FF (0xAABBCCTT, TT = 255 a release;
   ``src/lib/version/version.h``).

The probe socket is closed before :meth:`Px4Sitl.start` returns, so MAVSDK can bind the port.
Children are started and stopped by :mod:`common.processes` (own process group, PDEATHSIG); a
started :class:`Px4Sitl` registers with its registry, which the command line stops at exit and
on SIGTERM/SIGHUP, so neither Ctrl-C nor a killed parent leaves a PX4 behind. Start
:class:`Px4Sitl` from a thread that outlives it (normally the main thread): PDEATHSIG fires when
the thread that started the child ends.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, Future, ThreadPoolExecutor, wait
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

from common.cpu_pinning import core_for
from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, SIM_PORT
from common.processes import REGISTRY, spawn, terminate
from harness.autopilots.locate import PROJECT_ROOT, Px4Build, params_metadata
from harness.autopilots.ports import port_free, tcp_listening
from harness.autopilots.probe import (
    POLL,
    CancelledError,
    Probe,
    Px4ParamError,
    Px4SitlError,
    failure_lines,
    log_lines,
    param_value,
    set_param,
    version_string,
)

Simulator = Literal["jsbsim", "sih"]
AUTOSTART = {"jsbsim": 1033, "sih": 10041}
READY_LINE = "Startup script returned successfully"
PREARM_CHECK = 0x10000000  # MAV_SYS_STATUS_PREARM_CHECK (bit 28)


# -- configuration and instances ----------------------------------------------------------------


@dataclass(frozen=True)
class Px4SitlConfig:
    """What to run.

    build: the PX4 build (:func:`harness.autopilots.locate.require_px4`); run_dir: logs and work
    dirs (``sim.log``, ``px4/<i>/`` with ``px4.log``, ``ulog/<i>/``); instances: PX4 instance
    numbers (``-i``), consecutive for ``jsbsim`` (one simulator serves 4560+first ..); simulator:
    ``jsbsim`` = airframe 1033 ``jsbsim_rascal`` flown by ``python -m sim_bridge --px4``, ``sih``
    = airframe 10041, PX4's built-in airplane; speed_factor: K, lockstep K× real time
    (``PX4_SIM_SPEED_FACTOR``, and ``--speed-factor`` of the simulator); sim_args: extra
    arguments for ``python -m sim_bridge --px4``; params: set over MAVLink after boot (name →
    value); boot_params: set by ``rcS`` at boot from env ``PX4_PARAM_<name>`` (for parameters
    that need a reboot); boot_timeout: wall seconds per start attempt, boot to ready;
    attempts: start attempts per instance; sim_timeout: wall seconds for the simulator's ports;
    pin_cores: the k-th instance (and the simulator's thread for it) on the k-th core
    (:mod:`common.cpu_pinning`: the lockstep hand-over stays on one core); sim_processes:
    ``instance`` (one simulator process per PX4 instance, their world clock in a shared file:
    no GIL shared between two lockstep pairs on two cores) or ``one`` (one process, a thread
    per instance); nice: PX4's and the HIL simulator's CPU priority this much below the
    ground station's (in lockstep a slower autopilot only slows simulated time; a starved
    ground station misses MAVSDK's wall-clock timeouts).
    """

    build: Px4Build
    run_dir: Path
    instances: Sequence[int] = (0,)
    simulator: Simulator = "sih"
    speed_factor: float = 1.0
    sim_args: Sequence[str] = ()
    params: Mapping[str, float | int] = field(default_factory=dict)
    boot_params: Mapping[str, float | int] = field(default_factory=dict)
    boot_timeout: float = 60.0
    attempts: int = 3
    sim_model: str = "jsbsim_rascal"
    sim_timeout: float = 30.0
    pin_cores: bool = False
    sim_processes: Literal["instance", "one"] = "instance"
    nice: int = 0


@dataclass
class Px4Instance:
    """One PX4 SITL instance.

    index: ``-i``; sysid: MAV_SYS_ID (index + 1); api_url: where MAVSDK listens for it; api_port:
    14540+i (PX4 sends there from 14580+i); gcs_port: 18570+i, PX4's GCS link (it sends to
    14550); sim_port: 4560+i (1033 only); workdir: ``-w``; log_path: stdout+stderr; version:
    from AUTOPILOT_VERSION (``v1.16.0``); git_hash: flight_custom_version as hex; boot_s: wall
    seconds of the successful attempt, spawn to ready; attempts: attempts used; pid: of PX4.
    """

    index: int
    workdir: Path
    log_path: Path
    version: str | None = None
    git_hash: str | None = None
    boot_s: float | None = None
    attempts: int = 0
    pid: int | None = None
    failures: list[str] = field(default_factory=list)
    all_pids: list[int] = field(default_factory=list)
    proc: subprocess.Popen[bytes] | None = field(default=None, repr=False)
    t_spawn: float = field(default=0.0, repr=False)

    @property
    def sysid(self) -> int:
        return self.index + 1

    @property
    def api_port(self) -> int:
        return API_PORT + self.index

    @property
    def api_url(self) -> str:
        return f"udpin://127.0.0.1:{self.api_port}"

    @property
    def gcs_port(self) -> int:
        return GCS_BIND_PORT + self.index

    @property
    def sim_port(self) -> int:
        return SIM_PORT + self.index


class Px4Sitl:
    """PX4 SITL instances (and the simulator) as a context manager.

    ``with Px4Sitl(cfg) as sitl: sitl.instances[0].api_url`` — started and ready on entry, stopped
    on exit; :meth:`ulogs` lists the flight logs moved into ``run_dir/ulog/<i>/`` after stop.
    Raises Px4SitlError (Px4ParamError for parameters) with each failed attempt's reason.
    """

    def __init__(self, config: Px4SitlConfig) -> None:
        self.config = config
        self.run_dir = Path(config.run_dir).resolve()
        self.instances = [
            Px4Instance(i, self.run_dir / "px4" / str(i), self.run_dir / "px4" / str(i) / "px4.log")
            for i in config.instances
        ]
        self.sim_log = self.run_dir / "sim.log"
        self.sim_procs: list[subprocess.Popen[bytes]] = []
        self._cancel = threading.Event()
        self._param_types: dict[str, bool] = {}
        self._ulogs: list[Path] = []
        self._stopped = True

    # -- lifecycle ------------------------------------------------------------------------------

    def __enter__(self) -> Px4Sitl:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.stop()

    def start(self) -> list[Px4Instance]:
        """Start the simulator and every instance; return them once all are ready."""
        cfg = self.config
        if not self.instances:
            raise Px4SitlError("no PX4 instances given")
        idx = [x.index for x in self.instances]
        if not self._stopped:
            raise Px4SitlError("already started")
        if len(set(idx)) != len(idx) or min(idx) < 0 or max(idx) > 9:
            # px4-rc.mavlink: from instance 10 on every API link goes to 14549
            raise Px4SitlError(f"instance numbers must be distinct, 0..9, got {idx}")
        if cfg.simulator not in AUTOSTART:
            raise Px4SitlError(f"simulator must be one of {sorted(AUTOSTART)}, got {cfg.simulator}")
        if cfg.simulator == "jsbsim" and idx != list(range(idx[0], idx[0] + len(idx))):
            raise Px4SitlError(f"jsbsim needs consecutive instances (one simulator), got {idx}")
        self._param_types = self._resolve_params()
        self._check_ports()
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._cancel.clear()
        self._stopped = False
        REGISTRY.add(self)
        try:
            if cfg.simulator == "jsbsim":
                self._start_sim()
            self._start_instances()
        except BaseException:
            self.stop()
            raise
        return self.instances

    def stop(self) -> None:
        """SIGTERM, 5 s, SIGKILL for every PX4, then the simulator; copy the ULogs. Idempotent."""
        self._cancel.set()
        if self._stopped:
            return
        self._stopped = True
        for inst in self.instances:  # SIGTERM all first, so the graces overlap
            if inst.proc is not None and inst.proc.poll() is None:
                with contextlib.suppress(ProcessLookupError, PermissionError):
                    # a PX4 the router's clock hold left stopped (it was killed) takes its
                    # SIGTERM only once running again (groundstation/clock_hold.py)
                    os.killpg(inst.proc.pid, signal.SIGCONT)
                    os.killpg(inst.proc.pid, signal.SIGTERM)
        for inst in self.instances:
            terminate(inst.proc)
        for proc in self.sim_procs:
            terminate(proc)
        self._collect_ulogs()
        REGISTRY.discard(self)

    def ulogs(self) -> list[Path]:
        """ULog files moved into ``run_dir/ulog/<i>/`` by :meth:`stop` (sorted)."""
        return list(self._ulogs)

    def pids(self) -> list[int]:
        """PIDs of every child started so far (PX4s of all attempts, the simulator)."""
        out = [p for inst in self.instances for p in inst.all_pids]
        out += [proc.pid for proc in self.sim_procs]
        return out

    # -- steps ----------------------------------------------------------------------------------

    def _resolve_params(self) -> dict[str, bool]:
        """name → is_int for every parameter to set; unknown names fail here, before boot."""
        names = list(self.config.params) + list(self.config.boot_params)
        if not names:
            return {}
        try:
            meta = params_metadata(self.config.build)
        except FileNotFoundError:
            return {}  # no metadata: types are asked from PX4 (PARAM_REQUEST_READ)
        unknown = [n for n in names if n not in meta]
        if unknown:
            v = self.config.build.version_hint or "this build"
            raise Px4ParamError(
                f"PX4 {v} has no parameter {', '.join(unknown)} ({self.config.build.params_json})"
            )
        return {n: meta[n]["type"] == "Int32" for n in self.config.params}

    def _check_ports(self) -> None:
        busy: list[str] = []
        for inst in self.instances:
            # px4-rc.mavlink binds these too: payload 14280+i, gimbal 13030+i (SIH: 19450+i)
            ports = [inst.api_port, API_BIND_PORT + inst.index, inst.gcs_port]
            ports += [14280 + inst.index, 13030 + inst.index]
            if self.config.simulator == "sih":
                ports.append(19450 + inst.index)
            for port in ports:
                if not port_free(port, socket.SOCK_DGRAM):
                    busy.append(f"udp {port}")
            if self.config.simulator == "jsbsim" and tcp_listening(inst.sim_port):
                busy.append(f"tcp {inst.sim_port}")
        if busy:
            raise Px4SitlError(
                f"ports in use for PX4 instances {[i.index for i in self.instances]}: "
                + ", ".join(busy)
                + " (another PX4, simulator or MAVSDK?)"
            )

    def _start_sim(self) -> None:
        """The HIL simulator: one process per PX4 instance (``sim_processes`` "instance", each
        on its PX4's core with ``pin_cores``, their world clock in ``run_dir/world.steps``), or
        one process for all (``one``); every process logs into ``sim.log``."""
        cfg = self.config
        first = self.instances[0]
        base = [sys.executable, "-m", "sim_bridge", "--px4", "--speed-factor",
                f"{cfg.speed_factor:g}", *cfg.sim_args]  # fmt: skip
        self.sim_log.unlink(missing_ok=True)
        self.sim_procs = []
        if cfg.sim_processes == "instance":
            from sim_bridge.px4emu.lockstep import create

            world = create(self.run_dir / "world.steps", len(self.instances))
            for k, inst in enumerate(self.instances):
                argv = [*base, "--instances", "1", "--first-index", str(k), "--sim-port",
                        str(inst.sim_port), "--world-file", str(world), "--world-size",
                        str(len(self.instances))]  # fmt: skip
                core = core_for(k) if cfg.pin_cores else None  # with its PX4 (_spawn)
                self.sim_procs.append(
                    spawn(argv, log=self.sim_log, cwd=PROJECT_ROOT, core=core, nice=cfg.nice)
                )
        else:
            argv = [*base, "--instances", str(len(self.instances)), "--sim-port",
                    str(first.sim_port), *(["--pin-cores"] if cfg.pin_cores else [])]  # fmt: skip
            self.sim_procs.append(spawn(argv, log=self.sim_log, cwd=PROJECT_ROOT, nice=cfg.nice))
        deadline = time.monotonic() + cfg.sim_timeout
        ports = [x.sim_port for x in self.instances]
        while not all(tcp_listening(p) for p in ports):
            for proc in self.sim_procs:
                if proc.poll() is not None:
                    tail = " | ".join(log_lines(self.sim_log)[-3:])
                    raise Px4SitlError(
                        f"simulator exited with code {proc.returncode}: {tail} ({self.sim_log})"
                    )
            if time.monotonic() > deadline:
                raise Px4SitlError(
                    f"simulator: TCP {ports} not listening after {cfg.sim_timeout:g} s "
                    f"({self.sim_log})"
                )
            time.sleep(POLL)

    def _env(self) -> dict[str, str]:
        cfg = self.config
        # inherited PX4_* (PX4_SIMULATOR, PX4_PARAM_*, PX4_SIM_HOSTNAME ...) would change rcS
        env = {k: v for k, v in os.environ.items() if not k.startswith("PX4_")}
        env["PX4_SYS_AUTOSTART"] = str(AUTOSTART[cfg.simulator])
        if cfg.simulator == "jsbsim":
            env["PX4_SIM_MODEL"] = cfg.sim_model
        env["PX4_SIM_SPEED_FACTOR"] = f"{cfg.speed_factor:g}"
        for name, value in cfg.boot_params.items():
            env[f"PX4_PARAM_{name}"] = str(value)
        return env

    def _spawn(self, inst: Px4Instance) -> None:
        """A fresh work dir (a failed attempt's log kept beside it) and a new PX4 process."""
        if inst.workdir.exists():
            if inst.log_path.exists() and inst.attempts > 0:
                inst.log_path.replace(
                    inst.workdir.parent / f"{inst.index}.attempt{inst.attempts}.log"
                )
            shutil.rmtree(inst.workdir)
        inst.workdir.mkdir(parents=True)
        b = self.config.build
        argv = [
            str(b.px4_bin),
            "-d",
            "-i",
            str(inst.index),
            "-w",
            str(inst.workdir),
            str(b.etc_dir),
        ]
        inst.attempts += 1
        inst.t_spawn = time.monotonic()
        core = core_for(self.instances.index(inst)) if self.config.pin_cores else None
        inst.proc = spawn(
            argv,
            log=inst.log_path,
            cwd=inst.workdir,
            env=self._env(),
            core=core,
            nice=self.config.nice,
        )
        inst.pid = inst.proc.pid
        inst.all_pids.append(inst.proc.pid)

    def _start_instances(self) -> None:
        cfg = self.config
        with ThreadPoolExecutor(len(self.instances), thread_name_prefix="px4-ready") as pool:
            futs: dict[Future[None], Px4Instance] = {}
            try:
                for inst in self.instances:  # spawned here: PDEATHSIG follows this thread
                    self._spawn(inst)
                    futs[pool.submit(self._wait_ready, inst)] = inst
                while futs:
                    done, _ = wait(futs, return_when=FIRST_COMPLETED)
                    for f in done:
                        inst = futs.pop(f)
                        exc = f.exception()
                        if exc is None:
                            inst.boot_s = time.monotonic() - inst.t_spawn
                            continue
                        terminate(inst.proc)
                        inst.failures.append(f"attempt {inst.attempts}: {exc}")
                        if isinstance(exc, Px4ParamError):  # deterministic: no retry
                            raise Px4ParamError(self._why(inst)) from exc
                        if inst.attempts >= cfg.attempts:
                            raise Px4SitlError(self._why(inst)) from exc
                        self._spawn(inst)
                        futs[pool.submit(self._wait_ready, inst)] = inst
            finally:
                if futs:  # an error: let the other waits end now
                    self._cancel.set()

    def _why(self, inst: Px4Instance) -> str:
        return (
            f"PX4 instance {inst.index} not ready after {inst.attempts} attempt(s): "
            + "; ".join(inst.failures)
            + f" (log {inst.log_path})"
        )

    def _wait_ready(self, inst: Px4Instance) -> None:
        deadline = inst.t_spawn + self.config.boot_timeout
        # 1. rcS finished
        while READY_LINE not in "\n".join(log_lines(inst.log_path)):
            if self._cancel.is_set():
                raise CancelledError
            assert inst.proc is not None
            if inst.proc.poll() is not None:
                tail = " | ".join(log_lines(inst.log_path)[-3:])
                raise Px4SitlError(
                    f"px4 exited with code {inst.proc.returncode} during boot: {tail}"
                )
            if time.monotonic() > deadline:
                raise Px4SitlError(
                    f"no '{READY_LINE}' in px4.log after {self.config.boot_timeout:g} s"
                    + self._fails_suffix(inst)
                )
            time.sleep(POLL)
        probe = Probe(inst, self._cancel)
        try:
            # 2. heartbeat of sysid i+1
            if probe.recv(["HEARTBEAT"], deadline) is None:
                raise Px4SitlError(
                    f"no HEARTBEAT from sysid {inst.sysid} on udp 127.0.0.1:{inst.api_port}"
                )
            # 3. parameters
            for name, value in self.config.params.items():
                self._set_param(probe, name, value, deadline)
            # 4. PX4's preflight checks
            t_end = deadline
            while True:
                msg = probe.recv(["SYS_STATUS"], t_end)
                if msg is None:
                    raise Px4SitlError(
                        f"preflight checks not passing after {self.config.boot_timeout:g} s"
                        + self._fails_suffix(inst, probe.statustext)
                    )
                if msg.onboard_control_sensors_health & PREARM_CHECK:
                    break
            # 5. AUTOPILOT_VERSION
            msg = None
            while msg is None and time.monotonic() < deadline:
                probe.m.command_long_send(inst.sysid, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
                msg = probe.recv(["AUTOPILOT_VERSION"], min(deadline, time.monotonic() + 1.0))
            if msg is None:
                raise Px4SitlError("no AUTOPILOT_VERSION (MAV_CMD_REQUEST_MESSAGE 148)")
            inst.version = version_string(msg.flight_sw_version)
            inst.git_hash = f"{int.from_bytes(bytes(msg.flight_custom_version), 'little'):016x}"
        finally:
            probe.close()

    def _fails_suffix(self, inst: Px4Instance, extra: Sequence[str] = ()) -> str:
        fails = failure_lines(inst.log_path, extra)
        return (": " + " | ".join(fails)) if fails else " (no 'Preflight Fail' in px4.log)"

    def _set_param(self, probe: Probe, name: str, value: float | int, deadline: float) -> None:
        """``value`` set in PX4 (:func:`harness.autopilots.probe.set_param`), its type from PX4's
        parameter metadata, else asked of PX4. Raises Px4SitlError when no echo came before
        ``deadline`` (the start attempt is retried), Px4ParamError when PX4 refused it."""
        is_int = self._param_types.get(name)
        pid = name.encode()
        if is_int is None:  # no metadata: ask PX4 for the type
            for _ in range(3):
                probe.m.param_request_read_send(probe.inst.sysid, 1, pid, -1)
                msg = param_value(probe, name, min(deadline, time.monotonic() + 1.0))
                if msg is not None:
                    is_int = msg.param_type == 6
                    break
            if is_int is None:
                raise Px4ParamError(f"PX4 does not answer for parameter {name} (unknown to it?)")
        set_param(probe, name, value, is_int, deadline)

    def _collect_ulogs(self) -> None:
        out: list[Path] = []
        for inst in self.instances:
            src_root = inst.workdir / "log"
            dst_root = self.run_dir / "ulog" / str(inst.index)
            for src in sorted(src_root.glob("**/*.ulg")):
                dst = dst_root / src.relative_to(src_root)
                dst.parent.mkdir(parents=True, exist_ok=True)
                with contextlib.suppress(OSError):
                    try:  # moved, not copied: a long run's ULog is gigabytes (PX4 has stopped)
                        os.replace(src, dst)
                    except OSError:  # another file system
                        shutil.copy2(src, dst)
                    out.append(dst)
        self._ulogs = sorted(out)
