"""One simulated time for every vehicle: the instances step together (a multi-vehicle world).

Each instance runs PX4 in lockstep (:mod:`.lockstep`): its clock advances only as fast as its
PX4 answers. Two PX4 instances on one machine do not answer at the same pace — the vehicle
flying offboard and the one flying a mission load their PX4 differently, and a machine that
cannot hold the asked K runs each as fast as its share of the cores allows. Stepped on their
own, the two clocks drift apart: at K = 5 asked and about 4 achieved, by more than the ground
station's picture-age bound (0.25 s of autopilot time, ``groundstation/freshness.py``) within
a minute of flight, and the two vehicles no longer live in one world.

Gazebo, PX4's multi-vehicle simulator, has one world clock that every vehicle's PX4 takes its time
from (PX4 ``src/modules/simulation/gz_bridge/GZBridge.cpp``, ``GZBridge::clockCallback``).
:class:`WorldClock` is that rule for evade's N JSBSim instances: an instance may take its next step
only while it is less than ``lead_steps`` ahead of the slowest instance in session. A session that
ends leaves the world; one that starts joins it level with the slowest instance, so a PX4 restarted
mid-run does not hold the others back. A wait is bounded (the lockstep timeout, 1 wall s by
default): an instance whose partner is stuck steps on and the stall is counted, as lockstep itself
does.
"""

from __future__ import annotations

import mmap
import os
import threading
import time
from pathlib import Path
from typing import Any


class WorldClock:
    """The shared step count of N instances (thread-safe; one per :func:`~.server.serve`).

    Args:
        instances: N, the instance indices are 0..N-1.
        lead_steps: how many steps an instance may run ahead of the slowest one (≥ 1).
        timeout_s: the longest wall wait for the slowest one, s.
    """

    def __init__(self, instances: int, lead_steps: int, timeout_s: float = 1.0) -> None:
        if instances < 1 or lead_steps < 1:
            raise ValueError("a world needs >= 1 instance and a lead of >= 1 step")
        self.lead_steps = int(lead_steps)
        self.timeout_s = float(timeout_s)
        self._cond = threading.Condition()
        self._steps: list[int | None] = [None] * instances  # None: not in session
        self.waits = 0
        """Steps that had to wait for a slower instance."""
        self.stalls = 0
        """Waits that ran out (the slower instance did not step within ``timeout_s``)."""
        self.max_spread = 0
        """The largest lead over the slowest instance seen when a step was taken, steps."""
        self._waiting = 0  # instances inside wait_turn's wait: only then does a step notify

    def join(self, index: int) -> None:
        """Instance ``index`` starts a session, level with the slowest instance in session."""
        with self._cond:
            others = [s for s in self._steps if s is not None]
            self._steps[index] = min(others) if others else 0
            self._cond.notify_all()

    def leave(self, index: int) -> None:
        """Instance ``index``'s session ended: it no longer holds the others back."""
        with self._cond:
            self._steps[index] = None
            self._cond.notify_all()

    def _slowest(self) -> int | None:
        live = [s for s in self._steps if s is not None]
        return min(live) if live else None

    def wait_turn(self, index: int, stop: threading.Event | None = None) -> bool:
        """Block until instance ``index`` may step; False when the wait ran out (a stall)."""
        with self._cond:
            mine = self._steps[index]
            if mine is None:
                return True
            slowest = self._slowest()
            if slowest is None or mine - slowest < self.lead_steps:
                self.max_spread = max(
                    self.max_spread, mine - (mine if slowest is None else slowest)
                )
                return True
            self.waits += 1
            deadline = time.monotonic() + self.timeout_s
            self._waiting += 1
            try:
                while True:
                    if stop is not None and stop.is_set():
                        return True  # the session ends: nothing to wait for
                    remaining = deadline - time.monotonic()
                    if remaining <= 0.0:
                        self.stalls += 1
                        return False
                    self._cond.wait(min(remaining, 0.1))
                    mine, slowest = self._steps[index], self._slowest()
                    if mine is None or slowest is None or mine - slowest < self.lead_steps:
                        return True
            finally:
                self._waiting -= 1

    def stepped(self, index: int) -> None:
        """Instance ``index`` took a step."""
        with self._cond:
            s = self._steps[index]
            if s is None:
                return
            # it was (one of) the slowest and someone waits: the waiter may go on
            wake = self._waiting > 0 and s == self._slowest()
            self._steps[index] = s + 1
            if wake:
                self._cond.notify_all()

    def spread(self) -> int:
        """The fastest instance's lead over the slowest now, steps (0 with fewer than two)."""
        with self._cond:
            live = [s for s in self._steps if s is not None]
            return max(live) - min(live) if len(live) > 1 else 0


