"""Issue 13's hijacks and silent failures, each shown not to work any more (127.0.0.1 only).

* an unknown-id datagram (or any frame) from another local port does not move the telemetry;
* a foreign MISSION_COUNT during an upload is refused, the upload completes;
* commands from foreign sysids are obeyed, as PX4 v1.16 obeys them (``evaluate_target_ok``
  checks only the target): signing (issue 13 item 3, a later round) is the protection;
  broadcast commands are ignored as PX4 ignores them;
* out-of-range DO_SET_HOME is DENIED and telemetry keeps flowing;
* a failing emulator task is reported (CRITICAL STATUSTEXT, traceback, exit 3), the vehicle stops;
* NaN/inf SET_MESSAGE_INTERVAL does not kill the HIL simulator; one failing HIL instance does
  not stop the others;
* bad input gives one line and exit 2.

Issue 23's "found beside it": LOG_ERASE removes only the listed logs; a weights decompression
bomb is refused from its zip and npy headers; a crafted run id never becomes a path; a damaged
store is one line from every command; DO_SET_MODE and SET_MESSAGE_INTERVAL read odd values as
PX4 v1.16 does (inf mode: nothing changes; any negative interval off, tiny or NaN default).
"""

from __future__ import annotations

import asyncio
import io
import json
import math
import socket
import sqlite3
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.emulator import EmulatorConfig, run_vehicles, with_ports
from sim_bridge.px4emu.mission import MissionManager
from sim_bridge.px4emu.udp_link import clamp_fields
from sim_bridge.px4sim.supervise import run_supervised
from tests.conformance.conftest import api_partner, free_port_block, start_emulator
from tests.conformance.mavclient import Client, M

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

ROOT = Path(__file__).resolve().parent.parent
MAV = mavlink.MAVLink(None, srcSystem=250, srcComponent=190)


