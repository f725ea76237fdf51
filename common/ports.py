"""PX4 SITL's UDP/TCP port conventions, and a free block of them for tests.

PX4 v1.16 ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` and ``px4-rc.simulator``: instance
i (MAV_SYS_ID i+1) sends its offboard-API link to 14540+i from a socket bound on 14580+i, its GCS
link to 14550 from 18570+i, and connects to its simulator on TCP 4560+i.

Emulator port blocks (tests, ``evade fly --start-sim`` without fixed ports) keep the same shape
at a movable base P: api P+i, GCS P+10, api bind P+40+i, GCS bind P+60+i.
"""

from __future__ import annotations

import os
import random
import socket
import time

API_PORT = 14540  # offboard API (MAVSDK), + instance
API_BIND_PORT = 14580  # PX4's own end of the API link, + instance
GCS_PORT = 14550  # ground control station (QGroundControl), shared by all instances
GCS_BIND_PORT = 18570  # PX4's own end of the GCS link, + instance
SIM_PORT = 4560  # simulator TCP port (PX4's simulator_mavlink), + instance

# offsets of a movable emulator block (see the module docstring)
BLOCK_API, BLOCK_GCS, BLOCK_API_BIND, BLOCK_GCS_BIND = 0, 10, 40, 60
BLOCK_SPAN = 62


def block_ports(base: int, vehicles: int = 2) -> list[int]:
    """Every UDP port an emulator block at ``base`` uses for ``vehicles`` instances."""
    ports = [base + BLOCK_GCS]
    for i in range(vehicles):
        ports += [base + BLOCK_API + i, base + BLOCK_API_BIND + i, base + BLOCK_GCS_BIND + i]
    return ports


def udp_free(port: int, host: str = "127.0.0.1") -> bool:
    """Whether a UDP socket can be bound on ``host:port`` now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def free_port_base(vehicles: int = 2, tries: int = 200) -> int:
    """A random base port P whose emulator block (P … P + 62) is free on 127.0.0.1.

    Bounded: ``tries`` random candidates in 20000–59938, then :class:`RuntimeError`.
    """
    rnd = random.Random(os.getpid() ^ time.monotonic_ns())
    for _ in range(tries):
        base = rnd.randrange(20_000, 60_000 - BLOCK_SPAN)
        if all(udp_free(p) for p in block_ports(base, vehicles)):
            return base
    raise RuntimeError("no free block of UDP ports for the emulated vehicles on 127.0.0.1")


def free_port_blocks(
    n: int, vehicles: int = 2, *, avoid: tuple[int, ...] = (), tries: int = 200
) -> list[int]:
    """``n`` bases of emulator blocks that are free now and overlap neither each other nor the
    blocks at the bases in ``avoid`` (one block per vehicle pair: ``evade fly --pairs``).

    Bounded: ``tries`` candidates per block, then :class:`RuntimeError`.
    """
    taken = list(avoid)
    out: list[int] = []
    for _ in range(n):
        for _ in range(tries):
            base = free_port_base(vehicles, tries)
            if all(abs(base - other) > BLOCK_SPAN for other in taken):
                break
        else:
            raise RuntimeError("no free, separate blocks of UDP ports for the vehicle pairs")
        taken.append(base)
        out.append(base)
    return out


def connect_tcp(port: int, host: str = "127.0.0.1", timeout_s: float = 5.0) -> socket.socket:
    """A TCP connection to ``host:port``, retried every 50 ms until ``timeout_s`` s (a server
    that is still starting), with TCP_NODELAY set (lockstep peers answer small frames at once).

    Raises:
        OSError: still refused after ``timeout_s`` s.
    """
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            sock = socket.create_connection((host, port), timeout=1.0)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return sock
