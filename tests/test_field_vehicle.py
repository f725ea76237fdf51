"""Field prep against two emulated PX4s (one subprocess, free ports): preflight, --fix, a
provoked bad GPS fix, fence and mission round trips, a geofence breach through MAVLink."""

import asyncio

import pytest
import yaml

from common.ports import free_port_base
from groundstation import fence as gf
from groundstation.mavsdk_system import SystemSession
from groundstation.preflight import Status, preflight, settings_for
from groundstation.vehicle_link import VehicleLink
from harness.cli.main import main
from harness.config import load_config
from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
from sim_bridge.px4emu.emulator import with_ports

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pytest.importorskip("mavsdk.asyncio")

# MIS_TKO_LAND_REQ 0: PX4 v1.16's fixed-wing default (rc.fw_defaults) is 2, under which a
# loiter-only mission is infeasible and MISSION_START / AUTO.MISSION are refused (measured on
# PX4 v1.16 SITL, docs/conformance.md); evade's ground station sets 0 on both autopilots
# COM_OF_LOSS_T 1 s: a vehicle configured for the field (PX4's default at K = 1); the emulator
# here runs at K = 5, where PX4's rcS (and the emulator) would make it 5 s
GOOD = {"NAV_LOITER_RAD": 100.0, "COM_OBL_RC_ACT": 5, "MIS_TKO_LAND_REQ": 0, "COM_OF_LOSS_T": 1.0}


@pytest.fixture(scope="module")
def cfg_path(tmp_path_factory):
    base = free_port_base()
    path = tmp_path_factory.mktemp("field") / "field.yaml"
    link = {
        "f": {"url": f"udpin://127.0.0.1:{base}", "sysid": 1},
        "e": {"url": f"udpin://127.0.0.1:{base + 1}", "sysid": 2},
        "connect_timeout": 15.0,
        "command_timeout": 5.0,
    }
    path.write_text(yaml.safe_dump({"link": link}))
    emu = with_ports(EmulatorConfig(vehicles=2, speed_factor=5.0, airborne=True, params=GOOD), base)
    with EmulatorProcess(emu, timeout=30.0):
        yield str(path)


def _run(coro, timeout=60.0):
    return asyncio.run(asyncio.wait_for(coro, timeout))


async def _set_params(cfg, vehicle, **values):
    from mavsdk.asyncio.plugins.param import ParamAsync

    async with SystemSession(settings_for(cfg, vehicle)) as s:
        p = s.plugin(ParamAsync)
        for name, value in values.items():
            if isinstance(value, int):
                await p.set_param_int(name, value)
            else:
                await p.set_param_float(name, value)


def _rows(cfg, vehicles):
    return {(r.vehicle, r.name): r for r in _run(preflight(cfg, vehicles))}


def test_preflight_passes_on_a_configured_emulator(cfg_path, capsys):
    assert main(["preflight", "--config", cfg_path]) == 0
    text = capsys.readouterr().out
    assert "30 pass, 0 warn, 0 fail: ready" in text


def test_wrong_parameter_fails_its_row_and_fix_repairs_it(cfg_path, capsys):
    cfg = load_config(cfg_path)
    _run(_set_params(cfg, "f", COM_OBL_RC_ACT=0, FW_AIRSPD_MAX=18.0))
    rows = _rows(cfg, ["f"])
    failed = {name for (_, name), r in rows.items() if r.status is Status.FAIL}
    assert failed == {"COM_OBL_RC_ACT", "FW_AIRSPD_MAX"}
    assert rows["f", "COM_OBL_RC_ACT"].seen == "0 Position"
    assert main(["preflight", "--config", cfg_path, "--vehicle", "f"]) == 1
    capsys.readouterr()
    assert main(["preflight", "--config", cfg_path, "--vehicle", "f", "--fix", "--yes"]) == 0
    text = capsys.readouterr().out
    assert "COM_OBL_RC_ACT: 0 Position -> 5" in text and "FW_AIRSPD_MAX: 18 m/s -> 20" in text
    rows = _rows(cfg, ["f"])  # a second, independent preflight
    assert all(r.status is Status.PASS for r in rows.values()), rows


