"""The one interface every vehicle model implements.

A vehicle advances its own simulation clock; callers never use the wall clock. Frame: X North,
Y East, metres; height positive up; degrees; m/s.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np

from common.types import AttitudeSetpoint, VehicleState


@runtime_checkable
class Vehicle(Protocol):
    """A fixed-wing UAV model driven by PX4 fixed-wing offboard attitude setpoints."""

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
        """Start a new episode airborne at the given pose (m, m, m, m/s, deg); time = 0 s.

        ``rng`` is the only source of randomness (noise, turbulence) for the episode.
        """
        ...

    def step(self, setpoint: AttitudeSetpoint, dt: float) -> None:
        """Hold ``setpoint`` for ``dt`` seconds of simulation time and advance."""
        ...

    def state(self) -> VehicleState:
        """The current state in the agent's frame (time = simulation seconds since reset)."""
        ...
