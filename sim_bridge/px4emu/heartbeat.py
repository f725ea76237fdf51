"""HEARTBEAT of one emulated vehicle: what it says and when it goes out.

PX4 v1.16 streams HEARTBEAT at 1 Hz of its own clock, so at speed factor K it is K Hz wall. Here
it goes out every 1 s of simulation time (the physics loop), at least every 1 s of wall time (the
wall loop: a MAVSDK client keeps the link at K < 1 too) and at once on every arm or mode change.
"""

from __future__ import annotations

import time
from typing import Protocol

from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode, base_mode
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.params import ParamStore
from sim_bridge.px4emu.recorder import FlightRecorder

R = mavlink
PERIOD_S = 1.0
"""Heartbeat period, s (of simulation time, and the longest wall-time gap)."""


class VehicleStatus(Protocol):
    """What a heartbeat reports (PX4's vehicle_status)."""

    @property
    def mode(self) -> FlightMode:
        """The current flight mode."""
        ...

    @property
    def armed(self) -> bool:
        """True while armed."""
        ...

    @property
    def terminated(self) -> bool:
        """True after a flight termination (until restart)."""
        ...


class Heartbeat:
    """Sends one vehicle's HEARTBEAT on every link.

    Args:
        outbox: the vehicle's links.
        params: its parameters (MAV_TYPE, read per heartbeat).
        clock: its simulation clock.
        recorder: its flight log (a heartbeat makes it look at the vehicle status).
        status: what the heartbeat reports.
    """

    def __init__(
        self,
        outbox: Outbox,
        params: ParamStore,
        clock: SimClock,
        recorder: FlightRecorder,
        status: VehicleStatus,
    ) -> None:
        self._outbox = outbox
        self._params = params
        self._clock = clock
        self._recorder = recorder
        self._status = status
        self._last_wall = 0.0
        """Monotonic wall time of the last heartbeat, s."""
        self._last_sim = 0.0
        """Simulation time of the last heartbeat, s."""

    def send(self) -> None:
        """HEARTBEAT on every link, now."""
        self._last_wall = time.monotonic()
        self._last_sim = self._clock.sim_time
        self._recorder.poke()  # sent at once on every arm and mode change
        st = self._status
        mode, armed = st.mode, st.armed
        state = R.MAV_STATE_ACTIVE if armed else R.MAV_STATE_STANDBY
        if st.terminated:
            state = R.MAV_STATE_FLIGHT_TERMINATION
        self._outbox.send_all(
            R.MAVLink_heartbeat_message(
                int(self._params["MAV_TYPE"]),
                R.MAV_AUTOPILOT_PX4,
                base_mode(mode, armed),
                mode.custom_mode,
                state,
                3,
            )
        )

    def send_if_due(self, sim_time: float) -> None:
        """Send if :data:`PERIOD_S` of simulation time passed since the last one (at ``sim_time``
        s)."""
        if sim_time - self._last_sim >= PERIOD_S:
            self.send()

    def send_if_wall_quiet(self, wall_now: float) -> None:
        """Send if none went out for :data:`PERIOD_S` wall seconds (``wall_now``: monotonic s)."""
        if wall_now - self._last_wall >= PERIOD_S:
            self.send()
