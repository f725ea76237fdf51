"""The MAVLink log protocol of one link, as PX4 v1.16 serves its ULogs.

Followed: PX4 v1.16 ``src/modules/mavlink/mavlink_log_handler.cpp`` (``MavlinkLogHandler``, one
per MAVLink instance, i.e. per link). QGroundControl's Log Download and MAVProxy's ``log``
module use this protocol (not MAVLink FTP, which the emulator does not offer: its
AUTOPILOT_VERSION has no FTP capability bit).

* LOG_REQUEST_LIST: the list is built anew (PX4's ``logdata.txt``): every regular file in
  every sub-directory of the log directory (one level, as ``create_log_list_file`` /
  ``write_entries_to_file``), with its mtime and size at this moment. Then one LOG_ENTRY per
  file from ``start`` on — to the end of the list: PX4 ignores ``end`` except as
  ``last_log_num`` (``end``, or the number of logs when ``end`` is 0xFFFF). Ids are list
  positions. No log directory: nothing is sent (and no list is made); no logs: nothing is sent
  either (v1.16 sends no "zero logs" entry). PX4 orders by ``readdir``; here the list is sorted
  by path (date, then time), so ids are stable and oldest first.
* LOG_REQUEST_DATA: ignored before a list was made, for an id past the list, or for an offset
  at or past the file's listed size. Otherwise LOG_DATA messages of up to 90 bytes from
  ``ofs`` until ``ofs + count`` (computed in uint32 as PX4 does, so ``count`` 0xFFFFFFFF with
  ``ofs`` > 0 wraps and ends after the first message) or the listed size, whichever comes
  first. A new request replaces the one being sent.
* LOG_REQUEST_END: stops sending. LOG_ERASE: stops, deletes the files a LOG_REQUEST_LIST would
  list at this moment (:func:`list_logs`; a file being written keeps being written, unlinked,
  as on PX4) and each sub-directory they leave empty, and drops the list: data requests then
  find no file until the next LOG_REQUEST_LIST. PX4's ``delete_all_logs`` removes *everything*
  under its log directory (every file and sub-directory, recursively); the emulator removes
  only what it lists, so nothing else in the folder (stray files, deeper folders, symlinks and
  what they point to) is touched (issue 23).

Sending happens in :meth:`LogHandler.pump`, called by the vehicle's log task
(:meth:`LogService.serve`) every :data:`PUMP_S` (10 ms) wall; PX4 sends up to 256 KiB per
MAVLink loop iteration, the emulator :data:`BURST_FRAMES` frames per call (at most 1,600
frames, 144 kB, a second), so a transfer never holds up the physics and a Python ground station
on a loaded machine loses few frames (measured: MAVProxy 1.8.75 beside K = 5 telemetry at load
17 on 2 cores lost half of them at twice this rate; ground stations re-request what they miss).

Deviations, none a client can rely on: a file that shrank under a transfer ends the transfer
with a LOG_DATA of count 0 (PX4 would resend it forever); a data request after LOG_ERASE for the
id that was being sent finds no file (PX4 dereferences its closed file).
"""

from __future__ import annotations

import asyncio
import contextlib
import enum
import os
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from pymavlink.dialects.v20 import common as mavlink

R = mavlink
CHUNK = 90
"""LOG_DATA.data length, bytes."""
BURST_FRAMES = 16
"""LOG_ENTRY / LOG_DATA frames sent per :meth:`LogHandler.pump` call."""
NO_ID = 0xFFFF
PUMP_S = 0.01
"""Wall seconds between bursts of a log transfer (:meth:`LogService.serve`)."""


class State(enum.Enum):
    """PX4's ``LogHandlerState``."""

    IDLE = 0
    LISTING = 1
    SENDING = 2


@dataclass(frozen=True)
class Entry:
    """One listed log: its path, mtime (UTC s, as uint32) and size when listed (bytes)."""

    path: Path
    time_utc: int
    size: int


def list_logs(log_dir: Path) -> list[Entry] | None:
    """The files PX4 would list in ``log_dir`` (None when it does not exist)."""
    if not log_dir.is_dir():
        return None
    out = []
    for sub in sorted(p for p in log_dir.iterdir() if p.is_dir() and not p.is_symlink()):
        for f in sorted(sub.iterdir()):
            with contextlib.suppress(OSError):
                st = f.lstat()
                if f.is_file() and not f.is_symlink():
                    out.append(Entry(f, int(st.st_mtime) & 0xFFFFFFFF, st.st_size & 0xFFFFFFFF))
    return out


