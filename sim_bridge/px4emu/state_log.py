"""The emulator's own record of where its vehicles really were (ground truth for fault tests).

With ``EVADE_EMU_STATE_LOG=DIR`` in the emulator's environment (read by its command line,
``sim_bridge/__main__.py``, into ``VehicleSettings.state_log_dir``), every emulated vehicle
appends one binary record per physics step while it flies to ``DIR/vehicle<sysid>.bin``: the
wall clock (``time.monotonic()``, s — the same system-wide clock the ground station stamps its
transitions with, so records of two vehicles and the ground station's log can be lined up), the
autopilot time it reports as ``time_boot_ms`` (s), the true position (X North, Y East, height,
m, the local frame of the emulator's origin) and the PX4 custom mode. This is what a fault-
injection run is judged against (:mod:`harness.flight.truth`): the ground station's picture may
be delayed, lossy or reordered, this file is not. Records are buffered (64 KiB) and flushed on
stop.
"""

from __future__ import annotations

import os
import struct
from pathlib import Path
from typing import BinaryIO

ENV = "EVADE_EMU_STATE_LOG"
RECORD = struct.Struct("<dddddI")
"""wall s (monotonic), autopilot s, x m, y m, height m, PX4 custom_mode."""


def log_path(directory: str | os.PathLike[str], sysid: int) -> Path:
    """The state log of vehicle ``sysid`` in ``directory``."""
    return Path(directory) / f"vehicle{sysid}.bin"


class StateLog:
    """Appends :data:`RECORD`\\ s for one vehicle."""

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(path, "ab", buffering=1 << 16)  # noqa: SIM115
        self._pack = RECORD.pack

    def write(self, wall: float, t: float, x: float, y: float, h: float, mode: int) -> None:
        """One record (see :data:`RECORD`)."""
        if self._file is not None:
            self._file.write(self._pack(wall, t, x, y, h, mode))

    def close(self) -> None:
        """Flush and close (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None