def test_provoked_bad_gps_fix_fails_its_row(cfg_path):
    cfg = load_config(cfg_path)
    _run(_set_params(cfg, "e", SIM_GPS_FIX=1, SIM_GPS_USED=3))  # GPS_FIX_TYPE_NO_FIX
    try:
        rows = _rows(cfg, ["e"])
        failed = {name for (_, name), r in rows.items() if r.status is Status.FAIL}
        assert failed == {"GPS fix", "GPS satellites", "pre-arm health"}
        assert rows["e", "GPS fix"].seen == "NO_FIX"
    finally:
        _run(_set_params(cfg, "e", SIM_GPS_FIX=3, SIM_GPS_USED=14))
    assert main(["preflight", "--config", cfg_path, "--vehicle", "e"]) == 0


def test_fence_round_trips(cfg_path, capsys):
    cfg = load_config(cfg_path)
    # the emulated vehicles loiter (100 m) around homes at the region's SW corner: a 150 m
    # margin keeps them inside, else PX4 would drop the fence as soon as it is loaded
    margin = ["--margin", "150"]
    assert main(["fence", "upload", "--config", cfg_path, *margin]) == 0
    assert main(["fence", "show", "--config", cfg_path, "--vehicle", "e", *margin]) == 0
    text = capsys.readouterr().out
    assert "matches the config's fence" in text
    assert "home not set" not in text and "outside the fence" not in text
    origin = gf.origin_of(cfg)
    exact = [origin.to_global(x, y)[:2] for x, y in gf.fence_polygon(cfg, margin=150.0)]

    async def download(v):
        async with SystemSession(settings_for(cfg, v)) as session:
            return await gf.download(session)

    for v in ("f", "e"):
        polys, other = gf.polygons_from_items(_run(download(v)), origin)
        assert other == 0 and len(polys) == 1 and polys[0].inclusion
        got = [(p.lat, p.lon) for p in polys[0].vertices]
        assert len(got) == 4
        for (la, lo), (lb, lob) in zip(got, exact, strict=True):
            assert abs(la - lb) <= 1e-7 and abs(lo - lob) <= 1e-7
    # a fence without home: stored, but PX4 drops it on loading; show says so and fails
    far = gf.to_vertices([(2000, 2000), (2100, 2000), (2100, 2100), (2000, 2100)], origin)

    async def upload_far():
        async with SystemSession(settings_for(cfg, "f")) as session:
            await gf.upload(session, far)

    _run(upload_far())
    assert main(["fence", "show", "--config", cfg_path, "--vehicle", "f"]) == 1
    assert "home lies outside the fence: PX4 drops this polygon" in capsys.readouterr().out
    assert main(["fence", "clear", "--config", cfg_path]) == 0
    assert main(["fence", "show", "--config", cfg_path, "--vehicle", "f"]) == 1


def test_mission_round_trips(cfg_path, capsys):
    assert main(["mission", "upload", "--config", cfg_path]) == 0
    capsys.readouterr()
    assert main(["mission", "show", "--config", cfg_path]) == 0
    text = capsys.readouterr().out
    assert text.count("matches the configured loiter") == 2


def test_mission_through_the_router_records_tlogs(cfg_path, tmp_path, capsys):
    """``--tlog DIR``: the field tool's link router records each vehicle's MAVLink, both
    directions (the vehicle's HEARTBEAT, the ground station's MISSION_COUNT and
    MISSION_REQUEST_LIST: upload, then the read-back)."""
    from pymavlink import mavutil

    tlogs = tmp_path / "tlogs"
    assert main(["mission", "upload", "--config", cfg_path, "--tlog", str(tlogs)]) == 0
    assert "mission upload: link router: 0 foreign frames dropped (f 0, e 0)" in (
        capsys.readouterr().out
    )
    for v, sysid in (("f", 1), ("e", 2)):
        log = mavutil.mavlink_connection(str(tlogs / f"{v}.tlog"))
        seen = set()
        while (m := log.recv_match()) is not None:
            seen.add((m.get_type(), m.get_srcSystem()))
        assert ("HEARTBEAT", sysid) in seen, seen  # the vehicle's, to MAVSDK
        sent = {t for t, _ in seen}
        assert {"MISSION_COUNT", "MISSION_REQUEST_LIST"} <= sent, seen  # MAVSDK's, out


