"""sim_bridge/px4emu/clock.py + vehicle_node.py: the physics loop's batches of steps per wake-up
(one step per wake-up up to K = 20, at most 0.05 simulated s per batch), on an injected wall
clock; the steps themselves stay on the simulated schedule."""

from __future__ import annotations

import pytest

from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.vehicle_node import BATCH_MAX_SIM_S, BATCH_MIN_WALL_S


class _Wall:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


@pytest.mark.parametrize(
    ("k", "batch"), [(1, 1), (5, 1), (10, 1), (20, 1), (25, 2), (50, 3), (100, 5), (1000, 5)]
)
def test_batch_per_speed_factor(k: float, batch: int) -> None:
    clock = SimClock(k, 0.01, wall=_Wall())
    assert clock.batch_steps(BATCH_MIN_WALL_S, BATCH_MAX_SIM_S) == batch


def test_the_loop_sleeps_until_a_whole_batch_is_due_and_then_runs_it() -> None:
    wall = _Wall()
    clock = SimClock(100.0, 0.01, wall=wall)  # a step is 0.1 ms of wall
    clock.restart()
    batch = clock.batch_steps(BATCH_MIN_WALL_S, BATCH_MAX_SIM_S)
    assert batch == 5
    runs = []
    for _ in range(40):  # the physics loop of vehicle_node.EmulatedVehicle._physics
        todo = max(0, clock.steps_due() - clock.steps)
        for _ in range(todo):
            clock.advance()
        runs.append(todo)
        assert clock.note_lag() == 0.0  # never behind: a batch ends on its last step's time
        wall.now += max(0.0, clock.wall_delay_to_next(batch))
    assert runs == [0] + [5] * 39  # one step per wake-up would have taken 195 wake-ups
    assert clock.sim_time == pytest.approx(1.95)


def test_one_step_per_wakeup_at_k_20_as_before() -> None:
    wall = _Wall()
    clock = SimClock(20.0, 0.01, wall=wall)
    clock.restart()
    batch = clock.batch_steps(BATCH_MIN_WALL_S, BATCH_MAX_SIM_S)
    assert clock.wall_delay_to_next(batch) == pytest.approx(clock.wall_delay_to_next())
    assert clock.wall_delay_to_next() == pytest.approx(0.0005)
