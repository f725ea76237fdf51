"""Step responses of the JSBSim model at any FDM rate, to compare a rate with a reference rate.

Four manoeuvres from level flight at 15 m/s, heading 0 (North), 100 m, each 20 s sampled every
0.1 s (the harness's control period); the step comes at t = 2 s:

* ``roll``: attitude setpoint roll 0 -> 30 deg (pitch 2 deg, level-flight thrust for 15 m/s held);
* ``pitch``: pitch 2 -> 8 deg for 4 s, then back to 2 deg (roll 0);
* ``speed``: :class:`~sim_bridge.navigation.HoldController` speed 15 -> 20 m/s (heading and height
  held);
* ``heading``: :class:`~sim_bridge.navigation.HoldController` heading 0 -> 90 deg.

The first two exercise the PX4-like inner loops alone (open outer loop), the last two the loop the
harness flies. Calm air: turbulence draws one random number per frame, so runs at two rates see
different gusts and cannot be compared sample by sample.

:func:`deviation` gives the largest absolute differences of two runs of the same manoeuvre:
roll and pitch (deg), airspeed (m/s), horizontal position (m), height (m), course (deg).
``benchmarks/bench_jsbsim.py:trajectory_check`` prints them for several rates against the
reference; ``tests/test_jsbsim_dynamics.py`` holds the default rate to the tolerances stated in
docs/dynamics.md.
"""

from __future__ import annotations

import numpy as np

from common.types import AttitudeSetpoint
from sim_bridge.dynamics import JSBSimVehicle, steady_thrust_for_speed
from sim_bridge.navigation import HoldController, wrap180

MANOEUVRES = ("roll", "pitch", "speed", "heading")
SAMPLE_S = 0.1
"""Sampling period of the trajectories, s (the harness's control period)."""
DURATION_S = 20.0
STEP_AT_S = 2.0
COLUMNS = ("time", "roll", "pitch", "airspeed", "x", "y", "height", "course")
"""Columns of :func:`step_trajectory`: s, deg, deg, m/s, m North, m East, m, deg."""


def step_trajectory(manoeuvre: str, fdm_rate_hz: float, inner_loops: str = "jsbsim") -> np.ndarray:
    """One manoeuvre of :data:`MANOEUVRES` at ``fdm_rate_hz``: :data:`COLUMNS` every 0.1 s."""
    if manoeuvre not in MANOEUVRES:
        raise ValueError(f"manoeuvre must be one of {MANOEUVRES}, got {manoeuvre!r}")
    v = JSBSimVehicle(fdm_rate_hz=fdm_rate_hz, inner_loops=inner_loops)  # type: ignore[arg-type]
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
    hold = HoldController()
    thrust = steady_thrust_for_speed(15.0)
    step = round(STEP_AT_S / SAMPLE_S)
    rows = []
    for i in range(round(DURATION_S / SAMPLE_S)):
        s = v.state()
        if manoeuvre == "roll":
            sp = AttitudeSetpoint(0.0 if i < step else 30.0, 2.0, 0.0, thrust)
        elif manoeuvre == "pitch":
            sp = AttitudeSetpoint(0.0, 8.0 if step <= i < step + 40 else 2.0, 0.0, thrust)
        elif manoeuvre == "speed":
            speed = 15.0 if i < step else 20.0
            sp = hold.update(s, speed=speed, heading=0.0, height=100.0, dt=SAMPLE_S)
        else:
            heading = 0.0 if i < step else 90.0
            sp = hold.update(s, speed=15.0, heading=heading, height=100.0, dt=SAMPLE_S)
        v.step(sp, SAMPLE_S)
        f = v.full_state()
        rows.append((f.time, f.roll, f.pitch, f.airspeed, f.x, f.y, f.height, f.course))
    return np.array(rows)


def deviation(a: np.ndarray, b: np.ndarray) -> dict[str, float]:
    """Largest |a - b| of two :func:`step_trajectory` runs of one manoeuvre, sample by sample."""
    d = np.abs(a - b)
    return {
        "roll_deg": float(d[:, 1].max()),
        "pitch_deg": float(d[:, 2].max()),
        "airspeed_mps": float(d[:, 3].max()),
        "position_m": float(np.hypot(a[:, 4] - b[:, 4], a[:, 5] - b[:, 5]).max()),
        "height_m": float(d[:, 6].max()),
        "course_deg": float(np.abs([wrap180(x) for x in a[:, 7] - b[:, 7]]).max()),
    }
