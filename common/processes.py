"""The one way evade starts and stops child processes: PX4 SITL instances, the HIL simulator, the
emulated PX4s, the link router, fuzz targets and the Ray nodes of a local cluster.

Every child gets its own process group (so a stop reaches PX4's ``px4-*`` clients too) and
``prctl(PR_SET_PDEATHSIG, SIGTERM)`` on Linux, so a killed parent leaves no child behind.
:func:`terminate` stops a group: SIGTERM, ``grace`` wall seconds, SIGKILL, reap.

Long-lived owners (a :class:`~harness.autopilots.sitl.Px4Sitl`, an emulator) register with
:data:`REGISTRY`; the command line (never library code) calls :func:`install_cleanup` once, which
stops what is registered at exit and on SIGTERM/SIGHUP. PDEATHSIG fires when the *thread* that
started the child ends: start children from a thread that outlives them (normally the main one).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import faulthandler
import os
import signal
import subprocess
import threading
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any, Protocol

from common.cpu_pinning import pin_to

_PR_SET_PDEATHSIG = 1
try:
    _prctl: Callable[..., int] | None = ctypes.CDLL(None, use_errno=True).prctl
except (OSError, AttributeError):  # not Linux
    _prctl = None


def child_preexec(parent_pid: int, core: int | None = None, nice: int = 0) -> Callable[[], None]:
    """preexec_fn: SIGTERM when the parent dies; exit if it already has (fork → prctl race);
    with ``core``, the child (and every thread it starts) on that core only; with ``nice`` > 0,
    that much lower a CPU priority. Takes no lock (prctl, sched_setaffinity and nice only), so
    it is safe in a threaded parent."""

    def setup() -> None:
        if _prctl is not None:
            _prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)
        if core is not None:
            pin_to(core)  # not allowed here: the scheduler's choice, as without it
        if nice > 0:
            with contextlib.suppress(OSError):
                os.nice(nice)
        if os.getppid() != parent_pid:
            os._exit(1)

    return setup


def spawn(
    argv: Sequence[str],
    *,
    cwd: Path | str | None = None,
    env: Mapping[str, str] | None = None,
    log: Path | None = None,
    stdout: int | IO[Any] | None = None,
    text: bool = False,
    pdeathsig: bool = True,
    stdin: int | IO[Any] | None = subprocess.DEVNULL,
    stderr: int | IO[Any] | None = subprocess.STDOUT,
    core: int | None = None,
    nice: int = 0,
) -> subprocess.Popen[Any]:
    """Start ``argv`` in its own process group, with PDEATHSIG unless ``pdeathsig`` is False (for
    a child that watches its parent itself, e.g. the emulator's ``EVADE_PARENT_PID`` or the link
    router's stdin, and may be started from a short-lived thread). Output: appended to ``log``
    (stdout and stderr) if given, else to ``stdout`` (e.g. ``subprocess.PIPE``, ``DEVNULL``) with
    stderr merged into it unless ``stderr`` says otherwise; stdin is /dev/null unless ``stdin``
    says otherwise (the link router's is a pipe). ``core``: the child runs on that core only
    (:mod:`common.cpu_pinning`; needs ``pdeathsig``'s preexec); ``nice``: its CPU priority
    that much lower (the same preexec)."""
    kwargs: dict[str, Any] = {
        "cwd": cwd,
        "env": dict(env) if env is not None else None,
        "stdin": stdin,
        "stderr": subprocess.STDOUT if log is not None else stderr,
        "start_new_session": True,
        "preexec_fn": child_preexec(os.getpid(), core, nice) if pdeathsig else None,
        "text": text,
    }
    if log is None:
        return subprocess.Popen(list(argv), stdout=stdout, **kwargs)
    log.parent.mkdir(parents=True, exist_ok=True)
    with log.open("ab") as out:
        return subprocess.Popen(list(argv), stdout=out, **kwargs)


def terminate(proc: subprocess.Popen[Any] | None, grace: float = 5.0) -> int | None:
    """SIGTERM the process group of ``proc``, wait ``grace`` wall s, then SIGKILL what is left of
    the group (it may outlive its leader) and reap. The leader's exit code, None if no process."""
    if proc is None:
        return None
    terminate_all([proc], grace)
    return proc.returncode


def terminate_all(procs: Sequence[subprocess.Popen[Any]], grace: float = 5.0) -> None:
    """:func:`terminate` for several children at once: SIGTERM every group (last started first),
    wait up to ``grace`` wall s for each, then SIGKILL every group and reap."""
    live = [p for p in reversed(procs) if p.poll() is None]
    for p in live:
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGTERM)
    for p in live:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(grace)
    for p in reversed(procs):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.pid, signal.SIGKILL)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(grace)


class Stoppable(Protocol):
    """An owner of children that :data:`REGISTRY` can stop."""

    def stop(self) -> None:
        """Stop every child it owns (idempotent)."""


class ProcessRegistry:
    """The live owners of children, stopped at exit or on SIGTERM/SIGHUP once
    :func:`install_cleanup` has run."""

    def __init__(self) -> None:
        self._live: list[Stoppable] = []
        self._lock = threading.Lock()

    def add(self, owner: Stoppable) -> None:
        """Register ``owner`` (once)."""
        with self._lock:
            if not any(o is owner for o in self._live):
                self._live.append(owner)

    def discard(self, owner: Stoppable) -> None:
        """Forget ``owner`` (it stopped)."""
        with self._lock:
            self._live = [o for o in self._live if o is not owner]

    def stop_all(self) -> None:
        """Stop every registered owner, newest first; errors are swallowed (cleanup path)."""
        with self._lock:
            live = list(reversed(self._live))
        for owner in live:
            with contextlib.suppress(Exception):
                owner.stop()


REGISTRY = ProcessRegistry()
_installed = False


def _on_signal(signum: int, _frame: Any) -> None:
    REGISTRY.stop_all()
    signal.signal(signum, signal.SIG_DFL)
    os.kill(os.getpid(), signum)


def install_cleanup() -> None:
    """For a program's entry point: stop :data:`REGISTRY` at exit, and on SIGTERM/SIGHUP where
    no handler is set (main thread only). Idempotent."""
    global _installed
    if _installed:
        return
    _installed = True
    atexit.register(REGISTRY.stop_all)
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGTERM, signal.SIGHUP):
            if signal.getsignal(sig) == signal.SIG_DFL:
                signal.signal(sig, _on_signal)


def enable_crash_traces() -> None:
    """For a program's entry point: a crash in compiled code (numba, JSBSim, MAVSDK) prints
    every thread's Python stack on stderr (:mod:`faulthandler`) instead of dying silently.
    Nothing if it is on already (pytest, ``-X faulthandler``) or stderr has no file."""
    if faulthandler.is_enabled():
        return
    with contextlib.suppress(AttributeError, ValueError, OSError):  # io.UnsupportedOperation
        faulthandler.enable(all_threads=True)
