"""Pacing at speed factor K and the lockstep rule, as PX4 SITL does them.

Lockstep (PX4 ``ENABLE_LOCKSTEP_SCHEDULER``): PX4's clock *is* the simulator's — every
HIL_SENSOR with id 0 sets it to ``time_usec`` (``SimulatorMavlink::handle_message_hil_sensor``
calls ``px4_clock_settime``), and PX4 answers with HIL_ACTUATOR_CONTROLS once its modules have
run on that sample (``px4_lockstep_wait_for_components`` before ``send_controls``). So here:

* Before the first HIL_ACTUATOR_CONTROLS the simulation runs on its own (PX4 is booting and
  needs sensor time to start), paced at K.
* After it — if that message has HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP set in ``flags``, as
  ``SimulatorMavlink::actuator_controls_from_outputs`` sets it when PX4 is built with the
  lockstep scheduler (the default) — step n+1 happens only once an actuator message has
  arrived after sample n was sent. Without the flag the simulation keeps running paced at K.
  If none arrives within :attr:`Lockstep.timeout_s` wall seconds (default 1 s, as
  px4-jsbsim-bridge's ``pollForMAVLinkMessages``), one step is taken with the last command and
  the stall is counted and logged — a dropped message cannot freeze the world, a stopped PX4
  advances it only at 1 step per timeout. A closed connection ends the session.
* ``time_usec`` of every message is simulation time, ``n * dt``.

Pacing: step n is due at wall time ``t0 + (n - n0) * dt / K``, computed from n — never by
adding sleeps — so there is no drift and fractional K is exact (the approach of
:class:`sim_bridge.px4emu.clock.SimClock`). The waits subtract the time the step took (what
px4-jsbsim-bridge gets backwards: its ``elapsed_time = start - stop`` is negative, so its sleep
*adds* the compute time; it also truncates K to an int in ``getRealtimeFactor``). When the
simulation is late by more than :attr:`Pacer.max_lag_s` (PX4 stalled, a debugger) the schedule
is rebased at the current step instead of bursting to catch up. K = 0: no pacing, as fast as
lockstep lets PX4 go.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass


class Pacer:
    """Wall-clock schedule of fixed simulation steps at speed factor K (0: free-running).

    Args:
        speed_factor: K ≥ 0, simulated seconds per wall second.
        dt: simulation step, s.
        max_lag_s: wall seconds behind schedule after which the schedule is rebased.
        slack_s: wall seconds a step may be taken before it is due: a step due within it goes
            now, one due later is waited for until it is due. So steps go in bursts of about
            ``slack_s`` of schedule between two waits, not one wait per step: in lockstep below
            its CPU limit the simulator would otherwise sleep and wake every step (2,500 a
            wall second per instance at K = 10), and each wake-up costs more than the step's
            own work here (docs/px4_sitl.md). Simulation time is untouched: only when, in wall
            time, a step is taken.
        wall: the monotonic wall clock (injectable).
    """

    def __init__(
        self,
        speed_factor: float,
        dt: float,
        *,
        max_lag_s: float = 0.5,
        slack_s: float = 0.0,
        wall: Callable[[], float] = time.monotonic,
    ) -> None:
        if not (math.isfinite(speed_factor) and speed_factor >= 0.0):
            raise ValueError(f"speed factor must be >= 0, got {speed_factor}")
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt}")
        self.speed_factor = float(speed_factor)
        self.dt = float(dt)
        self.max_lag_s = float(max_lag_s)
        if not (math.isfinite(slack_s) and 0.0 <= slack_s <= 0.1):
            raise ValueError(f"slack must be 0..0.1 wall s, got {slack_s}")
        self.slack_s = float(slack_s)
        self._wall = wall
        self._t0 = wall()
        self._n0 = 0
        self.rebases = 0
        """How often the schedule was rebased after a stall."""

    def start(self, step: int = 0) -> None:
        """Step ``step`` is due now."""
        self._t0, self._n0 = self._wall(), step

    def due(self, step: int) -> float:
        """Wall time at which ``step`` is due (−inf when free-running)."""
        if self.speed_factor == 0.0:
            return -math.inf
        return self._t0 + (step - self._n0) * self.dt / self.speed_factor

    def delay(self, step: int) -> float:
        """Wall seconds to wait before ``step`` (0: take it now — due, late, or due within
        ``slack_s``); rebases on a long stall."""
        if self.speed_factor == 0.0:
            return 0.0
        now = self._wall()
        d = self.due(step) - now
        if d < -self.max_lag_s:
            self._t0, self._n0 = now, step
            self.rebases += 1
            return 0.0
        return 0.0 if d <= self.slack_s else d


@dataclass
class Lockstep:
    """The lockstep state of one PX4 session.

    Attributes:
        enabled: wait for actuators (SITL, while PX4's messages carry the lockstep flag); False
            for HITL, where the board keeps its own time.
        timeout_s: the wait for the next actuator message, wall seconds.
    """

    enabled: bool = True
    timeout_s: float = 1.0
    received: int = 0
    """HIL_ACTUATOR_CONTROLS received this session."""
    consumed: int = 0
    """``received`` when the last step was taken."""
    stalls: int = 0
    """Steps taken after a timeout instead of an actuator message."""

    @property
    def engaged(self) -> bool:
        """The simulation waits for PX4 (lockstep on and PX4 has answered once)."""
        return self.enabled and self.received > 0

    def may_step(self) -> bool:
        """A new actuator message arrived since the last step (or no wait is needed)."""
        return not self.engaged or self.received > self.consumed

    def on_actuators(self, lockstep_flag: bool | None) -> None:
        """A HIL_ACTUATOR_CONTROLS arrived; ``lockstep_flag``: its LOCKSTEP flag, which sets
        :attr:`enabled` (None in HITL, where ``flags`` is a motor-channel bitfield)."""
        if lockstep_flag is not None:
            self.enabled = lockstep_flag
        self.received += 1

    def count_stall(self) -> int:
        """A step was taken after a timeout instead of an actuator message; the stalls so far."""
        self.stalls += 1
        return self.stalls

    def stepped(self) -> None:
        """A step was taken: the actuator messages received so far are used up."""
        self.consumed = self.received
