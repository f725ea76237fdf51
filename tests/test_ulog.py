"""The emulated PX4's flight logs: the ULog encoder, one ULog per arming read back by pyulog,
and the MAVLink log protocol's handler (PX4 v1.16 mavlink_log_handler.cpp) without sockets.

The vehicle is stepped directly (no sockets, no wall clock): every count below is exact.
"""

from __future__ import annotations

import datetime as dt
import math
from pathlib import Path

import numpy as np
import pytest

from common.px4_modes import FlightMode
from sim_bridge.px4emu.flight_log import NAV_STATE, TOPICS
from sim_bridge.px4emu.log_handler import CHUNK, LogHandler, State
from sim_bridge.px4emu.ulog_writer import Topic, ULogError, ULogWriter
from sim_bridge.px4emu.vehicle_config import VehicleConfig
from sim_bridge.px4emu.vehicle_node import EmulatedVehicle

pyulog = pytest.importorskip("pyulog")

ATT = Topic("vehicle_attitude", (("uint64_t", "timestamp"), ("float[4]", "q"),
                                 ("uint8_t", "quat_reset_counter")))  # fmt: skip


# --------------------------------------------------------------------------- encoder
def test_writer_output_is_read_by_pyulog(tmp_path: Path) -> None:
    path = tmp_path / "a.ulg"
    w = ULogWriter(open(path, "wb"), 1_000, flush_bytes=64)  # noqa: SIM115 (small: many flushes)
    w.format(ATT)
    w.info("sys_name", "PX4")
    w.info("ver_sw_release", 0x011000FF, unsigned=True)
    w.info("time_ref_utc", -60)
    w.parameter("NAV_LOITER_RAD", 80.0)
    w.parameter("MAV_SYS_ID", 3)
    i = w.add_logged(ATT)
    for k in range(50):
        w.data(i, (1_000 + 10_000 * k, 1.0, 0.0, 0.0, k / 100, k % 256))
        if k == 20:
            w.logging(4, 201_000, "Failsafe activated")
            w.sync()
            w.parameter("NAV_LOITER_RAD", 120.0)
    w.close()
    w.close()  # idempotent
    u = pyulog.ULog(str(path))
    assert not u.file_corruption
    assert u.start_timestamp == 1_000
    assert u.msg_info_dict["sys_name"] == "PX4"
    assert u.msg_info_dict["ver_sw_release"] == 0x011000FF
    assert u.msg_info_dict["time_ref_utc"] == -60
    assert u.initial_parameters == {"NAV_LOITER_RAD": 80.0, "MAV_SYS_ID": 3}
    assert [(name, v) for _, name, v in u.changed_parameters] == [("NAV_LOITER_RAD", 120.0)]
    d = u.get_dataset("vehicle_attitude").data
    assert list(d["timestamp"]) == [1_000 + 10_000 * k for k in range(50)]
    np.testing.assert_allclose(d["q[3]"], np.arange(50) / 100, atol=1e-7)
    assert list(d["quat_reset_counter"]) == list(range(50))
    (m,) = u.logged_messages
    assert (m.log_level, m.timestamp, m.message) == (ord("4"), 201_000, "Failsafe activated")
    assert path.read_bytes()[:8] == b"ULog\x01\x12\x35\x01"


def test_writer_refuses_what_ulog_cannot_carry(tmp_path: Path) -> None:
    with pytest.raises(ULogError, match="timestamp"):
        Topic("x", (("float", "a"),))
    with pytest.raises(ULogError, match="bad ULog field"):
        Topic("x", (("uint64_t", "timestamp"), ("float64", "a")))
    w = ULogWriter(open(tmp_path / "b.ulg", "wb"), 0)  # noqa: SIM115
    with pytest.raises(ULogError, match="no format"):
        w.add_logged(ATT)
    w.format(ATT)
    with pytest.raises(ULogError, match="twice"):
        w.format(ATT)
    w.add_logged(ATT)
    with pytest.raises(ULogError, match="after the definitions"):
        w.info("late", "x")
    w.close()


# --------------------------------------------------------------------------- the vehicle's logs
def _vehicle(tmp_path: Path) -> EmulatedVehicle:
    return EmulatedVehicle(VehicleConfig(log_dir=str(tmp_path / "log")))


def _fly(v: EmulatedVehicle, seconds: float) -> None:
    for _ in range(round(seconds / v.clock.dt)):
        v._step(v.clock.dt)


def _arm_and_fly(v: EmulatedVehicle, seconds: float) -> None:
    assert v.commander.try_arm() == 0
    assert v.commander.try_set_mode(FlightMode.AUTO_TAKEOFF) == 0  # launches
    _fly(v, seconds)


