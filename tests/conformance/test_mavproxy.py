"""A ground-control client no one here wrote sees the vehicles: MAVProxy on the GCS port.

Two emulated vehicles send their GCS links to one UDP port, as PX4 SITL instances send to
14550 (here a free port). Vehicle 2 is first put in POSCTL with NAV_LOITER_RAD = 120 m through
its offboard-API link, so the two differ. MAVProxy (PyPI ``mavproxy``, run headless: no console,
no map, no state on disk, commands on stdin) then must show, for each sysid it selects with its
``vehicle`` command, that vehicle's flight mode and parameters (MAV_SYS_ID and NAV_LOITER_RAD).
Skipped, with the reason, when MAVProxy is not installed.
"""

from __future__ import annotations

import contextlib
import importlib.util
import queue
import re
import subprocess
import sys
import threading
import time

import pytest

from common.px4_modes import FlightMode
from tests.conformance.conftest import start_emulator
from tests.conformance.mavclient import Client, M

STARTUP_S = 30.0
"""Wall seconds MAVProxy may take to import and see both vehicles."""


class _Console:
    """MAVProxy's stdout as lines, read on a thread; ``expect`` waits for a pattern."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.proc = proc
        self.lines: list[str] = []
        self._q: queue.Queue[str | None] = queue.Queue(maxsize=100_000)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            with contextlib.suppress(queue.Full):
                self._q.put_nowait(line.rstrip("\n"))
        self._q.put(None)

    def send(self, command: str) -> None:
        assert self.proc.stdin is not None
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()

    def expect(self, pattern: str, timeout: float) -> re.Match[str] | None:
        """The first new line matching ``pattern`` within ``timeout`` wall s, else None."""
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            try:
                line = self._q.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            if line is None:
                return None
            self.lines.append(line)
            if m := rx.search(line):
                return m
        return None

    def ask(self, command: str, pattern: str, *, attempts: int = 10, wait: float = 1.0):
        """Send ``command`` until its output matches ``pattern`` (bounded retries)."""
        for _ in range(attempts):
            self.send(command)
            if m := self.expect(pattern, wait):
                return m
        return None

    def transcript(self) -> str:
        return "\n".join(self.lines[-60:])


def _mavproxy_cmd(port: int) -> list[str]:
    return [
        sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{port}",
        "--target-system=1", "--source-system=245", "--no-state",
        "--default-modules=link,param,mode",
    ]  # fmt: skip


def test_mavproxy_reads_mode_and_params_of_each_vehicle(emulator_only, tmp_path) -> None:
    if importlib.util.find_spec("MAVProxy") is None:
        pytest.skip("MAVProxy is not installed (pip install 'mavproxy>=1.8.70,<1.9')")
    proc, base = start_emulator(vehicles=2)
    mp = None
    try:
        v2 = Client("127.0.0.1", base + 1, target=2)  # vehicle 2's offboard-API link
        try:
            assert v2.heartbeat() is not None
            ack = v2.set_mode(*(int(v) for v in FlightMode.POSCTL.value))
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            assert v2.param_set("NAV_LOITER_RAD", 120.0, M.MAV_PARAM_TYPE_REAL32) is not None
        finally:
            v2.close()
        mp = subprocess.Popen(
            _mavproxy_cmd(base + 10), cwd=tmp_path, stdin=subprocess.PIPE,
            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
        )  # fmt: skip
        con = _Console(mp)
        seen: set[int] = set()
        deadline = time.monotonic() + STARTUP_S
        while seen != {1, 2} and time.monotonic() < deadline:
            m = con.expect(r"Detected vehicle (\d+):1", deadline - time.monotonic())
            if m is None:
                break
            seen.add(int(m.group(1)))
        assert seen == {1, 2}, f"MAVProxy saw vehicles {seen}:\n{con.transcript()}"
        expected = {1: ("LOITER", 80.0), 2: ("POSCTL", 120.0)}
        for sysid in (2, 1):  # 1 is MAVProxy's first target: each switch changes the mode shown
            mode, radius = expected[sysid]
            con.send(f"vehicle {sysid}")
            assert con.expect(rf"Mode {mode}\b", 10.0), f"no mode of {sysid}:\n{con.transcript()}"
            # `param show` answers once MAVProxy has fetched the vehicle's whole list (PX4's
            # 973 / 956 parameters): up to 60 s on a loaded machine
            m = con.ask("param show MAV_SYS_ID", r"MAV_SYS_ID\s+(\d+)", attempts=60)
            assert m is not None and int(m.group(1)) == sysid, con.transcript()
            m = con.ask("param show NAV_LOITER_RAD", r"NAV_LOITER_RAD\s+([-\d.]+)", attempts=60)
            assert m is not None and float(m.group(1)) == pytest.approx(radius), con.transcript()
    finally:
        if mp is not None:  # MAVProxy ignores "exit" and SIGTERM for seconds: kill it
            mp.kill()
            mp.wait(5.0)
        proc.stop()
