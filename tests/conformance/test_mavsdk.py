"""Conformance cases through MAVSDK (native binding 4.x), the client the ground station uses."""

from __future__ import annotations

import asyncio
import math

import pytest

mavsdk = pytest.importorskip("mavsdk.asyncio")
from mavsdk.asyncio import Autopilot, ComponentType, Configuration, Mavsdk, Vehicle  # noqa: E402
from mavsdk.asyncio.plugins.action import ActionAsync  # noqa: E402
from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync  # noqa: E402
from mavsdk.asyncio.plugins.offboard import OffboardAsync  # noqa: E402
from mavsdk.asyncio.plugins.param import ParamAsync  # noqa: E402
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem  # noqa: E402
from mavsdk.plugins.offboard import Attitude  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402


async def _autopilot_seconds(tel: TelemetryAsync, seconds: float, timeout: float = 60.0) -> None:
    """Wait until the autopilot's own clock (ATTITUDE's ``timestamp_us``) has advanced by
    ``seconds``: PX4's rules are timed in autopilot time, which a loaded machine stretches
    against the wall clock. Bounded by ``timeout`` wall seconds."""

    async def wait() -> None:
        t0 = None
        async for att in tel.subscribe_attitude_euler():
            t = att.timestamp_us * 1e-6
            t0 = t if t0 is None else t0
            if t - t0 >= seconds:
                return

    await asyncio.wait_for(wait(), timeout)


async def _command(call, tries: int = 5):
    """``await call()``, again on MAVSDK's TIMEOUT (bounded): its ACK wait is wall-clock
    (a few 0.5 s retries), which a starved autopilot process can miss; the answer, not its
    speed, is what these cases test."""
    for attempt in range(tries):
        try:
            return await call()
        except Exception as exc:  # ActionError, OffboardError, MissionRawError: one shape
            if "TIMEOUT" not in str(exc) or attempt == tries - 1:
                raise
    return None


async def _flight_mode(tel: TelemetryAsync, want: FlightMode, timeout: float) -> bool:
    async def wait() -> bool:
        async for mode in tel.subscribe_flight_mode():
            if mode == want:
                return True
        return False

    try:
        return await asyncio.wait_for(wait(), timeout)
    except TimeoutError:
        return False


@pytest.fixture
async def system(autopilot):
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    sdk = Mavsdk(cfg)
    await sdk.add_any_connection(autopilot.mavsdk_url)
    sys_ = await sdk.first_autopilot(timeout_s=10.0)
    assert sys_ is not None, "MAVSDK found no autopilot"
    plugins: list = []
    try:
        yield sys_, plugins
    finally:
        for p in plugins:  # plugins before the Mavsdk object, or the process can abort
            p.destroy()
        sdk.destroy()


async def test_discovery_type_and_autopilot(system) -> None:
    sys_, _ = system
    assert await sys_.autopilot_type() == Autopilot.PX4
    assert await sys_.vehicle_type() == Vehicle.FIXED_WING
    assert await sys_.get_system_id() == 1


async def test_param_round_trip(system) -> None:
    sys_, plugins = system
    param = ParamAsync(sys_)
    plugins.append(param)
    await param.set_param_float("NAV_LOITER_RAD", 110.0)
    assert await param.get_param_float("NAV_LOITER_RAD") == pytest.approx(110.0)
    await param.set_param_int("COM_OBL_RC_ACT", 3)
    assert await param.get_param_int("COM_OBL_RC_ACT") == 3
    assert await param.get_param_int("MAV_SYS_ID") == 1
    await param.set_param_int("COM_OBL_RC_ACT", 5)


async def test_offboard_attitude_and_mission(system) -> None:
    sys_, plugins = system
    tel, action, off, mis = (TelemetryAsync(sys_), ActionAsync(sys_), OffboardAsync(sys_),
                             MissionRawAsync(sys_))  # fmt: skip
    param = ParamAsync(sys_)
    plugins += [off, mis, action, tel, param]
    # PX4 v1.16's fixed-wing MIS_TKO_LAND_REQ (rc.fw_defaults) is 2: a mission without a landing
    # is infeasible and start_mission refused (measured on PX4 v1.16 SITL, docs/conformance.md);
    # set before the upload, as PX4 checks a mission only when it changes
    await param.set_param_int("MIS_TKO_LAND_REQ", 0)
    await _command(action.hold)
    await _command(action.arm)
    await _command(action.takeoff)
    assert await _flight_mode(tel, FlightMode.TAKEOFF, 30.0)
    await off.set_attitude(Attitude(10.0, 2.0, 0.0, 0.6))
    await _autopilot_seconds(tel, 1.3)  # PX4: setpoints > 2 Hz for > 1 s before the switch
    await _command(off.start)
    assert await _flight_mode(tel, FlightMode.OFFBOARD, 30.0)
    await _autopilot_seconds(tel, 1.5)  # > COM_OF_LOSS_T's 1 s: a lapse would have shown
    assert await tel.flight_mode() == FlightMode.OFFBOARD  # MAVSDK's 20 Hz stream keeps it
    await _command(off.stop)
    assert await _flight_mode(tel, FlightMode.HOLD, 30.0)

    lat, lon = 47.397742, 8.545594
    frame, wp, unlim = 6, 16, 17  # GLOBAL_RELATIVE_ALT_INT, NAV_WAYPOINT, NAV_LOITER_UNLIM
    items = [
        MissionItem(0, frame, wp, 1, 1, 0.0, 0.0, 0.0, math.nan, int((lat + 8e-4) * 1e7),
                    int(lon * 1e7), 40.0, 0),
        MissionItem(1, frame, unlim, 0, 1, 0.0, 0.0, 60.0, math.nan, int(lat * 1e7),
                    int((lon + 1e-3) * 1e7), 40.0, 0),
    ]  # fmt: skip
    await mis.upload_mission(items)
    down = await mis.download_mission()
    assert [it.command for it in down] == [wp, unlim]
    await _command(mis.start_mission)
    assert await _flight_mode(tel, FlightMode.MISSION, 30.0)
