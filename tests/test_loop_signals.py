"""A signal reaches an asyncio program even while other threads flood its loop with wake-ups
(common/loop_signals.py): the way SIGTERM and Ctrl-C were lost under load (issue 26's finding)."""

from __future__ import annotations

import asyncio
import os
import signal
import threading
import time

import pytest

from common.loop_signals import on_signals

FLOOD = 20_000
"""call_soon_threadsafe wake-ups sent while the loop is blocked: far more than a Unix socket
pair holds of one-byte writes (about 280 on Linux: each costs a whole buffer's overhead)."""


def _flood_then_signal(use_on_signals: bool) -> tuple[bool, bool]:
    """Block the loop, fill its self-pipe with wake-ups from a thread, send SIGUSR1 to this
    process while the pipe is full, unblock. Returns (the pipe was full, the handler ran)."""
    loop = asyncio.new_event_loop()
    got = threading.Event()
    full = threading.Event()
    flooded = threading.Event()

    def flood() -> None:
        for _ in range(FLOOD):
            loop.call_soon_threadsafe(lambda: None)
        try:  # is the pipe full now? (asyncio's own write drops the byte silently)
            loop._csock.send(b"\0")  # type: ignore[attr-defined]
        except BlockingIOError:
            full.set()
        os.kill(os.getpid(), signal.SIGUSR1)
        flooded.set()

    def block() -> None:  # the loop is busy: nobody reads the self-pipe meanwhile
        threading.Thread(target=flood, daemon=True).start()
        deadline = time.monotonic() + 60.0
        while not flooded.is_set() and time.monotonic() < deadline:
            time.sleep(0.01)

    async def main() -> None:
        restore = None
        if use_on_signals:
            restore = on_signals(loop, {signal.SIGUSR1: got.set})
        else:
            loop.add_signal_handler(signal.SIGUSR1, got.set)
        try:
            loop.call_soon(block)
            deadline = loop.time() + 120.0  # bounded: a lost signal ends the wait here
            while not got.is_set() and loop.time() < deadline:
                await asyncio.sleep(0.01)
        finally:
            if restore is not None:
                restore()
            else:
                loop.remove_signal_handler(signal.SIGUSR1)

    previous = signal.getsignal(signal.SIGUSR1)
    try:
        loop.run_until_complete(main())
    finally:
        loop.close()
        signal.signal(signal.SIGUSR1, previous)
    return full.is_set(), got.is_set()


@pytest.mark.skipif(threading.current_thread() is not threading.main_thread(), reason="signals")
def test_a_signal_arrives_while_the_loops_self_pipe_is_full() -> None:
    full, got = _flood_then_signal(use_on_signals=True)
    assert full, "the test did not fill the loop's self-pipe: it shows nothing"
    assert got, "the signal was lost"
