"""PX4-like attitude controller: signs, limits, trims, and tracking on the JSBSim model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.types import AttitudeSetpoint
from sim_bridge.autopilot import (
    BodyRateSetpoint,
    FwAttitudeController,
    FwAttitudeParams,
    Measurement,
)

LEVEL = Measurement(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 15.0)


def test_signs_follow_px4() -> None:
    ctl = FwAttitudeController()
    cmd = ctl.update(AttitudeSetpoint(20.0, 5.0, 0.0, 0.5), LEVEL, 0.01)
    assert cmd.aileron > 0.0  # roll right
    assert cmd.elevator > ctl.pitch_trim(15.0)  # nose up beyond trim
    assert cmd.throttle == 0.5


def test_setpoint_limits_fw_r_lim_and_fw_p_lim() -> None:
    params = FwAttitudeParams()
    a, b = FwAttitudeController(params), FwAttitudeController(params)
    over = a.update(AttitudeSetpoint(90.0, 60.0, 0.0, 2.0), LEVEL, 0.01)
    at = b.update(AttitudeSetpoint(params.FW_R_LIM, params.FW_P_LIM_MAX, 0.0, 1.0), LEVEL, 0.01)
    assert over == at
    assert over.throttle == params.FW_THR_MAX


def test_turn_coordination_commands_rudder_in_a_bank() -> None:
    ctl = FwAttitudeController()
    banked = Measurement(math.radians(30.0), 0.0, 0.0, 0.0, 0.0, 0.0, 15.0)
    cmd = ctl.update(AttitudeSetpoint(30.0, 0.0, 0.0, 0.5), banked, 0.01)
    assert cmd.rudder > 0.0  # coordinated right turn: yaw right


def test_airspeed_scaling_lowers_gains_when_fast() -> None:
    sp = BodyRateSetpoint(30.0, 0.0, 0.0, 0.5)
    slow = FwAttitudeController().update_rates(sp, LEVEL._replace(airspeed=10.0), 0.01)
    fast = FwAttitudeController().update_rates(sp, LEVEL._replace(airspeed=20.0), 0.01)
    assert slow.aileron > fast.aileron > 0.0


def test_pitch_trim_interpolates_dtrim() -> None:
    p = FwAttitudeParams()
    ctl = FwAttitudeController(p)
    assert ctl.pitch_trim(p.FW_AIRSPD_TRIM) == pytest.approx(p.TRIM_PITCH)
    assert ctl.pitch_trim(p.FW_AIRSPD_MIN) == pytest.approx(p.TRIM_PITCH + p.FW_DTRIM_P_VMIN)
    assert ctl.pitch_trim(p.FW_AIRSPD_MAX) == pytest.approx(p.TRIM_PITCH + p.FW_DTRIM_P_VMAX)


def test_integrator_is_bounded_by_imax() -> None:
    p = FwAttitudeParams()
    ctl = FwAttitudeController(p)
    for _ in range(10_000):
        ctl.update_rates(BodyRateSetpoint(60.0, 0.0, 0.0, 0.5), LEVEL, 0.01)
    assert abs(ctl._roll.integrator) <= p.FW_RR_IMAX


def test_tracks_roll_and_pitch_on_jsbsim() -> None:
    pytest.importorskip("jsbsim")
    from sim_bridge.dynamics import JSBSimVehicle

    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    for _ in range(30):
        v.step(AttitudeSetpoint(30.0, 5.0, 0.0, 0.6), 0.1)
    f = v.full_state()
    assert f.roll == pytest.approx(30.0, abs=2.0)
    assert f.pitch == pytest.approx(5.0, abs=3.0)  # P-only angle loop: PX4 leaves an offset
    assert abs(f.beta) < 3.0  # coordinated


def test_body_rate_setpoint_rolls_the_jsbsim_model() -> None:
    pytest.importorskip("jsbsim")
    from sim_bridge.dynamics import JSBSimVehicle

    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    ctl = v.autopilot
    fdm_dt = 1.0 / v.fdm_rate_hz
    for _ in range(round(0.5 * v.fdm_rate_hz)):  # 0.5 s at 40 deg/s
        f = v.full_state()
        meas = Measurement(
            math.radians(f.roll),
            math.radians(f.pitch),
            math.radians(f.yaw),
            math.radians(f.p),
            math.radians(f.q),
            math.radians(f.r),
            f.airspeed,
        )
        v.run_actuators(
            ctl.update_rates(BodyRateSetpoint(40.0, 0.0, 0.0, 0.5), meas, fdm_dt), fdm_dt
        )
    assert 12.0 <= v.full_state().roll <= 22.0  # 20 deg minus the rate-loop lag


def test_fcs_xml_defaults_equal_fw_attitude_params() -> None:
    import xml.etree.ElementTree as ET
    from dataclasses import fields
    from pathlib import Path

    import sim_bridge

    path = (
        Path(sim_bridge.__file__).parent / "aircraft/aerosonde_mini/Systems/px4_fw_att_control.xml"
    )
    declared = {
        el.text.strip().removeprefix("ap/param/"): float(el.get("value"))
        for el in ET.parse(path).getroot().findall("property")
        if el.text.strip().startswith("ap/param/")
    }
    defaults = FwAttitudeParams()
    assert declared == {f.name: float(getattr(defaults, f.name)) for f in fields(defaults)}


@pytest.mark.parametrize(
    "params", [FwAttitudeParams(), FwAttitudeParams(FW_RR_P=0.2, FW_R_LIM=35.0, FW_YR_I=0.1)]
)
def test_fcs_inner_loops_equal_the_python_controller(params: FwAttitudeParams) -> None:
    """Fed what the FCS saw in each frame, the Python controller gives the same commands."""
    pytest.importorskip("jsbsim")
    from sim_bridge.dynamics import FT, JSBSimVehicle

    v = JSBSimVehicle(inner_loops="jsbsim", autopilot_params=params)
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    ctl = FwAttitudeController(params)
    setpoints = [  # tracking, saturation (limits, anti-windup), fast and slow flight
        AttitudeSetpoint(30.0, 5.0, 0.0, 0.6),
        AttitudeSetpoint(-45.0, -8.0, 0.0, 0.3),
        AttitudeSetpoint(60.0, 35.0, 0.0, 1.2),
        AttitudeSetpoint(0.0, 2.0, 0.0, 0.5),
    ]
    vt_seen = 15.0  # the FCS reads airspeed from the previous frame's FGAuxiliary
    worst = 0.0
    for k in range(600):
        sp = setpoints[(k // 150) % 4]
        v.step(sp, 1.0 / v.fdm_rate_hz)  # one FDM frame
        angles = (v.property(f"attitude/{a}-rad") for a in ("phi", "theta", "psi"))
        rates = (v.property(f"velocities/{a}-rad_sec") for a in "pqr")
        cmd = ctl.update(sp, Measurement(*angles, *rates, vt_seen), 1.0 / v.fdm_rate_hz)
        vt_seen = v.property("velocities/vt-fps") * FT
        worst = max(worst, *(abs(a - b) for a, b in zip(cmd, v.last_command, strict=True)))
    assert worst < 1e-12
