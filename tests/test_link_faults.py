"""The link router's fault model (groundstation/link_faults.py) on a simulated clock.

No sockets, no processes, no sleeping (the fast tier): datagrams are pushed at given wall
times and the engine says what it passes on when. Each fault kind: exact counts and order for
a fixed seed, the same on every run; the bandwidth limit drains N datagrams of B bytes at R
bit/s in N*B*8/R autopilot seconds (1/K of that in wall seconds), in order, and drops beyond
its queue bound as ``overflow``; the configuration survives JSON to the router process.
"""

from __future__ import annotations

import json
import random
from collections.abc import Iterable, Sequence

import pytest

from groundstation.link_faults import (
    REORDER_HOLD_MAX,
    DirectionFaults,
    FaultEngine,
    LinkFaults,
    engines,
    parse_rate,
    stream,
)
from groundstation.link_router import open_route
from groundstation.router_client import RouteSpec


class Scripted(random.Random):
    """A random stream that returns the given numbers (then 0.99: no fault fires)."""

    def __init__(self, values: Iterable[float]) -> None:
        super().__init__(0)
        self.values = iter(values)

    def random(self) -> float:
        return next(self.values, 0.99)


def dgram(i: int, size: int = 8) -> bytes:
    """Datagram number ``i``, ``size`` bytes."""
    return i.to_bytes(4, "big") + bytes(size - 4)


def run(
    engine: FaultEngine[None], times: Sequence[float], size: int = 8, until: float | None = None
) -> list[tuple[float, int]]:
    """Push datagram i at wall s ``times[i]``; every release as (wall s, i), in order, as the
    router gets them (each push, and each :meth:`FaultEngine.next_time` until ``until``)."""
    out: list[tuple[float, int]] = []

    def take(now: float, released: list[tuple[bytes, None]]) -> None:
        out.extend((now, int.from_bytes(d[:4], "big")) for d, _ in released)

    for i, t in enumerate(times):
        while (nxt := engine.next_time()) is not None and nxt < t:  # timers due before it
            take(nxt, engine.release(nxt))
        take(t, engine.push(dgram(i, size), t, None))
    end = until if until is not None else (times[-1] if times else 0.0) + 1e6
    while (nxt := engine.next_time()) is not None and nxt <= end:
        take(nxt, engine.release(nxt))
    return out


def make(seed: int = 7, k: float = 1.0, t0: float = 0.0, **faults: float) -> FaultEngine[None]:
    """The down engine of link "f" with ``faults``, seed ``seed``, speed factor ``k``."""
    return FaultEngine(DirectionFaults(**faults), stream(seed, "f", "down"), t0, k)


def ids(out: list[tuple[float, int]]) -> list[int]:
    """The datagram numbers of :func:`run`'s releases, in order."""
    return [i for _, i in out]


TIMES = [i * 0.01 for i in range(1000)]


def test_loss_1_drops_everything_and_counts_it() -> None:
    e = make(loss=1.0)
    assert run(e, TIMES) == []
    s = e.stats()
    assert s["received"] == s["lost"] == 1000
    assert s["sent"] == s["unsent"] == 0


def test_loss_half_is_reproducible_for_a_seed() -> None:
    a, b, c = make(seed=3, loss=0.5), make(seed=3, loss=0.5), make(seed=4, loss=0.5)
    out_a, out_b, out_c = run(a, TIMES), run(b, TIMES), run(c, TIMES)
    assert out_a == out_b and a.stats() == b.stats()  # the same seed: the same fates
    assert ids(out_a) != ids(out_c)  # another seed: others
    assert 400 < a.stats()["lost"] < 600  # binomial(1000, 0.5): 6 sigma either side
    assert a.stats()["lost"] + a.stats()["sent"] == 1000
    assert ids(out_a) == sorted(ids(out_a))  # loss alone keeps the order
    assert all(t == TIMES[i] for t, i in out_a)  # and delays nothing


