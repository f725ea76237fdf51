"""Speed factor: the emulator's clock runs at K and never ahead of it, at K = 1, 5, 20.

Simulation time is read with TIMESYNC (PX4 answers ``tc1`` with its clock; the emulator with
simulation time). A test cannot ask "within 2 % of K" of a machine whose cores are busy with
other work: a starved emulator falls behind and says so (lag). What holds under any load is the
upper bound: over the outer wall window (the first request's send to the second reply's
receipt) simulated time advanced by at most K × that window (+ 2 %), and it advanced. The
accuracy itself (sim/wall within 2 % on a quiet machine) is measured by ``make bench``
(``benchmarks/bench_timing.py``), which reports the numbers. Against PX4 SITL it skips: K is
set on the SITL side (``PX4_SIM_SPEED_FACTOR``).
"""

from __future__ import annotations

import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.emulator import EmulatorProcess
from sim_bridge.px4emu.vehicle_node import MAX_LAG_WALL_S
from tests.conformance.conftest import Target, start_emulator

FACTORS = (1.0, 5.0, 20.0)
WINDOW_S = 3.0
"""Wall seconds (at least) between the two TIMESYNC samples of each K."""


@dataclass
class SpeedRun:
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


def timesync(run: SpeedRun, timeout: float = 5.0, attempts: int = 6) -> tuple[int, float, float]:
    """(autopilot ns, wall s of the request's send, wall s of the reply's receipt) from one
    TIMESYNC; bounded: ``attempts`` requests of ``timeout`` wall s each."""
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
                    return msg.tc1, t_send, time.monotonic()
    raise AssertionError(f"no TIMESYNC reply in {attempts} attempts")


def start_speed_runs(factors: tuple[float, ...]) -> dict[float, SpeedRun]:
    """One single-vehicle emulator per K, started together, each with its first sample taken
    (``sim0_ns``; ``wall0`` the first request's send). The caller stops them
    (:func:`stop_speed_runs`)."""
    runs: dict[float, SpeedRun] = {}
    try:
        for k in factors:
            proc, base = start_emulator(speed_factor=k)
            sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            runs[k] = SpeedRun(proc, sock, ("127.0.0.1", base + 60))
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
            sock.bind(("127.0.0.1", base + 10))  # the GCS link: PX4 "normal" rates, less to skip
        for run in runs.values():
            run.sim0_ns, run.wall0, _ = timesync(run)
    except BaseException:
        stop_speed_runs(runs)
        raise
    return runs


def stop_speed_runs(runs: dict[float, SpeedRun]) -> None:
    """Close the sockets and stop the emulators of :func:`start_speed_runs`."""
    for run in runs.values():
        run.sock.close()
        run.proc.stop()


@pytest.fixture(scope="module")
def speed_runs(autopilot: Target) -> Iterator[dict[float, SpeedRun]]:
    """One emulator per K, started together, each with its first sample taken."""
    if not autopilot.is_emulator:
        pytest.skip("needs PX4_SIM_SPEED_FACTOR set on the SITL side; run with the emulator")
    runs = start_speed_runs(FACTORS)
    try:
        yield runs
    finally:
        stop_speed_runs(runs)


@pytest.mark.parametrize("k", FACTORS)
def test_clock_advances_never_ahead_of_k(speed_runs: dict[float, SpeedRun], k: float) -> None:
    run = speed_runs[k]
    time.sleep(max(0.0, run.wall0 + WINDOW_S - time.monotonic()))  # a window, not an assert
    sim1_ns, _, wall1 = timesync(run)
    sim = (sim1_ns - run.sim0_ns) * 1e-9
    outer = wall1 - run.wall0
    assert sim > 0.0, "the emulator's clock did not advance"
    # the schedule may catch up at most MAX_LAG_WALL_S wall seconds of debt (a starved
    # emulator rebases beyond that: sim_bridge/px4emu/clock.py), plus a step each end
    bound = k * (outer + MAX_LAG_WALL_S) + 2 * 0.01
    assert sim <= bound, f"{sim:.2f} sim s in {outer:.2f} wall s at K = {k:g}"
