"""What flight model one vehicle flies — one description for every path.

The in-process world (``harness.inprocess.components.make_vehicles``), the emulated PX4
(:mod:`sim_bridge.px4emu`) and the HIL simulator build their vehicles from a :class:`ModelSpec`
with :func:`build_model`, so an enemy with heading and speed noise (kinematic) or Dryden
turbulence (JSBSim) in-process carries the same noise over the wire. A spec travels to a child
process as JSON (:meth:`ModelSpec.to_dict` / :meth:`ModelSpec.from_dict`, strict: an unknown or
missing key is an error, never a silent default).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, field, fields
from typing import Any

from common.geodesy import GeoOrigin
from sim_bridge.dynamics import FDM_RATE_HZ, Weather
from sim_bridge.kinematic import KinematicParams
from sim_bridge.vehicle import Vehicle

DYNAMICS = ("kinematic", "jsbsim")
INNER_LOOPS = ("jsbsim", "python")
TURBULENCE = ("none", "dryden", "tustin")


@dataclass(frozen=True)
class ModelSpec:
    """One vehicle's flight model.

    Attributes:
        dynamics: ``"kinematic"`` (:class:`sim_bridge.kinematic.KinematicVehicle`) or
            ``"jsbsim"`` (:class:`sim_bridge.dynamics.JSBSimVehicle`).
        kinematic: the kinematic model's limits, time constants and noise (m/s, deg, s).
        fdm_rate_hz: JSBSim integration rate, Hz (default :data:`~sim_bridge.dynamics.FDM_RATE_HZ`).
        inner_loops: where JSBSim's PX4-like inner loops run (``"jsbsim"`` FCS or ``"python"``).
        weather: JSBSim's steady wind (m/s toward North / East) and turbulence.
    """

    dynamics: str = "kinematic"
    kinematic: KinematicParams = field(default_factory=KinematicParams)
    fdm_rate_hz: float = FDM_RATE_HZ
    inner_loops: str = "jsbsim"
    weather: Weather = field(default_factory=Weather)

    def __post_init__(self) -> None:
        if self.dynamics not in DYNAMICS:
            raise ValueError(f"dynamics must be one of {DYNAMICS}, got {self.dynamics!r}")
        if self.inner_loops not in INNER_LOOPS:
            raise ValueError(f"inner_loops must be one of {INNER_LOOPS}, got {self.inner_loops!r}")
        if self.weather.turbulence not in TURBULENCE:
            raise ValueError(f"turbulence must be one of {TURBULENCE}")
        if not (math.isfinite(self.fdm_rate_hz) and self.fdm_rate_hz > 0.0):
            raise ValueError(f"fdm_rate_hz must be a positive number, got {self.fdm_rate_hz!r}")
        for name, value in self.kinematic._asdict().items():
            if not math.isfinite(value):
                raise ValueError(f"kinematic.{name} must be finite, got {value!r}")

    def to_dict(self) -> dict[str, Any]:
        """Plain JSON-able values (see :meth:`from_dict`)."""
        return {
            "dynamics": self.dynamics,
            "kinematic": self.kinematic._asdict(),
            "fdm_rate_hz": self.fdm_rate_hz,
            "inner_loops": self.inner_loops,
            "weather": asdict(self.weather),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ModelSpec:
        """The spec of :meth:`to_dict`'s output.

        Raises:
            ValueError: on an unknown or missing key, a wrong type or a value out of range.
        """
        _exact_keys(
            "model", data, {"dynamics", "kinematic", "fdm_rate_hz", "inner_loops", "weather"}
        )
        kin, wea = data["kinematic"], data["weather"]
        _exact_keys("model.kinematic", kin, set(KinematicParams._fields))
        _exact_keys("model.weather", wea, {f.name for f in fields(Weather)})
        try:
            return cls(
                dynamics=str(data["dynamics"]),
                kinematic=KinematicParams(
                    **{k: _number(f"kinematic.{k}", v) for k, v in kin.items()}
                ),
                fdm_rate_hz=_number("fdm_rate_hz", data["fdm_rate_hz"]),
                inner_loops=str(data["inner_loops"]),
                weather=Weather(
                    wind_north_mps=_number("weather.wind_north_mps", wea["wind_north_mps"]),
                    wind_east_mps=_number("weather.wind_east_mps", wea["wind_east_mps"]),
                    turbulence=str(wea["turbulence"]),  # type: ignore[arg-type]
                    severity=int(_number("weather.severity", wea["severity"])),
                    windspeed_20ft_mps=_number(
                        "weather.windspeed_20ft_mps", wea["windspeed_20ft_mps"]
                    ),
                ),
            )
        except TypeError as exc:
            raise ValueError(f"model: {exc}") from None


def _exact_keys(where: str, data: Any, keys: set[str]) -> None:
    if not isinstance(data, Mapping):
        raise ValueError(f"{where} must be a mapping, got {type(data).__name__}")
    extra, missing = set(data) - keys, keys - set(data)
    if extra or missing:
        raise ValueError(f"{where}: unknown keys {sorted(extra)}, missing keys {sorted(missing)}")


def _number(where: str, value: Any) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"{where} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"{where} must be finite, got {value!r}")
    return float(value)


def build_model(
    spec: ModelSpec, origin: GeoOrigin | None = None
) -> tuple[Vehicle, Callable[[float], float]]:
    """The vehicle of ``spec`` and its level-flight thrust (0..1) for an airspeed (m/s).

    ``origin`` places JSBSim's local frame (lat/lon deg, alt AMSL m; default PX4 SITL's home).
    """
    if spec.dynamics == "jsbsim":
        from sim_bridge.dynamics import JSBSimVehicle, steady_thrust_for_speed

        o = origin or GeoOrigin()
        vehicle = JSBSimVehicle(
            origin_lat_deg=o.lat,
            origin_lon_deg=o.lon,
            origin_alt_m=o.alt,
            fdm_rate_hz=spec.fdm_rate_hz,
            weather=spec.weather,
            inner_loops=spec.inner_loops,  # type: ignore[arg-type]
        )
        return vehicle, steady_thrust_for_speed
    from sim_bridge.kinematic import KinematicVehicle

    p = spec.kinematic
    return KinematicVehicle(p), lambda v: (v - p.speed_min) / max(1e-6, p.speed_max - p.speed_min)
