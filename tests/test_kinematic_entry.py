"""KinematicVehicle.step through the compiled entry point equals numba's dispatcher, bit for bit."""

from __future__ import annotations

import numpy as np

from common.types import AttitudeSetpoint
from sim_bridge.kinematic import (
    STATE_SIZE,
    KinematicParams,
    KinematicVehicle,
    kinematic_reset,
    kinematic_step,
    kinematic_step_calm,
)


def _run(params: KinematicParams, seed: int) -> tuple[bytes, bytes]:
    v = KinematicVehicle(params)
    v.reset(x=10.0, y=-5.0, height=100.0, speed=18.0, heading=350.0,
            rng=np.random.default_rng(seed))  # fmt: skip
    ref = np.zeros(STATE_SIZE)
    kinematic_reset(ref, 10.0, -5.0, 100.0, 18.0, 350.0)
    rng = np.random.default_rng(seed)
    sp = np.random.default_rng(99)
    for i in range(1500):
        roll, pitch, thrust = sp.uniform(-40, 40), sp.uniform(-10, 10), sp.uniform(0, 1)
        dt = 0.01 if i % 7 else 0.25  # sub-stepped now and then
        if i == 700:
            roll = 30  # an int setpoint: the same bits as 30.0
        v.step(AttitudeSetpoint(roll, pitch, 0.0, thrust), dt)
        if params.heading_noise > 0.0 or params.speed_noise > 0.0:
            kinematic_step(ref, params, float(roll), pitch, thrust, dt, rng)
        else:
            kinematic_step_calm(ref, params, float(roll), pitch, thrust, dt)
    return v.x.tobytes(), ref.tobytes()


def test_calm_and_noisy_steps_match_the_dispatcher() -> None:
    for params in (KinematicParams(), KinematicParams(heading_noise=1.5, speed_noise=0.4)):
        got, want = _run(params, 7)
        assert got == want


def test_a_new_params_object_is_picked_up() -> None:
    v = KinematicVehicle(KinematicParams())
    v.reset(x=0.0, y=0.0, height=50.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
    v.step(AttitudeSetpoint(0.0, 0.0, 0.0, 1.0), 0.01)
    v.params = KinematicParams(speed_max=40.0, speed_tau=0.1)  # faster to a higher ceiling
    for _ in range(300):
        v.step(AttitudeSetpoint(0.0, 0.0, 0.0, 1.0), 0.01)
    assert v.x[3] > 30.0  # airspeed, m/s: the new limits are flown


def test_the_state_is_python_floats_with_the_models_bits() -> None:
    """state() hands the guidance Python floats (cheaper arithmetic than NumPy scalars, same
    IEEE doubles): the same bits as the state vector, NumPy's float64 nowhere."""
    v = KinematicVehicle(KinematicParams(heading_noise=1.5, speed_noise=0.4))
    v.reset(x=10.0, y=-5.0, height=100.0, speed=18.0, heading=350.0,
            rng=np.random.default_rng(3))  # fmt: skip
    for _ in range(50):
        v.step(AttitudeSetpoint(20.0, 3.0, 0.0, 0.6), 0.01)
    s = v.state()
    assert all(type(c) is float for c in s)
    want = v.x[[0, 1, 2, 3, 4, 9]]  # x, y, height, speed, heading, time
    assert np.array(s, dtype=np.float64).tobytes() == want.tobytes()
