"""The world clock keeps N PX4 simulator instances within a lead of each other (issue 26): in
one process (WorldClock, a thread per instance) and across processes (SharedWorldClock, one
simulator process per PX4 instance, the counts in a shared file; here two views of one file,
as two processes have)."""

from __future__ import annotations

import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from sim_bridge.px4emu.lockstep import create
from sim_bridge.px4sim.world_clock import SharedWorldClock, WorldClock

Make = Callable[..., Any]


@pytest.fixture(params=["threads", "shared file"])
def make(request: pytest.FixtureRequest, tmp_path: Path) -> Make:
    """``make(instances, lead_steps, timeout_s)``: a clock of either kind; the shared kind
    gives each call its own view of one file (what each simulator process has)."""
    path = tmp_path / "world.steps"
    views: list[SharedWorldClock] = []

    def shared(instances: int, lead_steps: int, timeout_s: float) -> SharedWorldClock:
        if not path.exists():
            create(path, instances)
        views.append(SharedWorldClock(path, instances, lead_steps, timeout_s=timeout_s))
        return views[-1]

    def local(instances: int, lead_steps: int, timeout_s: float) -> WorldClock:
        return WorldClock(instances, lead_steps=lead_steps, timeout_s=timeout_s)

    yield shared if request.param == "shared file" else local
    for v in views:
        v.close()


def test_an_instance_runs_at_most_the_lead_ahead(make: Make) -> None:
    world = make(2, 3, 0.05)
    world.join(0)
    world.join(1)
    for _ in range(3):
        assert world.wait_turn(0)
        world.stepped(0)
    # 3 ahead of instance 1, which has not stepped: the wait runs out, counted as a stall
    assert world.wait_turn(0) is False
    assert (world.waits, world.stalls) == (1, 1)
    world.stepped(1)
    assert world.wait_turn(0)  # 2 ahead now
    assert world.max_spread == 2


def test_a_waiting_instance_goes_on_when_the_slowest_steps(make: Make) -> None:
    world = make(2, 1, 30.0)
    other = make(2, 1, 30.0)  # instance 1's own view (its process)
    world.join(0)
    other.join(1)
    world.stepped(0)
    result: list[bool] = []
    done = threading.Event()

    def lead() -> None:
        result.append(world.wait_turn(0))
        done.set()

    th = threading.Thread(target=lead)
    th.start()
    other.stepped(1)  # instance 1 catches up: instance 0 may step
    assert done.wait(30.0)
    th.join(30.0)
    assert result == [True] and world.stalls == 0


def test_two_instances_never_drift_apart(make: Make) -> None:
    """Two instances at very different paces stay within the lead of each other."""
    views = [make(2, 4, 30.0), make(2, 4, 30.0)]
    views[0].join(0)
    views[1].join(1)
    seen: list[int] = []
    steps = 400

    def run(index: int, work: int) -> None:
        world = views[index]
        for _ in range(steps):
            assert world.wait_turn(index)
            sum(range(work))  # instance 0 is far cheaper per step than instance 1
            seen.append(world.spread())
            world.stepped(index)

    threads = [threading.Thread(target=run, args=(i, w)) for i, w in ((0, 10), (1, 5000))]
    for th in threads:
        th.start()
    for th in threads:
        th.join(60.0)
    assert not any(th.is_alive() for th in threads)
    assert max(seen) <= 4 and views[0].stalls == views[1].stalls == 0


def test_leaving_and_rejoining_does_not_hold_the_others(make: Make) -> None:
    world = make(2, 2, 0.05)
    world.join(0)
    world.join(1)
    world.leave(1)  # instance 1's PX4 went away: instance 0 runs on alone
    for _ in range(50):
        assert world.wait_turn(0)
        world.stepped(0)
    world.join(1)  # a restarted PX4 joins level with the world, not 50 steps behind
    assert world.spread() == 0 and world.wait_turn(0) and world.stalls == 0


def test_a_dead_partner_in_session_holds_no_one_back_for_long(tmp_path: Path) -> None:
    """Across processes a partner that was killed cannot leave: once its count has stood still
    for twice the timeout it is left out, so the survivor stalls at most twice."""
    path = create(tmp_path / "world.steps", 2)
    me, dead = SharedWorldClock(path, 2, 2, timeout_s=0.05), SharedWorldClock(path, 2, 2)
    try:
        me.join(0)
        dead.join(1)  # and never steps again
        for _ in range(200):
            me.wait_turn(0)  # False: a stall, and it steps on all the same
            me.stepped(0)
        assert me.stalls <= 3  # then the dead one was left out
        assert me.spread() == 200  # its count is still in the file, 200 steps behind
    finally:
        me.close()
        dead.close()


def test_bad_settings_are_refused(tmp_path: Path) -> None:
    with pytest.raises(ValueError):
        WorldClock(2, lead_steps=0)
    with pytest.raises(ValueError):
        WorldClock(0, lead_steps=1)
    path = create(tmp_path / "world.steps", 2)
    with pytest.raises(ValueError, match="slots"):
        SharedWorldClock(path, 3, 1)
    with pytest.raises(ValueError):
        SharedWorldClock(path, 2, 0)


def test_the_first_process_makes_the_shared_file(tmp_path: Path) -> None:
    """Started by hand, each simulator process opens the world's file; the first makes it."""
    path = tmp_path / "world.steps"
    a = SharedWorldClock(path, 2, 2)
    a.join(0)
    b = SharedWorldClock(path, 2, 2)  # the file is there now: b does not reset a's count
    try:
        b.join(1)
        a.stepped(0)
        assert a.spread() == b.spread() == 1
    finally:
        a.close()
        b.close()
