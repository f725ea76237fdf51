"""A takeoff right after boot holds its altitude through real PX4 v1.16 and v1.17 SITL.

The ground station's own sequence (:class:`groundstation.vehicle_link.VehicleLink`:
``prepare_takeoff``, ``arm``, ``takeoff``) on PX4's SIH airplane (airframe 10041, runway
takeoff ``RWTO_TKOFF 1``), as soon as its telemetry is complete — a few seconds after boot,
when v1.17's TECS altitude reference is still hundreds of metres below the aircraft
(groundstation/px4_lines.py). Without the TECS reset of ``prepare_takeoff`` v1.17 climbs to its
takeoff altitude, hands over to Hold and dives to the ground (measured); v1.16 needs no reset.
Skips without a PX4 build, fails instead under ``CI=true``.
"""

from __future__ import annotations

import asyncio

import pytest

from common.geodesy import GeoOrigin
from groundstation.link_types import LinkSettings
from groundstation.vehicle_link import VehicleLink
from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig
from tests.px4_helpers import PX4_VERSIONS, instance_or_skip, px4_build_or_skip, ran_against

pytestmark = [pytest.mark.network, pytest.mark.process, pytest.mark.px4]  # tiers: tests/conftest.py

K = 5.0
"""Speed factor (PX4_SIM_SPEED_FACTOR): SIH in lockstep K× real time."""
HOLD_S = 30.0
"""Autopilot s watched in Hold after the takeoff; v1.17 without the reset is down in ~9 s."""
# PX4 SIH's home (SIH_LOC_LAT0/LON0); its ground is about 489 m AMSL
ORIGIN = GeoOrigin(47.397742, 8.545594, 488.0)
PARAMS = {"COM_RC_IN_MODE": 4, "NAV_DLL_ACT": 0, "NAV_RCL_ACT": 1, "COM_OBL_RC_ACT": 5}
"""As ``fly --start-px4`` sets them (harness/autopilots/params.py): no sticks, no GCS loss."""


async def _fly(i: int) -> dict[str, object]:
    """Connect, take off at once, watch Hold; heights in m above the first position seen."""
    link = VehicleLink(LinkSettings("f", f"udpin://127.0.0.1:{14540 + i}", i + 1), ORIGIN)
    try:
        async with asyncio.timeout(60.0):
            await link.connect()
            await link.wait_telemetry(30.0)
        assert link.tel.alt is not None
        ground = link.tel.alt
        t_boot = link.tel.time
        async with asyncio.timeout(60.0):
            await link.prepare_takeoff()
            modes = [link.tel.mode]
            await link.arm()
            await link.takeoff()
        t0 = link.tel.time
        assert t0 is not None and t_boot is not None
        top, low_in_hold, hold_t0 = 0.0, float("inf"), None
        # bounded: the takeoff (~15 s) plus HOLD_S of autopilot time, at K ≥ 1 with margin
        async with asyncio.timeout((30.0 + HOLD_S) * 3):
            while hold_t0 is None or (link.tel.time or 0.0) - hold_t0 < HOLD_S:
                await link.sample_after(link.tel.time)
                h = (link.tel.alt or ground) - ground
                top = max(top, h)
                if hold_t0 is None and link.tel.mode == "HOLD" and top > 15.0:
                    hold_t0 = link.tel.time
                if hold_t0 is not None:
                    low_in_hold = min(low_in_hold, h)
        return {
            "version": link.version,
            "reset_s": link.px4.tecs_reset_s,
            "takeoff_after_boot_s": t0,
            "mode_before_arming": modes[0],
            "top_m": top,
            "lowest_in_hold_m": low_in_hold,
        }
    finally:
        await link.close()


@pytest.mark.parametrize("version", PX4_VERSIONS)
def test_takeoff_right_after_boot_holds_its_altitude(version, tmp_path, request):
    build = px4_build_or_skip(request, version)
    i = instance_or_skip(0)
    sitl = Px4Sitl(
        Px4SitlConfig(build=build, run_dir=tmp_path, instances=[i], simulator="sih",
                      speed_factor=K, params=PARAMS)
    )  # fmt: skip
    with sitl:
        seen = asyncio.run(_fly(i))
    where = f"{ran_against(build)}: {seen}"
    assert seen["version"] is not None and f"v{seen['version'][0]}.{seen['version'][1]}" == (
        f"v{version}"
    ), where
    # soon after boot: within the ~150 s in which v1.17's TECS reference is still low
    assert seen["takeoff_after_boot_s"] < 100.0, where
    assert seen["mode_before_arming"] == "HOLD" or seen["reset_s"] == 0.0, where
    assert seen["top_m"] > 15.0, where
    assert seen["lowest_in_hold_m"] > 10.0, where  # v1.17 without the reset: on the ground
    assert seen["reset_s"] == (2.0 if version == "1.17" else 0.0), where
