"""Speed factor accuracy: simulated vs wall time within 2 % at K = 1, 5, 20 over 30 s each.

Simulation time is read with TIMESYNC (PX4 answers ``tc1`` with its clock; the emulator with
simulation time) at the start and end of a 30 wall-second window, the wall time at the midpoint
of each round trip. The three emulators (one vehicle each) run side by side, so the three
windows overlap and the case costs ~30 s rather than 90 s; each K still gets a full window of
its own. Against PX4 SITL it skips: K is set on the SITL side (``PX4_SIM_SPEED_FACTOR``).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.emulator import EmulatorProcess
from tests.conformance.conftest import Target, start_emulator

FACTORS = (1.0, 5.0, 20.0)
WINDOW_S = 30.0
"""Wall seconds between the two TIMESYNC samples of each K."""
TOLERANCE = 0.02


@dataclass
class _Run:
    """One emulator at speed factor K and its first TIMESYNC sample."""

    proc: EmulatorProcess
    sock: socket.socket
    dest: tuple[str, int]
    sim0_ns: int = 0
    wall0: float = 0.0


_MAV = mavlink.MAVLink(None, 250, 190)


def _drain(sock: socket.socket, max_datagrams: int = 200_000) -> None:
    """Discard the telemetry queued since the last read (a full buffer drops new replies)."""
    sock.setblocking(False)
    try:
        for _ in range(max_datagrams):
            sock.recv(4096)
    except BlockingIOError:
        pass
    finally:
        sock.settimeout(0.2)


def _timesync_ns(run: _Run, timeout: float = 2.0, attempts: int = 3) -> tuple[int, float]:
    """(autopilot ns, wall s at the midpoint of the round trip) from one TIMESYNC."""
    for attempt in range(attempts):
        _drain(run.sock)
        ts1 = 12345 + attempt
        t_send = time.monotonic()
        run.sock.sendto(mavlink.MAVLink_timesync_message(0, ts1).pack(_MAV), run.dest)
        deadline = t_send + timeout
        while time.monotonic() < deadline:
            try:
                data = run.sock.recv(4096)
            except TimeoutError:
                continue
            # cheap filter: a MAVLink 2 frame with msgid 111 (TIMESYNC); skip the telemetry
            if len(data) >= 10 and data[0] == 0xFD and data[7] == 111 and data[8] == data[9] == 0:
                msg = _MAV.parse_buffer(data)[0]
                if msg.ts1 == ts1 and msg.tc1 > 0:
                    return msg.tc1, (t_send + time.monotonic()) / 2
    raise AssertionError(f"no TIMESYNC reply in {attempts} attempts")


@pytest.fixture(scope="module")
def speed_runs(autopilot: Target) -> Iterator[dict[float, _Run]]:
    """One emulator per K, started together, each with its first sample taken."""
    if not autopilot.is_emulator:
        pytest.skip("needs PX4_SIM_SPEED_FACTOR set on the SITL side; run with the emulator")
    runs: dict[float, _Run] = {}
    try:
        for k in FACTORS:
            proc, base = start_emulator(speed_factor=k)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            runs[k] = _Run(proc, sock, ("127.0.0.1", base + 60))
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            sock.bind(("127.0.0.1", base + 10))  # the GCS link: PX4 "normal" rates, less to skip
        for run in runs.values():
            run.sim0_ns, run.wall0 = _timesync_ns(run)
        yield runs
    finally:
        for run in runs.values():
            run.sock.close()
            run.proc.stop()


@pytest.mark.slow
@pytest.mark.parametrize("k", FACTORS)
def test_speed_factor_accuracy(speed_runs: dict[float, _Run], k: float) -> None:
    run = speed_runs[k]
    time.sleep(max(0.0, run.wall0 + WINDOW_S - time.monotonic()))
    sim1_ns, wall1 = _timesync_ns(run)
    wall = wall1 - run.wall0
    assert wall >= WINDOW_S
    ratio = (sim1_ns - run.sim0_ns) * 1e-9 / wall
    print(f"K = {k:g}: sim/wall = {ratio:.5f} over {wall:.2f} wall s")
    assert ratio == pytest.approx(k, rel=TOLERANCE), f"sim/wall = {ratio:.4f} over {wall:.1f} s"