def _ensure(path: Path, instances: int) -> None:
    """Make the shared file (every count -1) unless it is there: written aside and linked into
    place, so that of two processes starting at once one makes it and neither sees it half
    written."""
    from sim_bridge.px4emu.lockstep import create

    if path.exists():
        return
    tmp = create(path.with_name(f".{path.name}.{os.getpid()}"), instances)
    try:
        os.link(tmp, path)
    except FileExistsError:
        pass  # the other process made it first
    finally:
        tmp.unlink(missing_ok=True)


class SharedWorldClock:
    """:class:`WorldClock` for instances in separate processes (one simulator process per PX4
    instance, each on its PX4's core: ``python -m sim_bridge --px4 --first-index I
    --world-file F``): the step counts in a small shared file, one int64 per instance in the
    machine's byte order (-1 out of session; made by the first process that opens it, or
    beforehand by :func:`sim_bridge.px4emu.lockstep.create`), the same rules. A wait polls the
    file (a cross-process condition variable would need a lock a dead process could leave
    held). A partner in session whose count has stood still for twice ``timeout_s`` wall s
    (its process stopped or was killed, and could not leave) holds no one back until it moves
    again: before that, each wait for it runs out after ``timeout_s``, counted as a stall, and
    the instance steps on.

    Args:
        path: the shared file.
        instances: N, the file's slots (the instance indices are 0..N-1).
        lead_steps: how many steps an instance may run ahead of the slowest one (≥ 1).
        timeout_s: the longest wall wait for the slowest one, s.
        poll_s: wall s between two looks at the file while waiting.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        instances: int,
        lead_steps: int,
        timeout_s: float = 1.0,
        poll_s: float = 2e-4,
    ) -> None:
        if instances < 1 or lead_steps < 1:
            raise ValueError("a world needs >= 1 instance and a lead of >= 1 step")
        _ensure(Path(path), instances)
        with open(path, "r+b") as fh:
            size = os.fstat(fh.fileno()).st_size
            if size != instances * 8:
                raise ValueError(f"{path}: {size} bytes, not {instances} step slots")
            self._map: mmap.mmap | None = mmap.mmap(fh.fileno(), size)
        self._steps: Any = memoryview(self._map).cast("q")
        self.lead_steps, self.timeout_s, self.poll_s = int(lead_steps), float(timeout_s), poll_s
        now = time.monotonic()
        self._seen = [(int(s), now) for s in self._steps]  # (count, wall s it last moved)
        self.waits = 0
        """Steps that had to wait for a slower instance."""
        self.stalls = 0
        """Waits that ran out (the slower instance did not step within ``timeout_s``)."""
        self.max_spread = 0
        """The largest lead over the slowest instance seen when a step was taken, steps."""

    def _live(self, index: int, now: float) -> list[int]:
        """The counts of the instances in session, a partner that stood still for twice
        ``timeout_s`` left out."""
        out = []
        for i, s in enumerate(self._steps):
            if s < 0:
                continue
            if i != index:
                last, since = self._seen[i]
                if s != last:
                    self._seen[i] = (s, now)
                elif now - since > 2.0 * self.timeout_s:
                    continue
            out.append(s)
        return out

    def join(self, index: int) -> None:
        """Instance ``index`` starts a session, level with the slowest instance in session."""
        self._steps[index] = -1  # not in session while the others are looked at
        live = self._live(index, time.monotonic())
        self._steps[index] = min(live) if live else 0

    def leave(self, index: int) -> None:
        """Instance ``index``'s session ended: it no longer holds the others back."""
        self._steps[index] = -1

    def _ok(self, index: int, now: float) -> bool:
        mine = self._steps[index]
        if mine < 0:
            return True
        live = self._live(index, now)
        slowest = min(live) if live else mine
        if mine - slowest < self.lead_steps:
            self.max_spread = max(self.max_spread, mine - slowest)
            return True
        return False

    def wait_turn(self, index: int, stop: threading.Event | None = None) -> bool:
        """Block until instance ``index`` may step; False when the wait ran out (a stall)."""
        now = time.monotonic()
        if self._ok(index, now):
            return True
        self.waits += 1
        deadline = now + self.timeout_s
        while True:
            if stop is not None and stop.is_set():
                return True  # the session ends: nothing to wait for
            time.sleep(self.poll_s)
            now = time.monotonic()
            if self._ok(index, now):
                return True
            if now >= deadline:
                self.stalls += 1
                return False

    def stepped(self, index: int) -> None:
        """Instance ``index`` took a step."""
        s = self._steps[index]
        if s >= 0:
            self._steps[index] = s + 1

    def spread(self) -> int:
        """The fastest instance's lead over the slowest now, steps (0 with fewer than two)."""
        live = [s for s in self._steps if s >= 0]
        return max(live) - min(live) if len(live) > 1 else 0

    def close(self) -> None:
        """Unmap the file (idempotent)."""
        if self._map is None or self._map.closed:
            return
        self._steps.release()
        self._map.close()