def _recv_types(sock: socket.socket, seconds: float, max_datagrams: int = 50_000) -> list[str]:
    """Message types received on ``sock`` within ``seconds`` (bounded)."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    out: list[str] = []
    deadline = time.monotonic() + seconds
    sock.settimeout(0.1)
    for _ in range(max_datagrams):
        if time.monotonic() >= deadline:
            break
        try:
            data = sock.recv(65536)
        except (TimeoutError, BlockingIOError):
            continue
        out += [m.get_type() for m in parser.parse_buffer(data) or []]
    return out


# -- hijack 1: the reply address ------------------------------------------------------------


def test_unknown_id_datagram_from_another_port_does_not_hijack() -> None:
    proc, base = start_emulator(airborne=True)
    partner = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    attacker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        partner.bind(("127.0.0.1", base))
        attacker.bind(("127.0.0.1", 0))
        dest = ("127.0.0.1", base + 40)
        partner.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(MAV), dest)
        assert "GLOBAL_POSITION_INT" in _recv_types(partner, 1.0)
        # 8-byte MAVLink 1 frame of an unknown id without a valid CRC, then a valid frame
        attacker.sendto(bytes([0xFE, 0, 0, 1, 1, 250, 0, 0]), dest)
        attacker.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(MAV), dest)
        got_attacker = _recv_types(attacker, 1.0)
        got_partner = _recv_types(partner, 1.0)
        assert got_attacker == []
        assert "GLOBAL_POSITION_INT" in got_partner and "HEARTBEAT" in got_partner
    finally:
        partner.close()
        attacker.close()
        proc.stop()


# -- hijack 2: the mission transfer ---------------------------------------------------------


def _item(seq: int, target=(1, 1)) -> mavlink.MAVLink_message:
    msg = mavlink.MAVLink_mission_item_int_message(
        *target, seq, 6, 16, 0, 1, 0, 0, 0, math.nan, 473977420, 85455940, 50.0, 0
    )
    return _from(msg, 255, 190)


def _from(msg: mavlink.MAVLink_message, sysid: int, compid: int) -> mavlink.MAVLink_message:
    """``msg`` as received from (sysid, compid)."""
    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
    return mavlink.MAVLink(None).decode(bytearray(msg.pack(mav)))


def test_foreign_mission_count_during_upload_is_refused() -> None:
    mm = MissionManager(1)
    to_gcs: list = []
    to_foe: list = []
    gcs_send, foe_send = to_gcs.append, to_foe.append
    count = _from(mavlink.MAVLink_mission_count_message(1, 1, 2, 0), 255, 190)
    assert mm.handle(count, gcs_send, 0.0)
    assert to_gcs[-1].get_type().startswith("MISSION_REQUEST") and to_gcs[-1].seq == 0
    foe = _from(mavlink.MAVLink_mission_count_message(1, 1, 0, 0), 77, 1)
    assert not mm.handle(foe, foe_send, 0.1)
    assert to_foe[-1].get_type() == "MISSION_ACK" and to_foe[-1].type == M.MAV_MISSION_ERROR
    clear = _from(mavlink.MAVLink_mission_clear_all_message(1, 1, 0), 77, 1)
    assert not mm.handle(clear, foe_send, 0.1)  # ignored while the upload runs
    assert not mm.handle(_from(_item(0), 77, 1), foe_send, 0.1)  # foreign item ignored
    assert mm.handle(_item(0), gcs_send, 0.2) and to_gcs[-1].seq == 1
    assert mm.handle(_item(1), gcs_send, 0.3)
    assert to_gcs[-1].get_type() == "MISSION_ACK" and to_gcs[-1].type == M.MAV_MISSION_ACCEPTED
    assert len(mm.items) == 2 and mm.state == "idle"


def test_mission_item_with_absurd_altitude_is_refused() -> None:
    mm = MissionManager(1)
    sent: list = []
    mm.handle(_from(mavlink.MAVLink_mission_count_message(1, 1, 1, 0), 255, 190), sent.append, 0)
    bad = mavlink.MAVLink_mission_item_int_message(
        1, 1, 0, 6, 16, 0, 1, 0, 0, 0, math.nan, 473977420, 85455940, 3e38, 0
    )
    assert not mm.handle(_from(bad, 255, 190), sent.append, 0.1)
    assert sent[-1].type == M.MAV_MISSION_INVALID_PARAM7 and mm.items == []


# -- commands: foreign sysids (as PX4), broadcast, ranges ------------------------------------


async def _ack(sock: socket.socket, cmd: int, seconds: float = 2.0):
    """The COMMAND_ACK for ``cmd`` on a non-blocking socket, or None (bounded)."""
    parser = mavlink.MAVLink(None)
    deadline = time.monotonic() + seconds
    for _ in range(100_000):
        if time.monotonic() >= deadline:
            return None
        try:
            data = sock.recv(65536)
        except BlockingIOError:
            await asyncio.sleep(0.01)
            continue
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m
    return None


async def test_commands_from_foreign_sysids_obeyed_as_px4_and_broadcast_ignored() -> None:
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, airborne=True), base)
    async with run_vehicles(cfg) as swarm:
        v = swarm.vehicles[0]
        sock, dest = api_partner(base)
        try:
            # PX4 v1.16 evaluate_target_ok: target checked, source not: sysid 77 is obeyed
            foe = mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
            rtl = mavlink.MAVLink_command_long_message(1, 1, 20, 0, *[math.nan] * 7)
            sock.sendto(rtl.pack(foe), dest)
            ack = await _ack(sock, 20)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
            assert ack.target_system == 77
            # broadcast (target_system 0) disarm: ignored, no ack, still armed
            disarm = mavlink.MAVLink_command_long_message(0, 0, 400, 0, 0, 21196, *[0] * 5)
            sock.sendto(disarm.pack(foe), dest)
            assert await _ack(sock, 400, 0.5) is None and v.commander.armed
        finally:
            sock.close()


def test_do_set_home_out_of_range_is_denied_and_telemetry_flows() -> None:
    proc, base = start_emulator(airborne=True)
    gcs = Client("127.0.0.1", base)
    try:
        assert gcs.heartbeat() is not None
        for alt in (1e7, -1e7, 3e38, math.nan, math.inf):
            ack = gcs.command(M.MAV_CMD_DO_SET_HOME, 0, 0, 0, math.nan, 47.39, 8.54, alt)
            assert ack is not None and ack.result == M.MAV_RESULT_DENIED, alt
        for p in ((math.nan, math.nan, math.nan, math.nan, 47.39, 8.54, 3e38),
                  (math.nan, math.nan, 3e38, math.nan, 47.39, 8.54, 600.0)):  # fmt: skip
            ack = gcs.command(M.MAV_CMD_DO_REPOSITION, *p)
            assert ack is not None and ack.result == M.MAV_RESULT_DENIED, p
        ack = gcs.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HOME_POSITION)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        assert gcs.wait("HOME_POSITION", 3.0) is not None
        first = gcs.wait("GLOBAL_POSITION_INT", 3.0)
        later = gcs.wait("GLOBAL_POSITION_INT", 3.0, lambda m: m.time_boot_ms > first.time_boot_ms)
        assert later is not None
    finally:
        gcs.close()
        proc.stop()


def test_no_value_overflows_a_sent_field() -> None:
    msg = mavlink.MAVLink_global_position_int_message(1, 2**40, -(2**40), math.nan, 0, 10**9,
                                                      0, 0, 99999)  # fmt: skip
    clamp_fields(msg)
    assert (msg.lat, msg.lon, msg.alt, msg.vx) == (2**31 - 1, -(2**31), 0, 32767)
    assert len(msg.pack(MAV)) > 0
    att = mavlink.MAVLink_attitude_message(0, 1e39, -1e39, math.nan, 0, 0, 0)
    clamp_fields(att)
    assert len(att.pack(MAV)) > 0


# -- nothing dies silently -------------------------------------------------------------------


async def test_failed_task_is_reported_and_the_vehicle_stops(monkeypatch) -> None:
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

    def boom(self, dt):
        raise OverflowError("float too large to pack")

    base = free_port_block()
    cfg = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0, airborne=True), base)
    sock, _ = api_partner(base)
    try:
        async with run_vehicles(cfg) as swarm:
            v = swarm.vehicles[0]
            monkeypatch.setattr(EmulatedVehicle, "_step", boom)
            await asyncio.wait_for(v.failed.wait(), 5.0)
            assert v.failure is not None and "physics" in v.failure
            texts = []
            parser = mavlink.MAVLink(None)
            for _ in range(20_000):
                try:
                    data = sock.recv(65536)
                except BlockingIOError:
                    break
                texts += [
                    m for m in parser.parse_buffer(data) or [] if m.get_type() == "STATUSTEXT"
                ]
            assert any(t.severity == M.MAV_SEVERITY_CRITICAL and "failure" in t.text
                       for t in texts)  # fmt: skip
            await asyncio.sleep(0)
            assert all(t.done() for t in v._tasks)  # no heartbeat from a frozen vehicle
    finally:
        sock.close()


def test_failed_task_ends_the_process_non_zero() -> None:
    base = free_port_block()
    args = with_ports(EmulatorConfig(vehicles=1, speed_factor=1.0), base).cli_args()
    code = (
        "import sys\n"
        "from sim_bridge.px4emu.vehicle_node import EmulatedVehicle\n"
        "def boom(self, dt): raise OverflowError('float too large to pack')\n"
        "EmulatedVehicle._step = boom\n"
        "from sim_bridge.__main__ import main\n"
        f"sys.exit(main({args!r}))\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=30,
                       cwd=ROOT)  # fmt: skip
    assert r.returncode == 3, r.stderr[-2000:]
    assert "Traceback" in r.stderr and "OverflowError" in r.stderr
    assert "vehicle 1 failed" in r.stderr


def test_hil_nan_message_interval_does_not_kill_the_simulator() -> None:
    from sim_bridge.px4sim import Px4SimConfig, serve
    from tests.test_px4sim import FakePx4, free_port

    cfg = Px4SimConfig(base_port=free_port())
    stop, ready, box = threading.Event(), threading.Event(), {}

    def body() -> None:
        try:
            serve(cfg, stop, ready)
        except BaseException as exc:  # recorded for the assertion below
            box["error"] = exc

    th = threading.Thread(target=body, daemon=True)
    th.start()
    try:
        assert ready.wait(20.0)
        px4 = FakePx4(cfg.base_port)
        try:
            for p1, p2 in ((math.nan, 5000), (115, math.nan), (115, math.inf), (math.inf, -1),
                           (115, 1e30), (-math.inf, math.inf)):  # fmt: skip
                px4.send(px4.mav.command_long_encode(0, 0, 511, 0, p1, p2, 0, 0, 0, 0, 0))
            times = []
            for _ in range(20):
                s = px4.next_sensor(3.0)
                assert s is not None, "no HIL_SENSOR after NaN/inf SET_MESSAGE_INTERVAL"
                times.append(s.time_usec)
                px4.actuate()
            assert times[-1] > times[0] and th.is_alive()
        finally:
            px4.close()
    finally:
        stop.set()
        th.join(10.0)
    assert "error" not in box


def test_one_hil_instance_error_does_not_stop_the_others() -> None:
    stop = threading.Event()
    errors: list[BaseException] = []
    calls = {"bad": 0, "good": 0}

    def bad(ev: threading.Event) -> None:
        calls["bad"] += 1
        raise ValueError("cannot convert float NaN to integer")

    def good(ev: threading.Event) -> None:
        calls["good"] += 1
        ev.wait(5.0)

    tb = threading.Thread(target=run_supervised, args=("bad", bad, stop, errors),
                          kwargs={"max_failures": 3, "backoff_s": 0.01})  # fmt: skip
    tg = threading.Thread(target=run_supervised, args=("good", good, stop, errors))
    tg.start()
    tb.start()
    tb.join(5.0)
    assert not tb.is_alive() and calls["bad"] == 3 and len(errors) == 3
    assert tg.is_alive() and not stop.is_set()  # the other instance goes on
    stop.set()
    tg.join(5.0)


# -- bad input: one line on stderr, exit 2 ---------------------------------------------------


def _evade(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    import os

    return subprocess.run([str(Path(sys.executable).parent / "evade"), *args],
                          capture_output=True, text=True, timeout=120, cwd=ROOT,
                          env={**os.environ, **(env or {})})  # fmt: skip


def _one_line_exit_2(r: subprocess.CompletedProcess, *needles: str) -> None:
    assert r.returncode == 2, (r.returncode, r.stderr[-1500:])
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    for n in needles:
        assert n in r.stderr, r.stderr


@pytest.mark.parametrize(
    "content, needle",
    [(bytes(range(256)) * 4, "not a text file"),
     (b"episode:\n  max_steps: true\n", "episode.max_steps"),
     (b"scenario:\n  entry_lateral_f: .inf\n", "entry_lateral_f")],
)  # fmt: skip
def test_bad_config_one_line(tmp_path: Path, content: bytes, needle: str) -> None:
    cfg = tmp_path / "c.yaml"
    cfg.write_bytes(content)
    r = _evade("train", "--config", str(cfg), "--episodes", "2", "--store", str(tmp_path / "s"))
    _one_line_exit_2(r, needle)


def test_bad_store_paths_and_a_locked_store_one_line(tmp_path: Path) -> None:
    (tmp_path / "dir").mkdir()
    (tmp_path / "file").write_text("x")
    _one_line_exit_2(_evade("train", "--episodes", "2", "--store", str(tmp_path / "dir")),
                     "directory")  # fmt: skip
    r = _evade("train", "--episodes", "2", "--store", str(tmp_path / "file" / "s.sqlite"))
    _one_line_exit_2(r, "file")
    store = tmp_path / "locked.sqlite"
    from harness.runs.store import RunStore

    RunStore(store).close()
    holder = sqlite3.connect(store, isolation_level=None)
    try:
        holder.execute("BEGIN EXCLUSIVE")
        r = _evade("train", "--episodes", "2", "--store", str(store),
                   env={"EVADE_STORE_BUSY_TIMEOUT": "0.5"})  # fmt: skip
        _one_line_exit_2(r, "locked by another process")
    finally:
        holder.close()


def test_bad_weights_one_line(tmp_path: Path) -> None:
    store = str(tmp_path / "s.sqlite")
    w = tmp_path / "w.npz"
    assert _evade("train", "--episodes", "10", "--store", store, "--out", str(w)).returncode == 0
    raw = w.read_bytes()
    (tmp_path / "empty.npz").write_bytes(b"")
    (tmp_path / "trunc.npz").write_bytes(raw[: len(raw) // 3])
    data = dict(np.load(w))
    data["w"] = data["w"].copy()
    data["w"][0, 0] = np.nan
    np.savez(tmp_path / "nan.npz", **data)
    for name, needle in (("empty", "empty"), ("trunc", "truncated"), ("nan", "non-finite")):
        r = _evade("evaluate", "--weights", str(tmp_path / f"{name}.npz"), "--store", store,
                   "--episodes", "2")  # fmt: skip
        _one_line_exit_2(r, needle)
    assert _evade("export", str(w), "--out", str(tmp_path / "p.npz")).returncode == 0
    _one_line_exit_2(_evade("policy-check", str(tmp_path / "empty.npz")), "empty")


def test_sim_unknown_param_one_line() -> None:
    r = subprocess.run([sys.executable, "-m", "sim_bridge", "--param", "FOO=1"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    _one_line_exit_2(r, "FOO")
    r = subprocess.run([sys.executable, "-m", "sim_bridge", "--param", "GF_ACTION=nan"],
                       capture_output=True, text=True, timeout=60, cwd=ROOT)  # fmt: skip
    _one_line_exit_2(r, "GF_ACTION")


def test_preflight_unreachable_vehicle_exits_2(tmp_path: Path) -> None:
    base = free_port_block()
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "link:\n  connect_timeout: 1.0\n"
        f"  f: {{url: 'udpin://127.0.0.1:{base}', sysid: 1}}\n"
        f"  e: {{url: 'udpin://127.0.0.1:{base + 1}', sysid: 2}}\n"
    )
    r = _evade("preflight", "--config", str(cfg), "--vehicle", "f")
    assert r.returncode == 2, (r.returncode, r.stdout[-1000:], r.stderr[-1000:])
    assert "Traceback" not in r.stderr and "no autopilot answering" in r.stderr


# -- issue 23: the field tools through the link router (helper "router-field") ---------------


def _field_config(tmp_path: Path, base: int, **link: object) -> Path:
    cfg = tmp_path / "field.yaml"
    cfg.write_text(json.dumps({"link": {
        "f": {"url": f"udpin://127.0.0.1:{base}", "sysid": 1},
        "e": {"url": f"udpin://127.0.0.1:{base + 1}", "sysid": 2},
        "connect_timeout": 15.0, "command_timeout": 5.0, **link,
    }}))  # fmt: skip
    return cfg


def _forged_vehicle_frames() -> list[bytes]:
    """What a local forger with f's own sysid/compid (1, 1) would send to make preflight fail
    if it got through: a multicopter HEARTBEAT of another autopilot, no GPS fix, an empty
    battery, and COM_OBL_RC_ACT 0 (a pilot's sticks) as a parameter answer."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    msgs = [
        mavlink.MAVLink_heartbeat_message(2, 3, 0, 0, 4, 3),  # QUADROTOR, ArduPilot
        mavlink.MAVLink_gps_raw_int_message(0, 0, 0, 0, 0, 0, 0, 0, 0, 0),  # no fix
        mavlink.MAVLink_sys_status_message(0, 0, 0, 0, 10_000, -1, 3, 0, 0, 0, 0, 0, 0),
        mavlink.MAVLink_param_value_message(b"COM_OBL_RC_ACT", 0.0, 6, 1000, 0),
    ]
    return [m.pack(mav) for m in msgs]


