"""MAVLink fuzzing of the emulated PX4 (UDP) and of the HIL simulator (TCP, as PX4 would).

    .venv/bin/python scripts/fuzz.py --emulator-frames 1000000 --hil-frames 100000

Frame kinds (each seeded, generated up front per chunk):

* ``random``    random bytes, 1..280 per datagram / write;
* ``valid``     a well-formed MAVLink 2 frame of every message type of the common dialect in
  turn, fields random: ints at random or at their type's extremes, floats among NaN, ±inf,
  ±3e38, ±1e7, tiny and ordinary values, strings random bytes; targeted at the vehicle
  (sysid 1, compid 1 or 0) so that handlers run;
* ``truncated`` a valid frame cut short at a random length.

After every category (and every ``check_every`` frames) the target must still be alive:
process running, physics advancing (emulator: TIMESYNC's autopilot time grows; HIL: the
HIL_SENSOR time grows), telemetry flowing (emulator: GLOBAL_POSITION_INT after its interval is
reset to the default, and its position moves while the vehicle is armed). The summary gives
frames sent per kind, crashes (0 or 1: the process died), failed liveness checks and the RSS
growth of the target process (``/proc/<pid>/status`` VmRSS, kB).

Only 127.0.0.1 and free ports outside PX4's 14540–14549 / 4560–4569 are used. Exit status 0 if
no crash and no failed check, else 1.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import random
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

from common.processes import spawn, terminate  # noqa: E402

KINDS = ("random", "valid", "truncated")
FLOATS = (math.nan, math.inf, -math.inf, 3e38, -3e38, 1e7, -1e7, 1e-45, 0.0, 1.0, -1.0)
_INT_RANGES = {
    f"{sign}int{bits}_t": ((0, 2**bits - 1) if sign else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1))
    for sign in ("", "u")
    for bits in (8, 16, 32, 64)
}
MESSAGE_CLASSES = sorted(
    (c for c in mavlink.mavlink_map.values() if getattr(c, "fieldnames", None) is not None),
    key=lambda c: c.id,
)


def _value(rng: random.Random, ftype: str, name: str, length: int):
    """A random value of one field (a list for arrays, bytes for char arrays)."""
    if ftype == "char":
        return bytes(rng.getrandbits(8) for _ in range(max(1, length)))
    if length:
        return [_value(rng, ftype, name, 0) for _ in range(length)]
    if name == "target_system":
        return rng.choice((1, 1, 1, 0, rng.randrange(256)))
    if name == "target_component":
        return rng.choice((1, 1, 0, rng.randrange(256)))
    if ftype in _INT_RANGES:
        lo, hi = _INT_RANGES[ftype]
        return rng.choice((lo, hi, 0, 1, rng.randint(lo, hi), rng.randint(0, min(hi, 1000))))
    if rng.random() < 0.6:
        return rng.choice(FLOATS)
    return rng.gauss(0.0, 1e3)


def random_message(rng: random.Random, cls) -> mavlink.MAVLink_message:
    """An instance of message class ``cls`` with random fields (see the module docstring)."""
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = [_value(rng, t, n, lengths.get(n, 0)) for n, t in zip(cls.fieldnames, cls.fieldtypes,
                                                                   strict=True)]  # fmt: skip
    return cls(*args)


class FrameSource:
    """Seeded frames of one kind; ``valid`` cycles through every message type."""

    def __init__(self, seed: int) -> None:
        self.rng = random.Random(seed)
        self.mav = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)
        self._next_cls = 0

    def valid(self) -> bytes:
        """One packed valid frame (a message type in turn)."""
        for _ in range(len(MESSAGE_CLASSES)):
            cls = MESSAGE_CLASSES[self._next_cls % len(MESSAGE_CLASSES)]
            self._next_cls += 1
            try:
                return random_message(self.rng, cls).pack(self.mav)
            except Exception:  # a field combination pymavlink cannot pack: next type
                continue
        raise RuntimeError("no packable message")

    def frame(self, kind: str) -> bytes:
        """One datagram's worth of ``kind``."""
        r = self.rng
        if kind == "random":
            return bytes(r.getrandbits(8) for _ in range(r.randint(1, 280)))
        data = self.valid()
        if kind == "truncated":
            return data[: r.randint(1, max(1, len(data) - 1))]
        return data


