"""One core per lockstep pair: where instance k of a run and its simulator thread run.

PX4 SITL in lockstep and its simulator hand every step to each other: the simulator's sensor
frames wake PX4's simulator thread, PX4's actuator answer wakes the simulator. When the two sides
sit on different cores, every hand-over is a cross-core wake-up of an idle core; in a virtual
machine that costs the woken side far more than the work it is woken for. With PX4 instance k
and the simulator's thread for instance k on the same core, the hand-over stays on that core
(docs/px4_sitl.md, "Speed: one core per PX4 instance"; measured with ``benchmarks.bench_cpu``).

Linux only (``os.sched_setaffinity``); elsewhere, or where the process may not choose its cores,
nothing is pinned.
"""

from __future__ import annotations

import os


def allowed_cores() -> list[int]:
    """The cores this process may run on, in order (empty where affinity is not supported)."""
    get = getattr(os, "sched_getaffinity", None)
    if get is None:
        return []
    try:
        return sorted(get(0))
    except OSError:
        return []


def core_for(k: int) -> int | None:
    """The core of lockstep pair ``k`` (0, 1, …: the run's instances in order): the k-th
    allowed core, round robin; None where affinity is not supported."""
    cores = allowed_cores()
    return cores[k % len(cores)] if cores else None


def pin_to(core: int) -> bool:
    """Run the calling thread (and the threads or processes it starts) on ``core`` only; False
    when that is not allowed here (then it runs where the scheduler puts it). No lock taken:
    safe in a forked child before exec."""
    try:
        os.sched_setaffinity(0, {core})  # pid 0: the calling thread
    except (OSError, AttributeError):
        return False
    return True


def pin_this_thread(k: int) -> int | None:
    """Run the calling thread (and the threads it starts) on :func:`core_for` ``k``; the core,
    or None when nothing could be pinned."""
    core = core_for(k)
    return core if core is not None and pin_to(core) else None