def test_a_forger_against_preflight_is_dropped_and_counted_by_its_router(
    tmp_path: Path, monkeypatch, capsys
) -> None:
    """``evade preflight`` goes through a link router of its own: a local forger sending f's
    own sysid/compid from another port, at a high rate while the checks run, changes no row
    (the vehicle is ready), and the summary line counts its datagrams as dropped."""
    pytest.importorskip("mavsdk.asyncio")
    import re

    from groundstation import preflight as gp
    from harness.cli.main import main

    good = {"NAV_LOITER_RAD": 100.0, "COM_OBL_RC_ACT": 5, "MIS_TKO_LAND_REQ": 0,
            "COM_OF_LOSS_T": 1.0}  # fmt: skip
    proc, base = start_emulator(vehicles=2, speed_factor=5.0, airborne=True, params=good)
    checking, stop, sent = threading.Event(), threading.Event(), [0]
    real_observe = gp.observe

    async def observe(session):  # the checks start: MAVSDK found the autopilot (latched)
        checking.set()
        return await real_observe(session)

    def forge() -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))  # not the emulator's address
        frames = _forged_vehicle_frames()
        try:
            if not checking.wait(120):
                return
            while not stop.is_set() and sent[0] < 200_000:
                for fr in frames:
                    sock.sendto(fr, ("127.0.0.1", base))  # the router's vehicle side
                    sent[0] += 1
                time.sleep(0.001)
        finally:
            sock.close()

    monkeypatch.setattr(gp, "observe", observe)
    forger = threading.Thread(target=forge, name="forger", daemon=True)
    cfg = _field_config(tmp_path, base)
    try:
        forger.start()
        code = main(["preflight", "--config", str(cfg), "--vehicle", "f"])
    finally:
        stop.set()
        forger.join(30)
        proc.stop()
    out = capsys.readouterr().out
    assert checking.is_set() and sent[0] > 0
    assert code == 0, out[-3000:]  # ready: no forged row got through
    m = re.search(r"0 fail: ready; link router: (\d+) foreign frames dropped \(f (\d+)\)", out)
    assert m is not None, out[-2000:]
    assert 1 <= int(m.group(1)) == int(m.group(2)) <= sent[0]


