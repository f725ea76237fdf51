"""The airframe of one emulated vehicle: its flight model and the ground truth it flies.

State in the local frame: x North, y East, height up (m), airspeed (m/s), course (deg clockwise
from North), time (simulation s). On the ground (disarmed, or before a launch) the vehicle sits
at home, speed 0, on the launch heading. A launch resets the model airborne (a hand launch, see
:mod:`.flight`). A model step that raises (e.g. a JSBSim flight-envelope error) or leaves a
state that is not finite is a crash: counted here, acted on by the vehicle (it disarms).

The yaw rate (deg/s) is measured over the model's own frame: a model whose frame is longer than
the physics step (JSBSim at 50 Hz under 0.01 s steps) advances every few steps and holds between,
so the rate is the heading change of the last frame over that frame's duration.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from common.types import AttitudeSetpoint, VehicleState
from sim_bridge.vehicle import Vehicle

log = logging.getLogger(__name__)


class Airframe:
    """The flight model of one vehicle and its current state (see the module docstring).

    Args:
        model: the flight model (kinematic or JSBSim).
        rng: the vehicle's random generator (a launch resets the model with it).
        home: local home (x, y, height) m, where the vehicle sits on the ground.
        heading: the launch heading, deg.
        sysid: the vehicle's MAVLink system id (for log lines).
    """

    def __init__(
        self,
        model: Vehicle,
        rng: np.random.Generator,
        *,
        home: tuple[float, float, float],
        heading: float,
        sysid: int,
    ) -> None:
        self._model = model
        self._rng = rng
        self._heading = heading
        self._sysid = sysid
        self._state = VehicleState(*home, 0.0, heading % 360.0, 0.0)
        self._launched = False
        self._crashes = 0
        self._prev_heading = self._state.heading
        self._yawspeed = 0.0
        self._model_time = math.nan  # the model's own time at the last heading sample, s
        self._ticks = 0  # physics steps since the model last advanced

    # -- what it is -----------------------------------------------------------------------
    @property
    def model(self) -> Vehicle:
        """The flight model."""
        return self._model

    @property
    def state(self) -> VehicleState:
        """The current state (local frame, time = simulation s)."""
        return self._state

    @property
    def launched(self) -> bool:
        """True while in the air (from a launch until disarmed)."""
        return self._launched

    @property
    def crashes(self) -> int:
        """Crashes so far (a model step that raised or left a non-finite state)."""
        return self._crashes

    @property
    def yawspeed(self) -> float:
        """Yaw rate over the model's last frame, deg/s (see the module docstring)."""
        return self._yawspeed

    def attitude(self) -> tuple[float, float]:
        """The model's (roll, pitch), deg (0, 0 for a model without an attitude)."""
        m = self._model
        if hasattr(m, "full_state"):
            fs = m.full_state()
            return fs.roll, fs.pitch
        return float(getattr(m, "roll", 0.0)), float(getattr(m, "pitch", 0.0))

    # -- what happens to it ---------------------------------------------------------------
    def launch(self, x: float, y: float, height: float, *, speed: float, sim_time: float) -> None:
        """Reset the model airborne at local (x, y, height) m, ``speed`` m/s on the launch
        heading; the state then is the model's at ``sim_time`` s."""
        self._model.reset(
            x=x, y=y, height=height, speed=speed, heading=self._heading, rng=self._rng
        )
        self._launched = True
        self._state = self._model_state(sim_time)

    def land(self, home: tuple[float, float, float], sim_time: float) -> None:
        """Back on the ground at local ``home`` (x, y, height) m (disarmed) at ``sim_time`` s."""
        self._launched = False
        self._state = VehicleState(*home, 0.0, self._heading % 360.0, sim_time)

    def rest(self, sim_time: float) -> None:
        """A physics step on the ground: the state holds, its time is ``sim_time`` s."""
        self._state = self._state._replace(time=sim_time)

    def fly(self, setpoint: AttitudeSetpoint, dt: float) -> Exception | None:
        """Hold ``setpoint`` (deg, deg, deg, thrust 0..1) for ``dt`` s; None, or the exception
        of a crash (counted)."""
        try:
            self._model.step(setpoint, dt)
        except Exception as exc:  # e.g. a flight-envelope error of the JSBSim model
            self._crashes += 1
            return exc
        return None

    def sample(self, sim_time: float, dt: float) -> bool:
        """Take the model's state after a step of ``dt`` s (time ``sim_time`` s) and the yaw
        rate; False for a state that is not finite (a crash, counted; the state is kept)."""
        model = self._model.state()
        # the model's state at the clock's time (as ``_replace(time=...)``, without its
        # keyword machinery: this runs every physics step)
        state = VehicleState(model.x, model.y, model.height, model.speed, model.heading, sim_time)
        # one sum is finite exactly when every term is (a NaN or ±inf anywhere spreads; no
        # state component comes near overflowing a double)
        if not math.isfinite(state.x + state.y + state.height + state.speed + state.heading):
            self._crashes += 1
            log.error("vehicle %d: non-finite model state %s: crash", self._sysid, state)
            return False
        self._state = state
        self._ticks += 1
        model_time = model.time
        if model_time != self._model_time:
            d = (state.heading - self._prev_heading + 180.0) % 360.0 - 180.0
            self._yawspeed = d / dt if self._ticks == 1 else d / (dt * self._ticks)
            self._prev_heading = state.heading
            self._model_time = model_time
            self._ticks = 0
        return True

    def _model_state(self, sim_time: float) -> VehicleState:
        return self._model.state()._replace(time=sim_time)
