"""sim_bridge/px4sim/lockstep.py Pacer: the speed factor's wall schedule of HIL steps, on a
simulated clock. With ``slack_s`` a step due within the slack goes now, one due later is
waited for until it is due: bursts of steps, one wait each, the same average rate."""

from __future__ import annotations

import pytest

from sim_bridge.px4sim.lockstep import Pacer


class Clock:
    def __init__(self) -> None:
        self.t = 100.0

    def __call__(self) -> float:
        return self.t


def test_without_slack_every_early_step_is_waited_for() -> None:
    clock = Clock()
    pacer = Pacer(10.0, 0.004, wall=clock)  # a step every 0.4 wall ms
    pacer.start(0)
    assert pacer.delay(0) == 0.0
    assert pacer.delay(1) == pytest.approx(0.0004)


def test_with_slack_steps_go_in_bursts_at_the_same_average_rate() -> None:
    clock = Clock()
    pacer = Pacer(10.0, 0.004, slack_s=0.002, wall=clock)
    pacer.start(0)
    waits, step = 0, 0
    while step < 1000:
        d = pacer.delay(step)
        if d > 0.0:
            assert d > 0.002  # never a wait for a step due within the slack
            clock.t += d
            waits += 1
            continue
        clock.t += 0.0001  # the step's own work: 0.1 wall ms
        step += 1
    # 1,000 steps of 0.4 ms of schedule: 0.4 s of wall, never more than the slack early
    assert clock.t - 100.0 == pytest.approx(0.4, abs=0.003)
    assert waits < 1000 / 5  # a wait per burst of several steps, not one a step


def test_a_bad_slack_is_refused() -> None:
    for bad in (-0.001, float("nan"), 0.5):
        with pytest.raises(ValueError, match="slack"):
            Pacer(10.0, 0.004, slack_s=bad)
