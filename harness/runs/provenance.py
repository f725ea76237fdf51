"""Where a run came from and who runs it: the source tree's git revision, the versions of the
libraries that shape its numbers, and the process that owns a running run (pid, start time and
boot id from Linux ``/proc``, so a stale owner is told from a live one)."""

from __future__ import annotations

import os
import socket
import subprocess
from importlib import metadata
from pathlib import Path
from typing import Any


def git_revision() -> str | None:
    """The source tree's git revision (with ``-dirty``), or None outside a checkout."""
    try:
        root = Path(__file__).resolve().parents[2]
        rev = subprocess.run(
            ["git", "-C", str(root), "describe", "--always", "--dirty"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        )
        return rev.stdout.strip() or None
    except (OSError, subprocess.SubprocessError):
        return None


def versions() -> dict[str, str]:
    """Versions of evade and the packages that change results."""
    out = {}
    for pkg in ("evade", "numpy", "numba", "jsbsim", "mavsdk", "pymavlink"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "absent"
    return out


def _boot_id() -> str | None:
    """This boot's id (Linux), or None."""
    try:
        return Path("/proc/sys/kernel/random/boot_id").read_text().strip() or None
    except OSError:
        return None


def _proc_stat(pid: int) -> tuple[str, int] | None:
    """A process's state letter and start time in clock ticks since boot (``/proc/<pid>/stat``
    fields 3 and 22), or None where there is no such file (not Linux, hidden, gone)."""
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    try:  # the command name (field 2) may hold spaces and parentheses: split after the last ')'
        rest = stat[stat.rindex(")") + 2 :].split()
        return rest[0], int(rest[19])
    except (ValueError, IndexError):
        return None


def _start_time(pid: int) -> int | None:
    """A process's start time in clock ticks since boot, or None where unknown."""
    st = _proc_stat(pid)
    return st[1] if st else None


def process_owner() -> dict[str, Any]:
    """Who owns a run started by this process: pid, host, boot id, start time."""
    pid = os.getpid()
    return {"pid": pid, "host": socket.gethostname(), "boot_id": _boot_id(),
            "start": _start_time(pid)}


def owner_alive(owner: dict[str, Any] | None) -> bool | None:
    """Whether the process recorded in ``owner`` still runs: True, False, or None when this
    machine cannot tell (no owner recorded, another host)."""
    if not owner or not isinstance(owner.get("pid"), int):
        return None
    if owner.get("host") != socket.gethostname():
        return None
    boot = _boot_id()
    if owner.get("boot_id") and boot and owner["boot_id"] != boot:
        return False  # the machine rebooted since
    pid = owner["pid"]
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        pass  # exists, another user's
    except OSError:
        return None
    st = _proc_stat(pid)
    if st is None:
        return True  # it exists (os.kill says so); nothing more to tell
    state, start = st
    if state in ("Z", "X"):
        return False  # dead, not yet reaped by its parent
    # a different start time: the pid was reused by another process
    return owner.get("start") is None or start == owner["start"]
