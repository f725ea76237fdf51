"""asyncio helpers shared by the ground station and the emulator."""

from __future__ import annotations

import asyncio


async def cancel_and_wait(task: asyncio.Task) -> None:
    """Cancel ``task`` and wait until it has finished, without eating the caller's own
    cancellation.

    ``task.cancel(); with suppress(CancelledError): await task`` also swallows a cancellation
    of the *waiting* task that lands during the wait — a Ctrl-C (asyncio.run cancels the main
    task once) that arrives while a stream is being stopped is then lost and the run goes on.
    Here the task's own CancelledError is absorbed, and re-raised only when the caller itself
    is being cancelled (``Task.cancelling()``, Python 3.11). Any other exception of ``task``
    propagates.
    """
    task.cancel()
    try:
        await task
    except asyncio.CancelledError:
        current = asyncio.current_task()
        if current is not None and current.cancelling():
            raise
