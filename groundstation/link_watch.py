"""The ground station's waits: every wait in autopilot time, with both links watched.

:class:`LinkWatch` is the base of :class:`groundstation.station.GroundStation`. A wait samples
on f's telemetry (each ATTITUDE is the autopilot clock) until its condition holds, within a
phase timeout of autopilot time and a wall-clock watchdog scaled by the expected speed factor;
at every sample (and at every ``link_timeout`` wall s without one) it raises what went wrong on
either link (:meth:`LinkWatch._check_links`), so nothing is lost between two waits.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Sequence
from typing import Any

from groundstation.episode_types import LinkLostError, PhaseTimeoutError, StationSettings
from groundstation.link_types import ImplausibleStateError
from groundstation.translator import SetpointStream
from groundstation.vehicle_link import VehicleLink


def _newer_than(link: VehicleLink, t0: float | None) -> Callable[[], bool]:
    """Whether ``link`` has an ATTITUDE newer than autopilot time ``t0`` (None: any)."""

    def newer() -> bool:
        t = link.tel.time
        return t is not None and (t0 is None or t > t0)

    return newer


class LinkWatch:
    """Waits on f's autopilot clock that raise every link failure of every vehicle."""

    f: VehicleLink
    e: VehicleLink
    stream_f: SetpointStream
    stream_e: SetpointStream
    _more: Sequence[VehicleLink] = ()  # the enemies' links after e (e2, …)
    _more_streams: Sequence[SetpointStream] = ()  # their setpoint streams
    settings: StationSettings
    observer: Callable[[str, Any], None] | None
    _reboots: dict[int, int]

    @property
    def links(self) -> list[VehicleLink]:
        """Every vehicle's link: f, e, then the enemies after e."""
        return [self.f, self.e, *self._more]

    @property
    def streams(self) -> list[SetpointStream]:
        """Every vehicle's setpoint stream, in the order of :attr:`links`."""
        return [self.stream_f, self.stream_e, *self._more_streams]

    _launching = False
    """Setup is under way (PX4 launching, its estimator settling): impossible states are logged
    only; the picture at the end of setup is the baseline the episodes are judged against."""

    def acknowledge_reboots(self) -> None:
        """Accept the reboots seen so far (after a recovery has set the vehicles up again)."""
        for link in self.links:
            self._reboots[id(link)] = link.reboots
            link.check.reset()  # the state history before the recovery no longer matters

    def _check_links(self) -> None:
        """Raise what went wrong on either link: a failed telemetry task or setpoint stream, a
        reboot, an impossible state, silence. Called at every wait, so nothing is lost."""
        for link in self.links:
            link.raise_failure()
        for stream in self.streams:
            if stream.error is not None:
                err, stream.error = stream.error, None
                raise LinkLostError(
                    f"{stream.link.where()}: setpoint stream failed: {type(err).__name__}: {err}"
                ) from err
        for link in self.links:
            if link.reboots != self._reboots.get(id(link), 0):
                self._reboots[id(link)] = link.reboots
                raise LinkLostError(f"{link.where()}: the autopilot rebooted (its clock restarted)")
            impossible = link.check.take_violation()
            if impossible is not None and not self._launching:
                raise ImplausibleStateError(f"{link.where()}: impossible state: {impossible}")
            if link.silent_for() > self.settings.link_timeout:
                raise LinkLostError(
                    f"{link.where()}: no telemetry for {link.silent_for():.1f} s (wall)"
                )

    async def _until(
        self,
        done: Callable[[], bool],
        what: str,
        timeout: float | None = None,
        on_sample: Callable[[], None] | None = None,
        also: Sequence[VehicleLink] = (),
    ) -> None:
        """Wait until ``done()``, sampling on f's telemetry (and on each sample of the links in
        ``also``: an enemy's sample may be what makes a deferred picture fresh enough to judge,
        groundstation/freshness.py), within ``timeout`` autopilot s of f's clock."""
        limit = timeout or self.settings.phase_timeout
        wall = limit / self.settings.speed_factor * 2.0 + 15.0
        t0 = self.f.tel.time or 0.0
        try:
            async with asyncio.timeout(wall):
                while not done():
                    try:
                        async with asyncio.timeout(self.settings.link_timeout):
                            t = await self._next_sample(also)
                    except TimeoutError:
                        self._check_links()
                        continue
                    self._check_links()
                    if on_sample is not None:
                        on_sample()
                    if self.observer is not None:
                        self.observer("sample", self)
                    if t - t0 > limit:
                        raise PhaseTimeoutError(
                            f"{what}: not done after {limit:g} s autopilot time"
                        )
        except TimeoutError:
            raise PhaseTimeoutError(f"{what}: not done after {wall:.0f} s wall time") from None

    async def _next_sample(self, also: Sequence[VehicleLink]) -> float:
        """f's next ATTITUDE, or the next of any link in ``also``, whichever comes first; f's
        clock then (autopilot s)."""
        if not also:
            return await self.f.sample_after(self.f.tel.time)
        futures = []
        for link in (self.f, *also):
            futures.append(link.picture.waiter(_newer_than(link, link.tel.time)))
        try:
            await asyncio.wait(futures, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for fut in futures:
                fut.cancel()
        return self.f.tel.time or 0.0

    MISSION_GRACE_S = 15.0
    """Autopilot s a vehicle may spend outside AUTO.MISSION after MISSION_START was accepted."""

    def _mission_watch(self) -> Callable[[], None]:
        """Fail fast when an autopilot accepted MISSION_START but does not fly the mission.

        PX4 v1.16 acknowledges the mode change, then its navigator may refuse the mission (e.g.
        "Landing waypoint/pattern required" with MIS_TKO_LAND_REQ 2) and hold instead; waiting
        for the loiter circle would cost the whole phase timeout.
        """
        since: dict[int, float] = {}

        def watch() -> None:
            for link in self.links:
                t = link.tel.time or 0.0
                if link.tel.mode == "MISSION":
                    since.pop(id(link), None)
                    continue
                t0 = since.setdefault(id(link), t)
                if t - t0 > self.MISSION_GRACE_S:
                    raise PhaseTimeoutError(
                        f"{link.where()}: in {link.tel.mode}, not AUTO.MISSION, "
                        f"{t - t0:.0f} s after MISSION_START (did the autopilot refuse the "
                        "mission? PX4: MIS_TKO_LAND_REQ must be 0 for loiter-only missions)"
                    )

        return watch
