"""benchmarks/bench_hil_step.py: the HIL simulator against its fake lockstep PX4."""

from __future__ import annotations

import pytest

from benchmarks import bench_hil_step

pytestmark = [pytest.mark.process, pytest.mark.network]  # tiers: tests/conftest.py


def test_one_instance_is_stepped_in_lockstep_and_its_cpu_counted():
    res = bench_hil_step.measure(instances=1, steps=400, warmup=150)
    assert res["lockstep_stalls"] == 0 and res["respawns"] == 0
    assert 0.9 <= res["simulated_s"] * bench_hil_step.RATE_HZ / 250 <= 1.1  # steps 150..400
    assert res["cpu_s"] > 0 and res["ms_per_simulated_s"] > 0
    assert res["us_per_step_per_aircraft"] == pytest.approx(
        1e6 * res["cpu_s"] / (res["simulated_s"] * bench_hil_step.RATE_HZ), rel=0.05
    )


def test_bad_arguments_are_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        bench_hil_step.main(["--steps", "10"])
    assert exc.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1].startswith("python -m benchmarks.bench_hil_step: error: --instances >= 1")


def test_the_bare_fdm_step_is_measured() -> None:
    us = bench_hil_step.fdm_us_per_step(seconds=0.4)
    assert 0.0 < us < 1e5
