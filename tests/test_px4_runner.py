"""harness.autopilots against the real PX4 v1.16.0 SITL build: locate, boot (SIH), params, stop,
ULog.

Skipped with a one-line reason when no PX4 is found (a failure under CI=true). Instances
``INSTANCE_BASE`` and ``INSTANCE_BASE + 1`` only (env ``EVADE_PX4_INSTANCE_BASE``). ~30 s.
"""

from __future__ import annotations

import io
import os
import select
import signal
import struct
import subprocess
import sys
import tarfile
import textwrap
import time
from pathlib import Path

import pytest

from harness.autopilots.locate import (
    DEFAULT_TARBALL,
    Px4NotFoundError,
    find_px4,
    params_metadata,
    require_px4,
)
from harness.autopilots.params import evade_params, evade_table, source_in
from harness.autopilots.probe import Probe, failure_lines, peer_known, version_string
from harness.autopilots.sitl import (
    Px4ParamError,
    Px4Sitl,
    Px4SitlConfig,
    Px4SitlError,
)
from harness.config import EvadeConfig
from tests.px4_helpers import (
    INSTANCE_BASE,
    PX4_VERSIONS,
    env_places,
    instance_or_skip,
    pid_alive,
    pids_with_arg,
    px4_build_or_skip,
    ran_against,
    wait_gone,
)

pytestmark = [pytest.mark.network, pytest.mark.process, pytest.mark.px4]  # tiers: tests/conftest.py

ROOT = Path(__file__).resolve().parents[1]


def _tarball() -> Path:
    env = os.environ.get("EVADE_PX4_TARBALL")
    t = Path(env) if env else DEFAULT_TARBALL
    if not t.is_file():
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and no PX4 tarball at {t}", pytrace=False)
        pytest.skip(f"no PX4 tarball at {t}")
    return t


# -- locate -------------------------------------------------------------------------------------


def test_locate_unpacks_tarball_once(tmp_path, monkeypatch):
    tarball = _tarball()
    monkeypatch.delenv("EVADE_PX4_DIR", raising=False)
    monkeypatch.setenv("EVADE_PX4_TARBALL", str(tarball))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    b = require_px4(places=env_places())
    assert b.px4_bin.is_file() and (b.etc_dir / "init.d-posix" / "rcS").is_file()
    assert b.root.is_relative_to(tmp_path / "cache" / "evade" / "px4")
    assert b.version_hint == "v1.16.0" and b.source.startswith("EVADE_PX4_TARBALL")
    stamp = b.px4_bin.stat().st_mtime_ns
    again = find_px4(places=env_places())
    assert again == b and again.px4_bin.stat().st_mtime_ns == stamp  # reused, not re-unpacked
    assert [p.name for p in (tmp_path / "cache" / "evade" / "px4").iterdir()] == [
        b.root.parent.name
    ]
    assert len(params_metadata(b)) > 900


def test_locate_two_processes_unpack_at_once(tmp_path):
    tarball = _tarball()
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path), "EVADE_PX4_TARBALL": str(tarball)}
    env.pop("EVADE_PX4_DIR", None)
    code = (
        "import os; from harness.autopilots.locate import Px4Places, require_px4; "
        "print(require_px4(places=Px4Places.from_environ(os.environ)).root)"
    )
    procs = [
        subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, env=env, stdout=subprocess.PIPE)
        for _ in range(2)
    ]
    roots = {p.communicate(timeout=60)[0].decode().strip() for p in procs}
    assert [p.returncode for p in procs] == [0, 0] and len(roots) == 1
    cache = tmp_path / "evade" / "px4"
    assert len(list(cache.iterdir())) == 1  # one copy, no temp dir left behind
    assert (Path(roots.pop()) / "bin" / "px4").is_file()