def test_delay_shifts_release_times_and_jitter_spreads_them() -> None:
    e = make(delay=0.05)
    out = run(e, TIMES[:100])
    assert ids(out) == list(range(100))
    assert [t for t, _ in out] == pytest.approx([t + 0.05 for t in TIMES[:100]])
    assert e.stats()["delayed"] == 100
    assert make(delay=0.05).push(dgram(0), 0.0, None) == []  # not at once
    j = make(delay=0.02, jitter=0.03)
    out = run(j, TIMES[:500])
    late = sorted(t - TIMES[i] for t, i in out)
    assert len(out) == 500 and late[0] >= 0.02 - 1e-12 and late[-1] <= 0.05 + 1e-12
    assert ids(out) != sorted(ids(out))  # 10 ms apart, 30 ms of jitter: some overtake


def test_next_time_is_the_first_release() -> None:
    e = make(delay=0.5)
    assert e.next_time() is None
    e.push(dgram(0), 1.0, None)
    e.push(dgram(1), 1.2, None)
    assert e.next_time() == pytest.approx(1.5)
    assert e.release(1.49) == []
    assert [d for d, _ in e.release(1.5)] == [dgram(0)]
    assert e.next_time() == pytest.approx(1.7)
    assert e.stats()["unsent"] == 1


def test_dup_doubles() -> None:
    e = make(dup=1.0)
    out = run(e, TIMES[:50])
    assert ids(out) == [i for i in range(50) for _ in (0, 1)]  # each copy right behind
    s = e.stats()
    assert s["duplicated"] == 50 and s["sent"] == 100 and s["received"] == 50


def test_reorder_swaps_with_the_successor() -> None:
    # draws per datagram: loss, dup, reorder, jitter — datagram 1 held (reorder 0.1 < 0.5)
    e = FaultEngine(DirectionFaults(reorder=0.5), Scripted([0.9] * 4 + [0.9, 0.9, 0.1, 0.9]))
    out = run(e, [0.0, 0.01, 0.02, 0.03])
    assert ids(out) == [0, 2, 1, 3]
    assert out[2][0] == pytest.approx(0.02)  # right after its successor
    assert e.stats()["reordered"] == 1 and e.stats()["sent"] == 4


def test_a_held_datagram_goes_after_the_hold_limit_without_successor() -> None:
    e = FaultEngine(DirectionFaults(reorder=0.5), Scripted([0.9, 0.9, 0.1, 0.9]))
    out = run(e, [1.0])
    assert out == [(pytest.approx(1.0 + REORDER_HOLD_MAX), 0)]
    # held and duplicated: the copy at once, the original after the successor
    e = FaultEngine(DirectionFaults(reorder=0.5, dup=0.5), Scripted([0.9, 0.1, 0.1, 0.9]))
    assert ids(run(e, [0.0, 0.01])) == [0, 1, 0]


def test_reorder_seeded_counts_are_reproducible() -> None:
    outs = [run(make(seed=11, reorder=0.1, dup=0.05), TIMES) for _ in range(2)]
    assert outs[0] == outs[1]
    got = ids(outs[0])
    assert sorted(set(got)) == list(range(1000))  # nothing lost
    assert got != sorted(got)


def test_cut_drops_in_the_window_only() -> None:
    e = make(t0=10.0, cut=1.0, cut_at=2.0)  # wall s 12..13 of the router's clock
    out = run(e, [10.0 + i * 0.125 for i in range(40)])  # 1/8 s apart: exact in binary
    cut = set(range(16, 24))  # 12.0 <= t < 13.0
    assert set(ids(out)) == set(range(40)) - cut
    assert e.stats()["cut"] == len(cut)
    p = make(cut=0.5, cut_at=1.0, cut_every=2.0)  # 1..1.5, 3..3.5, 5..5.5 …
    out = run(p, [i * 0.125 for i in range(48)])
    assert p.stats()["cut"] == 12 and len(out) == 36
    assert all(t < 1.0 or (t - 1.0) % 2.0 >= 0.5 for t, _ in out)


