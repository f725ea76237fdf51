"""The emulated PX4's offboard rule (PX4 v1.16 offboardCheck.cpp: a setpoint within COM_OF_LOSS_T,
on simulation time), and other emulator units."""

from sim_bridge.px4emu.offboard import OffboardMonitor, OffboardSetpoint, SetpointKind


def _sp() -> OffboardSetpoint:
    return OffboardSetpoint(SetpointKind.ATTITUDE)


def test_switch_needs_a_setpoint_within_com_of_loss_t() -> None:
    m = OffboardMonitor()
    assert not m.switch_allowed(0.0) and m.describe(0.0) == "no setpoint received yet"
    m.on_setpoint(_sp(), 0.0)  # one setpoint is enough for PX4 v1.16 (measured, conformance.md)
    assert m.switch_allowed(0.5, loss_timeout=1.0)
    assert not m.switch_allowed(1.6, loss_timeout=1.0)  # 1.6 s since the last setpoint
    assert m.switch_allowed(1.6, loss_timeout=5.0)  # COM_OF_LOSS_T = K s at K = 5 (rcS)
    m.on_setpoint(_sp(), 1.7)  # the gap restarted the stream
    assert m.switch_allowed(1.7)
    text = m.describe(1.8)
    assert "stream 0.000 s old" in text and "last setpoint 0.100 s ago" in text


def test_homes_reach_an_emulator_subprocess() -> None:
    """EmulatorProcess starts ``python -m sim_bridge`` with cli_args(): the homes go along."""
    import pytest

    from sim_bridge.__main__ import parse_args
    from sim_bridge.px4emu.emulator import EmulatorConfig

    cfg = EmulatorConfig(vehicles=2, homes=[(-350.0, 40.5), (350.0, -0.25)])
    assert list(parse_args(cfg.cli_args()).homes) == [(-350.0, 40.5), (350.0, -0.25)]
    assert parse_args(EmulatorConfig().cli_args()).homes is None
    with pytest.raises(SystemExit):
        parse_args(["--vehicles", "2", "--home=1,2"])  # once per vehicle


def test_clock_rebases_instead_of_racing_through_a_long_stall() -> None:
    from sim_bridge.px4emu.clock import SimClock

    now = [0.0]
    clock = SimClock(25.0, dt=0.01, wall=lambda: now[0])
    now[0] = 0.1  # 0.1 wall s at K = 25: 250 steps due
    assert not clock.rebase_if_behind(0.5) and clock.steps_due() == 250
    clock.steps = 250
    now[0] = 2.1  # a 2 s stall: 0.5 s is forgiven at most, the schedule moves to now
    assert clock.rebase_if_behind(0.5)
    assert clock.rebases == 1 and abs(clock.slipped - 2.0 * 25.0) < 0.5
    assert clock.steps_due() - clock.steps <= 1  # no debt of 1,250 steps left to race through
