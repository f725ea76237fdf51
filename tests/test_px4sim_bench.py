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


@pytest.mark.parametrize("mode", ["threads", "select"])
def test_the_floor_stand_in_answers_the_same_lockstep(mode: str) -> None:
    res = bench_hil_step.measure(instances=1, steps=400, warmup=150, floor=mode)
    assert res["tree"] == f"floor ({mode})"
    assert 0.9 <= res["simulated_s"] * bench_hil_step.RATE_HZ / 250 <= 1.1  # steps 150..400
    assert res["cpu_s"] >= 0 and res["ms_per_simulated_s"] >= 0


def test_the_floor_counts_whole_answers_however_the_stream_is_split() -> None:
    from pymavlink.dialects.v20 import common as mavlink

    from benchmarks.hil_floor import _Answers, step_bytes

    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    answer = mav.hil_actuator_controls_encode(0, [0.0] * 16, 129, 1).pack(mav)
    beat = mav.heartbeat_encode(1, 12, 0, 0, 0).pack(mav)
    stream = (beat + answer) * 5 + answer
    for cut in (1, 7, 13, len(answer) - 1, 64):
        a = _Answers()
        got = sum(a.feed(stream[i : i + cut]) for i in range(0, len(stream), cut))
        assert got == 6, cut
    plain, with_gps = step_bytes()
    msgs = mavlink.MAVLink(None).parse_buffer(with_gps)
    assert [m.get_type() for m in msgs] == ["HIL_SENSOR", "HIL_STATE_QUATERNION", "HIL_GPS"]
    assert with_gps.startswith(plain)


def test_the_simulator_on_its_peers_core_is_measured_and_this_process_gets_its_cores_back():
    import os

    before = os.sched_getaffinity(0)
    res = bench_hil_step.measure(instances=1, steps=400, warmup=150, same_core=True)
    assert res["tree"] == "this, one core with its peer" and res["lockstep_stalls"] == 0
    assert res["ms_per_simulated_s"] > 0 and os.sched_getaffinity(0) == before
