"""JSBSim flight dynamics for the ``aerosonde_mini`` fixed-wing UAV, behind the Vehicle Protocol.

:class:`JSBSimVehicle` flies ``sim_bridge/aircraft/aerosonde_mini`` (2.5 kg, 2.0 m span, electric;
derivatives and deviations documented in the XML) under the PX4-like attitude/rate loops of
:mod:`sim_bridge.autopilot`. They run either as JSBSim FCS components inside every
``fdm.run()`` (``inner_loops="jsbsim"``, the default: ``Systems/px4_fw_att_control.xml``) or in
Python between ``fdm.run()`` calls (``inner_loops="python"``); both take their gains from
:class:`~sim_bridge.autopilot.FwAttitudeParams` and give the same commands for the same
measurements (``tests/test_autopilot.py``: equal to 1e-12 along a flown trajectory). The FCS
loops act in the frame they measure; the Python loops one frame later.

Frames and units: local tangent plane at a geodetic origin given to the constructor, X North,
Y East, metres, height positive up above the origin's altitude; degrees; m/s. Local <-> geodetic
is an equirectangular projection on the WGS-84 ellipsoid (meridian and prime-vertical radii at
the origin), measured against the WGS-84 local tangent plane (pymap3d ``geodetic2enu``): 0.07 m
at the region's far corner (450 m N, 600 m E), 0.37 m at 2 km East, 2.2 m at 5 km East. It is
the model's own world; PX4's local frame (and :class:`common.geodesy.GeoOrigin`) is PX4's
spherical azimuthal-equidistant projection, 1.8 m from this one at that corner.

Episodes: :meth:`JSBSimVehicle.reset` builds a new ``FGFDMExec`` (about 3 ms), so an episode
depends only on its arguments and the ``rng``: two resets with equal seeds give bit-identical
trajectories. JSBSim's own turbulence generator is seeded from ``rng``. Re-using one
``FGFDMExec`` (``reset_to_initial_conditions`` with the FCS properties restored) is not
bit-identical: the initial-condition object keeps state (the first frame's velocities differ in
the last bits) and the turbulence differs from the second frame (docs/dynamics.md).

FDM rate: default 50 Hz (:data:`FDM_RATE_HZ`; the harness sets it from
``dynamics.jsbsim.fdm_rate``, the emulated PX4 uses the default), 100 Hz until the speed work of
issue 17. At 50 Hz the step responses under :class:`sim_bridge.navigation.HoldController` settle
as at 100 Hz to the 0.1 s sample (heading 5 deg in 2.2 s, 90 deg in 8.6 s, speed 15 -> 20 m/s in
7.5 s; peak height error 0.88 / 2.13 / 0.80 m), and the step trajectories of
:mod:`sim_bridge.rate_check` stay within 1.72 deg of roll, 0.27 deg of pitch, 0.027 m/s and
0.39 m of the 100 Hz ones -- about as far as the 100 Hz trajectories are from converged (1000 Hz)
ones (1.52 deg, 0.23 deg, 0.022 m/s, 0.37 m): the error is first order in the frame time (the
loops act on the frame's state, the surfaces one frame later). ``tests/test_jsbsim_dynamics.py``
holds these tolerances; docs/dynamics.md has the tables and the learned policy's goal fraction at
both rates. A ``step`` shorter than a frame (the emulator's 0.01 s) carries the fraction over:
the model then advances one frame every second call. The HIL simulator (``sim_bridge.px4sim``)
runs the same model at PX4's sensor rate (250 Hz), where PX4 itself closes the loops.

Speed (``benchmarks/bench_jsbsim.py``, docs/dynamics.md has the full table): see there; in short
the FCS inner loops cost ~2.2 us per FDM step in C++, the Python ones ~6 us, and a reset (new
FGFDMExec) ~3-5 ms.

Level-flight throttle for a steady airspeed (ISA at the default origin, 588 m MSL = 100 m above
it, no wind; 30 s settle, mean of the next 10 s under :class:`sim_bridge.navigation.HoldController`;
``benchmarks/bench_jsbsim.py:thrust_table`` re-measures it). Elevator at 10 m/s is -24 deg of
the +-30 deg travel, alpha 8.9 deg (stall 12.6 deg):

    ==========  =============
    speed m/s   thrust (0..1)
    ==========  =============
      10.0      0.372
      12.0      0.402
      14.0      0.460
      15.0      0.490
      16.0      0.521
      18.0      0.585
      20.0      0.651
    ==========  =============

:func:`steady_thrust_for_speed` interpolates this table (the guidance's trim feed-forward).

The model's value types have modules of their own and are importable from here too: the limits
and their error (:mod:`sim_bridge.flight_envelope`), the weather (:mod:`sim_bridge.weather`), the
JSBSim properties it reads and writes and its :class:`FullState` (:mod:`sim_bridge.jsbsim_props`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import fields
from pathlib import Path
from typing import Literal

import numpy as np

from common.geodesy import radii_of_curvature
from common.px4_defaults import HOME_ALT, HOME_LAT, HOME_LON
from common.types import AttitudeSetpoint, DesiredAttitude, VehicleState
from sim_bridge.aircraft_render import rendered_root
from sim_bridge.autopilot import (
    ActuatorCommand,
    FwAttitudeController,
    FwAttitudeParams,
    Measurement,
)
from sim_bridge.flight_envelope import Envelope, FlightEnvelopeError, raise_violation
from sim_bridge.jsbsim_props import (
    AP_OUT_PROPS,
    CMD_PROPS,
    FT,
    MEAS_PROPS,
    SP_PROPS,
    STATE_PROPS,
    FullState,
    read_full_state,
)
from sim_bridge.weather import TURBULENCE_TYPE, Weather

__all__ = [  # the model's interface (its value types live in their own modules)
    "AIRCRAFT",
    "FDM_RATE_HZ",
    "FT",
    "PACKAGE_DIR",
    "Envelope",
    "FlightEnvelopeError",
    "FullState",
    "InnerLoops",
    "JSBSimVehicle",
    "Weather",
    "steady_thrust_for_speed",
]

AIRCRAFT = "aerosonde_mini"
PACKAGE_DIR = Path(__file__).resolve().parent
"""The folder of the model's source, aircraft/<name>/ (loaded rendered: aircraft_render)."""

