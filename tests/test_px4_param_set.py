"""The emulator carries the emulated PX4 release's whole parameter set (issue 25, item 3).

Fast tier: the committed tables (sim_bridge/px4emu/px4_params/) have PX4 SITL SIH's count,
names, types and defaults, and its values at boot (``v<line>.boot.json``, from
scripts/px4_boot_params.py, whose ``param`` stub is tested here); the store's list order, hash
and lists. With a PX4 build: the tables are the build's metadata, the boot values its rcS's
(``slow``). ``network``: the PARAM_* protocol over UDP against the in-process emulator
(loopback, ports from 30000 up), a PARAM_SET of the wrong type as PX4 answers it (not at all).
"""

from __future__ import annotations

import asyncio
import json
import random
import struct

import pytest
from pymavlink.dialects.v20 import common as mavlink

from harness.autopilots.locate import params_metadata
from scripts import px4_boot_params as boot_script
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
    boot_overrides,
    crc32part,
    decode_value,
    px4_boot,
    px4_params,
    px4_table,
)
from sim_bridge.px4emu.px4_release import RELEASES
from tests.conformance.conftest import api_partner, free_port_block
from tests.px4_helpers import PX4_VERSIONS, px4_build_or_skip

PX4_COUNT = {"1.16": 973, "1.17": 956}
"""PARAM_VALUE.param_count of PX4 SITL SIH (airframe 10041) per release (issue 25; the
conformance suite's param_count)."""
BOOT_CHANGED = {"1.16": 87, "1.17": 94}
"""Listed parameters whose value after PX4 SITL SIH's boot at K = 5, instance > 0 is not the
compiled default: scripts/px4_boot_params.py's rcS values (78, 85), the 6 of K and the instance,
and the modules' 3. As many as in the ULogs of 19 v1.16 and 10 v1.17 SIH boots (2026-12-24)."""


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
    """Parameters whose type or compiled default v1.17 changed, and names it removed or added."""
    v16, v17 = ({s.name: s for s in px4_table(RELEASES[ln].params_table)} for ln in RELEASES)
    for name, kind, old, new in (
        ("ASPD_WERR_THR", REAL32, 0.55, 2.0),
        ("COM_FLTT_LOW_ACT", INT32, 3, 0),
        ("EKF2_GPS_CHECK", INT32, 1023, 2047),
        ("MAV_PROTO_VER", INT32, 0, 2),
    ):
        assert v16[name].type == v17[name].type == kind
        assert (v16[name].default, v17[name].default) == pytest.approx((old, new))
    assert "RC1_DZ" in v16 and "RC1_DZ" not in v17  # PR #25502
    assert "MAN_DEADZONE" not in v16 and v17["MAN_DEADZONE"] is not None
    assert v17["EKF2_GPS_MODE"].type == INT32
    boot16, boot17 = (ParamStore(px4_params(line)) for line in RELEASES)
    assert boot16["MAV_PROTO_VER"] == boot17["MAV_PROTO_VER"] == 2  # v1.16: rcS sets it
    assert (boot16["FW_PR_I"], boot17["FW_PR_I"]) == pytest.approx((0.1, 2.5))  # rc.fw_defaults


def _at_boot(line: str, speed_factor: float, instance: int) -> dict[str, float]:
    """Every listed parameter's value after PX4 SITL's boot, from the committed files alone."""
    rel = RELEASES[line]
    boot = px4_boot(rel.boot_table)
    out = {s.name: s.default for s in px4_table(rel.params_table)}
    out |= boot.values | boot.set_by_modules | boot_overrides(line, speed_factor, instance)
    return out


