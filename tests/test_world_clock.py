"""The world clock keeps N PX4 simulator instances within a lead of each other (issue 26)."""

from __future__ import annotations

import threading

import pytest

from sim_bridge.px4sim.world_clock import WorldClock


def test_an_instance_runs_at_most_the_lead_ahead() -> None:
    world = WorldClock(2, lead_steps=3, timeout_s=0.05)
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


def test_a_waiting_instance_goes_on_when_the_slowest_steps() -> None:
    world = WorldClock(2, lead_steps=1, timeout_s=30.0)
    world.join(0)
    world.join(1)
    world.stepped(0)
    result: list[bool] = []
    done = threading.Event()

    def lead() -> None:
        result.append(world.wait_turn(0))
        done.set()

    th = threading.Thread(target=lead)
    th.start()
    world.stepped(1)  # instance 1 catches up: instance 0 may step
    assert done.wait(30.0)
    th.join(30.0)
    assert result == [True] and world.stalls == 0


def test_two_threads_never_drift_apart() -> None:
    """Two instances at very different paces stay within the lead of each other."""
    world = WorldClock(2, lead_steps=4, timeout_s=30.0)
    world.join(0)
    world.join(1)
    seen: list[int] = []
    steps = 400

    def run(index: int, work: int) -> None:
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
    assert max(seen) <= 4 and world.stalls == 0


def test_leaving_and_rejoining_does_not_hold_the_others() -> None:
    world = WorldClock(2, lead_steps=2, timeout_s=0.05)
    world.join(0)
    world.join(1)
    world.leave(1)  # instance 1's PX4 went away: instance 0 runs on alone
    for _ in range(50):
        assert world.wait_turn(0)
        world.stepped(0)
    world.join(1)  # a restarted PX4 joins level with the world, not 50 steps behind
    assert world.spread() == 0 and world.wait_turn(0) and world.stalls == 0


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError):
        WorldClock(2, lead_steps=0)
    with pytest.raises(ValueError):
        WorldClock(0, lead_steps=1)
