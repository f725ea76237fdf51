"""The emulated PX4's geofence (GF_ACTION semantics) and sensor state, in-process (no sockets),
and `evade doctor`."""

import math
from dataclasses import replace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.geodesy import GeoOrigin
from common.px4_modes import FlightMode
from groundstation import fence as gf
from harness.cli.main import main
from sim_bridge.px4emu import EmulatorConfig
from sim_bridge.px4emu.geofence import FenceMonitor, inside_fence, parse_fence
from sim_bridge.px4emu.mission import MissionItem
from sim_bridge.px4emu.vehicle_config import VehicleConfig
from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

ORIGIN = GeoOrigin()


def _poly(local, command=5001):
    items = []
    for i, (x, y) in enumerate(local):
        lat, lon, _ = ORIGIN.to_global(x, y)
        items.append(MissionItem(i, 0, command, 1, float(len(local)), 0, 0, 0,
                                 round(lat * 1e7), round(lon * 1e7), 0.0, 1))  # fmt: skip
    return items


SQUARE = [(-500, -500), (500, -500), (500, 500), (-500, 500)]
SMALL = [(-40, -40), (40, -40), (40, 40), (-40, 40)]  # holds home and the launch point
FAR = [(2000, 2000), (2100, 2000), (2100, 2100), (2000, 2100)]
EAST = [(-500, 0), (500, 0), (500, 1000), (-500, 1000)]  # overlaps SQUARE for y 0..500


def test_fence_parsing_and_inside_rule():
    areas = parse_fence(_poly(SQUARE), ORIGIN)
    assert len(areas) == 1 and inside_fence(areas, 0, 0) and not inside_fence(areas, 600, 0)
    hole = parse_fence(
        _poly(SQUARE) + _poly([(-10, -10), (10, -10), (10, 10), (-10, 10)], 5002), ORIGIN
    )
    assert not inside_fence(hole, 0, 0) and inside_fence(hole, 100, 100)
    bad = _poly(SQUARE)[:3]  # param1 says 4 vertices, 3 present: discarded as PX4 does
    assert parse_fence(bad, ORIGIN) == []
    # PX4 (geofence.cpp) ANDs the areas: inside both inclusions, not just one of them
    both = parse_fence(_poly(SQUARE) + _poly(EAST), ORIGIN)
    assert inside_fence(both, 0, 250) and not inside_fence(both, 0, -250)
    assert not inside_fence(both, 0, 750)
    # param1 is rounded as PX4 reads it: (uint16_t)(param1 + 0.5f)
    for param1, n in ((3.6, 4), (3.4, 3)):  # 3.4: a triangle, the 4th item runs past the end
        areas = parse_fence([replace(it, param1=param1) for it in _poly(SQUARE)], ORIGIN)
        assert [len(a.vertices) for a in areas] == [n]


def _airborne(action):
    v = EmulatedVehicle(VehicleConfig(params={"GF_ACTION": action}))
    v.commander.start_airborne(0.0, 0.0, 100.0)  # loiters NAV_LOITER_RAD 80 m around (0, 0)
    texts = []
    v.outbox.statustext = lambda text, severity=6: texts.append(text)
    return v, texts


def _steps(v, n):
    for _ in range(n):
        v._step(v.clock.dt)


def _until_breach(v, max_s=60.0):
    """Step ≤ max_s s of simulation time until the first breach."""
    for _ in range(int(max_s / v.clock.dt)):
        v._step(v.clock.dt)
        if v.fence.breaches:
            return
    raise AssertionError("no breach")


@pytest.mark.parametrize(
    ("action", "mode", "armed", "text"),
    [
        (0, FlightMode.AUTO_LOITER, True, None),
        (1, FlightMode.AUTO_LOITER, True, "Geofence violation: warning only"),
        (2, FlightMode.AUTO_LOITER, True, "Geofence violation: Hold"),
        (3, FlightMode.AUTO_RTL, True, "Geofence violation: Return"),
        (4, FlightMode.AUTO_LOITER, False, "Geofence violation: Flight termination"),
        (5, FlightMode.AUTO_LAND, True, "Geofence violation: Land"),
    ],
)
def test_breach_runs_gf_action(action, mode, armed, text):
    v, texts = _airborne(action)
    v.mission.lists[1] = _poly(SMALL)  # holds the vehicle now; it flies out to its loiter circle
    _steps(v, 5)
    assert v.fence.areas and v.fence.breaches == 0 and texts == []
    _until_breach(v)
    if action != 4:  # (termination puts the model back at home)
        assert math.hypot(v.state().x, v.state().y) > 40  # it is outside
    assert v.fence.breaches == 1 and v.mode is mode and v.commander.armed is armed
    assert texts[:1] == ([text] if text else [])
    if action == 4:
        assert v.commander.terminated
        assert v.commander.try_arm() == mavlink.MAV_RESULT_TEMPORARILY_REJECTED


