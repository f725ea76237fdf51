"""The emulated PX4's offboard stream rule (> 2 Hz for > 1 s, on simulation time)."""

from sim_bridge.px4emu.offboard import OffboardMonitor, OffboardSetpoint, SetpointKind


def _sp() -> OffboardSetpoint:
    return OffboardSetpoint(SetpointKind.ATTITUDE)


def test_switch_needs_a_one_second_stream_without_gaps() -> None:
    m = OffboardMonitor()
    assert not m.switch_allowed(0.0) and m.describe(0.0) == "no setpoint received yet"
    for k in range(11):  # 10 Hz for 1.0 s
        m.on_setpoint(_sp(), 0.1 * k)
    assert m.switch_allowed(1.0)
    assert not m.switch_allowed(1.6)  # 0.6 s since the last setpoint
    m.on_setpoint(_sp(), 1.7)  # the gap restarted the stream
    assert not m.switch_allowed(1.7)
    text = m.describe(1.8)
    assert "stream 0.000 s old" in text and "last setpoint 0.100 s ago" in text


def test_homes_reach_an_emulator_subprocess() -> None:
    """EmulatorProcess starts ``python -m sim_bridge`` with cli_args(): the homes go along."""
    import pytest

    from sim_bridge.__main__ import parse_args
    from sim_bridge.px4emu.runner import EmulatorConfig

    cfg = EmulatorConfig(vehicles=2, homes=[(-350.0, 40.5), (350.0, -0.25)])
    assert list(parse_args(cfg.cli_args()).homes) == [(-350.0, 40.5), (350.0, -0.25)]
    assert parse_args(EmulatorConfig().cli_args()).homes is None
    with pytest.raises(SystemExit):
        parse_args(["--vehicles", "2", "--home=1,2"])  # once per vehicle
