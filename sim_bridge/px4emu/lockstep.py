"""Vehicles of one swarm kept at one simulation time, in one process or in several.

Each vehicle's physics loop is paced by the wall clock on its own (``SimClock``). Vehicles in
separate processes (one per vehicle, as PX4 SITL runs one ``px4 -i I`` per instance) drift
apart on a loaded machine: one is descheduled while the other runs on. Vehicles in one process
step by turns on one event loop, and drift apart all the same: each clock's schedule starts when
its vehicle starts (the second one some wall ms later: at K = 100 each ms is 0.1 s of
simulation), each is moved on its own when its vehicle falls too far behind
(``SimClock.rebase_if_behind``), and a vehicle behind its schedule catches up in chunks no
larger than its partner's. Measured at K = 100 in one process, from the router's tlog: e's clock
2 s behind f's at the start of a decision phase and 8.7 s behind at its end, and the episode
aborted. The ground station takes e falling behind f as an older picture
(groundstation/freshness.py), and aborts an episode whose picture is too old near an ending's
boundary. PX4 SITL's lockstep keeps each instance with its simulator, and evade's HIL simulator
keeps every instance on one world clock; :class:`SharedSteps` (processes) and
:class:`LocalSteps` (one process) do that here.

Each vehicle publishes its physics steps taken after every step and takes at most ``ahead``
steps beyond the slowest partner's count: across processes through one small shared file (one
int64 per instance in the machine's byte order, -1 before it starts), in one process through a
list. A partner whose count has not moved for :data:`PARTNER_STALL_WALL_S` wall seconds
(stopped, failed or killed) holds no one back until it moves again: a vehicle never waits for a
dead one. Every wait is the physics loop's own sleep
(:meth:`sim_bridge.px4emu.vehicle_node.EmulatedVehicle._physics`), so the vehicle keeps
receiving, sending heartbeats and answering meanwhile.
"""

from __future__ import annotations

import mmap
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

SLOT = 8
"""Bytes per instance (int64)."""
NOT_STARTED = -1
PARTNER_STALL_WALL_S = 2.0
"""Wall seconds a partner's count may stand still before it holds no one back."""
AHEAD_STEPS = 10
"""Steps a vehicle may run ahead of its slowest partner: 0.1 s of simulation at dt = 0.01, one
chunk of catch-up steps (``MAX_CATCHUP_STEPS``), one telemetry period at 10 Hz. Each step is
published as it is taken, so a partner running on the other core is seen moving step by step,
not a chunk late."""


def create(path: str | os.PathLike[str], instances: int) -> Path:
    """Write the shared file for ``instances`` vehicles (every count :data:`NOT_STARTED`)."""
    if instances < 1:
        raise ValueError(f"instances must be >= 1, got {instances}")
    p = Path(path)
    p.write_bytes(NOT_STARTED.to_bytes(SLOT, sys.byteorder, signed=True) * instances)
    return p


class SharedSteps:
    """One vehicle's view of the shared step counts.

    Args:
        path: the file made by :func:`create`.
        instance: this vehicle's slot (its PX4 SITL instance number).
        ahead: steps it may run ahead of the slowest live partner.
        wall: monotonic wall clock, s (injectable for tests).

    Raises:
        ValueError: the file is not a whole number of slots, or has no slot ``instance``.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        instance: int,
        *,
        ahead: int = AHEAD_STEPS,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        with open(path, "r+b") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size == 0 or size % SLOT:
                raise ValueError(f"{path}: {size} bytes is not a whole number of step slots")
            self._map: mmap.mmap | None = mmap.mmap(fh.fileno(), size)
        self._counts: Any = memoryview(self._map).cast("q")
        if not 0 <= instance < len(self._counts):
            self.close()
            raise ValueError(f"{path} has {size // SLOT} slots, none for instance {instance}")
        self._follow(instance, ahead, wall)

    def _follow(self, instance: int, ahead: int, wall: Callable[[], float]) -> None:
        """This vehicle's slot, bound and clock; every partner's count seen now (``_counts``
        set by the constructor)."""
        self.instance = instance
        self.ahead = ahead
        self._wall = wall
        now = wall()
        self._seen = [(int(c), now) for c in self._counts]  # partner: (count, when it moved)
        self.waits = 0
        """Chunks this vehicle cut short because a partner was behind."""

    def publish(self, steps: int) -> None:
        """This vehicle has taken ``steps`` physics steps."""
        self._counts[self.instance] = steps

    def allowed(self, steps: int) -> int | None:
        """How many steps beyond ``steps`` this vehicle may take now (≥ 0), None when no live
        partner holds it back."""
        now = self._wall()
        slowest = None
        for i, c in enumerate(self._counts):
            if i == self.instance:
                continue
            last, since = self._seen[i]
            if c != last:
                self._seen[i] = (c, now)
            elif now - since > PARTNER_STALL_WALL_S:
                continue  # stopped or gone: holds no one back
            if c == NOT_STARTED:
                continue
            slowest = c if slowest is None else min(slowest, c)
        if slowest is None:
            return None
        room = max(0, slowest + self.ahead - steps)
        if room == 0:
            self.waits += 1
        return room

    def close(self) -> None:
        """Unmap the file (idempotent)."""
        if self._map is None or self._map.closed:
            return
        self._counts.release()
        self._map.close()


class LocalSteps(SharedSteps):
    """:class:`SharedSteps` for the vehicles of one process: the counts in a list shared by
    every vehicle of the swarm (:func:`local_group`), the same rules."""

    def __init__(
        self,
        counts: list[int],
        instance: int,
        *,
        ahead: int = AHEAD_STEPS,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not 0 <= instance < len(counts):
            raise ValueError(f"{len(counts)} step slots, none for instance {instance}")
        self._map = None
        self._counts = counts
        self._follow(instance, ahead, wall)

    def close(self) -> None:
        """Nothing to release (a list)."""


def local_group(instances: int, *, ahead: int = AHEAD_STEPS) -> list[LocalSteps]:
    """One :class:`LocalSteps` per vehicle of a process's swarm, over one list of counts."""
    if instances < 1:
        raise ValueError(f"instances must be >= 1, got {instances}")
    counts = [NOT_STARTED] * instances
    return [LocalSteps(counts, i, ahead=ahead) for i in range(instances)]