def rss_kb(pid: int) -> int:
    """Resident set size of ``pid`` in kB (0 if unknown)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


@dataclass
class Summary:
    """What one fuzz run found."""

    target: str
    frames: dict[str, int] = field(default_factory=dict)
    crashes: int = 0
    failed_checks: list[str] = field(default_factory=list)
    checks: int = 0
    rss_start_kb: int = 0
    rss_end_kb: int = 0
    wall_s: float = 0.0

    @property
    def rss_growth_kb(self) -> int:
        """RSS growth over the run, kB."""
        return self.rss_end_kb - self.rss_start_kb

    @property
    def ok(self) -> bool:
        """No crash and every liveness check passed."""
        return self.crashes == 0 and not self.failed_checks

    def line(self) -> str:
        """One summary line."""
        total = sum(self.frames.values())
        per = ", ".join(f"{k} {v:,}" for k, v in self.frames.items())
        return (
            f"{self.target}: {total:,} frames ({per}) in {self.wall_s:.0f} s; crashes "
            f"{self.crashes}; liveness checks {self.checks - len(self.failed_checks)}/"
            f"{self.checks} passed; RSS {self.rss_start_kb / 1024:.1f} → "
            f"{self.rss_end_kb / 1024:.1f} MB ({self.rss_growth_kb / 1024:+.1f} MB)"
        )


# -- the emulator ---------------------------------------------------------------------------


class EmulatorTarget:
    """One emulated vehicle (a ``python -m sim_bridge`` child, airborne, K = 5) and a
    ground-station socket on its offboard-API link."""

    def __init__(self, base: int) -> None:
        from sim_bridge.px4emu.emulator import EmulatorConfig, EmulatorProcess, with_ports

        cfg = with_ports(
            EmulatorConfig(vehicles=1, speed_factor=5.0, airborne=True, start_height=100.0), base
        )
        self.proc = EmulatorProcess(cfg)
        self.proc.start()
        assert self.proc.proc is not None
        self.pid = self.proc.proc.pid
        self.gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.gcs.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        self.gcs.bind(("127.0.0.1", base))  # the latched partner: where telemetry goes
        self.dest = ("127.0.0.1", base + 40)
        self.mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
        self.gcs.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(self.mav),
                        self.dest)  # fmt: skip
        self.fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)  # another local port
        self.fuzz.bind(("127.0.0.1", 0))

    def alive(self) -> bool:
        """The child runs."""
        return self.proc.proc is not None and self.proc.proc.poll() is None

    def send(self, data: bytes, via_partner: bool) -> None:
        """A datagram to the vehicle from the partner's socket or from another port."""
        sock = self.gcs if via_partner else self.fuzz
        with contextlib.suppress(OSError):
            sock.sendto(data, self.dest)

    def _drain(self) -> None:
        self.gcs.setblocking(False)
        try:
            for _ in range(100_000):
                self.gcs.recv(65536)
        except BlockingIOError:
            pass

    def _collect(self, seconds: float, want: Callable[[mavlink.MAVLink_message], bool]):
        deadline = time.monotonic() + seconds
        self.gcs.settimeout(0.2)
        for _ in range(100_000):
            if time.monotonic() >= deadline:
                return None
            try:
                data = self.gcs.recv(65536)
            except (TimeoutError, BlockingIOError):
                continue
            for msg in self.mav.parse_buffer(data) or []:
                if msg.get_srcSystem() == 1 and want(msg):
                    return msg
        return None

    def probe(self) -> dict[str, float] | str:
        """Liveness: TIMESYNC autopilot time, GLOBAL_POSITION_INT time/position, armed.
        A dict, or a string saying what failed."""
        if not self.alive():
            return "process died"
        iv = mavlink.MAVLink_command_long_message(
            1, 1, 511, 0, mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 0, 0, 0, 0, 0, 0
        )  # interval 0: back to the default rate (a fuzzed frame may have switched it off)
        ts = None
        for _ in range(3):  # the child may still be working through the burst's backlog
            self._drain()
            ts1 = random.getrandbits(40)
            self.gcs.sendto(iv.pack(self.mav), self.dest)
            self.gcs.sendto(mavlink.MAVLink_timesync_message(0, ts1).pack(self.mav), self.dest)
            ts = self._collect(2.0, lambda m, t=ts1: m.get_type() == "TIMESYNC" and m.ts1 == t)
            if ts is not None:
                break
        if ts is None:
            return "no TIMESYNC reply (3 tries)"
        pos = self._collect(3.0, lambda m: m.get_type() == "GLOBAL_POSITION_INT")
        if pos is None:
            return "no GLOBAL_POSITION_INT"
        hb = self._collect(3.0, lambda m: m.get_type() == "HEARTBEAT")
        if hb is None:
            return "no HEARTBEAT"
        armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        return {"sim_ns": ts.tc1, "t_ms": pos.time_boot_ms, "lat": pos.lat, "lon": pos.lon,
                "alt": pos.alt, "armed": armed}  # fmt: skip

    def close(self) -> None:
        """Stop the child, close the sockets."""
        self.gcs.close()
        self.fuzz.close()
        self.proc.stop()


