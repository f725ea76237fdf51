"""The ground station's threads at a real-time priority while it flies (``link.gs_realtime``).

Through real PX4 at a K the machine cannot hold (SIH at K = 20 asked on two cores), the two
PX4 instances keep about seven threads runnable at any time (lockstep wakes a dozen threads per
4 ms step). A ground-station thread that wakes then waits behind them: its event loop woke
5 wall ms late at the median and 80–160 ms at p99, and MAVSDK's callback thread, with 100
callbacks queued, dropped the rest (common/gil_switch.py). Stale pictures aborted episodes.

Under ``SCHED_RR`` (priority 1, the lowest real-time one) a woken ground-station thread runs at
once, ahead of every normal thread; the ground station uses about a third of a core, so PX4
keeps the rest. Every thread of the process is promoted once MAVSDK has started its own
(:func:`promote_threads`, after the links connect), each with ``SCHED_RESET_ON_FORK``: a
process or thread started later (PX4, the HIL simulator, a thread pool) starts at the normal
policy. It needs root or ``CAP_SYS_NICE`` (or an ``RLIMIT_RTPRIO``); without, one log line
says so and the flight goes on at the normal policy. Leaving :func:`realtime_threads` puts
every promoted thread back to ``SCHED_OTHER``. Measured in docs/px4_sitl.md ("Speed at
saturation: the ground station first"); on the wire it halved the K achieved at K = 100
(docs/performance.md), so ``link.gs_realtime``'s default promotes only runs that start PX4 SITL.
"""

from __future__ import annotations

import contextlib
import logging
import os
from collections.abc import Iterator

__all__ = ["promote_threads", "realtime_threads"]

log = logging.getLogger("evade.rt")
PRIORITY = 1
"""SCHED_RR priority (1..99): the lowest, above every normal thread and below the kernel's own."""


class _State:
    def __init__(self) -> None:
        self.active = False
        self.promoted: set[int] = set()
        self.refused = False


_STATE = _State()


def _tids() -> list[int]:
    try:
        return [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:  # not Linux: nothing to promote
        return []


def promote_threads() -> int:
    """Inside :func:`realtime_threads`: every thread of this process not yet promoted to
    ``SCHED_RR`` (with reset-on-fork); the number promoted now. Outside it, or after a
    refusal: 0, nothing changed."""
    st = _STATE
    if not st.active or st.refused or not hasattr(os, "SCHED_RR"):
        return 0
    policy = os.SCHED_RR | getattr(os, "SCHED_RESET_ON_FORK", 0)
    n = 0
    for tid in _tids():
        if tid in st.promoted:
            continue
        try:
            os.sched_setscheduler(tid, policy, os.sched_param(PRIORITY))
        except PermissionError as exc:
            st.refused = True
            log.warning(
                "link.gs_realtime: the ground station stays at the normal priority (%s; needs "
                "root, CAP_SYS_NICE or an RLIMIT_RTPRIO)",
                exc.strerror or exc,
            )
            return n
        except (ProcessLookupError, OSError):  # the thread ended meanwhile
            continue
        st.promoted.add(tid)
        n += 1
    return n


@contextlib.contextmanager
def realtime_threads(enabled: bool) -> Iterator[None]:
    """While the block runs, :func:`promote_threads` promotes (``enabled``); after it, every
    promoted thread still alive is back at ``SCHED_OTHER``."""
    st = _STATE
    if not enabled or st.active:
        yield
        return
    st.active, st.refused = True, False
    try:
        yield
    finally:
        for tid in st.promoted:
            with contextlib.suppress(OSError):
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
        st.active = False
        st.promoted.clear()