@pytest.mark.parametrize(
    "command",
    [["fly"], ["preflight"], ["mission", "show"], ["fence", "show"]],
    ids=["fly", "preflight", "mission", "fence"],
)
def test_a_tlog_or_signing_without_the_router_is_refused_in_one_line(
    tmp_path: Path, command: list[str]
) -> None:
    """``--tlog`` (and a config's ``link.signing``) with ``--no-router``: one line, exit 2,
    before any vehicle or socket (a tlog and signing are the link router's features)."""
    cfg = _field_config(tmp_path, free_port_block())
    store = ["--store", str(tmp_path / "s.sqlite")] if command == ["fly"] else []
    tlog = ["--tlog"] if command == ["fly"] else ["--tlog", str(tmp_path / "tlogs")]
    r = _evade(*command, "--config", str(cfg), *tlog, "--no-router", *store)
    _one_line_exit_2(r, "--tlog without the link router")
    (tmp_path / "key").write_bytes(bytes(range(32)))
    signed = _field_config(tmp_path, free_port_block(), signing={"key_file": str(tmp_path / "key")})
    r = _evade(*command, "--config", str(signed), "--no-router", *store)
    _one_line_exit_2(r, "signing (link.signing) without the link router")
    assert not (tmp_path / "tlogs").exists()