@pytest.mark.parametrize("k", [1.0, 5.0, 25.0])
def test_rate_limit_drains_in_autopilot_time_in_order(k: float) -> None:
    n, size, rate = 12, 100, 8000.0  # 1000 B per autopilot s: 0.1 autopilot s a datagram
    e = make(k=k, rate_bps=rate)
    out = run(e, [5.0] * n, size=size)  # all at once
    assert ids(out) == list(range(n))
    tx = size * 8 / rate  # autopilot s
    assert [t for t, _ in out] == pytest.approx([5.0 + (i + 1) * tx / k for i in range(n)])
    assert (out[-1][0] - 5.0) * k == pytest.approx(n * size * 8 / rate)  # N*B*8/R autopilot s
    s = e.stats()
    assert s["queued"] == n - 1 and s["overflow"] == 0 and s["sent"] == n
    assert s["queued_max_bytes"] == n * size


@pytest.mark.parametrize("k", [1.0, 5.0])
def test_rate_limit_overflows_beyond_its_queue(k: float) -> None:
    # 0.1 autopilot s a datagram, a queue of 2 autopilot s: 20 fit, the one in flight included
    e = make(k=k, rate_bps=8000.0, queue_s=2.0)
    out = run(e, [0.0] * 25, size=100)
    assert ids(out) == list(range(20))
    s = e.stats()
    assert s["overflow"] == 5 and s["sent"] == 20 and s["queued_max_bytes"] == 2000
    # once the channel has drained, it takes datagrams again
    e2 = make(k=k, rate_bps=8000.0, queue_s=0.25)
    out = run(e2, [0.0, 0.0, 0.0, 0.3 / k], size=100)
    assert ids(out) == [0, 1, 3] and e2.stats()["overflow"] == 1


def test_rate_limit_below_capacity_queues_nothing() -> None:
    e = make(rate_bps=8000.0)  # 0.1 s a datagram, one every 0.2 s
    out = run(e, [i * 0.2 for i in range(20)], size=100)
    assert [t for t, _ in out] == pytest.approx([i * 0.2 + 0.1 for i in range(20)])
    assert e.stats()["queued"] == 0 and e.stats()["queued_max_bytes"] == 100


def test_a_lost_datagram_still_took_its_channel_time() -> None:
    # datagram 0 lost on the air (after the channel), datagram 1 waits behind it
    e = FaultEngine(DirectionFaults(rate_bps=8000.0, loss=0.5), Scripted([0.1] + [0.9] * 7))
    out = run(e, [0.0, 0.0], size=100)
    assert out == [(pytest.approx(0.2), 1)]
    assert e.stats()["lost"] == 1 and e.stats()["queued"] == 1


def test_rate_then_delay() -> None:
    e = make(rate_bps=8000.0, delay=0.05)
    out = run(e, [0.0, 0.0], size=100)
    assert [t for t, _ in out] == pytest.approx([0.15, 0.25])  # channel, then propagation


def test_every_fault_at_once_is_deterministic() -> None:
    spec = {
        "loss": 0.1,
        "delay": 0.01,
        "jitter": 0.02,
        "dup": 0.05,
        "reorder": 0.05,
        "cut": 0.5,
        "cut_at": 3.0,
        "rate_bps": 57600.0,
    }
    a, b = make(seed=5, k=5.0, **spec), make(seed=5, k=5.0, **spec)
    out_a, out_b = run(a, TIMES, size=60), run(b, TIMES, size=60)
    assert out_a == out_b and a.stats() == b.stats()
    s = a.stats()
    assert s["received"] == 1000
    assert s["sent"] == 1000 - s["lost"] - s["cut"] - s["overflow"] + s["duplicated"]
    assert all(s[k] > 0 for k in ("lost", "cut", "duplicated", "reordered", "delayed"))


