"""JSBSimVehicle: step responses (issue 3 bounds), determinism, frames, wind, envelope errors."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("jsbsim")

import itertools

from common.types import AttitudeSetpoint
from sim_bridge.autopilot import ActuatorCommand
from sim_bridge.dynamics import (
    FlightEnvelopeError,
    JSBSimVehicle,
    Weather,
    steady_thrust_for_speed,
)
from sim_bridge.navigation import HoldController, wrap180
from sim_bridge.vehicle import Vehicle

DT = 0.1


INNER_LOOPS = pytest.mark.parametrize("inner_loops", ["jsbsim", "python"])


def _step_response(
    speed1: float, heading1: float, seconds: float, inner_loops: str = "jsbsim"
) -> np.ndarray:
    """Settle 2 s at 15 m/s, heading 0, height 100 m; then step. Rows: t, dpsi, dv, dh."""
    vehicle = JSBSimVehicle(inner_loops=inner_loops)
    hold = HoldController()
    vehicle.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
    for _ in range(20):
        s = vehicle.state()
        vehicle.step(hold.update(s, speed=15.0, heading=0.0, height=100.0, dt=DT), DT)
    t0 = vehicle.state().time
    rows = []
    for _ in range(round(seconds / DT)):
        s = vehicle.state()
        vehicle.step(hold.update(s, speed=speed1, heading=heading1, height=100.0, dt=DT), DT)
        s = vehicle.state()
        rows.append(
            (s.time - t0, wrap180(s.heading - heading1), s.speed - speed1, s.height - 100.0)
        )
    return np.array(rows)


def _settling_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    outside = np.nonzero(np.abs(err) > tol)[0]
    return 0.0 if len(outside) == 0 else float(t[min(outside[-1] + 1, len(t) - 1)])


def test_is_a_vehicle() -> None:
    assert isinstance(JSBSimVehicle(), Vehicle)


@INNER_LOOPS
def test_heading_step_5_deg_settles_within_5_s_and_holds_height(inner_loops: str) -> None:
    r = _step_response(15.0, 5.0, 12.0, inner_loops)
    assert _settling_time(r[:, 0], r[:, 1], 0.5) <= 5.0
    assert np.abs(r[:, 3]).max() <= 3.0


@INNER_LOOPS
def test_heading_step_90_deg_settles_within_10_s_and_holds_height(inner_loops: str) -> None:
    r = _step_response(15.0, 90.0, 16.0, inner_loops)
    assert _settling_time(r[:, 0], r[:, 1], 0.5) <= 10.0
    assert np.abs(r[:, 3]).max() <= 3.0


@INNER_LOOPS
def test_speed_step_15_to_20_settles_within_15_s_and_holds_height(inner_loops: str) -> None:
    r = _step_response(20.0, 0.0, 20.0, inner_loops)
    assert _settling_time(r[:, 0], r[:, 2], 0.3) <= 15.0
    assert np.abs(r[:, 3]).max() <= 3.0


@INNER_LOOPS
def test_same_seed_gives_bit_identical_episodes_with_turbulence(inner_loops: str) -> None:
    weather = Weather(wind_north_mps=2.0, turbulence="dryden", severity=3)

    def episode(seed: int) -> list[tuple[float, ...]]:
        v = JSBSimVehicle(weather=weather, inner_loops=inner_loops)
        v.reset(
            x=10.0, y=-5.0, height=80.0, speed=16.0, heading=45.0, rng=np.random.default_rng(seed)
        )
        out = []
        for _ in range(30):
            v.step(AttitudeSetpoint(10.0, 3.0, 0.0, 0.5), DT)
            out.append(tuple(v.state()))
        return out

    assert episode(7) == episode(7)
    assert episode(7) != episode(8)


def test_initial_state_in_local_frame() -> None:
    v = JSBSimVehicle(origin_lat_deg=47.0, origin_lon_deg=8.0, origin_alt_m=400.0)
    v.reset(x=300.0, y=-200.0, height=50.0, speed=14.0, heading=270.0, rng=np.random.default_rng(0))
    s = v.state()
    assert s.x == pytest.approx(300.0, abs=0.01)
    assert s.y == pytest.approx(-200.0, abs=0.01)
    assert s.height == pytest.approx(50.0, abs=0.01)
    assert s.speed == pytest.approx(14.0, abs=0.01)
    assert s.heading == pytest.approx(270.0, abs=0.01)
    assert s.time == 0.0
    f = v.full_state()
    assert f.lat_deg == pytest.approx(47.0 + 300.0 / 111_142.0, abs=1e-6)
    assert f.alt_msl_m == pytest.approx(450.0, abs=0.01)
    # Flying West: y decreases.
    v.step(AttitudeSetpoint(0.0, 2.0, 270.0, steady_thrust_for_speed(14.0)), 1.0)
    assert v.state().y < -210.0


def test_steady_wind_separates_course_from_heading() -> None:
    v = JSBSimVehicle(weather=Weather(wind_east_mps=5.0))
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    hold = HoldController()
    for _ in range(30):
        v.step(hold.update(v.state(), speed=15.0, heading=0.0, height=100.0, dt=DT), DT)
    f = v.full_state()
    assert abs(wrap180(f.course)) < 2.0  # course held North ...
    assert wrap180(f.yaw) < -10.0  # ... by crabbing into the wind from the East
    assert f.groundspeed < f.airspeed


def test_thrust_table_is_monotonic_and_in_range() -> None:
    values = [steady_thrust_for_speed(v) for v in np.linspace(10.0, 20.0, 11)]
    assert all(0.0 < a < b < 1.0 for a, b in itertools.pairwise(values))


def test_envelope_error_names_the_property() -> None:
    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    with pytest.raises(FlightEnvelopeError) as info:
        for _ in range(100):  # full aileron: the roll limit goes first
            v.run_actuators(ActuatorCommand(1.0, 0.0, 0.0, 0.5), DT)
    assert info.value.prop == "attitude/phi-deg"
    assert "attitude/phi-deg" in str(info.value)


def test_a_tighter_envelope_names_airspeed_at_reset() -> None:
    from sim_bridge.dynamics import Envelope

    v = JSBSimVehicle(envelope=Envelope(max_airspeed_mps=14.0))
    with pytest.raises(FlightEnvelopeError) as info:
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    assert info.value.prop.startswith("velocities/vt-fps") and info.value.value == pytest.approx(15)


@INNER_LOOPS
def test_nan_setpoint_raises_rather_than_looping(inner_loops: str) -> None:
    v = JSBSimVehicle(inner_loops=inner_loops)
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    with pytest.raises(FlightEnvelopeError) as info:
        for _ in range(50):
            v.step(AttitudeSetpoint(math.nan, 0.0, 0.0, 0.5), DT)
    assert info.value.prop == "fcs/roll-sp-rad"


def test_state_is_cached_per_step_and_matches_the_properties() -> None:
    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    v.step(AttitudeSetpoint(20.0, 3.0, 0.0, 0.5), 1.0)
    s = v.state()
    assert v.state() is s
    assert s.time == pytest.approx(v.property("simulation/sim-time-sec"))
    assert s.speed == pytest.approx(v.property("velocities/vt-fps") * 0.3048)
    assert s.height == pytest.approx(v.property("position/h-sl-meters") - 488.0)
    v.step(AttitudeSetpoint(20.0, 3.0, 0.0, 0.5), 0.1)
    assert v.state().time == pytest.approx(s.time + 0.1)


def test_run_actuators_then_step_hands_control_back_to_the_fcs_loops() -> None:
    v = JSBSimVehicle()
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(0))
    v.run_actuators(ActuatorCommand(0.0, 0.2, 0.0, 0.5), DT)
    assert v.property("ap/engaged") == 0.0
    assert v.last_command == ActuatorCommand(0.0, 0.2, 0.0, 0.5)
    for _ in range(30):
        v.step(AttitudeSetpoint(20.0, 3.0, 0.0, 0.6), DT)
    assert v.property("ap/engaged") == 1.0
    assert v.full_state().roll == pytest.approx(20.0, abs=2.0)
    assert v.last_command.throttle == pytest.approx(0.6)


def test_thousand_random_short_episodes_without_error() -> None:
    rng = np.random.default_rng(2024)
    v = JSBSimVehicle(weather=Weather(turbulence="dryden", severity=3))
    for _ in range(1000):
        v.reset(
            x=float(rng.uniform(-300, 300)),
            y=float(rng.uniform(-300, 300)),
            height=float(rng.uniform(50, 150)),
            speed=float(rng.uniform(10, 20)),
            heading=float(rng.uniform(0, 360)),
            rng=rng,
        )
        sp = AttitudeSetpoint(
            float(rng.uniform(-50, 50)),
            float(rng.uniform(-10, 15)),
            0.0,
            float(rng.uniform(0.3, 1.0)),
        )
        v.step(sp, 0.5)
        s = v.state()
        assert all(math.isfinite(x) for x in s)


# Tolerances of the default FDM rate against the 100 Hz reference (docs/dynamics.md, "FDM
# rate"): about 1.5 x the largest deviation measured at 50 Hz, and no larger than the 100 Hz
# reference's own distance from the converged (1000 Hz) trajectories.
RATE_TOLERANCES = {
    "roll_deg": 2.5,
    "pitch_deg": 0.5,
    "airspeed_mps": 0.05,
    "position_m": 0.6,
    "height_m": 0.05,
    "course_deg": 1.2,
}


@pytest.mark.parametrize("manoeuvre", ["roll", "pitch", "speed", "heading"])
def test_default_rate_flies_the_100hz_step_responses_within_the_stated_tolerances(
    manoeuvre: str,
) -> None:
    from sim_bridge.dynamics import FDM_RATE_HZ
    from sim_bridge.rate_check import deviation, step_trajectory

    assert JSBSimVehicle().fdm_rate_hz == FDM_RATE_HZ
    d = deviation(step_trajectory(manoeuvre, FDM_RATE_HZ), step_trajectory(manoeuvre, 100.0))
    for key, tol in RATE_TOLERANCES.items():
        assert d[key] <= tol, (manoeuvre, key, d[key])


def test_rate_check_tells_a_coarser_rate_apart() -> None:
    from sim_bridge.rate_check import deviation, step_trajectory

    d = deviation(step_trajectory("roll", 25.0), step_trajectory("roll", 100.0))
    assert d["roll_deg"] > RATE_TOLERANCES["roll_deg"]  # the check can fail


def test_steps_shorter_than_a_frame_carry_the_fraction_over() -> None:
    sp = AttitudeSetpoint(20.0, 3.0, 0.0, 0.5)
    whole, parts = JSBSimVehicle(fdm_rate_hz=50.0), JSBSimVehicle(fdm_rate_hz=50.0)
    for v in (whole, parts):
        v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(3))
    times = []
    for _ in range(10):  # the emulator's 0.01 s steps: a 20 ms frame every second call
        parts.step(sp, 0.01)
        times.append(parts.state().time)
    whole.step(sp, 0.1)
    assert whole.state() == parts.state()  # same frames, same setpoint: the same bits
    assert times[0] == 0.0 and times[1] == pytest.approx(0.02) and times[2] == times[1]
    assert parts.state().time == pytest.approx(0.1)


def test_emulator_flies_the_default_rate_under_its_0_01_s_steps() -> None:
    """The emulated PX4 steps its model every 0.01 s: JSBSim at 50 Hz keeps the clock's time,
    and the ATTITUDE yaw rate (over the model's own frame) stays smooth in a steady loiter."""
    from sim_bridge.px4emu.vehicle_config import VehicleConfig
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

    node = EmulatedVehicle(VehicleConfig(dynamics="jsbsim", airborne=True, start_height=100.0))
    node.commander.start_airborne(0.0, 0.0, 100.0)  # (no sockets: nothing is sent)
    model = node.airframe.model
    assert node.clock.dt == pytest.approx(0.01) and model.fdm_rate_hz == 50.0
    rates = []
    for i in range(2500):  # 25 s: reach the loiter circle, then 5 s steady
        node._step(node.clock.dt)
        if i >= 2000:
            rates.append(node.airframe.yawspeed)
    assert node.airframe.crashes == 0
    assert model.state().time == pytest.approx(node.clock.sim_time, abs=0.011)
    assert 5.0 < np.mean(rates) < 20.0  # a loiter turn, deg/s
    assert np.ptp(rates) < 0.5  # no 0 / 2x flicker between frames


@INNER_LOOPS
def test_step_guided_flies_step_of_the_guidance_setpoint_bit_for_bit(inner_loops: str) -> None:
    from common.types import DesiredAttitude
    from groundstation.guidance import GuidanceParams, attitude_setpoint, guide_function

    params = GuidanceParams()
    law, guide = attitude_setpoint.py_func, guide_function(params)
    a, b = JSBSimVehicle(inner_loops=inner_loops), JSBSimVehicle(inner_loops=inner_loops)
    for v in (a, b):
        v.reset(x=5.0, y=7.0, height=100.0, speed=15.0, heading=20.0, rng=np.random.default_rng(4))
    rows_a, rows_b = [], []
    for i in range(60):  # turns, a climb and a speed change: every term of the law moves
        speed, heading, height = (
            12.0 + (i // 20) * 3.0,
            20.0 + 70.0 * (i >= 10),
            100.0 + 5.0 * (i >= 30),
        )
        des = DesiredAttitude(speed, heading, height)
        a.step(guide(des, a.state()), DT)
        b.step_guided(law, params, des, DT)
        rows_a.append(tuple(a.full_state().__dict__.values()))
        rows_b.append(tuple(b.full_state().__dict__.values()))
    assert rows_a == rows_b
    assert rows_a[-1] != rows_a[0]
    with pytest.raises(FlightEnvelopeError, match="roll-sp"):  # a bad setpoint as in step
        b.step_guided(lambda *args: (math.nan, 0.0, 0.0, 0.5), params, des, DT)