class LogHandler:
    """The log protocol of one link (see the module docstring).

    Args:
        log_dir: the vehicle's log directory (None: the vehicle keeps no logs).
        send: sends one message on the link.
    """

    def __init__(
        self, log_dir: str | Path | None, send: Callable[[mavlink.MAVLink_message], None]
    ) -> None:
        self.log_dir = Path(log_dir) if log_dir is not None else None
        self._send = send
        self.state = State.IDLE
        self._entries: list[Entry] | None = None
        self._num_logs = 0
        self._listed = False
        self._first = 0
        self._last = 0
        self._current = 0
        # the entry being sent (PX4's _current_entry) and the request (_entry_request)
        self._id = NO_ID
        self._fp: BinaryIO | None = None
        self._size = 0
        self._offset = 0
        self._req_ofs = 0
        self._req_count = 0
        self._finished = False
        self.sent_entries = 0
        self.sent_data = 0

    @property
    def busy(self) -> bool:
        """True while entries or data are to be sent."""
        return self.state is not State.IDLE

    def handle(self, msg: mavlink.MAVLink_message) -> bool:
        """Handle one LOG_* message; False if it is not one of the four."""
        kind = msg.get_type()
        if kind == "LOG_REQUEST_LIST":
            self._request_list(int(msg.start), int(msg.end))
        elif kind == "LOG_REQUEST_DATA":
            self._request_data(int(msg.id), int(msg.ofs), int(msg.count))
        elif kind == "LOG_REQUEST_END":
            self.state = State.IDLE
            self._idle()
        elif kind == "LOG_ERASE":
            self._erase()
        else:
            return False
        return True

    def pump(self, frames: int = BURST_FRAMES) -> None:
        """Send up to ``frames`` LOG_ENTRY / LOG_DATA frames of the current request."""
        if self.state is State.LISTING:
            self._listing(frames)
        elif self.state is State.SENDING:
            self._sending(frames)
        if self.state is State.IDLE:
            self._idle()

    def close(self) -> None:
        """Close the file being sent."""
        self._close_fp()

    # -- PX4's handlers ----------------------------------------------------------------------
    def _request_list(self, start: int, end: int) -> None:
        if self.log_dir is None:
            return
        entries = list_logs(self.log_dir)
        if entries is None:  # create_log_list_file: no log directory
            return
        self._entries = entries
        self._num_logs = len(entries)
        self._first = start
        self._last = self._num_logs if end == 0xFFFF else end
        self._current = start
        self._listed = True
        self.state = State.LISTING

    def _listing(self, frames: int) -> None:
        entries = self._entries or []
        for _ in range(frames):
            if self._current >= len(entries):
                self.state = State.IDLE
                return
            e = entries[self._current]
            self._send(
                R.MAVLink_log_entry_message(
                    self._current, self._num_logs, self._last & 0xFFFF, e.time_utc, e.size
                )
            )
            self.sent_entries += 1
            self._current += 1

    def _request_data(self, log_id: int, ofs: int, count: int) -> None:
        if not self._listed or log_id >= self._num_logs:
            self.state = State.IDLE
            return
        if log_id != self._id:
            self._close_fp()
            entries = self._entries
            if entries is None or log_id >= len(entries):  # the list was erased
                self.state = State.IDLE
                return
            entry = entries[log_id]
            try:
                fp = open(entry.path, "rb")  # noqa: SIM115  (closed by _close_fp)
            except OSError:
                return  # PX4: "Failed to open file", state unchanged
            self._fp, self._id, self._size = fp, log_id, entry.size
        if ofs >= self._size:
            self.state = State.IDLE
            return
        self._req_ofs, self._req_count = ofs, count
        self._offset = ofs
        self._finished = False
        self.state = State.SENDING

    def _sending(self, frames: int) -> None:
        fp = self._fp
        if fp is None:
            self.state = State.IDLE
            return
        end = (self._req_ofs + self._req_count) & 0xFFFFFFFF  # uint32 sum, as PX4
        for _ in range(frames):
            if self._offset >= self._size:
                self.state = State.IDLE
                return
            try:
                fp.seek(self._offset)
                data = fp.read(min(CHUNK, self._size - self._offset))
            except OSError:
                self._close_fp()
                self.state = State.IDLE
                return
            n = len(data)
            self._send(
                R.MAVLink_log_data_message(self._id, self._offset, n, data + bytes(CHUNK - n))
            )
            self.sent_data += 1
            self._offset += n
            self._finished = self._offset >= self._size
            if n == 0 or self._offset >= end or self._finished:
                self.state = State.IDLE
                return

    def _idle(self) -> None:
        """PX4's ``state_idle``: a file sent to its end is closed and forgotten."""
        if self._fp is not None and self._finished:
            self._close_fp()

    def _erase(self) -> None:
        """LOG_ERASE: stop, then delete only what :func:`list_logs` lists now (each a regular
        file, not a symlink, one level below the log directory) and the date folders that
        leaves empty; nothing else in the log directory is touched."""
        self._close_fp()
        self.state = State.IDLE
        self._entries = None
        if self.log_dir is None:
            return
        folders: set[Path] = set()
        for entry in list_logs(self.log_dir) or []:
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                folders.add(entry.path.parent)
        for folder in sorted(folders):
            with contextlib.suppress(OSError):  # not empty: something unlisted stays in it
                folder.rmdir()

    def _close_fp(self) -> None:
        if self._fp is not None:
            with contextlib.suppress(OSError):
                self._fp.close()
        self._fp = None
        self._id = NO_ID
        self._size = 0
        self._offset = 0


class LogService:
    """The log protocol on every link of one vehicle: a :class:`LogHandler` per link and the
    task that sends their bursts.

    Args:
        log_dir: the vehicle's log directory (None: the vehicle keeps no logs).
        senders: each link's send function, by link name.
    """

    def __init__(
        self,
        log_dir: str | Path | None,
        senders: Mapping[str, Callable[[mavlink.MAVLink_message], None]],
    ) -> None:
        self._handlers = {name: LogHandler(log_dir, send) for name, send in senders.items()}
        self._work = asyncio.Event()
        """Set when a log request arrived (wakes :meth:`serve`)."""

    def handle(self, link_name: str, msg: mavlink.MAVLink_message) -> None:
        """A LOG_* message received on link ``link_name`` (other messages are ignored)."""
        if self._handlers[link_name].handle(msg):
            self._work.set()

    async def serve(self) -> None:
        """The log task: send what the handlers have to send, a burst every :data:`PUMP_S`."""
        handlers = list(self._handlers.values())
        while True:
            await self._work.wait()
            self._work.clear()
            while any(h.busy for h in handlers):
                for h in handlers:
                    h.pump()
                await asyncio.sleep(PUMP_S)

    def close(self) -> None:
        """Close the files being sent."""
        for h in self._handlers.values():
            h.close()