def test_one_ulog_per_arming_with_px4_topics_changing_over_the_flight(tmp_path: Path) -> None:
    v = _vehicle(tmp_path)
    fl = v.recorder.logger
    assert fl is not None and not fl.active
    _fly(v, 1.0)  # disarmed: no file (SDLOG_MODE 0 logs while armed)
    assert not list((tmp_path / "log").glob("**/*.ulg"))
    _arm_and_fly(v, 40.0)
    assert v.commander.try_disarm(force=True) == 0
    _arm_and_fly(v, 5.0)
    v.params.set("NAV_LOITER_RAD", 150.0)
    _fly(v, 1.0)
    v.recorder.stop()  # as EmulatedVehicle.stop
    files = fl.files
    assert len(files) == 2 and all(f.exists() for f in files)
    today = files[0].parent.name
    assert dt.date.fromisoformat(today) and files[0].parent.parent == tmp_path / "log"
    u = pyulog.ULog(str(files[0]))
    assert not u.file_corruption
    names = {d.name for d in u.data_list}
    assert set(TOPICS) <= names
    att = u.get_dataset("vehicle_attitude").data
    q = np.column_stack([att[f"q[{i}]"] for i in range(4)])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-6)
    n = len(att["timestamp"])
    assert 39 * 20 <= n <= 41 * 20 + 1  # 50 ms interval over 40 s (+ the step of arming)
    assert np.all(np.diff(att["timestamp"]) >= 50_000)
    lp = u.get_dataset("vehicle_local_position").data
    assert 39 * 10 <= len(lp["x"]) <= 41 * 10 + 1
    z = lp["z"][-100:]
    assert np.all(z < -20.0)  # climbed to the takeoff height (NED: z negative up)
    track = np.hypot(np.diff(lp["x"]), np.diff(lp["y"]))
    assert track.sum() > 300.0  # 40 s at ~15 m/s
    speed = np.hypot(lp["vx"], lp["vy"])[-100:]
    assert np.all((speed > 8.0) & (speed < 25.0))
    gp = u.get_dataset("vehicle_global_position").data
    lat0, lon0 = v.geo.lat, v.geo.lon
    assert np.all(np.abs(gp["lat"] - lat0) < 0.01) and np.all(np.abs(gp["lon"] - lon0) < 0.01)
    assert np.ptp(gp["lat"]) > 1e-4 or np.ptp(gp["lon"]) > 1e-4
    yaw = np.unwrap(lp["heading"])
    assert np.ptp(yaw) > 1.0  # it turned (loiter after the takeoff)
    st = u.get_dataset("vehicle_status").data
    assert set(st["arming_state"]) == {2}
    assert NAV_STATE[FlightMode.AUTO_TAKEOFF] in set(st["nav_state"])
    assert set(st["system_id"]) == {1} and set(st["vehicle_type"]) == {2}
    sp = u.get_dataset("vehicle_attitude_setpoint").data
    assert np.all((sp["thrust_body[0]"] >= 0.0) & (sp["thrust_body[0]"] <= 1.0))
    texts = [m.message for m in u.logged_messages]
    assert "Armed by external command" in texts and "Disarmed by external command" in texts
    assert u.initial_parameters["MAV_SYS_ID"] == 1
    u2 = pyulog.ULog(str(files[1]))
    assert [(name, val) for _, name, val in u2.changed_parameters] == [("NAV_LOITER_RAD", 150.0)]
    assert u2.start_timestamp >= u.last_timestamp  # one clock since boot, as PX4's hrt


def test_a_log_that_cannot_be_written_stops_logging_not_the_vehicle(tmp_path: Path) -> None:
    v = _vehicle(tmp_path)
    (tmp_path / "log").write_text("a file where the directory should be")
    assert v.commander.try_arm() == 0  # mkdir fails: logged, logging off
    assert v.recorder.logger is None and v.commander.armed
    _fly(v, 0.5)


# --------------------------------------------------------------------------- log protocol
class _Msg:
    """A decoded LOG_* request as the link hands it over."""

    def __init__(self, kind: str, **fields: int) -> None:
        self._kind = kind
        self.__dict__.update(fields)

    def get_type(self) -> str:
        return self._kind


def _logs(tmp_path: Path, sizes: list[int]) -> tuple[Path, list[bytes]]:
    root = tmp_path / "log"
    out = []
    for i, size in enumerate(sizes):
        d = root / f"2026-01-0{1 + i // 2}"
        d.mkdir(parents=True, exist_ok=True)
        data = bytes((k * 7 + i) % 256 for k in range(size))
        (d / f"10_00_0{i}.ulg").write_bytes(data)
        out.append(data)
    (root / "stray.txt").write_text("top-level files are not logs")
    return root, out


def _handler(root: Path | None) -> tuple[LogHandler, list]:
    sent: list = []
    return LogHandler(root, sent.append), sent


def _drain(h: LogHandler, limit: int = 10_000) -> None:
    for _ in range(limit):
        if not h.busy:
            return
        h.pump()
    raise AssertionError("handler never went idle")


