"""The emulator carries the emulated PX4 release's whole parameter set (issue 25, item 3).

Fast tier: the committed tables (sim_bridge/px4emu/px4_params/) have PX4 SITL SIH's count,
names, types and defaults; the store's list order, hash and lists. ``network``: the PARAM_*
protocol over UDP against the in-process emulator (loopback, ports from 30000 up).
"""

from __future__ import annotations

import asyncio
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from harness.autopilots.locate import params_metadata
from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from sim_bridge.px4emu.param_list import ParamLists
from sim_bridge.px4emu.params import (
    EMULATOR_ONLY,
    INT32,
    PX4_SUBSET,
    REAL32,
    UINT32,
    UNLISTED_INDEX,
    ParamStore,
    crc32part,
    decode_value,
    px4_params,
    px4_table,
)
from sim_bridge.px4emu.px4_release import RELEASES
from tests.conformance.conftest import api_partner, free_port_block
from tests.px4_helpers import PX4_VERSIONS, px4_build_or_skip

PX4_COUNT = {"1.16": 973, "1.17": 956}
"""PARAM_VALUE.param_count of PX4 SITL SIH (airframe 10041) per release (issue 25; the
conformance suite's param_count)."""


@pytest.mark.parametrize("line", sorted(RELEASES))
def test_the_store_lists_px4s_count_and_names(line: str) -> None:
    store = ParamStore(px4_params(line))
    table = [s.name for s in px4_table(RELEASES[line].params_table)]
    assert len(store) == PX4_COUNT[line] == len(table)
    assert store.names() == table == sorted(table)  # PX4's index order: by name
    assert set(store.all_names()) - set(table) == EMULATOR_ONLY
    for name in EMULATOR_ONLY:
        assert store.index(name) == UNLISTED_INDEX
        assert store.param_value_msg(name).param_count == PX4_COUNT[line]
    assert store.index(table[-1]) == PX4_COUNT[line] - 1


def test_releases_differ_as_pxs_builds_do() -> None:
    """Parameters whose type or default v1.17 changed, and names it removed or added."""
    v16, v17 = (ParamStore(px4_params(line)) for line in ("1.16", "1.17"))
    for name, kind, old, new in (
        ("ASPD_WERR_THR", REAL32, 0.55, 2.0),
        ("COM_FLTT_LOW_ACT", INT32, 3, 0),
        ("EKF2_GPS_CHECK", INT32, 1023, 2047),
        ("MAV_PROTO_VER", INT32, 0, 2),
    ):
        assert v16.spec(name).type == v17.spec(name).type == kind
        assert (v16[name], v17[name]) == pytest.approx((old, new))
    assert v16.spec("RC1_DZ") is not None and v17.spec("RC1_DZ") is None  # PR #25502
    assert v16.spec("MAN_DEADZONE") is None and v17.spec("MAN_DEADZONE") is not None
    assert v17.spec("EKF2_GPS_MODE").type == INT32


@pytest.mark.parametrize("line", sorted(RELEASES))
def test_evades_values_where_it_sets_them_and_pxs_defaults_elsewhere(line: str) -> None:
    store = ParamStore(px4_params(line))
    pxs = {s.name: s for s in px4_table(RELEASES[line].params_table)}
    for spec in PX4_SUBSET:
        assert store[spec.name] == spec.default
        if spec.name not in EMULATOR_ONLY:
            assert pxs[spec.name].type == spec.type, spec.name
    assert pxs["MIS_TAKEOFF_ALT"].default == 2.5 and store["MIS_TAKEOFF_ALT"] == 25.0  # SIH boot
    assert store["FW_PR_P"] == pytest.approx(pxs["FW_PR_P"].default)
    assert ParamStore(px4_params(line), FW_PR_P=0.2)["FW_PR_P"] == pytest.approx(0.2)


@pytest.mark.parametrize("version", PX4_VERSIONS)
def test_the_committed_table_is_the_builds_metadata(version: str, request) -> None:
    """Each row's type and default are those of the build's own ``parameters.json.xz``."""
    meta = params_metadata(px4_build_or_skip(request, version))
    types = {"Int32": INT32, "Float": REAL32}
    for spec in px4_table(RELEASES[version].params_table):
        m = meta[spec.name]
        assert spec.type == types[m["type"]], spec.name
        assert spec.default == pytest.approx(float(m.get("default", 0))), spec.name
        assert spec.volatile == bool(m.get("volatile")), spec.name