_DEG = math.pi / 180.0

FDM_RATE_HZ = 50.0
"""Default JSBSim frame rate, Hz: integration and the PX4-like inner loops (module docstring)."""

# Measured steady level-flight thrust (see module docstring); speed m/s -> thrust 0..1.
_STEADY_SPEEDS = (10.0, 12.0, 14.0, 15.0, 16.0, 18.0, 20.0)
_STEADY_THRUSTS = (0.372, 0.402, 0.460, 0.490, 0.521, 0.585, 0.651)


def steady_thrust_for_speed(speed_mps: float) -> float:
    """Throttle (0..1) that holds ``speed_mps`` (m/s airspeed) in level flight, interpolated.

    Linear interpolation of the measured table in the module docstring; clamped at its ends.
    """
    return float(np.interp(speed_mps, _STEADY_SPEEDS, _STEADY_THRUSTS))


def _radii(lat_deg: float) -> tuple[float, float]:
    return radii_of_curvature(lat_deg)  # the one WGS-84 definition (agent/frame.py)


InnerLoops = Literal["jsbsim", "python"]


class JSBSimVehicle:
    """The Vehicle Protocol on JSBSim: ``aerosonde_mini`` under the PX4-like autopilot.

    Args:
        origin_lat_deg, origin_lon_deg, origin_alt_m: geodetic origin of the local frame
            (default: PX4 SITL's home, Zurich), degrees and metres above mean sea level.
        fdm_rate_hz: JSBSim integration and autopilot rate, Hz (default :data:`FDM_RATE_HZ`, 50;
            see the module docstring).
        weather: steady wind and turbulence (default calm).
        autopilot_params: PX4 parameters of the inner loops (both options).
        envelope: limits checked after every :meth:`step`.
        inner_loops: where the PX4-like attitude/rate loops run: ``"jsbsim"`` (default; FCS
            components of ``Systems/px4_fw_att_control.xml``, inside every ``fdm.run()``) or
            ``"python"`` (:class:`~sim_bridge.autopilot.FwAttitudeController` between
            ``fdm.run()`` calls, one frame later). Same loops, gains and limits; the module
            docstring compares their speed and step responses.
    """

    def __init__(
        self,
        *,
        origin_lat_deg: float = HOME_LAT,
        origin_lon_deg: float = HOME_LON,
        origin_alt_m: float = HOME_ALT,
        fdm_rate_hz: float = FDM_RATE_HZ,
        weather: Weather | None = None,
        autopilot_params: FwAttitudeParams | None = None,
        envelope: Envelope | None = None,
        inner_loops: InnerLoops = "jsbsim",
    ) -> None:
        if fdm_rate_hz <= 0.0:
            raise ValueError(f"fdm_rate_hz must be positive, got {fdm_rate_hz}")
        if inner_loops not in ("jsbsim", "python"):
            raise ValueError(f"inner_loops must be 'jsbsim' or 'python', got {inner_loops!r}")
        self.origin = (origin_lat_deg, origin_lon_deg, origin_alt_m)
        self.fdm_rate_hz = float(fdm_rate_hz)
        self.weather = weather or Weather()
        self.envelope = envelope or Envelope()
        self.inner_loops = inner_loops
        self.autopilot = FwAttitudeController(autopilot_params)
        self._m_per_deg_lat, self._m_per_deg_lon = (
            math.pi / 180.0 * r for r in _radii(origin_lat_deg)
        )
        self._fdm = None
        self._root: str | None = None  # the rendered model's folder, on the first reset
        self._fcs = inner_loops == "jsbsim"
        self._whole_dt: float | None = None  # a dt of a whole number of frames, and that number
        self._whole_n = 0
        self._height0 = 0.0
        self._state: VehicleState | None = None
        self._last_command: ActuatorCommand | None = ActuatorCommand(0.0, 0.0, 0.0, 0.0)

    # -- episode ----------------------------------------------------------------------------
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
        """Start airborne in level flight at (x, y, height) m, ``speed`` m/s, ``heading`` deg."""
        fdm = self._new_exec()
        fdm.set_dt(1.0 / self.fdm_rate_hz)
        w = self.weather
        seed = int(rng.integers(1, 2**31 - 1))
        fdm["simulation/randomseed"] = seed
        lat0, lon0, alt0 = self.origin
        fdm["ic/lat-geod-deg"] = lat0 + x / self._m_per_deg_lat
        fdm["ic/long-gc-deg"] = lon0 + y / self._m_per_deg_lon
        fdm["ic/h-sl-ft"] = (alt0 + height) / FT
        fdm["ic/terrain-elevation-ft"] = (alt0 - 1000.0) / FT
        # Attitude first, then the ground velocity = air velocity along the heading + wind, so
        # the episode starts in wind-relative level flight (no sideslip transient).
        alpha = _trim_alpha(speed)
        fdm["ic/phi-rad"] = 0.0
        fdm["ic/theta-rad"] = alpha
        fdm["ic/psi-true-deg"] = heading % 360.0
        psi = math.radians(heading)
        fdm["ic/vn-fps"] = (speed * math.cos(psi) + w.wind_north_mps) / FT
        fdm["ic/ve-fps"] = (speed * math.sin(psi) + w.wind_east_mps) / FT
        fdm["ic/vd-fps"] = 0.0
        if not fdm.run_ic():
            raise RuntimeError("JSBSim run_ic failed")
        fdm["atmosphere/wind-north-fps"] = w.wind_north_mps / FT
        fdm["atmosphere/wind-east-fps"] = w.wind_east_mps / FT  # run_ic clears the wind
        if w.turbulence != "none":
            fdm["atmosphere/randomseed"] = seed
            fdm["atmosphere/turb-type"] = TURBULENCE_TYPE[w.turbulence]
            fdm["atmosphere/turbulence/milspec/severity"] = int(w.severity)
            fdm["atmosphere/turbulence/milspec/windspeed_at_20ft_AGL-fps"] = (
                w.windspeed_20ft_mps / FT
            )
        else:
            fdm["atmosphere/turb-type"] = 0
        # No propulsion/set-running: its steady-state search cost 0.8 ms per reset and left the
        # trajectory bit-identical (a brushless_dc_motor runs whenever it is commanded; the
        # propeller spins up from 0 rpm in ~0.3 s, airspeed dips ~0.25 m/s at 15 m/s).
        self.autopilot.reset()
        pm = fdm.get_property_manager()

        def node(name: str):
            return pm.get_node(name, False)

        self._meas = [node(p) for p in MEAS_PROPS]
        self._cmd = [node(p) for p in CMD_PROPS]
        self._sp = [node(p).set_double_value for p in SP_PROPS]
        self._ap_out = [node(p).get_double_value for p in AP_OUT_PROPS]
        self._get = [node(p).get_double_value for p in STATE_PROPS]
        self._engaged = node("ap/engaged")  # the parameters are in the rendered model
        self._fcs = self.inner_loops == "jsbsim"  # read per episode, as the envelope is
        self._engaged.set_double_value(1.0 if self._fcs else 0.0)
        self._run = fdm.run
        self._fdm = fdm
        self._dt = 1.0 / self.fdm_rate_hz
        self._frames_owed = 0.0
        self._whole_dt = None
        self._height0 = height
        env = self.envelope  # read per episode: the envelope may be replaced between episodes
        self._limits = (
            env.min_airspeed_mps,
            env.max_airspeed_mps,
            env.max_abs_roll_deg,
            env.max_abs_pitch_deg,
            env.max_abs_alpha_deg,
            env.max_height_change_m,
        )
        self._last_command = ActuatorCommand(0.0, 0.0, 0.0, steady_thrust_for_speed(speed))
        self._check()

    def _new_exec(self):
        """A new ``FGFDMExec`` with ``aerosonde_mini`` loaded, rendered for this vehicle's PX4
        parameters and FDM rate (:mod:`sim_bridge.aircraft_render`)."""
        os.environ.setdefault("JSBSIM_DEBUG", "0")  # no banner on the first FGFDMExec
        import jsbsim

        if self._root is None:
            params = {
                f.name: float(getattr(self.autopilot.params, f.name))
                for f in fields(FwAttitudeParams)
            }
            self._root = str(rendered_root(AIRCRAFT, params, self.fdm_rate_hz))
        fdm = jsbsim.FGFDMExec(root_dir=self._root)
        fdm.set_debug_level(0)
        fdm.disable_output()
        fdm.set_aircraft_path("aircraft")
        fdm.set_engine_path(f"aircraft/{AIRCRAFT}/Engines")
        fdm.set_systems_path(f"aircraft/{AIRCRAFT}")
        if not fdm.load_model(AIRCRAFT):
            raise RuntimeError(f"JSBSim could not load {AIRCRAFT} from {self._root}")
        return fdm

    # -- stepping ---------------------------------------------------------------------------
    def step(self, setpoint: AttitudeSetpoint, dt: float) -> None:
        """Hold the attitude setpoint (deg, thrust 0..1) for ``dt`` s; then check the envelope.

        Raises:
            FlightEnvelopeError: a non-finite setpoint (named ``fcs/roll-sp-rad`` etc.) or a
                state outside :class:`Envelope` after the step.
        """
        if self._fdm is None:
            self._require()
        self._hold(setpoint.roll, setpoint.pitch, setpoint.thrust, setpoint, dt)

    def step_guided(
        self,
        law: Callable[..., tuple[float, float, float, float]],
        params: object,
        desired: DesiredAttitude,
        dt: float,
    ) -> None:
        """:meth:`step` on the attitude setpoint ``law`` gives for ``desired`` and this
        vehicle's state, in one call (the world loop's control step).

        ``law(params, desired speed m/s, heading deg, height m, speed, heading, height)`` returns
        (roll deg, pitch deg, yaw deg, thrust 0..1): the guidance law of
        :func:`groundstation.guidance.guide_function` as plain Python, with the same arguments
        in the same order, so the flight is bit for bit that of ``step(guide(desired,
        state()), dt)``; only the setpoint tuple and two calls are saved.

        Raises:
            FlightEnvelopeError: as :meth:`step`.
        """
        s = self._state
        if s is None:
            raise RuntimeError("JSBSimVehicle.reset() must be called before use")
        roll, pitch, yaw, thrust = law(
            params, desired.speed, desired.heading, desired.height, s.speed, s.heading, s.height
        )
        if self._fcs:
            self._hold(roll, pitch, thrust, None, dt)
        else:  # the Python loops take the whole setpoint (the yaw too)
            self._hold(roll, pitch, thrust, AttitudeSetpoint(roll, pitch, yaw, thrust), dt)

    def _hold(
        self,
        roll: float,
        pitch: float,
        thrust: float,
        setpoint: AttitudeSetpoint | None,
        dt: float,
    ) -> None:
        """Hold roll and pitch (deg) and thrust (0..1) for ``dt`` s, then check the envelope;
        ``setpoint`` is those as one tuple (read by the Python inner loops only)."""
        # A whole number of frames with nothing owed (the harness's 0.1 s: 5 frames) is the
        # common case: its count is cached; anything else goes through _frames.
        n = self._whole_n if dt == self._whole_dt else self._frames(dt)
        total = roll + pitch + thrust
        if total - total != 0.0:  # NaN or +-inf in any of the three (or an overflowing sum)
            self._bad_setpoint(roll, pitch, thrust)
        if self._fcs:
            set_roll, set_pitch, set_thrust = self._sp
            set_roll(roll * _DEG)
            set_pitch(pitch * _DEG)
            set_thrust(thrust)
            if self._last_command is not None:  # back from run_actuators
                self._engaged.set_double_value(1.0)
                self._last_command = None
            run = self._run
            for _ in range(n):
                run()
        else:
            assert setpoint is not None  # step_guided builds it for the Python loops
            self._step_python(setpoint, n)
        if n:
            self._check()

    def _frames(self, dt: float) -> int:
        """FDM frames that ``dt`` s of flight take, carrying any fraction of a frame over.

        ``dt`` a whole number of frames (the harness's 0.1 s at 50 Hz: 5) gives exactly that
        number. A shorter ``dt`` (the emulator's 0.01 s steps at 50 Hz) runs a frame every
        second call: the state then holds between frames, as a sampled model's does.
        """
        before = self._frames_owed
        owed = before + dt * self.fdm_rate_hz
        n = int(owed + 1e-6)  # floor, tolerant of the rounding of dt * rate
        self._frames_owed = 0.0 if abs(owed - n) < 1e-6 else owed - n
        if before == 0.0 and self._frames_owed == 0.0:
            self._whole_dt, self._whole_n = dt, n
        else:
            self._whole_dt = None
        return n

    def _step_python(self, setpoint: AttitudeSetpoint, n: int) -> None:
        ap = self.autopilot
        h = self._dt
        run = self._run
        m_roll, m_pitch, m_yaw, m_p, m_q, m_r, m_vt = self._meas
        c_ail, c_elev, c_rud, c_thr = self._cmd
        cmd = self._last_command
        for _ in range(n):
            meas = Measurement(
                m_roll.get_double_value(),
                m_pitch.get_double_value(),
                m_yaw.get_double_value(),
                m_p.get_double_value(),
                m_q.get_double_value(),
                m_r.get_double_value(),
                m_vt.get_double_value() * FT,
            )
            cmd = ap.update(setpoint, meas, h)
            c_ail.set_double_value(cmd.aileron)
            c_elev.set_double_value(-cmd.elevator)  # JSBSim: + is nose down
            c_rud.set_double_value(cmd.rudder)
            c_thr.set_double_value(cmd.throttle)
            run()
        self._last_command = cmd

    def run_actuators(self, command: ActuatorCommand, dt: float) -> None:
        """Bypass the autopilot: hold normalised PX4-sign actuator commands for ``dt`` s."""
        self._require()
        self._engaged.set_double_value(0.0)  # the FCS inner loops stop writing the commands
        c_ail, c_elev, c_rud, c_thr = self._cmd
        c_ail.set_double_value(command.aileron)
        c_elev.set_double_value(-command.elevator)
        c_rud.set_double_value(command.rudder)
        c_thr.set_double_value(command.throttle)
        run = self._run
        n = self._frames(dt)
        for _ in range(n):
            run()
        self._last_command = command
        if n:
            self._check()

    @property
    def last_command(self) -> ActuatorCommand:
        """The actuator command of the last FDM step (PX4 signs), from either inner loop."""
        if self._last_command is not None:
            return self._last_command
        aileron, elevator_jsbsim, rudder, throttle = (get() for get in self._ap_out)
        return ActuatorCommand(aileron, -elevator_jsbsim, rudder, throttle)

    # -- state out --------------------------------------------------------------------------
    def state(self) -> VehicleState:
        """Position (m), height (m), true airspeed (m/s), course over ground (deg), time (s).

        Computed once per :meth:`step` (with the envelope check) and returned from a cache.
        """
        if self._state is None:
            raise RuntimeError("JSBSimVehicle.reset() must be called before use")
        return self._state

    def full_state(self) -> FullState:
        """Attitude, body rates, air/ground speed, lat/lon/alt and more (see :class:`FullState`)."""
        return read_full_state(self._require(), self.state())

    @property  # before def property below, which shadows the builtin in this class body
    def fdm(self):
        """The running episode's JSBSim ``FGFDMExec`` (a new one after every :meth:`reset`):
        its property nodes read without :meth:`property`'s name lookup (the HIL simulator)."""
        return self._require()

    def property(self, name: str) -> float:
        """Any JSBSim property of the running episode (for diagnostics and tests)."""
        return float(self._require()[name])

    # -- internals --------------------------------------------------------------------------
    def _require(self):
        if self._fdm is None:
            raise RuntimeError("JSBSimVehicle.reset() must be called before use")
        return self._fdm

    def _local(self, lat_deg: float, lon_deg: float) -> tuple[float, float]:
        return (
            (lat_deg - self.origin[0]) * self._m_per_deg_lat,
            (lon_deg - self.origin[1]) * self._m_per_deg_lon,
        )

    def _bad_setpoint(self, roll: float, pitch: float, thrust: float) -> None:
        t = self._get[7]()
        for prop, value in zip(SP_PROPS, (roll, pitch, thrust), strict=True):
            if not math.isfinite(value):
                raise FlightEnvelopeError(prop, value, "finite (attitude setpoint)", t)

    def _check(self) -> None:
        """Read the state once, check the envelope, cache the VehicleState.

        The common case (everything inside the envelope) is one chained comparison; only a
        violation takes :func:`~sim_bridge.flight_envelope.raise_violation`, which names the
        property.
        """
        g_lat, g_lon, g_h, g_vt, g_vn, g_ve, g_psi, g_t, g_phi, g_theta, g_a, g_p, g_q, g_r = (
            self._get
        )
        lat, lon, h_msl, vt, vn, ve, t = g_lat(), g_lon(), g_h(), g_vt(), g_vn(), g_ve(), g_t()
        phi, theta, alpha, p, q, r = g_phi(), g_theta(), g_a(), g_p(), g_q(), g_r()
        vt *= FT
        lat0, lon0, alt0 = self.origin
        dh = h_msl - alt0 - self._height0
        v_lo, v_hi, roll, pitch, aoa, dh_max = self._limits
        if not (
            v_lo <= vt <= v_hi
            and -roll <= phi <= roll
            and -pitch <= theta <= pitch
            and -aoa <= alpha <= aoa
            and -dh_max <= dh <= dh_max
            and math.isfinite(p + q + r)  # False for NaN and for +-inf
        ):
            raise_violation(
                self.envelope, vt=vt, phi=phi, theta=theta, alpha=alpha, dh=dh, p=p, q=q, r=r, t=t
            )
        if vn * vn + ve * ve > 0.01:
            course = math.degrees(math.atan2(ve, vn)) % 360.0
        else:
            course = g_psi() % 360.0
        self._state = VehicleState(  # x, y, height, speed, heading, time (positional: faster)
            (lat - lat0) * self._m_per_deg_lat,
            (lon - lon0) * self._m_per_deg_lon,
            h_msl - alt0,
            vt,
            course,
            t,
        )


def _trim_alpha(speed_mps: float, mass_kg: float = 2.5, area_m2: float = 0.40) -> float:
    """Angle of attack, rad, of level flight at sea-level density (the linear lift range)."""
    cl = 2.0 * mass_kg * 9.80665 / (1.225 * max(speed_mps, 8.0) ** 2 * area_m2)
    return min((cl - 0.23) / 5.61, 0.2)