@pytest.mark.parametrize("kind", ["missing", "empty", "bin-only"])
def test_locate_bad_dir_gives_one_line_reason(tmp_path, kind):
    d = tmp_path / "px4"
    if kind != "missing":
        d.mkdir()
    if kind == "bin-only":
        (d / "bin").mkdir()
        (d / "bin" / "px4").write_text("#!/bin/sh\n")
        (d / "bin" / "px4").chmod(0o755)
    assert find_px4(d, places=env_places()) is None
    with pytest.raises(Px4NotFoundError) as exc:
        require_px4(d, places=env_places())
    msg = str(exc.value)
    assert "\n" not in msg and str(d) in msg and "--px4-dir" in msg


def test_locate_missing_tarball_names_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.delenv("EVADE_PX4_DIR", raising=False)
    monkeypatch.setenv("EVADE_PX4_TARBALL", str(tmp_path / "nope.tar.gz"))
    with pytest.raises(Px4NotFoundError, match=r"EVADE_PX4_DIR unset; EVADE_PX4_TARBALL .*nope"):
        require_px4(places=env_places())


@pytest.mark.parametrize("member", ["../evil", "/abs/evil"])
def test_locate_refuses_unsafe_tar_members(tmp_path, monkeypatch, member):
    bad = tmp_path / "bad.tar.gz"
    with tarfile.open(bad, "w:gz") as t:
        info = tarfile.TarInfo(member)  # addfile keeps the name as given (add() strips "/")
        info.size = 1
        t.addfile(info, io.BytesIO(b"x"))
    monkeypatch.delenv("EVADE_PX4_DIR", raising=False)
    monkeypatch.setenv("EVADE_PX4_TARBALL", str(bad))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    with pytest.raises(Px4NotFoundError, match="unsafe member path"):
        require_px4(places=env_places())
    assert not (tmp_path / "evil").exists()
    assert not any((tmp_path / "cache" / "evade" / "px4").iterdir())  # temp dir removed


# -- params (metadata of the found build) -------------------------------------------------------


@pytest.mark.parametrize("version", PX4_VERSIONS)
def test_evade_params_exist_in_px4_metadata_and_in_range(version, request):
    """Every parameter evade sets is in that PX4 release's own metadata
    (``etc/extras/parameters.json.xz``), with evade's type, inside its range, and an enum value
    PX4 documents; for the enums the value means the same on every release."""
    build = px4_build_or_skip(request, version)
    meta = params_metadata(build)
    where = ran_against(build)
    for name, p in evade_table(EvadeConfig()).items():
        assert name in meta, f"{name} ({source_in(version, p)}) is not a parameter of {where}"
        m = meta[name]
        assert isinstance(p.value, int) == (m["type"] == "Int32"), f"{name}: {where}"
        if "min" in m:
            assert p.value >= m["min"], f"{name}: {where}"
        if "max" in m:
            assert p.value <= m["max"], f"{name}: {where}"
        if "values" in m:
            assert p.value in {v["value"] for v in m["values"]}, f"{name}: {where}"
    # the enum values evade relies on, by PX4's own description (v1.16 / v1.17 wording)
    described = {n: {v["value"]: v["description"] for v in meta[n]["values"]}
                 for n in ("COM_RC_IN_MODE", "COM_OBL_RC_ACT", "NAV_DLL_ACT")}  # fmt: skip
    assert described["COM_RC_IN_MODE"][4] in {"Stick input disabled", "Disable manual control"}
    assert described["COM_OBL_RC_ACT"][5] == "Hold mode"
    assert described["NAV_DLL_ACT"][0] == "Disabled"


def test_version_string_and_failure_lines(tmp_path):
    assert version_string(0x011000FF) == "v1.16.0"
    assert version_string(0x011000C0) == "v1.16.0-rc"
    log = tmp_path / "px4.log"
    log.write_text(
        "INFO x\nWARN  [health_and_arming_checks] Preflight Fail: No connection to the GCS\n"
        "WARN  [health_and_arming_checks] Preflight Fail: \x1b[33mAirspeed\x1b[0m down\n"
    )
    lines = failure_lines(log)
    assert lines[-1].endswith("Preflight Fail: Airspeed down") and len(lines) == 2


# -- the runner, one SIH instance ---------------------------------------------------------------


