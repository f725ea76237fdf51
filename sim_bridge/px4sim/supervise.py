"""Supervision of the HIL simulator's instance threads: one instance's error never stops the others.

:func:`serve <sim_bridge.px4sim.server.serve>` runs each instance's ``run(stop)`` in a thread
through :func:`run_supervised`. An exception in an instance (a bug, a model error no session
guard caught) is logged with its traceback and recorded in ``errors``; that instance then serves
again after ``backoff_s`` (its PX4 reconnects as after a simulator restart) while every other
instance keeps running undisturbed. After ``max_failures`` errors the instance is given up (logged
at CRITICAL) and the others still run. ``serve`` re-raises the first recorded error when it ends,
so the process exits non-zero and nothing failed silently. ``KeyboardInterrupt``/``SystemExit``
inside an instance stop everything, as before.
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable

log = logging.getLogger("sim_bridge.px4sim")

MAX_FAILURES = 5
"""Errors of one instance after which it is given up (the others go on)."""
BACKOFF_S = 1.0
"""Wall seconds between an instance's error and its restart."""


def run_supervised(
    name: str,
    target: Callable[[threading.Event], None],
    stop: threading.Event,
    errors: list[BaseException],
    *,
    max_failures: int = MAX_FAILURES,
    backoff_s: float = BACKOFF_S,
) -> int:
    """Run ``target(stop)`` until it returns or ``stop`` is set, restarting it after an error.

    Args:
        name: the instance's name for the log ("instance 0").
        target: the instance's serve loop; returns when ``stop`` is set.
        stop: the shared stop event (set here only for KeyboardInterrupt/SystemExit).
        errors: every error is appended (the caller re-raises the first at the end).
        max_failures: errors after which the instance is given up.
        backoff_s: wall seconds to wait before a restart.

    Returns:
        The number of errors the instance had.
    """
    failures = 0
    while not stop.is_set():
        try:
            target(stop)
            return failures
        except Exception as exc:
            failures += 1
            errors.append(exc)
            if failures >= max_failures:
                log.critical(
                    "%s failed %d times, given up (the other instances go on): %s",
                    name,
                    failures,
                    exc,
                    exc_info=exc,
                )
                return failures
            log.error(
                "%s failed (%d of %d), restarting in %.1f s (the other instances go on): %s",
                name,
                failures,
                max_failures,
                backoff_s,
                exc,
                exc_info=exc,
            )
            stop.wait(backoff_s)
        except BaseException as exc:  # KeyboardInterrupt, SystemExit: stop everything
            errors.append(exc)
            stop.set()
            return failures + 1
    return failures
