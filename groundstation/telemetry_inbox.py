"""Telemetry updates from MAVSDK's callback threads, handled on the event loop: one wake-up of
the loop per burst of updates, not one per update.

MAVSDK (native library, mavsdk 4.x's ctypes binding) calls a subscription's callback on its own
thread. Handing every update over with ``loop.call_soon_threadsafe`` writes to the loop's
self-pipe and wakes the loop once per update (``BaseSelectorEventLoop._write_to_self`` /
``_read_from_self``: 9–11 % of the ground station's samples at K = 25, docs/performance.md).
Here an update goes into a deque (``append`` and ``popleft`` are atomic in CPython) and only the
first update after a drain wakes the loop; the drain runs every update queued by then, and any
that arrive while it runs, in the order they arrived (the order ``call_soon_threadsafe`` gave).

Why no update is lost: :meth:`TelemetryInbox.put` appends *before* it looks at the flag, and
:meth:`TelemetryInbox._drain` clears the flag *before* it empties the deque; so an update is
either seen by a drain already running or makes its putter schedule a new one (at worst an
extra drain that finds the deque empty).

Why every sample is seen: an update that resolves a waiter (f's ATTITUDE, the sample the
ending is judged on: groundstation/link_watch.py ``_until``) calls :meth:`TelemetryInbox.
yield_now`; the drain then stops after that update and goes on in a new callback, queued
behind the waiter's task, so the task sees the picture as it was at that sample. Without it a
burst of updates (the loop woke late, or MAVSDK's callback thread caught up) ran in one drain
and the task saw only the burst's last sample: at K = 100 a burst of ten wall ms is a second of
autopilot time between two judged samples, and near a boundary the episode was aborted as a
stale picture (groundstation/freshness.py).
"""

from __future__ import annotations

import asyncio
import contextlib
from collections import deque
from collections.abc import Callable
from typing import Any

Handler = Callable[[Any], None]


class TelemetryInbox:
    """Updates put from any thread, run on one loop by ``run(stream, handler, data)``.

    Attributes:
        updates: updates run so far.
        wakeups: drains the loop ran (each one wake-up of the loop from another thread).
        yields: drains cut short so that a woken waiter ran first (:meth:`yield_now`).
    """

    def __init__(self, run: Callable[[str, Handler, Any], None]) -> None:
        self._run = run
        self._queue: deque[tuple[str, Handler, Any]] = deque()
        self._scheduled = False
        self._loop: asyncio.AbstractEventLoop | None = None
        self._yield = False
        self.updates = 0
        self.wakeups = 0
        self.yields = 0

    def bind(self, loop: asyncio.AbstractEventLoop) -> None:
        """The loop the updates run on (the ground station's; before the first :meth:`put`)."""
        self._loop = loop

    def put(self, stream: str, handler: Handler, data: Any) -> None:
        """From any thread: run ``handler(data)`` (via ``run``) on the loop soon."""
        self._queue.append((stream, handler, data))
        if not self._scheduled and self._loop is not None:
            self._scheduled = True
            with contextlib.suppress(RuntimeError):  # the loop closed under a late update
                self._loop.call_soon_threadsafe(self._drain)

    def yield_now(self) -> None:
        """On the loop, from an update's handler: stop the drain after this update and run the
        rest in a new callback, after what the update woke (see the module doc)."""
        self._yield = True

    def _drain(self) -> None:
        """On the loop: run the queued updates, oldest first, until one asks to yield."""
        self._scheduled = False
        self.wakeups += 1
        queue, run = self._queue, self._run
        while queue:
            stream, handler, data = queue.popleft()
            self.updates += 1
            run(stream, handler, data)
            if self._yield:
                self._yield = False
                if queue and not self._scheduled and self._loop is not None:
                    self._scheduled = True
                    self.yields += 1
                    self._loop.call_soon(self._drain)
                return
