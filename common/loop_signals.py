"""Signal handlers for an asyncio program whose loop is woken by other threads all the time.

``loop.add_signal_handler`` delivers a signal through the loop's self-pipe: the C-level handler
writes the signal number into it and the loop dispatches what it reads. ``call_soon_threadsafe``
writes a wake-up byte into the *same* pipe, and MAVSDK's threads call it for every telemetry
message. While the loop is busy for a moment (a loaded machine, a long callback), the pipe
fills; the signal's byte is then dropped ("Exception ignored when trying to write to the signal
wakeup fd: BlockingIOError") and the signal with it: Ctrl-C or SIGTERM did nothing, and the
vehicles were never told to hold.

:func:`on_signals` installs Python-level handlers instead (``signal.signal``). Python runs them
in the main thread at the next bytecode boundary whatever the pipe holds; each schedules its
callback with ``call_soon_threadsafe``, which queues the callback even when its own wake-up byte
is dropped. Nothing is lost, only the wake-up may wait for the loop's next event.
"""

from __future__ import annotations

import asyncio
import signal
from collections.abc import Callable, Mapping
from typing import Any


def on_signals(
    loop: asyncio.AbstractEventLoop, handlers: Mapping[int, Callable[[], None]]
) -> Callable[[], None]:
    """Run ``handlers[sig]()`` on ``loop`` each time signal ``sig`` arrives.

    Must be called from the main thread (``signal.signal``'s rule), the loop's thread.

    Returns:
        A function that puts the previous handlers back.
    """
    previous: dict[int, Any] = {}

    def handler_for(callback: Callable[[], None]) -> Callable[[int, Any], None]:
        def handler(signum: int, frame: Any) -> None:
            loop.call_soon_threadsafe(callback)

        return handler

    for sig, callback in handlers.items():
        previous[sig] = signal.signal(sig, handler_for(callback))

    def restore() -> None:
        for sig, old in previous.items():
            signal.signal(sig, old)

    return restore
