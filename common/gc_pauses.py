"""Keep CPython's full garbage collections out of a process that must answer within
milliseconds of wall time (the ground station, the emulator, the link router at K = 100).

A full (generation 2) collection traverses every object the collector tracks while it holds
the GIL. With numba, pymavlink and MAVSDK's bindings imported, that is about 150,000 objects
and 50–140 ms of wall time in the ground station, about 20–130 ms in the emulator (measured with
a ``gc.callbacks`` probe in each process of ``evade fly --start-sim`` at K = 100: the probe is
:mod:`benchmarks.gc_probe_site`, docs/performance.md "Episodes counted at K = 100"). At K = 100
one wall ms is 0.1 s of autopilot time, so such a pause is many autopilot seconds:

* in the ground station, MAVSDK's callback thread waits for the GIL, its user-callback queue
  (100 entries in mavsdk 4.1's ``MavsdkImpl::enqueue_user_callback``) overflows and the oldest
  telemetry updates are dropped: the picture goes stale near a boundary and the episode is
  aborted (groundstation/freshness.py), or a position seems to jump (groundstation/trust.py);
* in the emulator, the physics loop stops and then sends a burst of frames;
* in the link router, every frame waits.

:func:`freeze_heap` collects once, then moves every object alive into the permanent
generation (``gc.freeze``, Python 3.7+): later collections traverse only objects made since,
a few thousand, so a full collection costs well under a millisecond. Called at the points where
a process has made its long-lived objects (after start-up; the ground station also after each
episode, when the episode's own objects are garbage). The price: a reference cycle that was
alive at a freeze and dies later is not reclaimed (objects freed by reference counting are, as
always); the ground station's per-episode freeze added about a dozen objects an episode to the
permanent generation in the probed runs.

A process opts in with :func:`enable` (the ``evade`` command line, ``python -m sim_bridge``, the
link router, the benchmarks that run a flight in their own process); in any other process —
a test run, a notebook that imports the ground station — :func:`freeze_heap` does nothing, so no
caller's heap is frozen behind its back. ``EVADE_GC_FREEZE=0`` in the environment keeps it off
(for an A/B of the pauses).
"""

from __future__ import annotations

import gc
import os

__all__ = ["enable", "enabled", "freeze_heap", "frozen"]

ENV = "EVADE_GC_FREEZE"
_enabled = False


def enable() -> bool:
    """Let :func:`freeze_heap` freeze this process's heap (unless ``EVADE_GC_FREEZE=0``);
    whether it now will."""
    global _enabled
    _enabled = os.environ.get(ENV, "1").strip() != "0"
    return _enabled


def enabled() -> bool:
    """Whether :func:`enable` turned freezing on in this process."""
    return _enabled


def freeze_heap() -> int:
    """In a process that called :func:`enable`: collect everything unreachable now, then
    freeze what is left (see the module doc). The number of objects in the permanent
    generation afterwards (unchanged where not enabled)."""
    if _enabled:
        gc.collect()
        gc.freeze()
    return gc.get_freeze_count()


def frozen() -> int:
    """Objects in the permanent generation (0 before the first :func:`freeze_heap`)."""
    return gc.get_freeze_count()