@pytest.fixture(scope="module")
def sih(tmp_path_factory):
    build = px4_build_or_skip()
    params = {**evade_params(EvadeConfig()), "NAV_LOITER_RAD": 90.0}
    cfg = Px4SitlConfig(
        build=build,
        run_dir=tmp_path_factory.mktemp("sih"),
        instances=[instance_or_skip(0)],
        simulator="sih",
        params=params,
        boot_timeout=60.0,
    )
    sitl = Px4Sitl(cfg)
    t0 = time.monotonic()
    sitl.start()
    sitl.boot_wall_s = time.monotonic() - t0  # type: ignore[attr-defined]
    yield sitl
    sitl.stop()


def test_sih_boots_ready_with_version(sih):
    (inst,) = sih.instances
    assert inst.index == INSTANCE_BASE and inst.sysid == INSTANCE_BASE + 1
    assert inst.api_url == f"udpin://127.0.0.1:{14540 + INSTANCE_BASE}"
    assert inst.gcs_port == 18570 + INSTANCE_BASE
    assert inst.version == "v1.16.0"
    assert "Startup script returned successfully" in inst.log_path.read_text()
    assert pid_alive(inst.pid)


def _read_param(port: int, sysid: int, name: str, timeout: float = 10.0) -> float | int:
    from pymavlink import mavutil

    c = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=254, dialect="common")
    try:
        deadline = time.monotonic() + timeout
        next_ask = 0.0
        while time.monotonic() < deadline:
            m = c.recv_match(blocking=True, timeout=0.1)
            if peer_known(c) and time.monotonic() >= next_ask:
                next_ask = time.monotonic() + 1.0
                c.mav.heartbeat_send(6, 8, 0, 0, 4)
                c.mav.param_request_read_send(sysid, 1, name.encode(), -1)
            if m is not None and m.get_type() == "PARAM_VALUE" and m.param_id == name:
                raw = struct.pack("<f", m.param_value)
                return struct.unpack("<i" if m.param_type == 6 else "<f", raw)[0]
        raise AssertionError(f"no PARAM_VALUE {name} on udp {port}")
    finally:
        c.close()


def test_params_set_after_boot_read_back(sih):
    (inst,) = sih.instances
    # the probe socket is closed: the API port can be bound again (as MAVSDK will)
    assert _read_param(inst.api_port, inst.sysid, "NAV_LOITER_RAD") == pytest.approx(90.0)
    assert _read_param(inst.api_port, inst.sysid, "COM_OBL_RC_ACT") == 5


def test_unknown_param_is_a_clear_error(tmp_path):
    cfg = Px4SitlConfig(
        build=px4_build_or_skip(),
        run_dir=tmp_path,
        instances=[INSTANCE_BASE + 1],  # refused before any port is used
        params={"NO_SUCH_PARAM": 1},
    )
    with pytest.raises(Px4ParamError, match=r"has no parameter NO_SUCH_PARAM"):
        Px4Sitl(cfg).start()
    assert not (tmp_path / "px4").exists()  # refused before anything started


def test_failed_attempts_are_retried_with_reasons(tmp_path):
    cfg = Px4SitlConfig(
        build=px4_build_or_skip(),
        run_dir=tmp_path,
        instances=[instance_or_skip(1)],
        boot_timeout=0.3,  # too short for rcS: every attempt times out
        attempts=2,
    )
    sitl = Px4Sitl(cfg)
    with pytest.raises(Px4SitlError, match=r"after 2 attempt\(s\): attempt 1: .*; attempt 2: "):
        sitl.start()
    assert wait_gone(sitl.pids(), 1.0) == []
    assert (tmp_path / "px4" / f"{INSTANCE_BASE + 1}.attempt1.log").is_file()


def test_stop_leaves_no_process_and_copies_ulog(sih):
    pids = sih.pids()
    sih.stop()
    assert wait_gone(pids, 1.0) == []
    assert pids_with_arg(str(sih.run_dir)) == []
    ulogs = sih.ulogs()
    assert ulogs and all(p.suffix == ".ulg" and p.stat().st_size > 0 for p in ulogs)
    assert all(p.is_relative_to(sih.run_dir / "ulog" / str(INSTANCE_BASE)) for p in ulogs)


