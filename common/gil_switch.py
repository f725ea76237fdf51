"""The ground station's GIL switch interval: how long a thread that wants the GIL waits
before it asks the holder to let go (``sys.setswitchinterval``, wall s; Python's default 5 ms).

MAVSDK (mavsdk 4.x's ctypes binding) calls every subscription callback from a native thread
of its own, one per ``Mavsdk`` instance (one per vehicle link), and each call must take the GIL.
With the default interval, each such call can wait up to 5 wall ms behind the event loop or
the other link's thread, so MAVSDK's thread serves only a few hundred updates a wall second.
MAVSDK holds at most 100 callbacks queued (``MavsdkImpl::call_user_callback_located``); past
that it drops them ("Dropping subscription callbacks … a subscriber is not keeping up"). On
real PX4 SIH at K = 20 asked, with both cores busy, that was more updates dropped than
delivered, and each lost position made the picture older: episodes aborted as stale near a
boundary (groundstation/freshness.py). A shorter interval hands the GIL over sooner; the
measurement is in docs/px4_sitl.md ("Speed at saturation: the ground station first").
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterator

__all__ = ["switch_interval"]


@contextlib.contextmanager
def switch_interval(ms: float | None) -> Iterator[None]:
    """``sys.setswitchinterval(ms / 1000)`` for the block (``ms``: wall ms, > 0), the
    previous interval restored after; None leaves it as it is."""
    if ms is None:
        yield
        return
    if not ms > 0:
        raise ValueError(f"a GIL switch interval is > 0 ms, not {ms!r}")
    before = sys.getswitchinterval()
    sys.setswitchinterval(ms / 1e3)
    try:
        yield
    finally:
        sys.setswitchinterval(before)
