"""The flight log of one emulated vehicle as the vehicle uses it: a ULog per arming.

:class:`FlightRecorder` wraps the optional :class:`~sim_bridge.px4emu.flight_log.FlightLogger`
(None without ``VehicleConfig.log_dir``: every call is then a no-op). A log that cannot be
written (disk full, a value ULog cannot carry) is closed and logging stops for good; the error
is logged and the vehicle flies on. Times are µs of the vehicle's clock (simulation time since
boot).
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Callable
from typing import Any

from common.px4_modes import FlightMode
from sim_bridge.px4emu.flight_log import FlightLogger
from sim_bridge.px4emu.telemetry import Snapshot

log = logging.getLogger(__name__)


class FlightRecorder:
    """Start, feed and stop one vehicle's ULogs (see the module docstring).

    Args:
        logger: the ULog writer of the vehicle's log directory, or None (no logs).
        sysid: the vehicle's MAVLink system id (for log lines).
    """

    def __init__(self, logger: FlightLogger | None, sysid: int) -> None:
        self._logger = logger
        self._sysid = sysid

    @property
    def logger(self) -> FlightLogger | None:
        """The ULog writer; None without a log directory or after a write failure."""
        return self._logger

    def start(self, t_us: int) -> None:
        """Open the log of a new arming at ``t_us``."""
        if self._logger is not None:
            path = self._call(self._logger.start, t_us)
            if path is not None:
                log.info("vehicle %d: logging to %s", self._sysid, path)

    def stop(self) -> None:
        """Close the log being written (disarm, vehicle stop)."""
        if self._logger is not None:
            self._call(self._logger.stop)

    def message(self, severity: int, t_us: int, text: str) -> None:
        """Log a STATUSTEXT (MAV_SEVERITY ``severity``) sent at ``t_us``."""
        if self._logger is not None:
            self._call(self._logger.message, severity, t_us, text)

    def poke(self) -> None:
        """Make the next :meth:`step` look at the vehicle status (a heartbeat went out)."""
        if self._logger is not None:
            self._logger.poke()

    def due(self, t_us: int) -> bool:
        """True if a log is open and something is due at ``t_us``."""
        fl = self._logger
        return fl is not None and fl.active and t_us >= fl.next_us

    def step(
        self,
        t_us: int,
        snapshot: Callable[[], Snapshot],
        *,
        armed: bool,
        mode: FlightMode,
        in_air: bool,
        terminated: bool,
    ) -> None:
        """Log what is due at ``t_us``; ``snapshot()`` gives the step's telemetry snapshot."""
        if self._logger is not None:
            self._call(
                self._logger.step,
                t_us,
                snapshot,
                armed=armed,
                mode=mode,
                in_air=in_air,
                terminated=terminated,
            )

    def _call(self, fn: Callable[..., Any], *args: Any, **kwargs: Any) -> Any:
        """``fn(*args, **kwargs)``; on a write failure the log is closed and logging stops."""
        try:
            return fn(*args, **kwargs)
        except (OSError, ValueError, OverflowError, struct.error) as exc:
            log.error("vehicle %d: flight log stopped: %s", self._sysid, exc)
            logger, self._logger = self._logger, None
            if logger is not None:
                try:
                    logger.stop()
                except OSError as close_exc:
                    log.error("vehicle %d: closing the flight log: %s", self._sysid, close_exc)
            return None