# -- issue 23, found beside it --------------------------------------------------------------


def _log_msg(kind: str, **fields: int) -> mavlink.MAVLink_message:
    """A LOG_* message as the receiver hands it to the log handler."""
    if kind == "LOG_REQUEST_LIST":
        return mavlink.MAVLink_log_request_list_message(1, 1, fields["start"], fields["end"])
    return mavlink.MAVLink_log_erase_message(1, 1)


def test_log_erase_removes_only_the_listed_logs(tmp_path: Path) -> None:
    from sim_bridge.px4emu.log_handler import LogHandler

    log, outside = tmp_path / "log", tmp_path / "outside"
    (log / "2026-01-01").mkdir(parents=True)
    (log / "2026-01-02" / "keep").mkdir(parents=True)
    outside.mkdir()
    ulogs = [log / "2026-01-01" / "10_00_00.ulg", log / "2026-01-01" / "11_00_00.ulg",
             log / "2026-01-02" / "09_00_00.ulg"]  # fmt: skip
    for i, u in enumerate(ulogs):
        u.write_bytes(b"ULog" + bytes(100 * (i + 1)))
    kept = [log / "notes.txt", log / "2026-01-02" / "keep" / "inner.txt", outside / "precious"]
    for k in kept:
        k.write_text("keep me")
    (log / "elsewhere").symlink_to(outside, target_is_directory=True)  # a symlinked folder
    (log / "2026-01-02" / "evil.ulg").symlink_to(outside / "precious")  # a symlinked file
    sent: list[mavlink.MAVLink_message] = []
    h = LogHandler(log, sent.append)
    h.handle(_log_msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    h.pump(100)
    assert [m.size for m in sent] == [u.stat().st_size for u in ulogs]  # what is listed
    h.handle(_log_msg("LOG_ERASE"))
    assert not any(u.exists() for u in ulogs)
    assert all(k.read_text() == "keep me" for k in kept)
    assert (log / "elsewhere").is_symlink() and (log / "2026-01-02" / "evil.ulg").is_symlink()
    assert not (log / "2026-01-01").exists()  # emptied by the erase: removed as PX4 does
    sent.clear()
    h.handle(_log_msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    h.pump(100)
    assert sent == []


def _npz_bomb(path: Path, shape: tuple[int, int], meta: dict) -> Path:
    """A weights file whose ``w`` is ``shape`` float64 zeros, deflated (~1/220 of its size)."""
    import json
    import zipfile

    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED, compresslevel=1) as zf:
        with zf.open("meta.npy", "w") as f:
            np.lib.format.write_array(f, np.array(json.dumps(meta)))
        with zf.open("w.npy", "w", force_zip64=True) as f:
            np.lib.format.write_array_header_1_0(
                f, {"descr": "<f8", "fortran_order": False, "shape": shape}
            )
            left, chunk = shape[0] * shape[1] * 8, bytes(1 << 24)
            while left > 0:
                f.write(chunk[: min(left, len(chunk))])
                left -= len(chunk)
    return path


def test_weights_decompression_bomb_refused_from_the_headers(tmp_path: Path, capsys) -> None:
    import tracemalloc

    from agent.sarsa import ConfigMismatchError, read_weights, weights_header
    from harness.cli.main import main
    from harness.config import load_config
    from harness.inprocess.components import weights_meta

    meta = json.loads(json.dumps(weights_meta(load_config(None))))
    bomb = _npz_bomb(tmp_path / "bomb.npz", (8192, 4096), meta)  # 256 MiB in ~1.2 MB
    assert bomb.stat().st_size < 2_000_000
    tracemalloc.start()
    try:
        t0 = time.monotonic()
        assert weights_header(bomb)[1] == (8192, 4096)
        with pytest.raises(ConfigMismatchError, match=r"weights shape \(8192, 4096\) != \(10, 5\)"):
            read_weights(bomb, shape=(10, 5))
        peak = tracemalloc.get_traced_memory()[1]
        elapsed = time.monotonic() - t0
    finally:
        tracemalloc.stop()
    assert peak < 16 << 20 and elapsed < 5.0, (peak, elapsed)
    rc = main(["evaluate", "--weights", str(bomb), "--store", str(tmp_path / "s.sqlite"),
               "--episodes", "1"])  # fmt: skip
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "weights shape (8192, 4096) !=" in " ".join(err.split())


def test_weights_zip_header_that_lies_or_a_huge_config_is_refused(tmp_path: Path) -> None:
    import zipfile

    from agent.sarsa import MAX_META_BYTES, ConfigMismatchError, read_weights

    liar = tmp_path / "liar.npz"
    with zipfile.ZipFile(liar, "w") as zf:
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.array("{}"))
        zf.writestr("meta.npy", buf.getvalue())
        buf = io.BytesIO()
        np.lib.format.write_array(buf, np.zeros((2, 2)))
        zf.writestr("w.npy", buf.getvalue() + bytes(1 << 20))  # 1 MiB beyond its (2, 2)
    with pytest.raises(ConfigMismatchError, match="bytes in the zip header"):
        read_weights(liar)
    huge = tmp_path / "huge.npz"
    np.savez(huge, w=np.zeros((2, 2)), meta=np.array("x" * (MAX_META_BYTES // 4 + 1)))
    with pytest.raises(ConfigMismatchError, match="config is"):
        read_weights(huge)


def _crafted_store(path: Path, run_id: str, kind: str) -> None:
    """A store with one row whose run id is ``run_id`` (as a hostile file would hold it)."""
    from harness.runs.store import RunStore

    with RunStore(path) as s, s.db:
        s.db.execute(
            "INSERT INTO runs (run_id, kind, created, seed, config, versions, status, summary)"
            " VALUES (?, ?, '2026-01-01T00:00:00+00:00', 0, '{}', '{}', 'interrupted', '{}')",
            (run_id, kind),
        )


@pytest.mark.parametrize("kind", ["reproduce", "fly", "train"])
def test_a_crafted_run_id_never_becomes_a_path(tmp_path: Path, kind: str, capsys) -> None:
    from harness.cli.main import main
    from harness.runs.store import RunStore, StoreError, check_run_id

    store = tmp_path / "a" / "b" / "s.sqlite"
    escape = "../../escaped"
    _crafted_store(store, escape, kind)
    before = sorted(p for p in tmp_path.rglob("*") if p.is_dir())
    argv = (["train", "--resume", escape] if kind == "train"
            else ["report", escape])  # fmt: skip
    assert main([*argv, "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "not an evade run id" in err, err
    assert sorted(p for p in tmp_path.rglob("*") if p.is_dir()) == before
    with RunStore(store) as s:
        good = s.start_run("train", {}, 3)
        assert check_run_id(good) == good and s.artefact_dir(good).parent == store.parent
        for bad in (escape, "/tmp/x", "train__0__20260101T000000__abcdef/..", "", "a/b"):
            with pytest.raises(StoreError, match="not an evade run id"):
                s.artefact_dir(bad)
        with pytest.raises(StoreError, match="not an evade run id"):
            s.start_run("train", {}, 0, run_id="../x")


def _damaged_store(path: Path) -> str:
    """A store with one run whose pages after the first are garbage; returns the run id."""
    from harness.runs.store import RunStore

    with RunStore(path) as s:
        run_id = s.start_run("reproduce", {"pad": "x" * 20_000}, 0)
        s.db.execute("PRAGMA wal_checkpoint(TRUNCATE)")
    raw = path.read_bytes()
    path.write_bytes(raw[:4096] + b"\xa5" * (len(raw) - 4096))
    return run_id


@pytest.mark.parametrize(
    "argv",
    [["runs"], ["report", "RUN"], ["train", "--episodes", "1"], ["evaluate", "--episodes", "1"],
     ["compare", "--seeds", "1", "--episodes", "1", "--eval-episodes", "1"],
     ["sweep", "--grid", "seed=1", "--seeds", "1", "--episodes", "1"],
     ["fidelity", "--episodes", "1"], ["reproduce", "--profile", "quick"]],
    ids=lambda a: a[0],
)  # fmt: skip
def test_a_damaged_store_is_one_line_from_every_command(
    tmp_path: Path, argv: list[str], capsys
) -> None:
    from harness.cli.main import main

    store = tmp_path / "s.sqlite"
    run_id = _damaged_store(store)
    argv = [run_id if a == "RUN" else a for a in argv]
    assert main([*argv, "--store", str(store)]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    assert "the store is damaged" in " ".join(err.split()), err


def _command(cmd: int, *params: float) -> mavlink.MAVLink_message:
    """A COMMAND_LONG for sysid 1 as the receiver parses it (sender 250/190)."""
    p = [*params] + [math.nan] * (7 - len(params))
    frame = mavlink.MAVLink_command_long_message(1, 1, cmd, 0, *p).pack(MAV)
    return mavlink.MAVLink(None).decode(bytearray(frame))


def _vehicle_and_acks():
    """An emulated vehicle (no sockets) and the COMMAND_ACK results its API link sends."""
    from sim_bridge.px4emu.vehicle_config import VehicleConfig
    from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

    v = EmulatedVehicle(VehicleConfig())
    link = v.links["api"]
    acks: list[int] = []
    link.send = lambda m: acks.append(m.result) if m.get_type() == "COMMAND_ACK" else None
    return v, link, acks


def test_do_set_mode_non_finite_params_change_nothing_as_px4() -> None:
    """Commander.cpp ``(uint8_t)cmd.param2``: inf/NaN → 0 on x86-64 SITL, no such main mode:
    ACCEPTED (twice: the receiver's, Commander's) and the mode stays."""
    v, link, acks = _vehicle_and_acks()
    mode = v.mode
    flag = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    for params in ((flag, math.inf, 0), (flag, -math.inf, 0), (flag, math.nan, 0),
                   (math.inf, 3, 0), (math.nan, 3, 0), (flag, 3e9, 0)):  # fmt: skip
        acks.clear()
        v.commands.handle(link, _command(mavlink.MAV_CMD_DO_SET_MODE, *params))
        assert acks == [mavlink.MAV_RESULT_ACCEPTED] * 2, params
        assert v.mode is mode, params
    v.commands.handle(link, _command(mavlink.MAV_CMD_DO_SET_MODE, flag, 3 + 256, 0))  # low byte
    assert v.mode.name == "POSCTL"


@pytest.mark.parametrize(
    "interval_us, result, after",
    [(-1.0, 0, 0.0), (-1e30, 0, 0.0), (-math.inf, 0, 0.0),  # any negative: off
     (0.0, 0, "default"), (1e-30, 0, "default"), (-1e-30, 0, "default"),  # ±tiny: default
     (math.nan, 0, "default"),  # NaN: every comparison false → default
     (0.5, 0, 0.0), (math.inf, 0, 0.0), (1e13, 0, 0.0),  # (int) of the interval is 0: off
     (200_000.0, 0, 0.2), (1.5, 0, 1e-3),  # 1.5 µs → 1 µs, sent every 1 ms here
     (3e9, 0, (2**31 - 1) * 1e-6)],  # beyond int32 µs: saturated (x86 SITL: unlimited)
)  # fmt: skip
def test_set_message_interval_as_px4(interval_us: float, result: int, after) -> None:
    """mavlink_receiver.cpp ``set_message_interval`` and mavlink_main.cpp
    ``configure_stream``: the stream's interval after SET_MESSAGE_INTERVAL(ATTITUDE, x)."""
    v, link, acks = _vehicle_and_acks()
    sched = v.telemetry.scheduler(link.name)
    default = sched.interval["ATTITUDE"]
    sched.interval["ATTITUDE"] = 0.5  # not the default, so "default" is seen to be set
    v.commands.handle(link, _command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL,
                                     mavlink.MAVLINK_MSG_ID_ATTITUDE, interval_us))  # fmt: skip
    assert acks == [result]
    want = default if after == "default" else after
    assert sched.interval["ATTITUDE"] == pytest.approx(want)


def test_set_message_interval_failures_as_px4() -> None:
    """HEARTBEAT, no stream for the id, param3/param4/param7 ≠ 0 → FAILED, nothing changes;
    param1 is rounded as ``(int)(param1 + 0.5f)``."""
    v, link, acks = _vehicle_and_acks()
    sched = v.telemetry.scheduler(link.name)
    before = dict(sched.interval)
    att = mavlink.MAVLINK_MSG_ID_ATTITUDE
    cmd = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    for params in ((0, 1000.0), (math.nan, 1000.0), (9999, 1000.0), (att, 1000.0, 1),
                   (att, 1000.0, math.nan, 1), (att, 1000.0, 0, 0, 0, 0, 2)):  # fmt: skip
        acks.clear()
        v.commands.handle(link, _command(cmd, *params))
        assert acks == [mavlink.MAV_RESULT_FAILED], params
    assert sched.interval == before
    acks.clear()
    v.commands.handle(link, _command(cmd, att - 0.4, 100_000.0, 0.4, 0.4, 0, 0, 0.4))
    assert acks == [mavlink.MAV_RESULT_ACCEPTED] and sched.interval["ATTITUDE"] == 0.1


# -- issue 23: the live view's clients cannot hold up the ground station (helper "liveview") --


def test_live_view_clients_cannot_hold_up_the_ground_station() -> None:
    """100 slow connections and 200 never-reading /events clients against the view process
    (harness/flight/live_view_server.py, default limits): the slow ones are cut by the header
    deadline, those over the cap of 64 get 503, the never-reading ones are dropped once their
    queue is full; meanwhile the ground station's hook goes on (every update taken or dropped,
    none waited for) and a reading page keeps getting events. Bounded waits on counters only."""
    import http.client

    from agent.mdp import Scenario
    from harness.flight.live_view import LiveView
    from tests.test_live_view import FakeStation

    def until(what: str, cond, timeout: float = 120.0) -> None:  # bounded, on events
        deadline = time.monotonic() + timeout
        while not cond():
            assert time.monotonic() < deadline, f"{what}: {view.status()}"
            time.sleep(0.2)

    def attackers(n: int, request: bytes) -> list[socket.socket]:
        out = []
        for _ in range(n):
            s = socket.create_connection(("127.0.0.1", view.port), timeout=30)
            s.sendall(request)
            out.append(s)
        return out

    with LiveView(Scenario()) as view:
        gs = FakeStation(view)
        calls, stop = [0], threading.Event()

        def ground_station() -> None:  # the hook at ~1,000 samples a wall second
            from groundstation.episode_types import Phase

            gs.phase(Phase.MISSION_LOITER)
            while not stop.is_set():
                i = calls[0]
                gs.sample(0.1 * i, (float(i % 600), 1.0), (2.0, float(i % 450)))
                calls[0] += 1
                time.sleep(0.001)

        got: list[int] = []  # seq of each message a reading page got

        def page() -> None:
            conn = http.client.HTTPConnection("127.0.0.1", view.port, timeout=30)
            conn.request("GET", "/events")
            for raw in conn.getresponse():
                if raw.startswith(b"data: "):
                    got.append(json.loads(raw[6:])["seq"])
                if stop.is_set():
                    return

        feeder = threading.Thread(target=ground_station, daemon=True)
        reader = threading.Thread(target=page, daemon=True)
        feeder.start()
        reader.start()
        until("the page's first events", lambda: len(got) >= 3)
        slow = attackers(100, b"GET / HTTP/1.1\r\nHo")  # never finish their headers
        until("the header deadline", lambda: view.status().get("timed_out", 0) >= 63)
        assert view.status().get("refused", 0) >= 37  # 1 page + 63 slow: the cap is 64
        mark = len(got)
        dumb = attackers(200, b"GET /events HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n")
        until("the never-reading clients dropped", lambda: (
            view.status().get("slow_dropped", 0) + view.status().get("write_dropped", 0) >= 63
        ))  # fmt: skip
        st = view.status()
        assert st.get("refused", 0) >= 37 + 200 - 63 and st["open"] <= 64
        until("the page's events during the attack", lambda: len(got) >= mark + 20)
        assert reader.is_alive() and got == sorted(got)  # the page was never dropped
        fresh = http.client.HTTPConnection("127.0.0.1", view.port, timeout=30)
        fresh.request("GET", "/state.json")  # a new page gets in, the attack over
        assert fresh.getresponse().status == 200
        stop.set()
        feeder.join(timeout=30)
        assert not feeder.is_alive() and calls[0] > 0
        assert view.flush()  # what the hook gathered last: every update taken or dropped
        assert view.sent + view.dropped == calls[0] + 1 and view.errors == 0 and not view.dead
        for s in slow + dumb:
            s.close()
