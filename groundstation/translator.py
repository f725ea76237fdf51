"""The translator: desired attitude → guidance law → offboard attitude setpoints on the wire.

A :class:`SetpointStream` runs while a UAV is (or is about to be) in OFFBOARD. On each
telemetry sample, once ``1 / rate`` s of *autopilot* time have passed since the last send, it
evaluates ``desired(state)`` (the agent's desired attitude, or simple-fly), turns it into an
attitude setpoint with :func:`groundstation.guidance.guide` and sends SET_ATTITUDE_TARGET.
Pacing in autopilot time keeps PX4's "> 2 Hz" offboard rule at any speed factor; MAVSDK also
repeats the last setpoint at 20 Hz of wall time.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable

from common.aio import cancel_and_wait
from common.types import DesiredAttitude, VehicleState
from groundstation.guidance import GuidanceParams, guide
from groundstation.vehicle_link import VehicleLink

DesiredFn = Callable[[VehicleState], DesiredAttitude]


class SetpointStream:
    """Streams guidance setpoints for one vehicle at ``rate`` Hz of autopilot time."""

    def __init__(self, link: VehicleLink, guidance: GuidanceParams, rate: float) -> None:
        if rate <= 2.0:
            raise ValueError(f"setpoint rate {rate} Hz: PX4 needs more than 2 Hz")
        self.link, self.guidance, self.period = link, guidance, 1.0 / rate
        self.desired: DesiredFn | None = None
        self.sent = 0
        self.first_time: float | None = None
        """Autopilot time (s) of the first setpoint of the current stream."""
        self.error: BaseException | None = None
        self._task: asyncio.Task[None] | None = None

    def start(self, desired: DesiredFn) -> None:
        """Begin streaming toward ``desired`` (replaces any running stream)."""
        self.desired = desired
        if self._task is None or self._task.done():
            self.sent, self.first_time = 0, None
            self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        """Stop sending (MAVSDK's own repeat stops with ``stop_offboard``)."""
        if self._task is not None:
            task, self._task = self._task, None
            await cancel_and_wait(task)  # a Ctrl-C landing here still cancels the caller

    async def _run(self) -> None:
        t_next = None
        t = None
        try:
            while True:
                t = await self.link.sample_after(t)
                if t_next is not None and t < t_next:
                    continue
                state = self.link.state()
                assert self.desired is not None  # start() sets it before the task runs
                sp = guide(self.desired(state), state, self.guidance)
                await self.link.set_attitude(sp)
                if self.first_time is None:
                    self.first_time = t
                self.sent += 1
                t_next = t + self.period
        except asyncio.CancelledError:
            raise
        except Exception as exc:  # the station raises it at its next wait (_check_links)
            self.error = exc
