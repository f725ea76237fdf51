"""One world clock for PX4 SITL instances that simulate themselves (SIH), held by the router.

Two PX4 SITL instances with SIH (airframe 10041) are two lockstep worlds, each with its own
clock: PX4's SIH steps its simulated time once a loop and sleeps the rest of a wall interval
of ``1/(rate · K)`` (``Sih::lockstep_loop``, src/modules/simulation/simulator_sih/sih.cpp).
When the host cannot hold K, each instance runs as fast as it gets the CPU, and the two clocks
drift apart: on this project's 2-core host at K = 20 asked, by up to ten autopilot seconds
within a minute (docs/px4_sitl.md). The ground station then sees e's clock fall behind f's,
takes e's picture as that much older (groundstation/freshness.py) and, near the collision
radius, aborts the episode as a stale picture. Gazebo gives every PX4 instance its one world
clock (``GZBridge::clockCallback``, src/modules/simulation/gz_bridge/GZBridge.cpp), evade's
JSBSim HIL simulator its shared step counts (sim_bridge/px4sim/world_clock.py); SIH has none.

:class:`ClockHold` is that clock from outside: the router reads each vehicle's clock off the
frames it routes anyway (``time_boot_ms``, the first field of ATTITUDE and
GLOBAL_POSITION_INT) and stops the instance that leads (``SIGSTOP``) until the other has caught
up (``SIGCONT``). A stopped SITL process is a paused world: its simulated time advances only
by its own loop (``px4_clock_settime``), so it resumes where it stopped; PX4's timeouts
(``COM_OF_LOSS_T``, the failsafes) run on that simulated time and see nothing. Only a process
the run started (PX4 SITL's) is ever held, never a vehicle of a real link.

The lead is measured from the clocks' offset when both were first seen (two instances boot
at different moments): instance r leads by ``(c_r − b_r) − min_s (c_s − b_s)`` autopilot s,
``c`` its newest clock, ``b`` its clock at the base. It is stopped past ``lead_s`` and let go at
``resume_s``. Nothing is held until every clock has moved since the base (each instance is
running); the lead counts from that moment. A hold is bounded in wall time: a partner whose
clock does not advance for ``max_hold_wall_s`` (stopped by a debugger, rebooting, gone)
releases the holder and the base is taken again (a *rebase*), and nothing is held until the
partner's clock moves again, so no instance waits on a dead one for longer than that.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass, field

TIME_BOOT_MS_IDS = frozenset({30, 33})
"""ATTITUDE (30) and GLOBAL_POSITION_INT (33): both begin with ``uint32 time_boot_ms``."""


def frame_clock(msgid: int, payload: bytes) -> float | None:
    """The autopilot clock (s) a frame carries: ``time_boot_ms`` of ATTITUDE or
    GLOBAL_POSITION_INT (MAVLink 2's trailing zeros restored), else None."""
    if msgid not in TIME_BOOT_MS_IDS:
        return None
    return int.from_bytes(payload[:4].ljust(4, b"\0"), "little") * 1e-3


@dataclass
class _Clock:
    now: float | None = None  # the newest clock reading, autopilot s
    base: float | None = None  # the reading at the base
    proven: bool = False  # its clock has moved since the base was taken (alive)
    held_since: float | None = None  # wall s the hold began (None: running)


@dataclass
class ClockHold:
    """Which instance to stop and let go, from the clocks of ``names`` (see the module doc).

    Attributes:
        lead_s: autopilot s of lead past which the leader is stopped.
        resume_s: autopilot s of lead at which a stopped instance is let go (< ``lead_s``).
        max_hold_wall_s: wall s a hold may last; then every instance is let go and rebased.
        holds: stops so far, by instance; held_wall_s: wall s each spent stopped (holds
            that ended); rebases: the times every instance was let go and the base taken again.
    """

    names: Iterable[str]
    lead_s: float = 0.2
    resume_s: float = 0.05
    max_hold_wall_s: float = 0.5
    holds: dict[str, int] = field(default_factory=dict)
    held_wall_s: dict[str, float] = field(default_factory=dict)
    rebases: int = 0
    _clocks: dict[str, _Clock] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self._clocks = {n: _Clock() for n in self.names}
        self.holds = dict.fromkeys(self._clocks, 0)
        self.held_wall_s = dict.fromkeys(self._clocks, 0.0)
        if not 0.0 <= self.resume_s < self.lead_s < math.inf:
            raise ValueError(f"need 0 <= resume_s < lead_s, got {self.resume_s}, {self.lead_s}")
        if not 0.0 < self.max_hold_wall_s < math.inf:
            raise ValueError(f"need max_hold_wall_s > 0, got {self.max_hold_wall_s}")

    def held(self) -> list[str]:
        """The instances stopped now."""
        return [n for n, c in self._clocks.items() if c.held_since is not None]

    def observe(self, name: str, t: float, wall: float) -> list[tuple[str, bool]]:
        """Instance ``name``'s clock read ``t`` (autopilot s) at ``wall`` (monotonic s): the
        actions to take, ``(instance, stop)`` — True: stop it, False: let it go."""
        c = self._clocks[name]
        if c.now is not None and t < c.now - 1.0:  # its clock went back: a reboot
            return self._rebase(wall)
        c.now = t if c.now is None else max(c.now, t)
        clocks = self._clocks.values()
        if any(x.now is None for x in clocks):
            return []
        if c.base is None:
            self._take_base()
        if not c.proven and c.now > c.base:  # type: ignore[operator]
            c.proven = True
            if all(x.proven for x in clocks):  # every clock runs: the lead counts from now
                self._take_base(keep_proven=True)
        if not all(x.proven for x in clocks):
            return []
        return self._decide(wall)

    def _take_base(self, keep_proven: bool = False) -> None:
        for x in self._clocks.values():
            x.base = x.now
            x.proven = x.proven and keep_proven

    def due(self) -> float | None:
        """Wall s by which :meth:`tick` must run (a hold's bound), None with nothing held."""
        starts = [c.held_since for c in self._clocks.values() if c.held_since is not None]
        return min(starts) + self.max_hold_wall_s if starts else None

    def tick(self, wall: float) -> list[tuple[str, bool]]:
        """The actions at ``wall`` with no new reading: a hold past its bound is let go."""
        due = self.due()
        return self._rebase(wall) if due is not None and wall >= due else []

    def release_all(self, wall: float) -> list[tuple[str, bool]]:
        """Let every stopped instance go (the router is closing)."""
        out = []
        for n, c in self._clocks.items():
            if c.held_since is not None:
                self.held_wall_s[n] += wall - c.held_since
                c.held_since = None
                out.append((n, False))
        return out

    def _rebase(self, wall: float) -> list[tuple[str, bool]]:
        self.rebases += 1
        out = self.release_all(wall)
        self._take_base()  # and no hold until every clock has moved again
        return out

    def _decide(self, wall: float) -> list[tuple[str, bool]]:
        ahead = {n: c.now - c.base for n, c in self._clocks.items()}  # type: ignore[operator]
        slowest = min(ahead.values())
        out = []
        for n, c in self._clocks.items():
            lead = ahead[n] - slowest
            if c.held_since is None and lead > self.lead_s:
                c.held_since = wall
                self.holds[n] += 1
                out.append((n, True))
            elif c.held_since is not None and lead <= self.resume_s:
                self.held_wall_s[n] += wall - c.held_since
                c.held_since = None
                out.append((n, False))
        return out
