"""The kinematic model and the shared guidance law."""

import math

import numpy as np
import pytest

from common.types import AttitudeSetpoint, DesiredAttitude
from groundstation.guidance import GuidanceParams, guide
from sim_bridge.kinematic import KinematicParams, KinematicVehicle
from sim_bridge.vehicle import Vehicle


def fly(v, desired, seconds, dt=0.1, params=None):
    params = params or GuidanceParams()
    for _ in range(round(seconds / dt)):
        v.step(guide(desired, v.state(), params), dt)
    return v.state()


def new(speed=15.0, heading=90.0, params=None):
    v = KinematicVehicle(params)
    v.reset(x=0.0, y=0.0, height=100.0, speed=speed, heading=heading, rng=np.random.default_rng(0))
    return v


def test_implements_the_vehicle_protocol():
    assert isinstance(KinematicVehicle(), Vehicle)


def test_coordinated_turn_rate():
    v = new()
    for _ in range(100):  # bank settles at 30°
        v.step(AttitudeSetpoint(30.0, 0.0, 0.0, 0.5), 0.1)
    h0 = v.state().heading
    v.step(AttitudeSetpoint(30.0, 0.0, 0.0, 0.5), 1.0)
    rate = (v.state().heading - h0) % 360.0
    assert rate == pytest.approx(
        math.degrees(9.80665 * math.tan(math.radians(30)) / 15.0), rel=0.02
    )


def test_bank_and_roll_rate_limits():
    v = new(params=KinematicParams(roll_limit=40.0, roll_rate_max=20.0))
    v.step(AttitudeSetpoint(80.0, 0.0, 0.0, 0.5), 0.5)
    assert v.roll == pytest.approx(10.0, abs=0.5)  # 20 °/s for 0.5 s
    v.step(AttitudeSetpoint(80.0, 0.0, 0.0, 0.5), 10.0)
    assert v.roll == pytest.approx(40.0, abs=1e-6)


def test_speed_follows_thrust_within_range():
    v = new()
    v.step(AttitudeSetpoint(0.0, 0.0, 0.0, 1.0), 30.0)
    assert v.state().speed == pytest.approx(20.0, abs=0.05)
    v.step(AttitudeSetpoint(0.0, 0.0, 0.0, 0.0), 30.0)
    assert v.state().speed == pytest.approx(10.0, abs=0.05)


@pytest.mark.parametrize("step", [5.0, 90.0, -120.0])
def test_guidance_settles_heading_steps_and_holds_height(step):
    v = new()
    target = (90.0 + step) % 360.0
    s = fly(v, DesiredAttitude(15.0, target, 100.0), 12.0)
    assert abs((s.heading - target + 180) % 360 - 180) < 0.5
    assert abs(s.height - 100.0) < 1.0


def test_guidance_speed_and_height_steps():
    v = new()
    s = fly(v, DesiredAttitude(19.0, 90.0, 120.0), 20.0)
    assert s.speed == pytest.approx(19.0, abs=0.2)
    assert s.height == pytest.approx(120.0, abs=1.0)


def test_noise_is_deterministic_by_seed_and_oscillates():
    p = KinematicParams(heading_noise=2.0, speed_noise=0.3)
    tracks = []
    for seed in (1, 1, 2):
        v = KinematicVehicle(p)
        v.reset(x=0, y=0, height=100, speed=15, heading=90, rng=np.random.default_rng(seed))
        hs = []
        for _ in range(300):
            v.step(guide(DesiredAttitude(15.0, 90.0, 100.0), v.state()), 0.1)
            hs.append(v.state().heading)
        tracks.append(np.array(hs))
    assert np.array_equal(tracks[0], tracks[1]) and not np.array_equal(tracks[0], tracks[2])
    dev = (tracks[0] - 90.0 + 180) % 360 - 180
    assert 0.05 < np.std(dev) < 5.0  # a little, not a lot


def test_guide_function_is_bit_for_bit_the_compiled_law():
    import struct

    from common.types import VehicleState
    from groundstation.guidance import attitude_setpoint, guide_function

    rng = np.random.default_rng(0)
    params = [GuidanceParams(), GuidanceParams(trim_thrust_low=0.372, trim_thrust_high=0.651)]
    special = [0.0, -0.0, 180.0, -180.0, 360.0, 359.999, 1e-300]
    for p in params:
        g = guide_function(p)
        for i in range(20_000):
            des = DesiredAttitude(rng.uniform(8, 22), rng.uniform(-720, 720), rng.uniform(50, 150))
            st = VehicleState(0.0, 0.0, rng.uniform(50, 150), rng.uniform(0, 25),
                              rng.uniform(-10, 370))  # fmt: skip
            if i % 5 == 0:  # exact ties: no heading, speed or height error, wrap edges
                des = des._replace(heading=st.heading + special[i % len(special)],
                                   speed=st.speed, height=st.height)  # fmt: skip
            want = attitude_setpoint(p, *des, st.speed, st.heading, st.height)
            got = g(des, st)
            assert struct.pack("4d", *got) == struct.pack("4d", *want), (des, st)
