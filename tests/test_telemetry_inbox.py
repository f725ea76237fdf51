"""groundstation/telemetry_inbox.py: updates from another thread run on the loop, in order, one
wake-up per burst; none lost when the putter races the drain."""

from __future__ import annotations

import asyncio
import threading

from groundstation.telemetry_inbox import TelemetryInbox


def test_a_burst_from_another_thread_runs_in_order_with_one_wakeup() -> None:
    async def main() -> tuple[list[tuple[str, int]], TelemetryInbox]:
        seen: list[tuple[str, int]] = []
        done = asyncio.get_running_loop().create_future()

        def run(stream: str, handler, data: int) -> None:
            handler(data)
            seen.append((stream, data))
            if data == 99 and not done.done():
                done.set_result(None)

        inbox = TelemetryInbox(run)
        inbox.bind(asyncio.get_running_loop())
        puts = [(("attitude", "position")[i % 2], i) for i in range(100)]
        handled: list[int] = []
        t = threading.Thread(target=lambda: [inbox.put(s, handled.append, i) for s, i in puts])
        t.start()
        t.join()  # the loop is blocked here: all 100 arrive before it can drain
        await asyncio.wait_for(done, 10.0)
        assert handled == list(range(100))
        return seen, inbox

    seen, inbox = asyncio.run(main())
    assert seen == [(("attitude", "position")[i % 2], i) for i in range(100)]
    assert inbox.updates == 100
    assert inbox.wakeups == 1  # call_soon_threadsafe per update would have woken it 100 times


def test_no_update_is_lost_while_a_thread_puts_during_drains() -> None:
    n = 20_000

    async def main() -> TelemetryInbox:
        got: list[int] = []
        done = asyncio.get_running_loop().create_future()

        def run(stream: str, handler, data: int) -> None:
            got.append(data)
            if len(got) == n and not done.done():
                done.set_result(None)

        inbox = TelemetryInbox(run)
        inbox.bind(asyncio.get_running_loop())
        t = threading.Thread(target=lambda: [inbox.put("attitude", None, i) for i in range(n)])
        t.start()
        while t.is_alive():  # let the loop drain while the thread is still putting
            await asyncio.sleep(0)
        await asyncio.wait_for(done, 30.0)
        t.join()
        assert got == list(range(n))
        return inbox

    inbox = asyncio.run(main())
    assert inbox.updates == n
    assert 1 <= inbox.wakeups <= n


def test_a_waiter_woken_in_a_burst_sees_every_sample_it_waits_for() -> None:
    """A burst of f's ATTITUDE samples in one drain: a task waiting sample by sample (as
    LinkWatch._until does) runs after each one, never after the burst's last only."""
    from common.geodesy import GeoOrigin
    from groundstation.telemetry_picture import TelemetryPicture

    class Att:
        def __init__(self, t_s: float) -> None:
            self.timestamp_us, self.yaw_deg = int(t_s * 1e6), 0.0

    async def main() -> tuple[list[float], TelemetryInbox]:
        picture = TelemetryPicture(GeoOrigin(), where=lambda: "f")
        inbox = TelemetryInbox(lambda stream, handler, data: handler(data))
        inbox.bind(asyncio.get_running_loop())
        picture.on_woken = inbox.yield_now
        seen: list[float] = []

        async def watcher() -> None:
            last = None
            while len(seen) < 50:
                await picture.wait_for(lambda last=last: picture.tel.time != last)
                last = picture.tel.time
                seen.append(last)

        task = asyncio.create_task(watcher())
        await asyncio.sleep(0)  # the watcher waits for the first sample
        samples = [Att(0.1 * i) for i in range(1, 51)]
        t = threading.Thread(
            target=lambda: [inbox.put("attitude_euler", picture.on_attitude, a) for a in samples]
        )
        t.start()
        t.join()  # all fifty queued before the loop runs: one burst
        await asyncio.wait_for(task, 10.0)
        return seen, inbox

    seen, inbox = asyncio.run(main())
    assert seen == [int(0.1 * i * 1e6) * 1e-6 for i in range(1, 51)]
    assert inbox.yields >= 49  # the drain stepped aside after each sample that woke it


def test_a_waiter_future_resolves_on_the_next_sample_and_a_cancelled_one_is_dropped() -> None:
    """TelemetryPicture.waiter (LinkWatch._next_sample waits on f's and the enemies' at once)."""
    from common.geodesy import GeoOrigin
    from groundstation.telemetry_picture import TelemetryPicture

    class Att:
        def __init__(self, t_s: float) -> None:
            self.timestamp_us, self.yaw_deg = int(t_s * 1e6), 0.0

    async def main() -> None:
        p = TelemetryPicture(GeoOrigin(), where=lambda: "e")
        now = p.waiter(lambda: True)
        assert now.done()  # holds already
        nxt = p.waiter(lambda: p.tel.time is not None)
        gone = p.waiter(lambda: p.tel.time is not None)
        gone.cancel()
        assert not nxt.done()
        p.on_attitude(Att(1.0))
        assert nxt.done() and not p._waiters  # resolved; the cancelled one dropped

    asyncio.run(main())
