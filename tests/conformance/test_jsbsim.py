"""``--dynamics jsbsim``: the emulator flying the JSBSim aerosonde_mini is a plausible PX4.

One airborne vehicle at K = 10: discovered as a PX4 fixed-wing, armed in AUTO.LOITER, and its
GLOBAL_POSITION_INT moves as an aircraft on the loiter circle does (airspeed band, height held,
NAV_LOITER_RAD around the entry point, position steps consistent with the reported velocity).
"""

from __future__ import annotations

import itertools
import math
import time

import pytest

from common.px4_modes import FlightMode
from sim_bridge.px4emu.geo import GeoOrigin
from tests.conformance.conftest import start_emulator
from tests.conformance.mavclient import Client, M

pytest.importorskip("jsbsim")

K = 10.0
HEIGHT = 100.0
SETTLE_MS = 20_000
"""Simulated time to reach the circle from its centre (the airborne start point)."""
SAMPLE_MS = 25_000
"""Simulated time sampled after settling (2.5 wall s at K = 10)."""


def _local(msg, origin: GeoOrigin) -> tuple[float, float]:
    dn = math.radians(msg.lat * 1e-7 - origin.lat) * 6378137.0
    de = math.radians(msg.lon * 1e-7 - origin.lon) * 6378137.0 * math.cos(math.radians(origin.lat))
    return dn, de


def test_jsbsim_vehicle_discovered_loitering_and_moving(emulator_only) -> None:
    proc, base = start_emulator(
        dynamics="jsbsim", airborne=True, start_height=HEIGHT, speed_factor=K
    )
    gcs = Client("127.0.0.1", base)
    origin = GeoOrigin()
    try:
        hb = gcs.heartbeat()
        assert hb is not None, "no HEARTBEAT from the JSBSim vehicle"
        assert hb.type == M.MAV_TYPE_FIXED_WING and hb.autopilot == M.MAV_AUTOPILOT_PX4
        assert hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.custom_mode == FlightMode.AUTO_LOITER.custom_mode
        samples = []
        # until the autopilot's clock has passed the window (an event in autopilot time; the
        # wall bound is generous: a loaded machine runs K = 10 JSBSim slower than K)
        t_end = time.monotonic() + 120.0
        while time.monotonic() < t_end:
            m = gcs.wait("GLOBAL_POSITION_INT", 1.0)
            if m is None or m.time_boot_ms < SETTLE_MS:
                continue
            samples.append(m)
            if m.time_boot_ms >= SETTLE_MS + SAMPLE_MS:
                break
        assert len(samples) > 100, f"only {len(samples)} GLOBAL_POSITION_INT after settling"
        assert samples[-1].time_boot_ms >= SETTLE_MS + SAMPLE_MS, "the window did not pass"
        radius = 80.0  # NAV_LOITER_RAD default, around the start point (home, the origin)
        bearings = []
        for m in samples:
            n, e = _local(m, origin)
            speed = math.hypot(m.vx, m.vy) / 100.0
            assert 10.0 <= speed <= 20.0, f"ground speed {speed:.1f} m/s"
            assert abs(m.relative_alt / 1000.0 - HEIGHT) < 5.0
            assert math.hypot(n, e) == pytest.approx(radius, rel=0.1)
            bearings.append(math.degrees(math.atan2(e, n)))
        # the position advances at the reported speed (compare samples ≈ 1 simulated s apart)
        for a, b in zip(samples[::50], samples[50::50], strict=False):
            dt = (b.time_boot_ms - a.time_boot_ms) / 1000.0
            moved = math.dist(_local(a, origin), _local(b, origin))
            speed = (math.hypot(a.vx, a.vy) + math.hypot(b.vx, b.vy)) / 200.0
            chord_ratio = moved / (speed * dt)  # a chord of the circle: a little under 1
            assert 0.85 < chord_ratio < 1.05, f"moved {moved:.1f} m in {dt:.2f} s at {speed:.1f}"
        swept = sum(abs((b - a + 180.0) % 360.0 - 180.0) for a, b in itertools.pairwise(bearings))
        # 25 s at ~15 m/s on an 80 m circle is ≈ 270°
        assert swept > 180.0, f"swept only {swept:.0f}° around the loiter centre"
    finally:
        gcs.close()
        proc.stop()
