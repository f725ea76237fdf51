"""common.aio.cancel_and_wait: stopping a task never eats the caller's own cancellation."""

from __future__ import annotations

import asyncio

import pytest

from common.aio import cancel_and_wait


async def slow_to_stop() -> None:
    """A task whose cleanup after its cancellation takes a moment (a stream's last send)."""
    try:
        await asyncio.sleep(30)
    except asyncio.CancelledError:
        await asyncio.sleep(0.05)
        raise


def test_cancel_and_wait_stops_the_task_and_returns() -> None:
    async def main() -> bool:
        task = asyncio.create_task(asyncio.sleep(30))
        await asyncio.sleep(0)
        await cancel_and_wait(task)
        return task.cancelled()

    assert asyncio.run(asyncio.wait_for(main(), 5))


def test_a_cancellation_of_the_caller_during_the_wait_is_not_lost() -> None:
    """The Ctrl-C case: the caller is cancelled while it waits for the stopped task (which
    takes a moment to finish); it must end cancelled, not go on."""
    went_on = []

    async def caller() -> None:
        task = asyncio.create_task(slow_to_stop())
        await asyncio.sleep(0)
        await cancel_and_wait(task)
        went_on.append(True)  # must not be reached
        await asyncio.sleep(30)

    async def main() -> None:
        c = asyncio.create_task(caller())
        await asyncio.sleep(0.01)  # caller is inside cancel_and_wait now
        c.cancel()
        with pytest.raises(asyncio.CancelledError):
            await c

    asyncio.run(asyncio.wait_for(main(), 5))
    assert went_on == []


def test_the_old_pattern_loses_it() -> None:
    """What cancel_and_wait replaces: suppress(CancelledError) around the wait."""
    import contextlib

    went_on = []

    async def caller() -> None:
        task = asyncio.create_task(slow_to_stop())
        await asyncio.sleep(0)
        task.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await task
        went_on.append(True)

    async def main() -> None:
        c = asyncio.create_task(caller())
        await asyncio.sleep(0.01)
        c.cancel()
        with contextlib.suppress(asyncio.CancelledError):
            await c

    asyncio.run(asyncio.wait_for(main(), 5))
    assert went_on == [True]
