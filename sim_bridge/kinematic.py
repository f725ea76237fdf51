"""A fast point-mass fixed-wing model driven by PX4 fixed-wing offboard attitude setpoints.

Transition dynamics (integrated with explicit Euler at ``dt_max`` or finer), frame X North,
Y East, height up, metres; angles degrees; speeds m/s:

    φ̇ = clip((clip(φ_sp, ±roll_limit) − φ) / roll_tau, ±roll_rate_max)   bank follows the setpoint
    θ̇ = (clip(θ_sp, pitch_min, pitch_max) − θ) / pitch_tau
    V̇ = (V_ss(thrust) − V) / speed_tau + n_v,  V_ss = V_min + (V_max − V_min)·thrust,
         V clipped to [V_min, V_max]                                   airspeed lags thrust
    ψ̇ = g·tan φ / V + n_ψ                                             coordinated turn
    ḣ = V·sin θ,  Ẋ = V·cos θ·cos ψ,  Ẏ = V·cos θ·sin ψ                  no wind

n_ψ (deg/s) and n_v (m/s²) are optional Ornstein–Uhlenbeck disturbances with standard
deviations ``heading_noise`` / ``speed_noise`` and correlation time ``noise_tau``: the paper's
Assumption 1, "actual speed and heading oscillate a little around the desired ones". With both
at 0 no random numbers are drawn. The yaw of the setpoint is ignored, as PX4 fixed-wing does
outside its turn coordination.

The state is a float64 array (see the ``S_*`` indices); :func:`kinematic_step` is compiled and
shared by :class:`KinematicVehicle` and the in-process fast loop.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from common import interrupts
from common import px4_defaults as px4
from common.types import AttitudeSetpoint, VehicleState

S_X, S_Y, S_H, S_V, S_PSI, S_PHI, S_THETA, S_NPSI, S_NV, S_T = range(10)
STATE_SIZE = 10
G = 9.80665


class KinematicParams(NamedTuple):
    """Limits and time constants. Defaults follow PX4 fixed-wing defaults where PX4 has them."""

    speed_min: float = px4.FW_AIRSPD_MIN  # FW_AIRSPD_MIN-like floor, m/s
    speed_max: float = px4.FW_AIRSPD_MAX  # FW_AIRSPD_MAX-like ceiling, m/s
    roll_limit: float = px4.FW_R_LIM  # FW_R_LIM, deg
    roll_rate_max: float = 70.0  # FW_R_RMAX, deg/s
    roll_tau: float = 0.4  # FW_R_TC, s
    pitch_max: float = px4.FW_P_LIM_MAX  # FW_P_LIM_MAX, deg
    pitch_min: float = px4.FW_P_LIM_MIN  # FW_P_LIM_MIN, deg
    pitch_tau: float = 0.4  # FW_P_TC, s
    speed_tau: float = 2.0  # airspeed lag, s
    heading_noise: float = 0.0  # std of the turn-rate disturbance, deg/s
    speed_noise: float = 0.0  # std of the acceleration disturbance, m/s²
    noise_tau: float = 2.0  # correlation time of both disturbances, s
    dt_max: float = 0.1  # largest integration step, s


@njit(cache=True)
def kinematic_reset(
    state: np.ndarray, x: float, y: float, height: float, speed: float, heading: float
) -> None:
    """Wings level at the given pose (m, m, m, m/s, deg), disturbances zero, time 0."""
    state[:] = 0.0
    state[S_X], state[S_Y], state[S_H] = x, y, height
    state[S_V], state[S_PSI] = speed, heading % 360.0


@njit(cache=True)
def kinematic_step(
    state: np.ndarray,
    p: KinematicParams,
    roll_sp: float,
    pitch_sp: float,
    thrust: float,
    dt: float,
    rng: np.random.Generator,
) -> None:
    """Advance ``state`` by ``dt`` seconds holding the attitude setpoint (deg, deg, 0..1)."""
    n, h, a, b = step_constants(p, dt)
    kinematic_step_with(state, p, roll_sp, pitch_sp, thrust, n, h, a, b, rng)


@njit(cache=True)
def step_constants(p: KinematicParams, dt: float) -> tuple[int, float, float, float]:
    """What a ``dt``-s :func:`kinematic_step` derives from ``p`` alone: (sub-steps n, their
    length h s, the disturbances' AR(1) factors a = exp(-h / noise_tau), b = sqrt(1 - a²); a
    and b 0 without disturbances). A loop of equal steps computes them once."""
    n = max(1, int(math.ceil(dt / p.dt_max - 1e-9)))
    h = dt / n
    a = b = 0.0
    if p.heading_noise > 0.0 or p.speed_noise > 0.0:
        a = math.exp(-h / p.noise_tau)
        b = math.sqrt(1.0 - a * a)
    return n, h, a, b


@njit(cache=True)
def kinematic_step_with(
    state: np.ndarray,
    p: KinematicParams,
    roll_sp: float,
    pitch_sp: float,
    thrust: float,
    n: int,
    h: float,
    a: float,
    b: float,
    rng: np.random.Generator,
) -> None:
    """:func:`kinematic_step` with its :func:`step_constants` given (bit for bit the same)."""
    roll_sp = min(max(roll_sp, -p.roll_limit), p.roll_limit)
    pitch_sp = min(max(pitch_sp, p.pitch_min), p.pitch_max)
    v_ss = p.speed_min + (p.speed_max - p.speed_min) * min(max(thrust, 0.0), 1.0)
    noisy = p.heading_noise > 0.0 or p.speed_noise > 0.0
    for _ in range(n):
        if noisy:
            state[S_NPSI] = a * state[S_NPSI] + p.heading_noise * b * rng.normal()
            state[S_NV] = a * state[S_NV] + p.speed_noise * b * rng.normal()
        _substep(state, p, roll_sp, pitch_sp, v_ss, h)


@njit(cache=True)
def kinematic_step_calm(
    state: np.ndarray,
    p: KinematicParams,
    roll_sp: float,
    pitch_sp: float,
    thrust: float,
    dt: float,
) -> None:
    """:func:`kinematic_step` for parameters without disturbances (``heading_noise`` and
    ``speed_noise`` 0), bit for bit the same, without the Generator argument: passing one costs
    numba's dispatcher ~10 µs a call (its type is looked up through ctypes each time), more than
    the step itself — the emulated PX4 calls this 100 times per simulated second."""
    n = max(1, int(math.ceil(dt / p.dt_max - 1e-9)))
    h = dt / n
    roll_sp = min(max(roll_sp, -p.roll_limit), p.roll_limit)
    pitch_sp = min(max(pitch_sp, p.pitch_min), p.pitch_max)
    v_ss = p.speed_min + (p.speed_max - p.speed_min) * min(max(thrust, 0.0), 1.0)
    for _ in range(n):
        _substep(state, p, roll_sp, pitch_sp, v_ss, h)


@njit(cache=True)
def _substep(
    state: np.ndarray, p: KinematicParams, roll_sp: float, pitch_sp: float, v_ss: float, h: float
) -> None:
    """One explicit-Euler step of ``h`` s with clipped setpoints (the disturbances as they are)."""
    roll_rate = (roll_sp - state[S_PHI]) / p.roll_tau
    roll_rate = min(max(roll_rate, -p.roll_rate_max), p.roll_rate_max)
    state[S_PHI] += roll_rate * h
    state[S_THETA] += (pitch_sp - state[S_THETA]) / p.pitch_tau * h
    v = state[S_V]
    psi_dot = math.degrees(G * math.tan(math.radians(state[S_PHI])) / v) + state[S_NPSI]
    theta = math.radians(state[S_THETA])
    psi = math.radians(state[S_PSI])
    # level flight holds theta at exactly ±0 (height held, no pitch command): cos(±0) = 1 and
    # sin(±0) = ±0 exactly, so skipping the two calls there gives the same bits
    cos_theta = 1.0 if theta == 0.0 else math.cos(theta)
    sin_theta = theta if theta == 0.0 else math.sin(theta)
    state[S_X] += v * cos_theta * math.cos(psi) * h
    state[S_Y] += v * cos_theta * math.sin(psi) * h
    state[S_H] += v * sin_theta * h
    psi_new = state[S_PSI] + psi_dot * h
    if psi_new < 0.0 or psi_new >= 360.0:
        psi_new %= 360.0
    state[S_PSI] = psi_new
    v += ((v_ss - v) / p.speed_tau + state[S_NV]) * h
    state[S_V] = min(max(v, p.speed_min), p.speed_max)
    state[S_T] += h


class KinematicVehicle:
    """The kinematic model behind the :class:`sim_bridge.vehicle.Vehicle` interface."""

    def __init__(self, params: KinematicParams | None = None) -> None:
        self.params = params or KinematicParams()
        self.x = np.zeros(STATE_SIZE)
        self._rng = np.random.default_rng(0)
        self._compiled_for: KinematicParams | None = None
        self._compiled: Any = None

    def reset(
        self,
        *,
        x: float,
        y: float,
        height: float,
        speed: float,
        heading: float,
        rng: np.random.Generator,
    ) -> None:
        """Start airborne, wings level, at the pose (m, m, m, m/s, deg); time 0 s."""
        self._rng = rng
        kinematic_reset(self.x, x, y, height, speed, heading)

    @property
    def rng(self) -> np.random.Generator:
        """The Generator of the disturbances (given at :meth:`reset`); compiled loops that
        advance :attr:`x` with :func:`kinematic_step` themselves draw from it."""
        return self._rng

    def step(self, setpoint: AttitudeSetpoint, dt: float) -> None:
        """Hold ``setpoint`` for ``dt`` s of simulation time."""
        p = self.params
        step = self._compiled if p is self._compiled_for else self._entry_point(p)
        roll, pitch, thrust = float(setpoint.roll), float(setpoint.pitch), float(setpoint.thrust)
        if p.heading_noise > 0.0 or p.speed_noise > 0.0:
            interrupts.hold()  # the Generator's unboxing runs Python: common/interrupts.py
            try:
                step(self.x, p, roll, pitch, thrust, float(dt), self._rng)
            finally:
                interrupts.release()
        else:
            step(self.x, p, roll, pitch, thrust, float(dt))

    def _entry_point(self, p: KinematicParams) -> Any:
        """The compiled entry point of :func:`kinematic_step` (``p`` with disturbances) or
        :func:`kinematic_step_calm` for ``p``'s types (float64 state and setpoints, a
        Generator): the machine code numba's dispatcher would call, without its type look-up
        of every argument on every call (the Generator's through ctypes: about half of a 16 µs
        call; the 13-float ``p``'s a few µs). Found, or compiled, once per ``params`` object."""
        if p.heading_noise > 0.0 or p.speed_noise > 0.0:
            fn: Any = kinematic_step
            args: tuple[Any, ...] = (self.x, p, 0.0, 0.0, 0.0, 0.0, self._rng)
        else:
            fn, args = kinematic_step_calm, (self.x, p, 0.0, 0.0, 0.0, 0.0)
        sig = tuple(fn.typeof_pyval(a) for a in args)
        if sig not in fn.overloads:
            fn.compile(sig)
        self._compiled, self._compiled_for = fn.overloads[sig].entry_point, p
        return self._compiled

    def state(self) -> VehicleState:
        """Position, height, airspeed, heading and time in the agent's frame."""
        s = self.x.tolist()  # Python floats: the guidance's arithmetic on them is cheaper
        return VehicleState(s[S_X], s[S_Y], s[S_H], s[S_V], s[S_PSI], s[S_T])

    @property
    def roll(self) -> float:
        """Current bank angle, degrees (right wing down positive)."""
        return float(self.x[S_PHI])

    @property
    def pitch(self) -> float:
        """Current pitch angle, degrees (nose up positive)."""
        return float(self.x[S_THETA])
