"""A fly run's ULogs: collected into runs/<run-id>/ulog/<i>/ and drawn by `evade report`.

The unit cases build ULogs with the emulator's own writer (two vehicles, three OFFBOARD spans
each) under a run of a real store; the end-to-end case flies one episode through two emulated
PX4s with `evade fly --start-sim` and reads their ULogs back with pyulog.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from common.geodesy import GeoOrigin
from harness.config import load_config
from harness.flight.flight_logs import (
    collect_emulator_ulogs,
    emulator_log_dir,
    episode_tracks,
    flown_tracks,
    run_ulogs,
)
from harness.runs.store import RunStore
from sim_bridge.px4emu.flight_log import TOPICS
from sim_bridge.px4emu.ulog_writer import ULogWriter
from tests.emulated_config import emulated_config

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pyulog = pytest.importorskip("pyulog")

ORIGIN = GeoOrigin()
SPANS = ((10, 30), (50, 80), (100, 110))
"""OFFBOARD spans of the synthetic flights, s of autopilot time."""


def _flight_ulog(path: Path, east0: float) -> None:
    """120 s at 5 Hz flying east at 15 m/s from (200, east0), OFFBOARD during SPANS."""
    path.parent.mkdir(parents=True, exist_ok=True)
    gp, st = TOPICS["vehicle_global_position"], TOPICS["vehicle_status"]
    w = ULogWriter(open(path, "wb"), 0)  # noqa: SIM115 (closed below)
    w.format(gp)
    w.format(st)
    i_gp, i_st = w.add_logged(gp), w.add_logged(st)
    for k in range(600):
        t = k * 200_000
        s = t * 1e-6
        lat, lon, alt = ORIGIN.to_global(200.0, east0 + 15.0 * s, 100.0)
        if k % 5 == 0:
            nav = 14 if any(a <= s < b for a, b in SPANS) else 4
            w.data(i_st, (t, 0, 0, 0, 2, nav, nav, 2, False, 1, 1, 1))
        w.data(i_gp, (t, t, lat, lon, alt, True, True, False))
    w.close()


def test_emulator_ulogs_are_moved_as_px4_sitls_are_copied(tmp_path: Path) -> None:
    for i in (0, 1):
        _flight_ulog(emulator_log_dir(tmp_path) / str(i) / "2026-12-18" / "08_00_00.ulg", 0.0)
    moved = collect_emulator_ulogs(tmp_path)
    assert [p.relative_to(tmp_path).as_posix() for p in moved] == [
        "ulog/0/2026-12-18/08_00_00.ulg", "ulog/1/2026-12-18/08_00_00.ulg"]  # fmt: skip
    assert not emulator_log_dir(tmp_path).exists()
    assert sorted(run_ulogs(tmp_path)) == [0, 1]
    assert collect_emulator_ulogs(tmp_path) == []  # nothing left: idempotent


def test_tracks_are_the_offboard_spans_in_the_scenario_frame(tmp_path: Path) -> None:
    _flight_ulog(tmp_path / "ulog" / "0" / "d" / "a.ulg", 0.0)
    _flight_ulog(tmp_path / "ulog" / "1" / "d" / "a.ulg", 600.0)
    flights = flown_tracks(tmp_path, ORIGIN)
    f = flights[0]
    assert f.x.size == 600
    np.testing.assert_allclose(f.x, 200.0, atol=1e-3)
    np.testing.assert_allclose(f.y, 15.0 * np.arange(600) * 0.2, atol=1e-3)
    np.testing.assert_allclose(f.height, 100.0, atol=1e-3)
    ends = [t for a, b in f.spans() for t in (f.t[a], f.t[b - 1])]
    assert ends == pytest.approx([10.0, 29.8, 50.0, 79.8, 100.0, 109.8])
    tracks = episode_tracks(flights, ["goal", "collision"])
    assert [t["ending"] for t in tracks] == ["goal", "collision", "?"]
    assert tracks[1]["f"][0] == pytest.approx((200.0, 750.0), abs=1e-3)
    assert tracks[1]["e"][0] == pytest.approx((200.0, 1350.0), abs=1e-3)
    with pytest.raises(Exception, match="no ULogs"):
        flown_tracks(tmp_path / "nothing", ORIGIN)


def _fly_run(store: RunStore, endings: list[str]) -> str:
    cfg = load_config("configs/emulated.yaml")
    run_id = store.start_run("fly", cfg.model_dump(), cfg.seed, via="mavlink")
    store.add_episodes(run_id, phase="test", policy="fixed-rule", seed=0, first=0,
                       ending=np.array([{"goal": 2, "collision": 1}[e] for e in endings]),
                       steps=np.ones(len(endings), int), ret=np.zeros(len(endings)),
                       mean_q=np.zeros(len(endings)), sim_time=np.ones(len(endings)),
                       via="mavlink")  # fmt: skip
    store.finish_run(run_id, "done", {"episodes": len(endings)})
    return run_id


def test_report_of_a_fly_run_draws_its_tracks(tmp_path: Path, capsys) -> None:
    from harness.cli.main import main

    db = tmp_path / "s.sqlite"
    with RunStore(db) as store:
        run_id = _fly_run(store, ["goal", "collision", "goal"])
        run_dir = store.artefact_dir(run_id)
        empty = _fly_run(store, ["goal"])
    _flight_ulog(run_dir / "ulog" / "0" / "d" / "a.ulg", 0.0)
    _flight_ulog(run_dir / "ulog" / "1" / "d" / "a.ulg", 600.0)
    assert main(["report", run_id, "--store", str(db)]) == 0
    md = (run_dir / "report.md").read_text()
    assert "![flown_episodes.png](flown_episodes.png)" in md
    assert "| 0 | 600 | 3 |" in md
    for name in ("flown_overview.png", "flown_episodes.png"):
        assert (run_dir / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    spans = json.loads((run_dir / "flown_tracks.json").read_text())
    assert len(spans["0"]["offboard_spans"]) == 3
    capsys.readouterr()
    assert main(["report", empty, "--store", str(db)]) == 2  # one line, no traceback
    err = capsys.readouterr().err
    assert "no ULogs" in err and "Traceback" not in err


def test_fly_start_sim_keeps_a_ulog_per_vehicle(tmp_path: Path, capsys) -> None:
    from harness.cli.main import main

    config = emulated_config(tmp_path / "c.yaml", speed_factor=10.0)
    store = tmp_path / "runs" / "s.sqlite"
    argv = ["fly", "--config", str(config), "--start-sim", "--episodes", "1",
            "--store", str(store), "--json"]  # fmt: skip
    rc = main(argv)
    summary = json.loads(capsys.readouterr().out)
    assert rc == (1 if summary["not_counted"] else 0)
    run_dir = store.parent / summary["run_id"]
    logs = run_ulogs(run_dir)
    assert sorted(logs) == [0, 1] and all(len(p) == 1 for p in logs.values())
    assert summary["ulogs"] == [str(p) for i in (0, 1) for p in logs[i]]
    assert not emulator_log_dir(run_dir).exists()
    for i, (path,) in logs.items():
        u = pyulog.ULog(str(path))
        assert not u.file_corruption
        assert u.initial_parameters["MAV_SYS_ID"] == i + 1
        gp = u.get_dataset("vehicle_global_position").data
        lp = u.get_dataset("vehicle_local_position").data
        assert math.hypot(np.ptp(lp["x"]), np.ptp(lp["y"])) > 100.0  # it flew
        assert np.all(np.abs(gp["lat"] - 47.397742) < 0.02)
        nav = set(u.get_dataset("vehicle_status").data["nav_state"].tolist())
        assert 14 in nav or summary["not_counted"]  # the episode was flown in OFFBOARD
    assert main(["report", summary["run_id"], "--store", str(store)]) == 0
    assert (run_dir / "flown_overview.png").exists()
