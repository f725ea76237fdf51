"""The weather of a JSBSim episode: steady wind and JSBSim's turbulence models.

Wind is the velocity of the air (towards North / East, m/s); :meth:`~sim_bridge.dynamics.
JSBSimVehicle.reset` starts the aircraft in wind-relative level flight, so an episode begins
without a sideslip transient.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

TURBULENCE_TYPE = {"none": 0, "dryden": 3, "tustin": 4}
"""JSBSim ``atmosphere/turb-type`` of each :attr:`Weather.turbulence` (0 off, 3 ttMilspec,
4 ttTustin)."""


@dataclass(frozen=True)
class Weather:
    """Steady wind and JSBSim turbulence for an episode.

    Attributes:
        wind_north_mps, wind_east_mps: steady wind velocity (towards North / East), m/s.
        turbulence: ``"none"``, ``"dryden"`` (JSBSim ttMilspec, MIL-F-8785C Dryden forms) or
            ``"tustin"`` (ttTustin, the same spectra discretised with Tustin's method).
        severity: MIL-F-8785C probability-of-exceedance index 0..7 (JSBSim
            ``atmosphere/turbulence/milspec/severity``: 3 light, 4 moderate, 6 severe).
        windspeed_20ft_mps: wind speed at 20 ft AGL that scales the low-altitude intensities,
            m/s (light 7.6, moderate 15.2, severe 22.9 in JSBSim's reference table).
    """

    wind_north_mps: float = 0.0
    wind_east_mps: float = 0.0
    turbulence: Literal["none", "dryden", "tustin"] = "none"
    severity: int = 0
    windspeed_20ft_mps: float = 7.6
