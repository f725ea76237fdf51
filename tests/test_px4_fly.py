"""Episodes through real PX4 SITL, v1.16 and v1.17: ``evade fly --start-px4`` end to end.

Two PX4 instances (``INSTANCE_BASE``, ``INSTANCE_BASE + 1``) boot with airframe 1033 and evade's
JSBSim aircraft (``python -m sim_bridge --px4``), each at rest on its catapult launcher; the
ground station arms, commands a takeoff (PX4 fires the catapult by running the motor up and
flies the climb-out), uploads the loiter missions and flies a fixed-rule episode through PX4's
offboard API (v1.17 after the ground station's TECS reset in MANUAL, groundstation/px4_lines.py).
Skips without a PX4 build, fails instead under ``CI=true``.
"""

from __future__ import annotations

import json
import math
import sqlite3
from pathlib import Path

import pytest
import yaml

from harness.cli.main import main
from tests.px4_helpers import PX4_VERSIONS, instance_or_skip, px4_build_or_skip

pytestmark = [pytest.mark.network, pytest.mark.process, pytest.mark.px4]  # tiers: tests/conftest.py


def _two_instances(tmp_path: Path, k: float) -> tuple[int, Path]:
    """PX4 instances i and i + 1 (skipped when their ports are taken) and a config flying them
    at K = ``k``: (i, the config's path)."""
    i = instance_or_skip(0)
    instance_or_skip(1)
    link = {
        "f": {"url": f"udpin://127.0.0.1:{14540 + i}", "sysid": i + 1},
        "e": {"url": f"udpin://127.0.0.1:{14541 + i}", "sysid": i + 2},
        "speed_factor": k,
        "connect_timeout": 60.0,
        "phase_timeout": 300.0,
    }
    path = tmp_path / "px4.yaml"
    path.write_text(yaml.safe_dump({"link": link}))
    return i, path


@pytest.mark.parametrize("version", PX4_VERSIONS)
def test_fly_start_px4_records_px4_and_keeps_ulogs(
    tmp_path: Path, capsys, request: pytest.FixtureRequest, version: str
) -> None:
    build = px4_build_or_skip(request, version=version)
    i, path = _two_instances(tmp_path, 5.0)
    store = tmp_path / "s.sqlite"
    rc = main(["fly", "--config", str(path), "--start-px4", "--policy", "fixed-rule",
               "--episodes", "3", "--tolerate", "2", "--store", str(store),
               "--px4-version", version])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0, out
    assert f"PX4 SITL {build.version_hint}" in out and build.version_hint == f"v{version}.0"
    with sqlite3.connect(store) as db:
        ((run_id, autopilot, status, summary),) = db.execute(
            "SELECT run_id, autopilot, status, summary FROM runs"
        ).fetchall()
        endings = [r[0] for r in db.execute("SELECT ending FROM episodes")]
    ap = json.loads(autopilot)
    assert status == "done"
    assert ap["kind"] == "px4_sitl" and ap["version"] == f"v{version}.0"
    assert ap["instances"] == [i, i + 1]
    assert len(endings) == 3
    s = json.loads(summary)
    # at least one flown to an MDP ending; aborts (with their reason stored, never counted) are
    # tolerated: with both cores busy the first entry's episode aborted "telemetry 1.0 s of
    # autopilot time old ... the ending cannot be told" through the link router and through
    # MAVSDK's own socket alike (2 of 2 and 1 of 2; the router's tlog shows GLOBAL_POSITION_INT
    # every 0.1 s of autopilot time, no gap: the age arises in the ground station's process)
    assert s["counted"] >= 1, s["not_counted"]
    # decision lateness is measured in autopilot seconds and stored with the run; how late the
    # decisions are depends on the machine's load (the ground station is not in PX4's lockstep),
    # so its size is `make bench`'s (benchmarks/bench_px4.py), not a test's
    late = s["decision_lateness_s"]
    assert late["decisions"] >= 1 and 0.0 <= late["mean"] <= late["max"], late
    assert all(math.isfinite(v) for v in late.values()), late
    ulogs = sorted((tmp_path / run_id / "ulog").rglob("*.ulg"))
    assert len({p.parts[-3] for p in ulogs}) == 2  # ulog/<i>/<date>/*.ulg for both instances
    assert all(p.stat().st_size > 100_000 for p in ulogs)
    sim_log = (tmp_path / run_id / "sim.log").read_text()
    # both launched from rest by PX4's takeoff (a recovery after an abort may launch one again)
    for i in (0, 1):
        assert f"instance {i}: catapult release" in sim_log


@pytest.mark.slow
def test_fly_start_px4_sih_holds_both_instances_on_one_clock(
    tmp_path: Path, capsys, request: pytest.FixtureRequest
) -> None:
    """SIH: each PX4 its own world clock, kept together by the link router's clock hold
    (groundstation/clock_hold.py): its counters are in the run's router stats, the PX4
    processes it may stop are not in the stored autopilot, and none is left stopped."""
    px4_build_or_skip(request)
    _, path = _two_instances(tmp_path, 10.0)
    store = tmp_path / "s.sqlite"
    rc = main(["fly", "--config", str(path), "--start-px4", "--simulator", "sih",
               "--policy", "fixed-rule", "--episodes", "1", "--tolerate", "1",
               "--store", str(store)])  # fmt: skip
    out = capsys.readouterr().out
    assert rc == 0, out
    with sqlite3.connect(store) as db:
        ((autopilot, status, summary),) = db.execute(
            "SELECT autopilot, status, summary FROM runs"
        ).fetchall()
    ap, s = json.loads(autopilot), json.loads(summary)
    assert status == "done" and ap["simulator"] == "sih" and "hold_pids" not in ap
    for name in ("f", "e"):
        hold = s["router"][name]["clock_hold"]
        assert hold["lead_s"] == 0.2 and hold["holds"] >= 0 and hold["held_wall_s"] >= 0.0
    # the run stopped its PX4s: none is left (held or not)
    left = [p for p in Path("/proc").glob("[0-9]*") if _px4_of(p, tmp_path)]
    assert left == []


def _px4_of(proc: Path, run_root: Path) -> bool:
    """Whether /proc/<pid> is a PX4 SITL process working under ``run_root``."""
    try:
        return str(run_root) in (proc / "cmdline").read_bytes().decode(errors="replace")
    except OSError:
        return False