def test_breach_is_reported_once_while_outside():
    mon = FenceMonitor(ORIGIN, home=(0.0, 0.0))
    mon.load(_poly(SQUARE))
    assert not mon.check(0, 0, 0.0, active=True)
    hits = [mon.check(600, 0, 0.2 * k, active=True) for k in range(1, 20)]  # outside for 4 s
    assert hits[0] and not any(hits[1:]) and mon.breaches == 1
    assert not mon.check(0, 0, 4.0, active=True) and mon.check(600, 0, 4.2, active=True)
    assert mon.breaches == 2  # back inside, then out again: a new breach


def test_fence_that_would_be_breached_is_not_enforced():
    """As PX4's _updateFence: an area without home, or (flying) without the vehicle, is dropped."""
    v, _ = _airborne(3)
    v.mission.lists[1] = _poly(FAR)  # the flying vehicle is outside it
    _steps(v, 300)
    assert v.fence.areas == [] and v.fence.breaches == 0 and v.mode is FlightMode.AUTO_LOITER
    assert v.fence.discarded == ["Geofence invalid, doesn't contain Home position"]  # PX4 order
    mon = FenceMonitor(ORIGIN, home=(0.0, 0.0))
    mon.load(_poly([(-100, -100), (100, -100), (100, 100), (-100, 100)]))
    mon.check(500, 0, 0.0, active=True)  # home inside, the flying vehicle outside
    assert mon.areas == [] and mon.discarded == [
        "Geofence invalid, doesn't contain current vehicle position"
    ]
    mon = FenceMonitor(ORIGIN, home=(0.0, 0.0))
    mon.load(_poly([(100, 100), (300, 100), (300, 300), (100, 300)]))
    mon.check(200, 200, 0.0, active=False)  # on the ground, home outside
    assert mon.areas == [] and mon.discarded == ["Geofence invalid, doesn't contain Home position"]


def test_ground_station_predicts_which_fence_px4_drops():
    box = gf.to_vertices(SQUARE, ORIGIN)
    ok = gf.Whereabouts(home=(0.0, 0.0), position=(700.0, 0.0), in_air=False)
    assert gf.load_problems(box, ok) == []  # on the ground the position is not checked
    flying_out = gf.Whereabouts(home=(0.0, 0.0), position=(700.0, 0.0), in_air=True)
    assert gf.load_problems(box, flying_out) == [
        "the flying vehicle is outside the fence: PX4 drops it if loaded now"
    ]
    far_home = gf.Whereabouts(home=(0.0, 900.0), position=None, in_air=None)
    assert gf.load_problems(box, far_home) == [
        "home lies outside the fence: PX4 drops this polygon"
    ]
    assert gf.vertex_count(3.6) == 4 and gf.vertex_count(3.4) == 3
    assert gf.vertex_count(float("nan")) == 0


def test_land_action_ends_landed_and_disarmed():
    v, texts = _airborne(5)
    v.mission.lists[1] = _poly(SMALL)
    for _ in range(200):  # ≤ 200 s of simulation time
        _steps(v, 100)
        if not v.commander.armed:
            break
    assert not v.commander.armed and "Landing detected" in texts


def test_sensor_state_becomes_simulator_parameters():
    emu = EmulatorConfig(vehicles=1, gps_fix=1, gps_satellites=3, battery_remaining=20)
    params = emu.vehicle_configs()[0].params
    assert params == {"SIM_GPS_FIX": 1.0, "SIM_GPS_USED": 3.0, "SIM_BAT_PCT": 20.0}
    args = emu.cli_args()
    assert "SIM_GPS_FIX=1.0" in args and "SIM_BAT_PCT=20.0" in args
    assert not any("SIM_" in a for a in EmulatorConfig().cli_args())
    v = EmulatedVehicle(emu.vehicle_configs()[0])
    snap = v.telemetry.snapshot()
    from sim_bridge.px4emu.telemetry import build

    gps, status = build("GPS_RAW_INT", snap), build("SYS_STATUS", snap)
    assert (gps.fix_type, gps.satellites_visible, status.battery_remaining) == (1, 3, 20)
    assert not status.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK


@pytest.mark.network
@pytest.mark.process
def test_doctor_reports_versions_ports_devices_and_emulator(capsys):
    assert main(["doctor"]) == 0
    text = capsys.readouterr().out
    for word in ("mavsdk", "pymavlink", "numpy", "14540", "14550", "4560", "18570",
                 "serial devices", "emulated vehicle 1"):  # fmt: skip
        assert word in text, word
    assert text.count("answers, sysid") == 2


def test_bad_input_is_one_line_not_a_traceback(capsys):
    assert main(["preflight", "--yes"]) == 2
    with pytest.raises(SystemExit) as exc:
        main(["fence", "show", "--margin", "-5"])
    assert exc.value.code == 2
    assert main(["export", "no-such-weights.npz", "--out", "x.npz"]) == 2
    assert main(["fence", "show", "--config", "no-such.yaml"]) == 2
    assert "Traceback" not in capsys.readouterr().err
