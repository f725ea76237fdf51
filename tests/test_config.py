"""Config errors name the file, the key and the allowed range; good files load."""

from pathlib import Path

import pytest

from harness.config import ConfigError, load_config, parse_config, with_overrides

ROOT = Path(__file__).resolve().parent.parent


def write(tmp_path, text):
    p = tmp_path / "c.yaml"
    p.write_text(text)
    return p


def test_shipped_configs_load():
    assert load_config(ROOT / "configs" / "default.yaml") == load_config(None)
    paper = load_config(ROOT / "configs" / "paper.yaml")
    assert paper.sarsa.gamma == 0.0 and paper.sarsa.alpha == 0.1 and paper.sarsa.epsilon == 0.01
    assert paper.tiles.n_tilings == 32 and paper.train.episodes == 14362


def test_out_of_range_names_file_key_and_range(tmp_path):
    p = write(tmp_path, "sarsa:\n  gamma: 1.5\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert str(p) in msg and "sarsa.gamma" in msg and "le 1" in msg and "1.5" in msg


def test_wrong_type(tmp_path):
    with pytest.raises(ConfigError, match=r"episode\.max_steps.*integer"):
        load_config(write(tmp_path, "episode:\n  max_steps: lots\n"))


def test_unknown_key(tmp_path):
    with pytest.raises(ConfigError, match=r"scenario\.colision_radius: unknown key"):
        load_config(write(tmp_path, "scenario:\n  colision_radius: 40\n"))
    with pytest.raises(ConfigError, match=r"tiles\.widths\.speed"):
        load_config(write(tmp_path, "tiles:\n  widths: {speed: 2.0}\n"))


def test_cross_field_checks(tmp_path):
    with pytest.raises(ConfigError, match="speed_min must be below"):
        load_config(write(tmp_path, "scenario: {speed_min: 20, speed_max: 10}\n"))
    with pytest.raises(ConfigError, match="whole multiple"):
        load_config(write(tmp_path, "episode: {decision_period: 1.0, control_period: 0.3}\n"))
    with pytest.raises(ConfigError, match="must divide 360"):
        load_config(
            write(
                tmp_path,
                "tiles:\n  widths: {v_f: 2, psi_f: 35, d_fg: 75, om_g: 30, "
                "v_e: 2, psi_e: 30, d_fe: 50, om_e: 30}\n",
            )
        )


def test_unreadable_and_malformed_files(tmp_path):
    with pytest.raises(ConfigError, match="cannot read config"):
        load_config(tmp_path / "missing.yaml")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(write(tmp_path, "sarsa: [unclosed\n"))
    with pytest.raises(ConfigError, match="mapping"):
        load_config(write(tmp_path, "- a\n- b\n"))


def test_overrides_are_validated():
    cfg = with_overrides(parse_config({}), {"sarsa.gamma": 0.5})
    assert cfg.sarsa.gamma == 0.5
    with pytest.raises(ConfigError, match=r"sarsa\.epsilon"):
        with_overrides(cfg, {"sarsa.epsilon": -1})


def test_guidance_trim_of_each_vehicle_from_its_own_model():
    """e's trim thrust comes from e's kinematic speed range, not f's (issue 14's bug)."""
    from harness.inprocess.components import guidance_params

    cfg = with_overrides(load_config(None), {"dynamics.e.speed_min": 8.0,
                                             "dynamics.e.speed_max": 24.0})  # fmt: skip
    gf, ge = guidance_params(cfg)
    kf, ke = cfg.dynamics.f, cfg.dynamics.e
    lo = cfg.guidance.e.trim_speed_low
    assert ge.trim_thrust_low == pytest.approx((lo - ke.speed_min) / (ke.speed_max - ke.speed_min))
    lo_f = cfg.guidance.f.trim_speed_low
    assert gf.trim_thrust_low == pytest.approx(
        (lo_f - kf.speed_min) / (kf.speed_max - kf.speed_min)
    )
    assert ge.trim_thrust_low != gf.trim_thrust_low