@pytest.mark.parametrize("line", sorted(RELEASES))
def test_every_parameter_starts_as_px4_sitl_boots_the_sih_airplane(line: str) -> None:
    """rcS's values (at K and the instance), the modules' ones, compiled defaults elsewhere."""
    k, instance = 5.0, 4
    store = ParamStore(px4_params(line), **boot_overrides(line, k, instance))
    pxs = {s.name: s for s in px4_table(RELEASES[line].params_table)}
    want = _at_boot(line, k, instance)
    for name in store.names():
        got, kind = store[name], pxs[name].type
        assert got == (want[name] if kind == INT32 else pytest.approx(want[name])), name
    assert store["SYS_AUTOSTART"] == 10041 and store["MIS_TAKEOFF_ALT"] == 25.0
    assert pxs["MIS_TAKEOFF_ALT"].default == 2.5  # compiled: a multicopter's
    assert (store["MAV_SYS_ID"], store["UXRCE_DDS_KEY"]) == (5, 5)  # instance + 1
    assert (store["COM_OF_LOSS_T"], store["COM_RC_LOSS_T"]) == (5.0, 5.0)  # K s
    assert (store["COM_DL_LOSS_T"], store["COM_OBC_LOSS_T"]) == (50, 25.0)  # 10 K, 5 K
    assert store["SIH_VEHICLE_TYPE"] == 1 and store["CA_SV_CS_COUNT"] == 3  # airframe 10041
    assert store["CAL_BARO0_ID"] == 6620172  # the sensors module's, from PX4's ULog
    changed = {n for n in store.names() if store[n] != pytest.approx(pxs[n].default)}
    assert len(changed) == BOOT_CHANGED[line]
    assert ParamStore(px4_params(line), FW_PR_P=0.2)["FW_PR_P"] == pytest.approx(0.2)


@pytest.mark.parametrize("line", sorted(RELEASES))
def test_evades_parameters_keep_the_boot_values_px4_reports(line: str) -> None:
    """The values the emulator acts on are PX4 SITL's at K = 1, instance 0 (and typed as PX4)."""
    pxs = {s.name: s for s in px4_table(RELEASES[line].params_table)}
    want = _at_boot(line, 1.0, 0)
    for spec in PX4_SUBSET:
        if spec.name in EMULATOR_ONLY:
            continue
        assert pxs[spec.name].type == spec.type, spec.name
        assert spec.default == pytest.approx(want[spec.name]), spec.name


def test_rcs_k_and_instance_values_as_bc_and_strtol_make_them() -> None:
    o = boot_overrides("1.16", 2.5, 3)
    assert o["COM_DL_LOSS_T"] == 25 and o["COM_OBC_LOSS_T"] == 12.5 and o["UXRCE_DDS_KEY"] == 4
    assert boot_overrides("1.17", 0.25, 0)["COM_DL_LOSS_T"] == 2  # bc "2.50", strtol 2
    assert boot_overrides("1.17", 100.0, 0)["COM_OF_LOSS_T"] == 60.0  # the emulator's range
    assert boot_overrides("1.17", 100.0, 0)["COM_RC_LOSS_T"] == 100.0  # PX4 has no bound


def test_the_param_stub_keeps_pxs_layers(tmp_path) -> None:
    """scripts/px4_boot_params.py's ``param``: set, set-default, reset_all, compare as PX4."""
    state = tmp_path / "p.json"
    state.write_text(
        json.dumps(
            {
                "types": {"A": "Int32", "B_X": "Float", "C": "Float"},
                "fw": {"A": 0.0, "B_X": 1.0, "C": 2.0},
                "rt": {},
                "user": {},
            }
        )
    )

    def param(*args: str) -> int:
        return boot_script._stub_param(state, ["--instance", "0", *args])

    def values() -> dict[str, float]:
        st = json.loads(state.read_text())
        return {n: st["user"].get(n, st["rt"].get(n, st["fw"][n])) for n in st["types"]}

    assert param("set", "A", "7") == 0 and param("set-default", "A", "3") == 0
    assert values()["A"] == 7  # a set value stays over a later default
    assert param("set-default", "B_X", "0.3") == 0 and param("set-default", "C", "2") == 0
    runtime_defaults = json.loads(state.read_text())["rt"]  # C's 2 is its compiled default
    assert runtime_defaults == {"A": 3.0, "B_X": pytest.approx(0.3)}
    assert param("compare", "B_X", "0.3") == 0 and param("compare", "A", "6", "7") == 0
    assert param("greater", "A", "7") == 1 and param("compare", "-s", "NOPE", "1") == 1
    assert param("set", "NOPE", "1") == 0 and param("set", "NOPE", "1", "fail") == 1
    assert param("set", "B_X", "5") == 0 and param("reset_all", "B_*") == 0
    assert values() == {"A": 3, "B_X": 5.0, "C": 2.0}  # A back to its runtime default
    assert boot_script.c_strtol("25.0") == 25 and boot_script.c_strtod(".5") == 0.5


