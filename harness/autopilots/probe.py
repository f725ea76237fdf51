"""Talking to a booting PX4 SITL instance with pymavlink before MAVSDK does: a GCS heartbeat at
1 Hz (PX4 refuses to arm without a GCS), PARAM_SET / PARAM_VALUE with PX4's byte-wise ints
(PX4 v1.16.0 ``src/modules/mavlink/mavlink_parameters.cpp``), the firmware version string
(``src/lib/version/version.h``) and the failure lines of PX4's log."""

from __future__ import annotations

import contextlib
import re
import socket
import struct
import threading
import time
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from harness.autopilots.sitl import Px4Instance

_FW_TYPES = {0: "dev", 64: "alpha", 128: "beta", 192: "rc"}  # version.h FIRMWARE_TYPE, 255 release
_FAIL_RE = re.compile(r"Preflight Fail|Arming denied|unknown param|param types mismatch")
POLL = 0.05  # s between polls of logs and sockets
PARAM_WAIT_S = (1.0, 1.0, 2.0, 2.0, 4.0)  # wall s for PX4's echo of each PARAM_SET, then the last
RCVBUF_BYTES = 4 << 20  # the probe socket's receive buffer asked (the kernel caps it: rmem_max)


class Px4SitlError(RuntimeError):
    """PX4 SITL could not be started or driven; the message says which instance and why."""


class Px4ParamError(Px4SitlError):
    """A parameter PX4 does not know, or one it did not take."""


class CancelledError(Exception):
    """The start was cancelled (another instance failed, or stop was called)."""


def version_string(flight_sw_version: int) -> str:
    """``v<major>.<minor>.<patch>`` from PX4's 0xAABBCCTT, with ``-rc`` etc. unless a release."""
    v = flight_sw_version
    s = f"v{(v >> 24) & 0xFF}.{(v >> 16) & 0xFF}.{(v >> 8) & 0xFF}"
    typ = v & 0xFF
    return s if typ == 0xFF else f"{s}-{_FW_TYPES.get(typ, f'type{typ}')}"


def encode_param(value: float | int, is_int: bool) -> float:
    """PARAM_SET's float field: int32 bytes as they are (PX4 is byte-wise), else the float."""
    if is_int:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(param_value: float, param_type: int) -> float | int:
    raw = struct.pack("<f", param_value)
    return struct.unpack("<i", raw)[0] if param_type == 6 else struct.unpack("<f", raw)[0]


def f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", float(x)))[0]


def log_lines(path: Path) -> list[str]:
    try:
        return path.read_text(errors="replace").splitlines()
    except OSError:
        return []


def failure_lines(path: Path, extra: Sequence[str] = (), n: int = 4) -> list[str]:
    """The last ``n`` distinct 'Preflight Fail' / 'Arming denied' / param errors of a log."""
    seen: list[str] = []
    for ln in [*log_lines(path), *extra]:
        if _FAIL_RE.search(ln):
            ln = re.sub(r"\x1b\[[0-9;]*m", "", ln).strip()
            if ln in seen:
                seen.remove(ln)
            seen.append(ln)
    return seen[-n:]


def frame_msgid(frame: bytes) -> int | None:
    """The message id in a MAVLink 1/2 frame's header (None: too short or no magic)."""
    if len(frame) >= 10 and frame[0] == 0xFD:
        return frame[7] | frame[8] << 8 | frame[9] << 16
    if len(frame) >= 6 and frame[0] == 0xFE:
        return frame[5]
    return None


def keep_frames(data: bytes, wanted: frozenset[int]) -> bytes:
    """The frames of ``data`` (one datagram) whose message id is in ``wanted``, in order; a
    frame whose id cannot be read is kept (pymavlink judges it)."""
    from groundstation.trust import split_frames

    return b"".join(
        fr for fr in split_frames(data) if (mid := frame_msgid(fr)) is None or mid in wanted
    )


def peer_known(conn: Any) -> bool:
    """Whether a pymavlink ``udpin`` link has heard its peer (so it has somewhere to send)."""
    return bool(getattr(conn, "clients", None) or getattr(conn, "last_address", None))