def test_engines_are_none_for_a_direction_without_faults() -> None:
    up, down = engines(LinkFaults(down=DirectionFaults(rate_bps=57600.0)), "f", 0.0, 5.0)
    assert up is None and down is not None and down.speed_factor == 5.0
    assert engines(LinkFaults(), "f", 0.0) == (None, None)
    assert not DirectionFaults(queue_s=1.0).active  # a queue without a rate changes nothing
    assert DirectionFaults(rate_bps=1.0).active


def test_streams_are_per_seed_link_and_direction() -> None:
    first = {
        (s, n, d): stream(s, n, d).random() for s in (0, 1) for n in "fe" for d in ("up", "down")
    }
    assert len(set(first.values())) == 8
    assert stream(0, "f", "up").random() == first[(0, "f", "up")]


def test_faults_travel_as_json() -> None:
    up = DirectionFaults(loss=0.2, delay=0.03)
    down = DirectionFaults(rate_bps=57600, queue_s=1.5, cut=2, cut_at=10, cut_every=30)
    lf = LinkFaults(up=up, down=down, seed=42)
    assert LinkFaults.from_dict(json.loads(json.dumps(lf.to_dict()))) == lf
    assert isinstance(lf.down.rate_bps, float) and isinstance(lf.down.cut, float)
    assert lf.describe() == ("up loss=0.2,delay=30ms; down cut=2s@10s/30s,rate=57600bps,queue=1.5s")
    assert LinkFaults().describe() == "none"
    assert LinkFaults.from_dict({"down": {"loss": 0.1}}).up == DirectionFaults()
    spec = RouteSpec("f", "udpin://127.0.0.1:14540", 1, faults=lf, speed_factor=25.0).plain()
    spec = json.loads(json.dumps(spec))  # the router's stdin
    assert LinkFaults.from_dict(spec["faults"]) == lf and spec["speed_factor"] == 25.0
    assert RouteSpec("f", "udpin://127.0.0.1:14540", 1).plain()["faults"] is None


@pytest.mark.parametrize(
    ("data", "message"),
    [
        ({"up": {"loss": 1.5}}, "faults.up: loss: 1.5 not in [0, 1]"),
        ({"down": {"delay": -1}}, "faults.down: delay: -1"),
        ({"up": {"rate_bps": float("nan")}}, "rate_bps"),
        ({"up": {"dup": True}}, "dup: a number"),
        ({"up": {"loss": "0.2"}}, "loss: a number"),
        ({"up": {"cut": 5, "cut_every": 5}}, "cut_every (5 s) must be longer than the cut"),
        ({"up": {"lag": 1}}, "faults.up: unknown fault 'lag'"),
        ({"sideways": {}}, "unknown key 'sideways'"),
        ({"seed": -1}, "seed"),
        ({"down": {"queue_s": 0}}, "queue_s"),
    ],
)
def test_bad_faults_are_one_line(data: dict, message: str) -> None:
    with pytest.raises(ValueError) as info:
        LinkFaults.from_dict(data)
    assert message in str(info.value)
    # the router refuses them before it opens anything (no socket: this runs in the fast tier)
    with pytest.raises(ValueError):
        open_route({"name": "f", "url": "udpin://127.0.0.1:9", "faults": data})


def test_bad_speed_factor() -> None:
    with pytest.raises(ValueError, match="speed_factor"):
        RouteSpec("f", "udpin://127.0.0.1:9", 1, speed_factor=0.0)
    with pytest.raises(ValueError, match="speed_factor"):
        open_route({"name": "f", "url": "udpin://127.0.0.1:9", "speed_factor": -1})
    with pytest.raises(ValueError, match="speed_factor"):
        make(k=float("inf"))


def test_parse_rate() -> None:
    assert parse_rate("57600bps") == 57600.0
    assert parse_rate("57.6kbps") == pytest.approx(57600.0)
    assert parse_rate("1Mbps") == 1e6
    assert parse_rate(" 9600 ") == 9600.0
    with pytest.raises(ValueError, match="not a rate"):
        parse_rate("fast")
