"""One vehicle's telemetry picture: the newest of each MAVSDK stream, and waits on its clock.

Fed on the ground station's event loop by :class:`groundstation.vehicle_link.VehicleLink`'s
subscriptions (PX4 message → MAVSDK stream):
    ATTITUDE → ``attitude_euler`` (its ``timestamp_us`` is the autopilot clock, s),
    GLOBAL_POSITION_INT → ``position`` and ``velocity_ned``, VFR_HUD → ``fixedwing_metrics``
    (airspeed), HEARTBEAT → ``flight_mode``, ``armed``; EXTENDED_SYS_STATE → ``in_air``.

Every state it takes is also given to its :class:`groundstation.trust.StateCheck`, from
MAVSDK's streams, stamped with the last ATTITUDE time and
:data:`groundstation.trust.STAMP_SLACK_S` (autopilot s, whatever the speed factor K) as slack.
"""

from __future__ import annotations

import asyncio
import math
import time
from collections.abc import Callable
from typing import Any

from common.geodesy import GeoOrigin
from common.types import VehicleState
from groundstation.link_types import LinkError, Telemetry
from groundstation.trust import STAMP_SLACK_S, StateCheck


class TelemetryPicture:
    """The newest telemetry of one vehicle and the waiters for its next ATTITUDE."""

    def __init__(self, origin: GeoOrigin, *, where: Callable[[], str]) -> None:
        self.origin, self._where = origin, where
        self.tel = Telemetry()
        self.check = StateCheck()  # impossible states and reboots (GroundStation sets limits)
        self._epoch = 0  # the check's clock epoch that tel.time belongs to
        self.samples = 0  # ATTITUDE messages received
        self._pos_at = -1  # self.samples when the last position was judged
        # waiters for the next ATTITUDE (the autopilot clock): (condition, future)
        self._waiters: list[tuple[Callable[[], bool], asyncio.Future[None]]] = []
        self.on_woken: Callable[[], None] | None = None
        """Called when an ATTITUDE resolved a waiter (VehicleLink: the inbox yields, so the
        waiter sees this sample before the next update; groundstation/telemetry_inbox.py)."""

    # -- stream handlers (the event loop) ------------------------------------------------------

    def _touch(self) -> None:
        self.tel.wall = time.monotonic()

    def on_attitude(self, a: Any) -> None:
        """ATTITUDE: the autopilot clock (s) and the yaw (deg); wakes the waiters."""
        t = a.timestamp_us * 1e-6
        self.check.clock(t)
        self.samples += 1
        self._touch()
        epoch = self.check.epoch
        if not (self.tel.time is not None and t < self.tel.time and epoch == self._epoch):
            # (older, and not a new clock epoch: late or reordered, or a reboot not yet
            # confirmed — not news)
            self.tel.time, self._epoch = t, epoch
            self.tel.yaw = a.yaw_deg % 360.0
        self.tel.clock_log.append((self.tel.wall, self.tel.time or t))  # the newest reading
        self._wake()

    def on_position(self, p: Any) -> None:
        """GLOBAL_POSITION_INT: latitude, longitude (deg), altitude AMSL (m)."""
        self.tel.lat, self.tel.lon, self.tel.alt = (
            p.latitude_deg,
            p.longitude_deg,
            p.absolute_altitude_m,
        )
        self.tel.pos_time = self.tel.time  # how old it is: groundstation/freshness.py
        if self.tel.time is not None and self.samples != self._pos_at:
            # judged only on a fresh stamp: with no ATTITUDE since the last position (both
            # streams lost for a while) the stamp says nothing of the gap, so this position is
            # not compared; the next one with a fresh stamp is, against the last judged one
            self._pos_at = self.samples
            x, y, h = self.origin.to_local(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m)
            self.check.position(self.tel.time, x, y, h, slack=STAMP_SLACK_S)
            self.tel.track.append((self.tel.time, x, y))
        self._touch()

    def on_velocity(self, v: Any) -> None:
        """GLOBAL_POSITION_INT's velocity: north, east (m/s)."""
        self.tel.vn, self.tel.ve = v.north_m_s, v.east_m_s
        self.check.speed(ground=math.hypot(v.north_m_s, v.east_m_s))

    def on_airspeed(self, m: Any) -> None:
        """VFR_HUD: airspeed (m/s)."""
        self.tel.airspeed = m.airspeed_m_s
        self.check.speed(air=m.airspeed_m_s)

    def on_mode(self, m: Any) -> None:
        """HEARTBEAT: MAVSDK's flight mode name."""
        self.tel.mode = m.name

    def on_armed(self, a: Any) -> None:
        """HEARTBEAT: armed."""
        self.tel.armed = bool(a)

    def on_in_air(self, a: Any) -> None:
        """EXTENDED_SYS_STATE: in the air."""
        self.tel.in_air = bool(a)

    # -- reading and waiting -------------------------------------------------------------------

    def state(self) -> VehicleState:
        """The vehicle in the agent's frame; heading is the course over ground (yaw if slow)."""
        t = self.tel
        if not t.complete:
            raise LinkError(f"{self._where()}: no complete telemetry yet")
        assert t.lat is not None and t.lon is not None and t.alt is not None  # complete
        assert t.airspeed is not None and t.time is not None
        x, y, h = self.origin.to_local(t.lat, t.lon, t.alt)
        gs = math.hypot(t.vn, t.ve)
        course = math.degrees(math.atan2(t.ve, t.vn)) % 360.0 if gs > 1.0 else t.yaw
        return VehicleState(x, y, h, t.airspeed, course, t.time)

    def _wake(self) -> None:
        """Resolve the waiters whose condition now holds (after each ATTITUDE)."""
        if not self._waiters:
            return
        keep = []
        woke = False
        for cond, fut in self._waiters:
            if fut.done():
                continue
            if cond():
                fut.set_result(None)
                woke = True
            else:
                keep.append((cond, fut))
        self._waiters = keep
        if woke and self.on_woken is not None:
            self.on_woken()

    def waiter(self, cond: Callable[[], bool]) -> asyncio.Future[None]:
        """A future that resolves at the first ATTITUDE after which ``cond()`` holds (done
        now if it holds now); cancel it to stop waiting (a cancelled waiter is dropped)."""
        fut: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        if cond():
            fut.set_result(None)
        else:
            self._waiters.append((cond, fut))
        return fut

    async def wait_for(self, cond: Callable[[], bool]) -> None:
        """Until ``cond()`` holds, checked now and after each ATTITUDE (no deadline: the
        caller bounds it)."""
        while not cond():
            fut = asyncio.get_running_loop().create_future()
            self._waiters.append((cond, fut))
            await fut

    def cancel_waiters(self) -> None:
        """Cancel every wait (the link is closing)."""
        for _, fut in self._waiters:
            fut.cancel()
        self._waiters = []

    def silent_for(self) -> float:
        """Wall seconds since the last telemetry message."""
        return time.monotonic() - self.tel.wall if self.tel.wall else math.inf
