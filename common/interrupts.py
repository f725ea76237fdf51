"""Interrupts that arrive while compiled code takes its arguments wait until the call returns.

numba's entry to a compiled function unboxes a NumPy ``Generator`` argument by calling Python
from C (its bit generator's ``ctypes`` interface, ``ctypes.cast`` per function pointer). A
Python signal handler runs at the first bytecode after a signal, so it can run inside those
calls; one that raises there (``KeyboardInterrupt``, evade's SIGTERM as
:class:`harness.cli.commands.common.Terminated`) returns an error into numba's C unboxing, and
the process dies of SIGSEGV. CI saw it twice in ``tests/test_resume.py``'s SIGTERM case:
faulthandler's stack ended in the call of ``harness.inprocess.fastloop.run_batch``.

So the handlers evade installs call :func:`raise_or_defer`, and the code that calls compiled
functions with Generators holds interrupts around the call (:func:`hold` / :func:`release`):
an interrupt inside is kept and raised by :func:`release` once the call has returned. Only the
first interrupt held is kept. Main thread only (Python runs signal handlers there).
"""

from __future__ import annotations

_depth = 0
_pending: type[BaseException] | None = None


def hold() -> None:
    """Interrupts wait from now until the matching :func:`release`."""
    global _depth
    _depth += 1


def release() -> None:
    """End a :func:`hold`; the outermost one raises an interrupt that arrived meanwhile."""
    global _depth, _pending
    _depth -= 1
    if _depth == 0 and _pending is not None:
        exc, _pending = _pending, None
        raise exc()


def held() -> bool:
    """True between a :func:`hold` and its :func:`release`."""
    return _depth > 0


def raise_or_defer(exc: type[BaseException]) -> None:
    """For a signal handler: raise ``exc`` now, or at the :func:`release` if interrupts are
    held (the first one kept)."""
    global _pending
    if _depth > 0:
        if _pending is None:
            _pending = exc
        return
    raise exc()


def on_sigint(signum: int, frame: object) -> None:
    """SIGINT as Python's own handler (``KeyboardInterrupt``), held while interrupts are."""
    raise_or_defer(KeyboardInterrupt)
