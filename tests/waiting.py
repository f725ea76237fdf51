"""Waiting for an event, bounded: the only way a test here waits.

A test never sleeps a fixed time and then asserts that something did (or did not) happen: on a
machine whose cores are busy with other work a fixed sleep is either too short (the event has
not happened yet) or proves nothing. It waits for the event with a generous wall-clock bound and
fails, saying what it waited for, when the bound runs out.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import TypeVar

T = TypeVar("T")


def wait_for(predicate: Callable[[], T], timeout: float, what: str = "the event",
             interval: float = 0.01) -> T:  # fmt: skip
    """Poll ``predicate`` every ``interval`` wall s until it returns a true value, and return
    that; :class:`AssertionError` naming ``what`` after ``timeout`` wall seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise AssertionError(f"{what}: not seen within {timeout:g} wall s")
        time.sleep(interval)
