"""How fast this host runs Python right now: a fixed pure-Python workload's CPU time, ms.

A virtual machine's speed changes with what its neighbours on the host do, and that changes
every CPU-per-autopilot-second figure with it (twice as slow within one session here, with the
machine's own load under 2). Each bench row records this probe beside its load, so that rows
measured minutes apart can be told apart by the host they ran on rather than by the code. The
workload (a loop of float arithmetic, dict and attribute access, like the emulator's per-step
Python) is the same in every tree; the best of ``repeats`` is the least disturbed.

``python -m benchmarks.host_speed`` prints it.
"""

from __future__ import annotations

import math
import time

ITERATIONS = 100_000


class _State:
    __slots__ = ("heading", "x", "y")

    def __init__(self) -> None:
        self.x = self.y = self.heading = 0.0


def _workload(n: int) -> float:
    s, table = _State(), {"k": 0.5}
    for i in range(n):
        h = math.radians(s.heading)
        s.x += 0.2 * math.cos(h)
        s.y += 0.2 * math.sin(h)
        s.heading = (s.heading + table["k"] * (i % 7)) % 360.0
    return s.x + s.y


def probe_ms(repeats: int = 5, iterations: int = ITERATIONS) -> float:
    """CPU ms (this thread) of the workload, the best of ``repeats`` runs."""
    best = math.inf
    for _ in range(max(1, repeats)):
        t0 = time.thread_time()
        _workload(iterations)
        best = min(best, time.thread_time() - t0)
    return round(best * 1e3, 2)


if __name__ == "__main__":
    print(f"host probe: {probe_ms()} ms CPU ({ITERATIONS} iterations, best of 5)")
