"""One emulator process per vehicle, as PX4 SITL runs one ``px4 -i I`` per instance: the
instance numbering (``first_instance``, ``python -m sim_bridge --instance``), the split of a
pair's configuration, and a pair of processes flown through the wire."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from benchmarks.bench_cpu import _names
from benchmarks.bench_cpu_docs import table
from harness.flight.provision import _processes, emulated_vehicles
from sim_bridge.__main__ import parse_args
from sim_bridge.model_spec import ModelSpec
from sim_bridge.px4emu import lockstep
from sim_bridge.px4emu.emulator import EmulatorConfig
from sim_bridge.px4emu.lockstep import SharedSteps, create
from tests.emulated_config import emulated_evade_config


def test_a_first_instance_gives_that_instances_ports_sysid_seed_and_log_folder(tmp_path):
    cfg = EmulatorConfig(vehicles=1, first_instance=1, seed=7, log_dir=str(tmp_path))
    (v,) = cfg.vehicle_configs()
    both = EmulatorConfig(vehicles=2, seed=7, log_dir=str(tmp_path)).vehicle_configs()
    assert v.instance == 1 and v.sysid == 2
    assert (v.api_port, v.api_bind_port, v.gcs_bind_port) == (14541, 14581, 18571)
    assert (v.api_port, v.api_bind_port, v.gcs_bind_port, v.seed) == (
        both[1].api_port,
        both[1].api_bind_port,
        both[1].gcs_bind_port,
        both[1].seed,
    )
    assert v.log_dir == os.path.join(str(tmp_path), "1") == both[1].log_dir
    assert v.home == both[1].home == (0.0, 30.0)  # instance 1's default home


def test_the_instance_goes_to_the_child_and_back():
    cfg = EmulatorConfig(vehicles=1, first_instance=3)
    assert parse_args(cfg.cli_args()).first_instance == 3
    assert EmulatorConfig.from_json(cfg.to_json()).first_instance == 3
    assert parse_args([]).first_instance == 0


@pytest.mark.parametrize("bad", [-1, True, 1.5])
def test_a_bad_first_instance_is_refused(bad):
    data = json.loads(EmulatorConfig(vehicles=1).to_json())
    data["first_instance"] = bad
    with pytest.raises(ValueError, match="first_instance"):
        EmulatorConfig.from_json(json.dumps(data))


def test_a_negative_instance_on_the_command_line_is_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        parse_args(["--instance", "-1"])
    assert exc.value.code == 2
    assert "--instance must be >= 0" in capsys.readouterr().err


def test_a_pair_splits_into_one_process_per_vehicle_with_its_home_and_model():
    spec_f = ModelSpec(dynamics="kinematic")
    spec_e = ModelSpec(dynamics="kinematic", fdm_rate_hz=50.0)
    emu = EmulatorConfig(
        vehicles=2, homes=[(1.0, 2.0), (3.0, 4.0)], models=(spec_f, spec_e), seed=5
    )
    f, e = _processes(emu, "vehicle")
    assert (f.vehicles, f.first_instance, list(f.homes)) == (1, 0, [(1.0, 2.0)])
    assert (e.vehicles, e.first_instance, list(e.homes)) == (1, 1, [(3.0, 4.0)])
    assert (f.models, e.models) == ((spec_f,), (spec_e,))
    # each vehicle as the one-process pair configures it: ports, sysid, seed, home, model
    split = [f.vehicle_configs()[0], e.vehicle_configs()[0]]
    assert split == emu.vehicle_configs()
    assert _processes(emu, "one") == [emu]


def test_the_bench_names_a_vehicles_emulator_f_and_e_and_the_table_sums_them():
    ms = _names({"emulator 0": 0.0068, "emulator 1": 0.0059, "ground station": 0.005})
    assert set(ms) == {"emulator f", "emulator e", "ground station"}
    row = {
        "path": "wire", "k_asked": 100.0, "k_achieved": 99.0, "episodes": 6, "counted": 6,
        "cpu_ms_per_autopilot_s": {"emulator f": 6.8, "emulator e": 5.9, "ground station": 5.0},
        "total_ms": 17.7, "limit_k": 113.0, "achieved_over_limit": 0.88, "load": [1.0, 1.0],
    }  # fmt: skip
    line = table([row]).splitlines()[-1]
    assert "`12.7` (f `6.8`, e `5.9`)" in line
    assert "emulator f" not in line  # not listed again among the other processes


@pytest.mark.network
@pytest.mark.process
def test_a_pair_flies_with_one_emulator_process_per_vehicle(tmp_path):
    """Two ``python -m sim_bridge --instance i`` children, each answering as its instance."""
    pytest.importorskip("mavsdk.asyncio")
    import asyncio

    from harness.flight.fly import fly
    from harness.runs.store import RunStore

    cfg = emulated_evade_config(speed_factor=10.0, connect_timeout=20.0, sim_processes="vehicle")
    log = tmp_path / "emulators.log"
    with emulated_vehicles(cfg, log_path=str(log)) as ap:
        pids = ap["pids"]
        assert len(pids) == 2 and len(set(pids)) == 2
        for pid, instance in zip(pids, (0, 1), strict=True):
            argv = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            config = json.loads(Path(argv[argv.index(b"--config") + 1].decode()).read_text())
            assert (config["vehicles"], config["first_instance"]) == (1, instance)
        with RunStore(tmp_path / "s.sqlite") as store:
            result = asyncio.run(
                asyncio.wait_for(fly(cfg, policy="fixed-rule", episodes=1, store=store), 300)
            )
    assert result.status == "done" and len(result.episodes) == 1
    text = log.read_text()
    assert "vehicle 1: api" in text and "vehicle 2: api" in text  # one line from each child
    assert text.count("px4emu ready: 1 vehicles") == 2


# -- the shared step counts (sim_bridge/px4emu/lockstep.py) -------------------------------------


class _Wall:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_a_vehicle_runs_at_most_ahead_steps_beyond_its_slowest_partner(tmp_path):
    path = create(tmp_path / "steps.bin", 3)
    wall = _Wall()
    a, b, c = (SharedSteps(path, i, ahead=10, wall=wall) for i in range(3))
    assert a.allowed(0) is None  # no partner has started
    b.publish(100)
    assert a.allowed(0) == 110 and a.allowed(105) == 5 and a.allowed(110) == 0
    assert a.allowed(200) == 0 and a.waits == 2  # never negative; each hold counted
    c.publish(50)  # the slowest partner holds it back
    assert a.allowed(0) == 60
    assert b.allowed(100) == 0  # b is held by c too, a not started yet
    for s in (a, b, c):
        s.close()


def test_a_partner_that_stands_still_holds_no_one_back_until_it_moves(tmp_path):
    path = create(tmp_path / "steps.bin", 2)
    wall = _Wall()
    a, b = (SharedSteps(path, i, ahead=10, wall=wall) for i in (0, 1))
    b.publish(10)
    assert a.allowed(20) == 0
    wall.t = lockstep.PARTNER_STALL_WALL_S - 0.1  # b has not moved since t = 0
    assert a.allowed(20) == 0
    wall.t = lockstep.PARTNER_STALL_WALL_S + 0.1  # b stopped (or died)
    assert a.allowed(20) is None
    b.publish(15)  # back: it holds a again
    assert a.allowed(20) == 5
    a.close(), b.close()


@pytest.mark.parametrize("size", [0, 7, 12])
def test_a_step_file_of_the_wrong_size_or_slot_is_refused(tmp_path, size):
    path = tmp_path / "steps.bin"
    path.write_bytes(b"\0" * size)
    with pytest.raises(ValueError, match="slots"):
        SharedSteps(path, 0)
    with pytest.raises(ValueError, match="none for instance 2"):
        SharedSteps(create(tmp_path / "two.bin", 2), 2)


def _wait(cond, timeout: float, what: str):
    """Poll ``cond()`` every 5 ms until it gives a truthy value (returned), at most ``timeout``
    wall s (AssertionError naming ``what``)."""
    import time

    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        got = cond()
        if got:
            return got
        time.sleep(0.005)
    raise AssertionError(f"timed out waiting for {what}")


@pytest.mark.network
@pytest.mark.process
def test_a_stopped_vehicle_process_holds_its_partner_then_is_left_behind(tmp_path):
    """SIGSTOP e's emulator: f runs to exactly AHEAD_STEPS beyond e's count and waits there;
    after PARTNER_STALL_WALL_S it runs on alone; SIGCONT and e steps again."""
    import signal

    cfg = emulated_evade_config(speed_factor=10.0, sim_processes="vehicle")
    with emulated_vehicles(cfg) as ap:
        f_pid, e_pid = ap["pids"]
        argv = Path(f"/proc/{f_pid}/cmdline").read_bytes().split(b"\0")
        config = json.loads(Path(argv[argv.index(b"--config") + 1].decode()).read_text())
        counts = memoryview(bytearray(16)).cast("q")

        def read() -> tuple[int, int]:
            data = Path(config["lockstep_path"]).read_bytes()
            counts.obj[:] = data  # type: ignore[union-attr]
            return counts[0], counts[1]

        def together() -> bool:  # both stepping, the boot offset made up (f waited for e)
            f, e = read()
            return min(f, e) > 0 and abs(f - e) <= lockstep.AHEAD_STEPS

        _wait(together, 30.0, "both vehicles stepping together")
        os.kill(e_pid, signal.SIGSTOP)
        try:
            _, e_count = read()
            limit = e_count + lockstep.AHEAD_STEPS
            seen = _wait(lambda: read()[0] >= limit and read()[0], 30.0, "f at e's count + ahead")
            assert seen == limit  # held exactly there, not beyond
            _wait(lambda: read()[0] > limit, 30.0, "f running on without a stalled e")
        finally:
            os.kill(e_pid, signal.SIGCONT)
        _wait(lambda: read()[1] > e_count, 30.0, "e stepping again")


def test_the_split_summary_pairs_rows_by_repetition_and_k():
    from harness.report.perf_split_pages import split_summary

    def row(rep, path, k_ach, total, late, counted=6):
        ms = {"emulator": 12.0} if path == "wire" else {"emulator f": 6.0, "emulator e": 6.5}
        return {"rep": rep, "path": path, "k_asked": 100.0, "k_achieved": k_ach,
                "total_ms": total, "lateness_p95_s": late, "counted": counted, "episodes": 6,
                "cpu_ms_per_autopilot_s": ms}  # fmt: skip

    rows = [row(0, "wire", 80.0, 21.0, 0.1), row(0, "wire-split", 90.0, 23.0, 0.3),
            row(1, "wire-split", 70.0, 25.0, 0.4, counted=5), row(1, "wire", 75.0, 22.0, 0.0),
            row(2, "wire", 60.0, 30.0, 0.1)]  # rep 2 has no split row: not a pair  # fmt: skip
    text = split_summary(rows)
    assert "2 pairs: the split achieved the higher K in 1 and had the higher Σ in 2" in text
    assert "median achieved K 77.5× in one process, 80.0× split" in text
    assert "counted 12 of 12 and 11 of 12" in text
