"""Simulation time at speed factor K against the wall clock.

Simulation time advances in fixed physics steps; step n ends at sim time ``n * dt`` and is due
at wall time ``t0 + n * dt / K`` (computed from n, never accumulated, so there is no drift over
long runs and fractional K is exact). ``time_boot_ms`` in every message is simulation time,
as PX4 SITL in lockstep reports it. Heartbeats, command acks, mission-protocol replies and the
offboard link-liveness timers run on the wall clock instead, so MAVSDK's wall-clock timers
(3 s heartbeat timeout, 0.5 s command retries) hold at any K.

K comes from the caller (the emulator's configuration); this module reads no environment.
``python -m sim_bridge`` reads ``PX4_SIM_SPEED_FACTOR`` at its command line when no
``--speed-factor`` is given, as PX4 SITL does.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable


class SimClock:
    """Fixed-step simulation clock paced against a monotonic wall clock.

    Args:
        speed_factor: K > 0, simulated seconds per wall second.
        dt: physics step, simulated seconds.
        wall: the wall clock (seconds, monotonic); injectable for tests.
    """

    def __init__(
        self,
        speed_factor: float,
        dt: float = 0.01,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(speed_factor) and speed_factor > 0):
            raise ValueError(f"speed factor must be > 0, got {speed_factor}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.speed_factor = float(speed_factor)
        self.dt = float(dt)
        self._wall = wall
        self._t0 = wall()
        self.steps = 0
        """Physics steps taken since start."""
        self.max_lag = 0.0
        """Largest observed lag of simulation behind the wall schedule, simulated seconds."""
        self.rebases = 0
        """Times the schedule was moved to now because the simulation fell too far behind."""
        self.slipped = 0.0
        """Simulated seconds the schedule gave up in those rebases (K was not kept for them)."""

    def rebase_if_behind(self, max_lag_wall_s: float) -> bool:
        """If the next step is overdue by more than ``max_lag_wall_s`` wall seconds, move the
        schedule so that it is due now: an overloaded emulator then runs slower than K, as a
        lockstep simulator does, instead of racing through the debt later. True if moved."""
        late = -self.wall_delay_to_next()
        if late <= max_lag_wall_s:
            return False
        self._t0 += late
        self.rebases += 1
        self.slipped += late * self.speed_factor
        return True

    def advance(self) -> None:
        """Count one physics step taken (simulation time moves on by ``dt``)."""
        self.steps += 1

    def restart(self) -> None:
        """Start the schedule now: step 0 at the current wall time, no steps taken."""
        self._t0 = self._wall()
        self.steps = 0
        self.max_lag = 0.0
        self.rebases, self.slipped = 0, 0.0

    @property
    def start_wall(self) -> float:
        """Wall time (monotonic s) at which step 0 of the schedule was due."""
        return self._t0

    def align(self, start_wall: float) -> None:
        """Due step 0 at wall time ``start_wall`` instead: the schedule a swarm's vehicles
        share (:func:`sim_bridge.px4emu.emulator.run_vehicles`). The steps already taken stand;
        a clock moved later waits for its next step to come due."""
        self._t0 = float(start_wall)

    @property
    def sim_time(self) -> float:
        """Simulation time reached, s (``steps * dt``)."""
        return self.steps * self.dt

    @property
    def time_boot_ms(self) -> int:
        """Simulation time in whole milliseconds (MAVLink ``time_boot_ms``)."""
        return int(self.steps * self.dt * 1000.0)

    @property
    def time_usec(self) -> int:
        """Simulation time in microseconds."""
        return int(self.steps * self.dt * 1e6)

    def wall_elapsed(self) -> float:
        """Wall seconds since start."""
        return self._wall() - self._t0

    def steps_due(self) -> int:
        """How many steps should have been taken by now (floor of K * wall / dt)."""
        return int(math.floor(self.wall_elapsed() * self.speed_factor / self.dt + 1e-9))

    def wall_delay_to_next(self) -> float:
        """Wall seconds until step ``steps + 1`` is due (≤ 0 when late)."""
        due = self._t0 + (self.steps + 1) * self.dt / self.speed_factor
        return due - self._wall()

    def note_lag(self) -> float:
        """Record and return how far simulation time trails the schedule, s."""
        lag = max(0.0, (self.steps_due() - self.steps) * self.dt)
        self.max_lag = max(self.max_lag, lag)
        return lag
