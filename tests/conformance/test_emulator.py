"""Emulator-side cases: loiter radius flown, malformed frames dropped and counted.

The speed-factor accuracy case is in test_speed_factor.py.
"""

from __future__ import annotations

import asyncio
import math
import struct
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from tests.conformance.conftest import api_partner, free_port_block, start_emulator
from tests.conformance.mavclient import Client, M


def test_loiter_radius_flown(emulator_only) -> None:
    proc, base = start_emulator(speed_factor=10.0, airborne=True, start_height=80.0)
    gcs = Client("127.0.0.1", base)
    try:
        assert gcs.heartbeat() is not None
        radius = 90.0
        assert gcs.param_set("NAV_LOITER_RAD", radius, M.MAV_PARAM_TYPE_REAL32) is not None
        gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, -1)
        gcs.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, -1)
        lat0, lon0 = 47.397742, 8.545594 + 0.002
        ack = gcs.command(M.MAV_CMD_DO_REPOSITION, -1, 0, radius, math.nan, lat0, lon0, 488 + 80)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        # 60 s of simulated flight to settle on the circle, then one lap ≈ 38 s (wall ÷ 10)
        dists = []
        t_end = time.monotonic() + 10.0
        while time.monotonic() < t_end:
            m = gcs.wait("GLOBAL_POSITION_INT", 1.0)
            if m is None or m.time_boot_ms < 60_000:
                continue
            dn = math.radians(m.lat * 1e-7 - lat0) * 6378137.0
            de = math.radians(m.lon * 1e-7 - lon0) * 6378137.0 * math.cos(math.radians(lat0))
            dists.append(math.hypot(dn, de))
            if m.time_boot_ms > 100_000:
                break
        assert len(dists) > 50
        mean = sum(dists) / len(dists)
        assert mean == pytest.approx(radius, rel=0.08), f"mean radius {mean:.1f} m"
        assert max(dists) - min(dists) < 0.25 * radius
    finally:
        gcs.close()
        proc.stop()


async def test_malformed_frames_dropped_and_counted(emulator_only) -> None:
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0), base)
    async with run_vehicles(cfg) as swarm:
        v = swarm.vehicles[0]
        sock, dest = api_partner(base)
        mav = mavlink.MAVLink(None, 250, 190)
        good = mavlink.MAVLink_command_long_message(1, 1, 512, 0, 148, *[math.nan] * 6).pack(mav)
        bad_crc = bytearray(good)
        bad_crc[-1] ^= 0xFF
        foreign = mavlink.MAVLink_command_long_message(7, 1, 400, 0, 1, *[0] * 6).pack(mav)
        nan_cmd = mavlink.MAVLink_command_long_message(1, 1, 178, 0, *[math.nan] * 7).pack(mav)
        for payload in (b"\x00garbage\xff" * 3, bytes(bad_crc), good[:7], foreign, nan_cmd,
                        struct.pack("<I", 0xDEADBEEF), good):  # fmt: skip
            sock.sendto(payload, dest)
        st = v.links["api"].stats
        async with asyncio.timeout(30):  # all seven datagrams read (an event, bounded)
            while st.rx_datagrams < 7 or st.rx_out_of_range < 1:
                await asyncio.sleep(0.01)
        assert st.rx_malformed >= 3
        assert st.rx_foreign == 1
        assert st.rx_out_of_range >= 1  # DO_CHANGE_SPEED with NaN params: DENIED, counted
        assert not v.commander.armed
        got_ack = False
        for _ in range(200):
            try:
                data = sock.recv(4096)
            except BlockingIOError:
                break
            for msg in mav.parse_buffer(data) or []:
                if msg.get_type() == "COMMAND_ACK" and msg.command == 512:
                    got_ack = True
        sock.close()
        assert got_ack, "the good frame after the junk was not answered"
