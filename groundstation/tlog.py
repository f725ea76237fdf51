"""Telemetry logs (.tlog) of the MAVLink the ground station exchanges with a vehicle.

A tlog is what QGroundControl and MAVProxy write: every MAVLink frame, in both directions, each
prefixed by its capture time as a big-endian uint64 of microseconds since the Unix epoch.
pymavlink reads it back (``mavutil.mavlink_connection("f.tlog")``, ``mavlogdump.py f.tlog``).

The link router writes them (:mod:`groundstation.link_router`, ``evade fly --tlog``, the field
tools' ``--tlog DIR``): the frames its partner filter passed to MAVSDK and the frames MAVSDK sent
(signed, as they went over the wire; the key itself is in no frame). Dropped datagrams are
counted in the router's stats, not logged. Without the router (``--no-router``) there is no
tlog: MAVSDK's own socket has no place to record one, and a tlog is refused in one line.
"""

from __future__ import annotations

import struct
import threading
import time
from pathlib import Path
from typing import BinaryIO

from groundstation.trust import split_frames


class TlogWriter:
    """Appends timestamped frames to a tlog; safe to call from several threads."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._file: BinaryIO | None = open(self.path, "wb")  # noqa: SIM115 (closed in close())
        self._lock = threading.Lock()
        self._last_us = 0
        self.frames = 0

    def write(self, *datagrams: bytes) -> None:
        """Record the frames of datagrams (either direction) at the current time."""
        frames = [f for d in datagrams for f in split_frames(d)]
        with self._lock:
            if self._file is None:
                return
            us = max(time.time_ns() // 1000, self._last_us)  # monotonic in the file
            self._last_us = us
            stamp = struct.pack(">Q", us)
            self._file.write(stamp + stamp.join(frames))
            self.frames += len(frames)

    def flush(self) -> None:
        """Push buffered frames to the file."""
        with self._lock:
            if self._file is not None:
                self._file.flush()

    def close(self) -> None:
        """Flush and close (idempotent)."""
        with self._lock:
            if self._file is not None:
                self._file.close()
                self._file = None