def _px4_crc32part(data: bytes, crc: int) -> int:
    """PX4's lib_crc32.c loop, bit by bit (its table is this polynomial's)."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ (0xEDB88320 if crc & 1 else 0)
    return crc


def test_the_hash_is_pxs_crc_over_names_and_values() -> None:
    rng = random.Random(7)
    for n in (0, 1, 5, 64):
        data, seed = rng.randbytes(n), rng.getrandbits(32)
        assert crc32part(data, seed) == _px4_crc32part(data, seed)
    store = ParamStore(px4_params("1.17"))
    before = store.hash_check()
    msg = store.hash_msg()
    assert msg.param_type == UINT32 and msg.param_index == UNLISTED_INDEX
    assert struct.unpack("<I", struct.pack("<f", msg.param_value))[0] == before
    volatile = next(s.name for s in px4_params("1.17") if s.volatile and s.listed)
    assert store.set(volatile, store[volatile] + 1) and store.hash_check() == before
    assert store.set("NAV_LOITER_RAD", 90.0) and store.hash_check() != before


class _Link:
    name = "gcs"

    def __init__(self) -> None:
        self.sent: list[mavlink.MAVLink_message] = []

    def send(self, msg: mavlink.MAVLink_message) -> None:
        self.sent.append(msg)


def test_a_list_opens_with_the_hash_then_every_listed_parameter_once() -> None:
    store = ParamStore(px4_params("1.16"))
    link = _Link()
    ParamLists(store).request(link)  # no event loop: all at once
    names = [m.param_id for m in link.sent]
    assert names[0] == "_HASH_CHECK" and names[1:] == store.names()
    assert [m.param_index for m in link.sent[1:]] == list(range(973))
    assert {m.param_count for m in link.sent} == {973}


async def test_the_list_streams_at_most_a_burst_per_pass() -> None:
    store = ParamStore(px4_params("1.17"))
    link = _Link()
    lists = ParamLists(store)
    lists.request(link)
    await asyncio.sleep(0)  # the task's first pass
    assert len(link.sent) == 20 and lists.active == 1
    lists.request(link)  # a restart while running: index 0, no second hash
    async with asyncio.timeout(30):
        while lists.active:
            await asyncio.sleep(0.01)
    names = [m.param_id for m in link.sent]
    assert names.count("_HASH_CHECK") == 1
    assert names[-956:] == store.names()


# -- over MAVLink ---------------------------------------------------------------------------


async def _replies(sock, mav, want, timeout: float = 30.0) -> list[mavlink.MAVLink_message]:
    """PARAM_VALUEs read until ``want(got)`` is true (bounded by ``timeout`` s)."""
    got: list[mavlink.MAVLink_message] = []
    async with asyncio.timeout(timeout):
        while not want(got):
            try:
                data = sock.recv(65536)
            except BlockingIOError:
                await asyncio.sleep(0.005)
                continue
            for m in mav.parse_buffer(data) or []:
                if m.get_type() == "PARAM_VALUE":
                    got.append(m)
    return got


def _has(name: str):
    return lambda got: any(m.param_id == name for m in got)


def _read(mav, name: str = "", index: int = -1) -> bytes:
    return mavlink.MAVLink_param_request_read_message(1, 1, name.encode(), index).pack(mav)


@pytest.mark.network
@pytest.mark.parametrize("line", ["1.16", "1.17"])
async def test_list_read_and_unknown_set_over_udp(line: str) -> None:
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, px4_version=line), base)
    sock, dest = api_partner(base)
    mav = mavlink.MAVLink(None, 250, 190)
    count = PX4_COUNT[line]
    try:
        async with run_vehicles(cfg) as swarm:
            v = swarm.vehicles[0]
            sock.sendto(mavlink.MAVLink_param_request_list_message(1, 1).pack(mav), dest)
            got = await _replies(sock, mav, lambda g: len({m.param_index for m in g}) > count)
            listed = {m.param_index: m for m in got if m.param_id != "_HASH_CHECK"}
            assert sorted(listed) == list(range(count)) and {m.param_count for m in got} == {count}
            assert [listed[i].param_id for i in range(count)] == v.params.names()

            sock.sendto(_read(mav, "FW_AIRSPD_TRIM"), dest)  # by name
            sock.sendto(_read(mav, index=v.params.index("GF_ACTION")), dest)  # by index
            sock.sendto(_read(mav, index=count), dest)  # past the end: nothing
            sock.sendto(_read(mav, "SIM_GPS_FIX"), dest)  # unlisted, by name
            got = await _replies(sock, mav, lambda g: len(g) >= 3)
            assert [m.param_id for m in got] == ["FW_AIRSPD_TRIM", "GF_ACTION", "SIM_GPS_FIX"]
            assert got[0].param_type == REAL32 and got[0].param_value == 15.0
            assert got[1].param_type == INT32 and decode_value(got[1].param_value, INT32) == 2
            assert got[2].param_index == UNLISTED_INDEX and got[2].param_count == count

            st = v.links["api"].stats
            out_of_range = st.rx_out_of_range
            unknown = mavlink.MAVLink_param_set_message(1, 1, b"NO_SUCH_PARAM", 1.0, REAL32)
            sock.sendto(unknown.pack(mav), dest)  # PX4: "unknown param", no PARAM_VALUE
            sock.sendto(_read(mav, "NAV_LOITER_RAD"), dest)  # handled after it, in order
            got = await _replies(
                sock, mav, lambda g: any(m.param_id == "NAV_LOITER_RAD" for m in g)
            )
            assert [m.param_id for m in got] == ["NAV_LOITER_RAD"]
            assert st.rx_out_of_range == out_of_range + 1
            assert v.params.spec("NO_SUCH_PARAM") is None
    finally:
        sock.close()
