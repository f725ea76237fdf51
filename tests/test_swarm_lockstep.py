"""The vehicles of one emulator process on one simulation time (sim_bridge/px4emu/lockstep.py,
``LocalSteps``; ``run_vehicles`` shares one schedule): a slow vehicle holds its partner back
instead of falling behind it, which the ground station would take as an older picture."""

from __future__ import annotations

import asyncio
import time

import pytest

from common.ports import free_port_base
from sim_bridge.px4emu import lockstep
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from sim_bridge.px4emu.lockstep import LocalSteps, local_group


class _Wall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_local_group_shares_its_counts_and_holds_at_ahead_steps():
    wall = _Wall()
    counts = [lockstep.NOT_STARTED] * 2
    a, b = (LocalSteps(counts, i, ahead=10, wall=wall) for i in (0, 1))
    assert a.allowed(0) is None  # the partner has not started
    b.publish(40)
    assert a.allowed(30) == 20 and a.allowed(50) == 0 and a.waits == 1
    a.publish(50)
    assert b.allowed(40) == 20  # b sees a's count through the same list
    wall.t = lockstep.PARTNER_STALL_WALL_S + 0.1  # b stood still: it holds no one back
    assert a.allowed(50) is None
    a.close(), b.close()  # nothing to release


def test_a_local_group_is_one_list_and_refuses_a_bad_slot():
    group = local_group(3)
    group[2].publish(7)
    assert [g.instance for g in group] == [0, 1, 2]
    assert group[0].allowed(0) == 17  # slot 1 not started: the one started partner + ahead
    group[1].publish(3)
    assert group[0].allowed(0) == 13  # the slowest started partner (3) + ahead (10)
    with pytest.raises(ValueError, match="none for instance 2"):
        LocalSteps([0, 0], 2)
    with pytest.raises(ValueError, match=">= 1"):
        local_group(0)


def test_a_clock_aligned_later_waits_and_keeps_its_steps():
    now = [10.0]
    clock = SimClock(100.0, dt=0.01, wall=lambda: now[0])
    now[0] = 10.005  # 0.5 s of simulation due: 50 steps
    assert clock.steps_due() == 50
    for _ in range(50):
        clock.advance()
    clock.align(10.004)  # the swarm's schedule starts 4 ms later
    assert clock.start_wall == 10.004 and clock.steps == 50
    assert clock.steps_due() == 10 and clock.wall_delay_to_next() > 0  # it waits


@pytest.mark.network
async def test_a_slow_vehicle_holds_its_partner_in_one_process():
    """e's physics step made slow (a busy wait of a wall ms a step): f, which could keep K,
    never runs more than AHEAD_STEPS beyond e, and both reach the step count awaited."""
    cfg = with_ports(EmulatorConfig(vehicles=2, speed_factor=50.0), free_port_base())
    worst = 0
    async with run_vehicles(cfg) as swarm:
        f, e = swarm.vehicles
        assert isinstance(f.lockstep, LocalSteps) and f.lockstep._counts is e.lockstep._counts
        assert f.clock.start_wall == e.clock.start_wall  # one schedule
        slow, fast = e._step, f._step

        def slow_step(dt: float) -> None:
            end = time.perf_counter() + 0.001
            while time.perf_counter() < end:
                pass
            slow(dt)

        def watched_step(dt: float) -> None:
            nonlocal worst
            fast(dt)
            worst = max(worst, f.clock.steps - e.clock.steps)

        deadline = time.monotonic() + 60.0
        while e.clock.steps == 0 or f.clock.steps == 0:  # both stepping (published): bounded
            assert time.monotonic() < deadline, "the vehicles never started stepping"
            await asyncio.sleep(0.01)
        e._step, f._step = slow_step, watched_step
        target = e.clock.steps + 300
        while e.clock.steps < target:  # bounded: 300 slow steps take ~0.3 wall s unloaded
            assert time.monotonic() < deadline, f"e reached {e.clock.steps} of {target} steps"
            await asyncio.sleep(0.01)
    assert worst <= lockstep.AHEAD_STEPS
