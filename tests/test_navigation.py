"""Navigation modes (hold, goto, loiter) on the JSBSim model; the loiter radius bound of issue 3."""

from __future__ import annotations

import math

import numpy as np
import pytest

from common.types import AttitudeSetpoint, VehicleState
from sim_bridge.navigation import (
    GotoController,
    HoldController,
    LoiterController,
    npfg_lateral_accel,
    wrap180,
)

jsbsim = pytest.importorskip("jsbsim")
from sim_bridge.dynamics import JSBSimVehicle  # noqa: E402

DT = 0.1


def test_wrap180() -> None:
    assert wrap180(190.0) == -170.0
    assert wrap180(-190.0) == 170.0
    assert wrap180(180.0) == -180.0


def test_npfg_on_the_circle_is_pure_curvature_feedforward() -> None:
    a = npfg_lateral_accel(
        speed=15.0,
        course_deg=90.0,
        track_error=0.0,
        toward_path_deg=0.0,
        tangent_deg=90.0,
        curvature=1.0 / 50.0,
        period_s=10.0,
        damping=0.7,
    )
    assert a == pytest.approx(15.0**2 / 50.0)


def test_hold_outputs_an_attitude_setpoint() -> None:
    sp = HoldController().update(
        VehicleState(0.0, 0.0, 90.0, 14.0, 0.0, 0.0), speed=15.0, heading=30.0, height=100.0, dt=DT
    )
    assert isinstance(sp, AttitudeSetpoint)
    assert sp.roll > 0.0 and sp.pitch > 0.0


@pytest.mark.parametrize(("radius", "direction"), [(50.0, 1), (100.0, -1)])
def test_loiter_radius_error_within_10_percent_after_one_turn(
    radius: float, direction: int
) -> None:
    v = JSBSimVehicle()
    v.reset(x=-200.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(3))
    loiter = LoiterController()
    angle_travelled, last = 0.0, None
    errors = []
    for _ in range(2000):
        s = v.state()
        v.step(
            loiter.update(
                s, x=0.0, y=0.0, radius=radius, direction=direction, height=100.0, speed=15.0, dt=DT
            ),
            DT,
        )
        s = v.state()
        d = math.hypot(s.x, s.y)
        bearing = math.degrees(math.atan2(s.y, s.x))
        if abs(d - radius) < 0.2 * radius or angle_travelled > 0.0:
            if last is not None:
                angle_travelled += wrap180(bearing - last) * direction
            last = bearing
        if angle_travelled >= 360.0:
            errors.append(abs(d - radius) / radius)
            if angle_travelled >= 720.0:
                break
        assert abs(s.height - 100.0) < 5.0
    assert errors, "did not complete a turn on the circle"
    assert max(errors) <= 0.10


def test_goto_reaches_point_then_loiters() -> None:
    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=180.0, rng=np.random.default_rng(4))
    goto = GotoController()
    for _ in range(600):
        s = v.state()
        v.step(
            goto.update(s, x=200.0, y=150.0, height=110.0, speed=16.0, dt=DT, loiter_radius=60.0),
            DT,
        )
        if goto.reached:
            break
    assert goto.reached
    for _ in range(300):
        s = v.state()
        v.step(
            goto.update(s, x=200.0, y=150.0, height=110.0, speed=16.0, dt=DT, loiter_radius=60.0),
            DT,
        )
    s = v.state()
    assert abs(math.hypot(s.x - 200.0, s.y - 150.0) - 60.0) < 12.0
    assert abs(s.height - 110.0) < 3.0