_PARENT = textwrap.dedent(
    """
    import os
    import sys
    from pathlib import Path
    from harness.autopilots.locate import Px4Places, require_px4
    from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig
    from common.processes import install_cleanup
    install_cleanup()  # the program's entry point stops registered children on SIGTERM
    # NAV_DLL_ACT 2 (as airframe 1033): ready only if PX4 takes the probe's GCS heartbeat
    places = Px4Places.from_environ(os.environ)  # the entry point reads EVADE_PX4_*
    cfg = Px4SitlConfig(build=require_px4(places=places), run_dir=Path(sys.argv[1]),
                        instances=[int(sys.argv[2])], simulator="sih",
                        boot_params={"NAV_DLL_ACT": 2})
    s = Px4Sitl(cfg)
    s.start()
    print("READY", s.instances[0].pid, flush=True)
    sys.stdin.read()
    """
)


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_killed_parent_leaves_no_px4(tmp_path, sig):
    """SIGKILL: only PDEATHSIG is left to stop PX4; SIGTERM: the handler the entry point installed
    (:func:`common.processes.install_cleanup`) stops it (ULog kept)."""
    px4_build_or_skip()
    parent = subprocess.Popen(
        [sys.executable, "-c", _PARENT, str(tmp_path), str(instance_or_skip(1))],
        cwd=ROOT,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        ready, _, _ = select.select([parent.stdout], [], [], 90.0)  # bounded wait for READY
        line = parent.stdout.readline() if ready else ""
        assert line.startswith("READY"), f"parent did not start PX4: {line!r}"
        pid = int(line.split()[1])
        assert pid_alive(pid)
        parent.send_signal(sig)
        assert parent.wait(10) == -sig
        assert wait_gone([pid], 10.0) == [], "PX4 survived its parent"
        assert pids_with_arg(str(tmp_path)) == []
        if sig == signal.SIGTERM:  # stopped by the handler: ULogs collected
            assert list((tmp_path / "ulog").glob("**/*.ulg"))
    finally:
        if parent.poll() is None:
            parent.kill()
        for p in pids_with_arg(str(tmp_path)):
            os.kill(p, signal.SIGKILL)


def test_preflight_failure_is_reported(tmp_path, monkeypatch):
    """No GCS heartbeat, NAV_DLL_ACT 2: PX4's own 'Preflight Fail' line is the reason given."""
    monkeypatch.setattr(Probe, "_heartbeat", lambda self: None)
    cfg = Px4SitlConfig(
        build=px4_build_or_skip(),
        run_dir=tmp_path,
        instances=[instance_or_skip(1)],
        boot_params={"NAV_DLL_ACT": 2},
        boot_timeout=8.0,
        attempts=1,
    )
    with pytest.raises(Px4SitlError) as exc:
        Px4Sitl(cfg).start()
    msg = str(exc.value)
    assert "preflight checks not passing" in msg
    assert "Preflight Fail: No connection to the ground control station" in msg


@pytest.mark.slow
@pytest.mark.parametrize("sim_processes", ["instance", "one"])
def test_jsbsim_1033_with_sim_bridge_boots_ready(tmp_path, sim_processes):
    """Airframe 1033 flown by ``python -m sim_bridge --px4`` (a process per instance, with its
    world clock's file; or one process): ready, version, everything stopped."""
    cfg = Px4SitlConfig(
        build=px4_build_or_skip(),
        run_dir=tmp_path,
        instances=[instance_or_skip(0)],
        simulator="jsbsim",
        params=evade_params(EvadeConfig()),
        sim_processes=sim_processes,
    )
    with Px4Sitl(cfg) as sitl:
        (inst,) = sitl.instances
        assert inst.version == "v1.16.0"
        sim_log = sitl.sim_log.read_text()
        assert "px4sim ready" in sim_log and "connected" in sim_log  # PX4 is its TCP client
        assert len(sitl.sim_procs) == 1
        assert (tmp_path / "world.steps").exists() is (sim_processes == "instance")
        pids = sitl.pids()
    assert wait_gone(pids, 1.0) == []
    assert sitl.ulogs()