def test_geofence_breach_triggers_gf_action(cfg_path):
    """GF_ACTION 3 → Return mode when the vehicle flies out of a fence that held it.

    The fence holds home and the vehicle when it is loaded (PX4 drops a fence that does not,
    geofence.cpp ``_updateFence``); a loiter 1 km beyond it then takes the vehicle out.
    """
    cfg = load_config(cfg_path)
    origin = gf.origin_of(cfg)

    async def breach():
        texts = []
        link = VehicleLink(settings_for(cfg, "e"), origin)
        try:
            await link.connect()
            await link.wait_telemetry(10.0)

            async def collect():
                async for t in link.telemetry.subscribe_status_text():
                    texts.append(t.text)

            task = asyncio.get_running_loop().create_task(collect())
            home = None
            async with asyncio.timeout(10):
                async for h in link.telemetry.subscribe_home():
                    home = origin.to_local(h.latitude_deg, h.longitude_deg)[:2]
                    break
            here = link.state()
            xs, ys = (home[0], here.x), (home[1], here.y)
            s, n, w, e = min(xs) - 150, max(xs) + 150, min(ys) - 150, max(ys) + 150
            box = gf.to_vertices([(s, w), (n, w), (n, e), (s, e)], origin)
            await link.mission.upload_geofence(gf.fence_items(box))
            # 2 s of the autopilot's clock (PX4 checks the fence every cycle): the vehicle
            # inside the new fence is not sent home (a wait for an event, bounded)
            t0 = link.tel.time
            async with asyncio.timeout(60):
                while link.tel.time is None or t0 is None or link.tel.time < t0 + 2.0:
                    t0 = link.tel.time if t0 is None else t0
                    await asyncio.sleep(0.02)
            assert link.tel.mode != "RETURN_TO_LAUNCH"  # it held the vehicle
            await link.upload_loiter(n + 1000.0, (w + e) / 2, here.height, 100.0)
            await link.start_mission()
            async with asyncio.timeout(30):
                while link.tel.mode != "RETURN_TO_LAUNCH":
                    await asyncio.sleep(0.05)
            async with asyncio.timeout(30):  # PX4's STATUSTEXT comes with the switch
                while not any("Geofence violation" in t for t in texts):
                    await asyncio.sleep(0.02)
            task.cancel()
            await asyncio.gather(task, return_exceptions=True)
            await link.hold()
        finally:
            await link.close()
        async with SystemSession(settings_for(cfg, "e")) as session:
            await gf.clear(session)
        return texts

    _run(_set_params(cfg, "e", GF_ACTION=3))
    try:
        texts = _run(breach(), timeout=90.0)
    finally:
        _run(_set_params(cfg, "e", GF_ACTION=2))
    assert any("Geofence violation: Return" in t for t in texts), texts


def test_unreachable_vehicle_is_a_fail_row_not_a_traceback(tmp_path, capsys):
    port = free_port_base()
    path = tmp_path / "nobody.yaml"
    link = {"f": {"url": f"udpin://127.0.0.1:{port}", "sysid": 1}, "connect_timeout": 1.0}
    path.write_text(yaml.safe_dump({"link": link}))
    # exit 2 (not 1 = a check failed): an unreachable vehicle, as cmd_field's docstring says
    assert main(["preflight", "--config", str(path), "--vehicle", "f"]) == 2
    assert "connection" in capsys.readouterr().out
    assert main(["mission", "show", "--config", str(path), "--vehicle", "f"]) == 2
    assert "no autopilot" in capsys.readouterr().err