class Probe:
    """A pymavlink link on 127.0.0.1:14540+i sending a GCS heartbeat at 1 Hz while it waits."""

    def __init__(self, inst: Px4Instance, cancel: threading.Event) -> None:
        from pymavlink import mavutil
        from pymavlink.dialects.v20 import common

        self.mavutil = mavutil
        self._ids = common
        self.inst = inst
        self.cancel = cancel
        self.statustext: list[str] = []
        try:
            self.conn = mavutil.mavlink_connection(
                f"udpin:127.0.0.1:{inst.api_port}",
                source_system=255,
                source_component=190,
                dialect="common",
            )
        except OSError as exc:
            raise Px4SitlError(f"cannot bind udp 127.0.0.1:{inst.api_port}: {exc}") from exc
        self.m = self.conn.mav
        # PX4 at a high K floods this link while it boots; a wait the host delayed must find
        # PX4's answer still queued, not dropped by a full buffer (the default is ~200 KB).
        with contextlib.suppress(OSError, AttributeError):
            self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RCVBUF_BYTES)
        self._next_hb = 0.0
        # Only the frames a wait asks for are parsed: at K = 20 a booting PX4 streams thousands
        # of frames a wall second on this link (ATTITUDE at 100 Hz of autopilot time, …), and
        # pymavlink parsing each of them, for two instances in one process beside the booting
        # PX4s, fell seconds behind: a PARAM_VALUE echo came after its 1 s wait, five times.
        self._want: frozenset[int] = frozenset()
        self._raw_recv = self.conn.recv
        self.conn.recv = self._recv_wanted

    def _recv_wanted(self, n: int | None = None) -> bytes:
        data = self._raw_recv(n)
        return keep_frames(data, self._want) if data else data

    def close(self) -> None:
        with contextlib.suppress(Exception):
            self.conn.close()

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now >= self._next_hb and peer_known(self.conn):
            self._next_hb = now + 1.0
            self.m.heartbeat_send(6, 8, 0, 0, 4)  # MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, ACTIVE

    def recv(self, types: Sequence[str], deadline: float) -> Any | None:
        """The next message of ``types`` from PX4 (sysid i+1) before ``deadline``, or None
        (frames of other messages are dropped unparsed, STATUSTEXT is kept for the log)."""
        self._want = frozenset(
            getattr(self._ids, f"MAVLINK_MSG_ID_{t}") for t in (*types, "STATUSTEXT")
        )
        while time.monotonic() < deadline:
            if self.cancel.is_set():
                raise CancelledError
            if self.inst.proc is not None and self.inst.proc.poll() is not None:
                raise Px4SitlError(f"px4 exited with code {self.inst.proc.returncode}")
            self._heartbeat()
            msg = self.conn.recv_match(blocking=True, timeout=POLL)
            if msg is None:
                continue
            self._heartbeat()  # first packet: PX4's address is known now
            if msg.get_srcSystem() != self.inst.sysid:
                continue
            t = msg.get_type()
            if t == "STATUSTEXT":
                self.statustext.append(f"STATUSTEXT: {msg.text}")
            if t in types:
                return msg
        return None


def param_value(probe: Probe, name: str, until: float) -> Any | None:
    """The next PARAM_VALUE of ``name`` from PX4 before ``until`` (monotonic s), or None."""
    while True:
        msg = probe.recv(["PARAM_VALUE"], until)
        if msg is None or msg.param_id.rstrip("\x00") == name:
            return msg


def set_param(probe: Probe, name: str, value: float | int, is_int: bool, deadline: float) -> None:
    """PARAM_SET ``name`` until PX4's PARAM_VALUE echoes ``value``, as a ground station does
    (PX4 answers every PARAM_SET with the value it holds: ``MavlinkParametersManager``,
    src/modules/mavlink/mavlink_parameters.cpp). The waits for the echo grow (``PARAM_WAIT_S``)
    and the tries go on until ``deadline`` (monotonic s, the start attempt's): on a host whose
    cores are busy a booting PX4 at a high K answers late, not never. Raises Px4SitlError when
    no echo came (the start attempt is retried), Px4ParamError when PX4 refused the value."""
    ptype = 6 if is_int else 9  # MAV_PARAM_TYPE_INT32 / REAL32
    want: float | int = int(value) if is_int else f32(value)
    got: float | int | None = None
    pid = name.encode()
    tries = 0
    while True:
        wait_s = PARAM_WAIT_S[min(tries, len(PARAM_WAIT_S) - 1)]
        tries += 1
        probe.m.param_set_send(probe.inst.sysid, 1, pid, encode_param(value, is_int), ptype)
        msg = param_value(probe, name, min(deadline, time.monotonic() + wait_s))
        if msg is not None:
            got = decode_param(msg.param_value, msg.param_type)
            if got == want:
                return
        fails = [ln for ln in failure_lines(probe.inst.log_path) if name in ln]
        if fails:
            raise Px4ParamError(f"PARAM_SET {name}={value}: {fails[-1]}")
        if got is not None and tries >= len(PARAM_WAIT_S):
            break  # PX4 answered, with another value, every time
        if time.monotonic() >= deadline:
            break
    if got is None:  # a timeout, not PX4's answer (a loaded machine): the attempt is retried
        raise Px4SitlError(f"PARAM_SET {name}={value}: no PARAM_VALUE echo in {tries} tries")
    raise Px4ParamError(f"PARAM_SET {name}={value}: PX4 echoed {got}")
