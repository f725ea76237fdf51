"""The emulator's shared settings are written once (VehicleSettings) and K comes from the config.

EmulatorConfig (the run's N vehicles, sent to the child as JSON) and VehicleConfig (one vehicle)
both are VehicleSettings; the child reads PX4_SIM_SPEED_FACTOR only at its command line.
"""

import dataclasses
import json

import pytest

from common.signing import SigningKey
from sim_bridge.__main__ import parse_args
from sim_bridge.px4emu import EmulatorConfig
from sim_bridge.px4emu.geo import GeoOrigin
from sim_bridge.px4emu.vehicle_config import VehicleConfig, VehicleSettings

SHARED = {f.name for f in dataclasses.fields(VehicleSettings)}


def test_the_shared_block_is_declared_once_and_handed_to_every_vehicle():
    assert {"px4_version", "speed_factor", "dynamics", "gcs_streams", "seed"} <= SHARED
    for cls in (EmulatorConfig, VehicleConfig):  # neither declares a shared field again
        own = set(cls.__dataclass_fields__) - SHARED
        assert own and not own & SHARED
        assert cls.__annotations__.keys().isdisjoint(SHARED)
    emu = EmulatorConfig(
        vehicles=3,
        dynamics="kinematic",
        speed_factor=7.5,
        origin=GeoOrigin(47.0, 8.0, 400.0),
        dt=0.02,
        airborne=True,
        start_height=80.0,
        seed=11,
        signing_key=SigningKey(bytes(range(32))),
        gcs_streams="wall",
        px4_version="1.16",
    )
    vcs = emu.vehicle_configs()
    assert [v.instance for v in vcs] == [0, 1, 2]
    for v in vcs:
        assert v.shared() == emu.shared()
    assert [v.api_port - emu.api_port for v in vcs] == [0, 1, 2]


def test_json_keeps_its_keys_and_an_old_null_speed_factor_is_one_line():
    emu = EmulatorConfig(vehicles=2, speed_factor=4.0, px4_version="1.16")
    data = json.loads(emu.to_json())
    assert data["speed_factor"] == 4.0 and data["px4_version"] == "1.16"
    assert EmulatorConfig.from_json(emu.to_json()) == emu
    data["speed_factor"] = None  # the old "K from PX4_SIM_SPEED_FACTOR" value
    with pytest.raises(ValueError, match="speed_factor must be a number > 0, got None") as err:
        EmulatorConfig.from_json(json.dumps(data))
    assert "\n" not in str(err.value)
    with pytest.raises(ValueError, match="speed_factor"):
        VehicleConfig(speed_factor=0.0)


def test_k_comes_from_the_config_not_the_environment(monkeypatch):
    monkeypatch.setenv("PX4_SIM_SPEED_FACTOR", "9")
    assert EmulatorConfig().speed_factor == 1.0  # the library reads no environment
    assert {v.speed_factor for v in EmulatorConfig(speed_factor=3.0).vehicle_configs()} == {3.0}
    assert parse_args([]).speed_factor == 9.0  # the command line reads it, as PX4 SITL does
    assert parse_args(["--speed-factor", "2"]).speed_factor == 2.0
    args = EmulatorConfig(speed_factor=6.0).cli_args()  # K always goes to the child
    assert args[args.index("--speed-factor") + 1] == "6.0"