@pytest.mark.process  # starts a child process
@pytest.mark.slow
@pytest.mark.parametrize("version", PX4_VERSIONS)
def test_the_boot_values_are_those_the_builds_rcs_sets(version: str, request) -> None:
    """The build's own rcS, run with stubbed modules at K = 5, instance 4, gives the committed
    values (scripts/px4_boot_params.py; the modules' values need a running PX4: not checked)."""
    build = px4_build_or_skip(request, version)
    meta = boot_script.load_metadata(build.root)
    got = boot_script.run_rcs(build.root, meta, airframe=10041, instance=4, speed_factor=5.0)
    want = _at_boot(version, 5.0, 4)
    modules = px4_boot(RELEASES[version].boot_table).set_by_modules
    for name, value in want.items():
        if name not in modules:
            assert got[name] == pytest.approx(value), name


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


def _set(mav, name: str, value: float, ptype: int) -> bytes:
    return mavlink.MAVLink_param_set_message(1, 1, name.encode(), value, ptype).pack(mav)


@pytest.mark.network
@pytest.mark.parametrize("line", ["1.16", "1.17"])
async def test_a_param_set_of_the_wrong_type_sets_nothing_and_gets_no_reply(line: str) -> None:
    """PX4 mavlink_parameters.cpp PARAM_SET: the param_type must be the parameter's own
    (INT32 for an INT32, REAL32 for a float), else "param types mismatch" and no PARAM_VALUE."""
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, px4_version=line), base)
    sock, dest = api_partner(base)
    mav = mavlink.MAVLink(None, 250, 190)
    try:
        async with run_vehicles(cfg) as swarm:
            v = swarm.vehicles[0]
            st = v.links["api"].stats
            before = st.rx_out_of_range
            loiter, action = v.params["NAV_LOITER_RAD"], v.params["GF_ACTION"]
            int_bytes = struct.unpack("<f", struct.pack("<i", 120))[0]
            for msg in (
                _set(mav, "NAV_LOITER_RAD", int_bytes, INT32),  # a float sent as an INT32
                _set(mav, "NAV_LOITER_RAD", 120.0, mavlink.MAV_PARAM_TYPE_REAL64),
                _set(mav, "GF_ACTION", 3.0, REAL32),  # an INT32 sent as a float
                _set(mav, "GF_ACTION", int_bytes, mavlink.MAV_PARAM_TYPE_UINT32),
                _set(mav, "SIM_GPS_FIX", 1.0, REAL32),  # the emulator's own, INT32 too
            ):
                sock.sendto(msg, dest)
            sock.sendto(_read(mav, "MIS_TAKEOFF_ALT"), dest)  # handled after them, in order
            got = await _replies(sock, mav, _has("MIS_TAKEOFF_ALT"))
            assert [m.param_id for m in got] == ["MIS_TAKEOFF_ALT"]  # no echo of any of them
            assert st.rx_out_of_range == before + 5
            assert (v.params["NAV_LOITER_RAD"], v.params["GF_ACTION"]) == (loiter, action)
            assert v.params["SIM_GPS_FIX"] == 3

            sock.sendto(_set(mav, "NAV_LOITER_RAD", 120.0, REAL32), dest)  # the right types
            sock.sendto(_set(mav, "GF_ACTION", struct.unpack("<f", struct.pack("<i", 3))[0],
                             INT32), dest)  # fmt: skip
            got = await _replies(sock, mav, lambda g: _has("NAV_LOITER_RAD")(g) and _has(
                "GF_ACTION")(g))  # fmt: skip
            echo = {m.param_id: m for m in got}
            assert echo["NAV_LOITER_RAD"].param_type == REAL32
            assert echo["NAV_LOITER_RAD"].param_value == 120.0
            assert decode_value(echo["GF_ACTION"].param_value, INT32) == 3
            assert (v.params["NAV_LOITER_RAD"], v.params["GF_ACTION"]) == (120.0, 3)
            assert st.rx_out_of_range == before + 5
    finally:
        sock.close()
