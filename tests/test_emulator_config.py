"""One config for every path: the emulator flies the config's vehicle models, noise and seed.

The harness hands the emulator child one JSON file (``python -m sim_bridge --config FILE``);
the child reports what each vehicle flies, and these tests read that back.
"""

import json
import subprocess
import sys

import pytest

from common.ports import free_port_base
from harness.config import load_config, with_overrides
from harness.inprocess.components import model_specs
from sim_bridge.model_spec import ModelSpec
from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
from sim_bridge.px4emu.emulator import with_ports

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

NOISY = {
    "dynamics.e.heading_noise": 3.0,
    "dynamics.e.speed_noise": 0.4,
    "dynamics.f.heading_noise": 0.5,
    "seed": 1234,
}


def _emulator_config(cfg) -> EmulatorConfig:
    return with_ports(
        EmulatorConfig(vehicles=2, models=model_specs(cfg), seed=cfg.seed, airborne=True),
        free_port_base(),
    )


def test_the_config_survives_the_json_hand_off_exactly():
    cfg = with_overrides(load_config(None), NOISY)
    emu = _emulator_config(cfg)
    back = EmulatorConfig.from_json(emu.to_json())
    assert back == EmulatorConfig(**{**emu.__dict__, "models": tuple(emu.models), "homes": None})
    assert back.models[1].kinematic.heading_noise == 3.0
    assert back.models[1].kinematic.speed_noise == 0.4
    assert back.seed == 1234


@pytest.mark.parametrize(
    "bad",
    [
        '{"vehicles": true}',
        '{"nonsense": 1}',
        '{"models": [{"dynamics": "kinematic"}], "vehicles": 1}',
        "[1, 2]",
        "not json",
    ],
)
def test_a_bad_config_file_is_one_line_and_exit_2(tmp_path, bad):
    path = tmp_path / "emu.json"
    path.write_text(bad)
    r = subprocess.run([sys.executable, "-m", "sim_bridge", "--config", str(path)],
                       capture_output=True, text=True, timeout=60)  # fmt: skip
    assert r.returncode == 2, r.stderr
    assert r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


def test_the_wire_enemy_carries_the_configs_noise_and_seed():
    """Read back from the running emulator child: e flies dynamics.e's noise, seeded by --seed."""
    cfg = with_overrides(load_config(None), NOISY)
    with EmulatorProcess(_emulator_config(cfg), timeout=60.0) as proc:
        lines = [ln for ln in proc.output if " model: " in ln]
    assert len(lines) == 2, proc.output
    reported = {}
    for ln in lines:
        head, _, rest = ln.partition(" model: ")
        spec, _, seed = rest.rpartition(" seed ")
        reported[int(head.split()[1])] = (ModelSpec.from_dict(json.loads(spec)), int(seed))
    f_spec, e_spec = model_specs(cfg)
    assert reported[1] == (f_spec, 1234)
    assert reported[2] == (e_spec, 1234)
    assert reported[2][0].kinematic.heading_noise == 3.0  # not KinematicVehicle() defaults


def test_in_process_and_emulator_build_the_same_vehicle():
    from harness.inprocess.components import make_vehicles
    from sim_bridge.model_spec import build_model

    cfg = with_overrides(load_config(None), NOISY)
    _, e_in_process = make_vehicles(cfg)
    e_emulated, _ = build_model(_emulator_config(cfg).models[1])
    assert e_in_process.params == e_emulated.params


def test_the_hil_simulator_takes_the_runs_config_from_one_file(tmp_path, capsys):
    """The HIL simulator (python -m sim_bridge --px4) reads the run's settings from the JSON file
    the harness writes; only the process wiring may be given beside it."""
    from harness.flight.provision import simulator_config_file
    from sim_bridge.__main__ import parse_px4_args

    cfg = with_overrides(load_config(None), {"seed": 77, "dynamics.jsbsim.e.severity": 4,
                                             "link.origin.lat": 46.0})  # fmt: skip
    path = simulator_config_file(cfg, tmp_path / "simulator.json")
    sim = parse_px4_args(["--px4", "--instances", "2", "--sim-port", "4570", "--config", str(path)])
    f_spec, e_spec = model_specs(cfg)
    assert (sim.instances, sim.base_port, sim.seed, sim.origin.lat) == (2, 4570, 77, 46.0)
    assert sim.weather_of(0) == f_spec.weather and sim.weather_of(1) == e_spec.weather
    assert sim.weather_of(1).severity == 4
    with pytest.raises(SystemExit) as exc:  # a setting beside the file: it belongs in the file
        parse_px4_args(["--px4", "--config", str(path), "--seed", "3"])
    assert exc.value.code == 2 and "belongs in the file" in capsys.readouterr().err
    path.write_text('{"instances": true}')
    with pytest.raises(SystemExit):
        parse_px4_args(["--px4", "--config", str(path)])
    assert "Traceback" not in capsys.readouterr().err