def test_list_sends_every_entry_from_start_as_px4(tmp_path: Path) -> None:
    root, _ = _logs(tmp_path, [100, 90, 5])
    h, sent = _handler(root)
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    assert [(m.id, m.num_logs, m.last_log_num, m.size) for m in sent] == [
        (0, 3, 3, 100), (1, 3, 3, 90), (2, 3, 3, 5)]  # fmt: skip
    assert all(m.time_utc > 1_600_000_000 for m in sent)
    sent.clear()
    h.handle(_Msg("LOG_REQUEST_LIST", start=1, end=1))  # PX4 sends to the end, last_log_num=end
    _drain(h)
    assert [(m.id, m.last_log_num) for m in sent] == [(1, 1), (2, 1)]


def test_no_log_directory_or_no_logs_sends_nothing(tmp_path: Path) -> None:
    for root in (None, tmp_path / "missing", tmp_path):
        h, sent = _handler(root)
        h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
        _drain(h)
        assert sent == []


def _download(h: LogHandler, sent: list, log_id: int, ofs: int, count: int) -> bytes:
    sent.clear()
    h.handle(_Msg("LOG_REQUEST_DATA", id=log_id, ofs=ofs, count=count))
    _drain(h)
    assert all(m.id == log_id and m.count <= CHUNK for m in sent)
    return b"".join(bytes(m.data[: m.count]) for m in sent)


def test_data_in_90_byte_chunks_and_px4s_out_of_range_answers(tmp_path: Path) -> None:
    root, data = _logs(tmp_path, [1000, 180, 7])
    h, sent = _handler(root)
    assert _download(h, sent, 0, 0, 0xFFFFFFFF) == b""  # not listed yet: ignored
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    assert _download(h, sent, 0, 0, 0xFFFFFFFF) == data[0]
    assert [m.count for m in sent] == [90] * 11 + [10]
    assert [m.ofs for m in sent] == list(range(0, 1000, 90))
    assert _download(h, sent, 1, 0, 0xFFFFFFFF) == data[1]  # a multiple of 90: no empty end
    assert _download(h, sent, 0, 450, 180) == data[0][450:630]
    assert _download(h, sent, 0, 455, 1) == data[0][455:545]  # whole chunks, as PX4
    assert _download(h, sent, 0, 90, 0xFFFFFFFF) == data[0][90:180]  # uint32 wrap: one chunk
    assert _download(h, sent, 2, 0, 0xFFFFFFFF) == data[2]
    assert _download(h, sent, 3, 0, 0xFFFFFFFF) == b""  # id past the list
    assert _download(h, sent, 0xFFFF, 0, 10) == b""
    assert _download(h, sent, 0, 1000, 10) == b""  # offset at the size
    assert _download(h, sent, 0, 0xFFFFFFFF, 0xFFFFFFFF) == b""
    assert _download(h, sent, 0, 0, 0) == data[0][:90]  # count 0: PX4 sends one chunk
    assert h.state is State.IDLE


def test_request_end_stops_and_a_new_request_replaces_the_old(tmp_path: Path) -> None:
    root, data = _logs(tmp_path, [9000, 100])
    h, sent = _handler(root)
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    sent.clear()
    h.handle(_Msg("LOG_REQUEST_DATA", id=0, ofs=0, count=0xFFFFFFFF))
    h.pump(3)
    h.handle(_Msg("LOG_REQUEST_END"))
    assert not h.busy
    h.pump()
    assert len(sent) == 3
    sent.clear()
    h.handle(_Msg("LOG_REQUEST_DATA", id=0, ofs=0, count=0xFFFFFFFF))
    h.pump(2)
    assert _download(h, sent, 1, 0, 0xFFFFFFFF) == data[1]  # switches file at once


def test_erase_deletes_every_listed_log_and_the_list(tmp_path: Path) -> None:
    root, _ = _logs(tmp_path, [500, 20])
    h, sent = _handler(root)
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    h.handle(_Msg("LOG_REQUEST_DATA", id=0, ofs=0, count=0xFFFFFFFF))
    h.pump(1)
    h.handle(_Msg("LOG_ERASE", target_system=1, target_component=1))
    assert not h.busy and root.is_dir() and list(root.iterdir()) == [root / "stray.txt"]
    assert _download(h, sent, 0, 0, 0xFFFFFFFF) == b""
    assert _download(h, sent, 1, 0, 0xFFFFFFFF) == b""
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    assert sent == []


def test_a_file_being_written_is_listed_at_its_size_on_disk(tmp_path: Path) -> None:
    v = _vehicle(tmp_path)
    _arm_and_fly(v, 30.0)
    fl = v.recorder.logger
    assert fl is not None and fl.active
    h, sent = _handler(tmp_path / "log")
    h.handle(_Msg("LOG_REQUEST_LIST", start=0, end=0xFFFF))
    _drain(h)
    (entry,) = sent
    assert entry.size == fl.path.stat().st_size > 0
    got = _download(h, sent, 0, 0, 0xFFFFFFFF)
    assert got == fl.path.read_bytes()[: entry.size]
    assert math.isfinite(entry.time_utc)