def _advanced(a: dict, b: dict, moving: bool) -> str | None:
    """None if ``b`` (a later probe) shows physics and telemetry advancing past ``a``."""
    if not b["sim_ns"] > a["sim_ns"]:
        return "autopilot time did not advance"
    if not b["t_ms"] > a["t_ms"]:
        return "GLOBAL_POSITION_INT time did not advance"
    if moving and a["armed"] and b["armed"] and (a["lat"], a["lon"]) == (b["lat"], b["lon"]):
        return "position did not move while armed"
    return None


@contextlib.contextmanager
def _fuzz_run(summary: Summary, target: EmulatorTarget | HilTarget) -> Iterator[None]:
    """Times the run into ``summary``; on the way out (finished, returned early or raised) a
    dead target counts as a crash and the target is closed."""
    t0 = time.monotonic()
    try:
        yield
    finally:
        summary.wall_s = time.monotonic() - t0
        if not target.alive():
            summary.crashes = 1
        target.close()


def fuzz_emulator(
    frames: int, *, seed: int = 0, check_every: int = 50_000, base: int | None = None,
    log: Callable[[str], None] = print,
) -> Summary:  # fmt: skip
    """``frames`` frames split over the kinds, against a fresh emulator child."""
    if base is None:
        from tests.conformance.conftest import free_port_block

        base = free_port_block()
    target = EmulatorTarget(base)
    summary = Summary("emulator", dict.fromkeys(KINDS, 0))
    src = FrameSource(seed)
    with _fuzz_run(summary, target):
        time.sleep(0.5)  # one HEARTBEAT round: the partner is latched
        summary.rss_start_kb = rss_kb(target.pid)
        last = target.probe()
        summary.checks += 1
        if isinstance(last, str):
            summary.failed_checks.append(f"before fuzzing: {last}")
            return summary
        per_kind = -(-frames // len(KINDS))  # at least ``frames`` in all
        for kind in KINDS:
            sent = 0
            while sent < per_kind:
                burst = min(check_every, per_kind - sent)
                for i in range(burst):
                    target.send(src.frame(kind), via_partner=i % 4 == 0)
                    if i % 200 == 199:
                        time.sleep(0.002)  # ≈ 50 k frames/s: the child parses what it gets
                sent += burst
                summary.frames[kind] += burst
                now = target.probe()
                summary.checks += 1
                if isinstance(now, str):
                    summary.failed_checks.append(f"{kind} after {sent:,}: {now}")
                    if not target.alive():
                        summary.crashes = 1
                        return summary
                    continue
                if (why := _advanced(last, now, moving=True)) is not None:
                    summary.failed_checks.append(f"{kind} after {sent:,}: {why}")
                last = now
            log(f"  emulator: {kind}: {summary.frames[kind]:,} frames, RSS "
                f"{rss_kb(target.pid) / 1024:.1f} MB")  # fmt: skip
        summary.rss_end_kb = rss_kb(target.pid)
    return summary


# -- the HIL simulator ----------------------------------------------------------------------


def free_tcp_port() -> int:
    """A free TCP port on 127.0.0.1, outside PX4's 4560–4569."""
    for _ in range(50):
        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            port = s.getsockname()[1]
        if not 4560 <= port <= 4569 and not 14540 <= port <= 14549:
            return port
    raise RuntimeError("no free TCP port")


class HilTarget:
    """``python -m sim_bridge --px4`` (one instance, free-running lockstep) and a TCP client
    that plays PX4: it answers HIL_SENSOR with HIL_ACTUATOR_CONTROLS and sends the fuzz."""

    def __init__(self, port: int, timeout: float = 60.0) -> None:
        cmd = [sys.executable, "-m", "sim_bridge", "--px4", "--instances", "1", "--sim-port",
               str(port), "--speed-factor", "0", "--prearm", "free", "--no-noise"]  # fmt: skip
        env = dict(os.environ, EVADE_PARENT_PID=str(os.getpid()))
        self.proc = spawn(cmd, stdout=subprocess.DEVNULL, env=env, cwd=ROOT)
        self.pid = self.proc.pid
        deadline = time.monotonic() + timeout
        self.sock: socket.socket | None = None
        while time.monotonic() < deadline and self.proc.poll() is None:
            try:
                self.sock = socket.create_connection(("127.0.0.1", port), timeout=1.0)
                break
            except OSError:
                time.sleep(0.1)
        if self.sock is None:
            self.close()
            raise RuntimeError("HIL simulator did not start")
        self.sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self.sock.settimeout(2.0)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.rx = mavlink.MAVLink(None)
        self.rx.robust_parsing = True
        self.last_sensor_us = -1

    def alive(self) -> bool:
        """The child runs."""
        return self.proc.poll() is None

    def actuate(self) -> None:
        """One lockstep answer (armed, mid throttle)."""
        c = [0.0] * 16
        c[3] = 0.6
        self.send(mavlink.MAVLink_hil_actuator_controls_message(0, c, 129, 1).pack(self.mav))

    def send(self, data: bytes) -> None:
        """Bytes to the simulator (connection errors end the run as a failed check)."""
        assert self.sock is not None
        self.sock.sendall(data)

    def pump(self, seconds: float = 0.05) -> None:
        """Read what arrived; answer each HIL_SENSOR (lockstep); note its time."""
        assert self.sock is not None
        deadline = time.monotonic() + seconds
        self.sock.settimeout(0.01)
        for _ in range(10_000):
            if time.monotonic() >= deadline:
                break
            try:
                data = self.sock.recv(65536)
            except TimeoutError:
                continue
            if not data:
                raise ConnectionError("the simulator closed the connection")
            for msg in self.rx.parse_buffer(data) or []:
                if msg.get_type() == "HIL_SENSOR":
                    self.last_sensor_us = max(self.last_sensor_us, msg.time_usec)
                    self.actuate()

    def close(self) -> None:
        """Close the client, stop the child."""
        if self.sock is not None:
            self.sock.close()
        terminate(self.proc)


def fuzz_hil(
    frames: int, *, seed: int = 1, check_every: int = 5_000, min_advance_us: int = 200_000,
    log: Callable[[str], None] = print,
) -> Summary:  # fmt: skip
    """``frames`` frames split over the kinds, against a fresh HIL simulator child; after each
    burst the HIL time must advance by more than ``min_advance_us`` within 5 s."""
    target = HilTarget(free_tcp_port())
    summary = Summary("HIL simulator", dict.fromkeys(KINDS, 0))
    src = FrameSource(seed)
    with _fuzz_run(summary, target):
        target.actuate()
        target.pump(2.0)
        summary.rss_start_kb = rss_kb(target.pid)
        last = target.last_sensor_us
        per_kind = -(-frames // len(KINDS))  # at least ``frames`` in all
        for kind in KINDS:
            sent = 0
            while sent < per_kind:
                burst = min(check_every, per_kind - sent)
                try:
                    for i in range(burst):
                        target.send(src.frame(kind))
                        if i % 50 == 49:
                            target.pump(0.0)
                    sent += burst
                    summary.frames[kind] += burst
                    # garbage may have swallowed a lockstep answer: the simulator steps on
                    # after its 1 s lockstep timeout, so wait up to 3 s for time to advance
                    deadline = time.monotonic() + 5.0
                    while (target.last_sensor_us <= last + min_advance_us
                           and time.monotonic() < deadline):  # fmt: skip
                        target.actuate()
                        target.pump(0.1)
                except (ConnectionError, OSError) as exc:
                    summary.checks += 1
                    summary.failed_checks.append(f"{kind} after {sent:,}: {exc}")
                    summary.crashes = int(not target.alive())
                    return summary
                summary.checks += 1
                if not target.alive():
                    summary.failed_checks.append(f"{kind} after {sent:,}: process died")
                    summary.crashes = 1
                    return summary
                if not target.last_sensor_us > last + min_advance_us:
                    summary.failed_checks.append(
                        f"{kind} after {sent:,}: HIL time advanced only "
                        f"{(target.last_sensor_us - last) / 1e3:.0f} ms in 5 s"
                    )
                last = target.last_sensor_us
            log(f"  HIL: {kind}: {summary.frames[kind]:,} frames, sim t = {last / 1e6:.3f} s, "
                f"RSS {rss_kb(target.pid) / 1024:.1f} MB")  # fmt: skip
        summary.rss_end_kb = rss_kb(target.pid)
    return summary


def iter_kinds() -> Iterator[str]:
    """The frame kinds, in order."""
    yield from KINDS


def main(argv: list[str] | None = None) -> int:
    """Run both fuzzers; print the summary (and JSON with --json)."""
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--emulator-frames", type=int, default=1_000_000)
    p.add_argument("--hil-frames", type=int, default=100_000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", default=None, metavar="FILE", help="also write the summary here")
    a = p.parse_args(argv)
    results = []
    if a.emulator_frames > 0:
        results.append(fuzz_emulator(a.emulator_frames, seed=a.seed))
    if a.hil_frames > 0:
        results.append(fuzz_hil(a.hil_frames, seed=a.seed + 1))
    print("fuzz summary")
    for r in results:
        print("  " + r.line())
        for f in r.failed_checks:
            print(f"    failed: {f}")
    if a.json:
        Path(a.json).write_text(json.dumps([{
            "target": r.target, "frames": r.frames, "crashes": r.crashes,
            "failed_checks": r.failed_checks, "checks": r.checks,
            "rss_start_kb": r.rss_start_kb, "rss_end_kb": r.rss_end_kb, "wall_s": r.wall_s,
        } for r in results], indent=2))  # fmt: skip
    return 0 if all(r.ok for r in results) else 1


if __name__ == "__main__":
    sys.exit(main())
