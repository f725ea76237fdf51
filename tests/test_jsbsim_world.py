"""The world loop on JSBSim: the guided control step (step_guided) flies what step(guide()) does."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("jsbsim")

from harness.config import load_config, with_overrides
from harness.inprocess.batch import WorldRunner
from harness.inprocess.world import Track, spawn_streams


def _episodes(guided: bool, config: str | None, policy: str) -> tuple[list, list]:
    cfg = with_overrides(load_config(config), {"dynamics.model": "jsbsim"})
    runner = WorldRunner(cfg, spawn_streams(2, 1))
    assert runner.world._guided  # every model is a JSBSimVehicle
    runner.world._guided = guided
    tracks: list[Track] = []
    res = runner.batch(2, policy, None, False, tracks)
    cols = [getattr(res, k).tolist() for k in ("ending", "steps", "ret", "sim_time")]
    return cols, [(t.f, t.e, t.e2) for t in tracks]


@pytest.mark.parametrize(
    ("config", "policy"), [(None, "fixed-rule"), ("configs/two_enemies.yaml", "random")]
)
def test_guided_control_step_gives_the_same_episodes_bit_for_bit(
    config: str | None, policy: str
) -> None:
    guided, plain = _episodes(True, config, policy), _episodes(False, config, policy)
    assert guided == plain
    assert len(guided[1][0][0]) > 10 and np.isfinite(guided[0][3]).all()
