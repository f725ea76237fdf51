"""Log download from the emulated PX4 over UDP, as ground stations do it.

The emulator (a subprocess, K = 2, airborne, logging to a temporary directory) flies, is
force-disarmed (its ULog is closed), and then:

* a pymavlink client driven as QGroundControl's Log Download drives it (LogDownloadController:
  LOG_REQUEST_LIST, then LOG_REQUEST_DATA in chunks of 512 × 90 bytes, missing bins asked again,
  LOG_REQUEST_END) fetches a file byte-identical to the ULog on the emulator's disk, which
  pyulog reads;
* requests PX4 ignores (before a list, an id past it, an offset past the end) get no LOG_DATA
  and the vehicle keeps answering;
* MAVProxy's ``log list`` / ``log download`` fetch the same bytes.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sim_bridge.px4emu.emulator import EmulatorConfig, EmulatorProcess, with_ports
from tests.conformance.conftest import free_port_block
from tests.conformance.mavclient import Client, M
from tests.conformance.test_mavproxy import STARTUP_S, _Console

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pyulog = pytest.importorskip("pyulog")

K = 2.0
FLIGHT_MS = 8_000
"""Autopilot time flown before the disarm, ms."""
BIN = 90
QGC_BINS = 512
"""Bins per request (QGC LogDownloadController kTableBins)."""


@pytest.fixture
def logged_flight(tmp_path: Path):
    """An emulator that flew FLIGHT_MS and was disarmed: (process, port base, its ULog)."""
    base = free_port_block()
    cfg = EmulatorConfig(vehicles=1, speed_factor=K, airborne=True,
                         log_dir=str(tmp_path / "emu"))  # fmt: skip
    proc = EmulatorProcess(with_ports(cfg, base), timeout=60.0)
    proc.start()
    c = Client("127.0.0.1", base, target=1)
    try:
        assert c.heartbeat(10.0) is not None
        seen = c.wait("GLOBAL_POSITION_INT", 60.0, lambda m: m.time_boot_ms >= FLIGHT_MS)
        assert seen is not None, "the emulator did not fly"
        ack = c.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 21196)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED
        (ulog,) = sorted((tmp_path / "emu" / "0").glob("*/*.ulg"))
        yield proc, base, c, ulog
    finally:
        c.close()
        proc.stop()


def _list(c: Client, timeout: float = 5.0) -> list:
    """LOG_REQUEST_LIST (0, 0xFFFF); the LOG_ENTRY messages until all arrived."""
    for _ in range(3):
        c.mav.log_request_list_send(1, 1, 0, 0xFFFF)
        entries: dict[int, object] = {}
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = c.wait("LOG_ENTRY", deadline - time.monotonic())
            if m is None:
                break
            entries[m.id] = m
            if len(entries) == m.num_logs:
                return [entries[i] for i in sorted(entries)]
    return []


def qgc_download(c: Client, log_id: int, size: int, *, timeout_s: float = 60.0) -> bytes:
    """Fetch log ``log_id`` of ``size`` bytes as QGroundControl does (bounded)."""
    data = bytearray(size)
    have: set[int] = set()
    nbins = (size + BIN - 1) // BIN
    deadline = time.monotonic() + timeout_s
    for chunk_start in range(0, nbins, QGC_BINS):
        chunk = set(range(chunk_start, min(nbins, chunk_start + QGC_BINS)))
        while chunk - have:
            assert time.monotonic() < deadline, f"download stuck, {len(chunk - have)} bins left"
            first = min(chunk - have)
            last = max(chunk - have)
            c.mav.log_request_data_send(1, 1, log_id, first * BIN, (last - first + 1) * BIN)
            while True:  # until the burst pauses (QGC: kTimeOutMilliseconds 500)
                m = c.wait("LOG_DATA", 0.5)
                if m is None:
                    break
                if m.id == log_id and m.ofs % BIN == 0 and m.ofs < size:
                    data[m.ofs : m.ofs + m.count] = bytes(m.data[: m.count])
                    have.add(m.ofs // BIN)
                if chunk <= have:
                    break
    c.mav.log_request_end_send(1, 1)
    return bytes(data)


def test_qgc_style_download_is_byte_identical_and_pyulog_reads_it(logged_flight, tmp_path):
    _, _, c, ulog = logged_flight
    entries = _list(c)
    assert len(entries) == 1
    (e,) = entries
    assert e.size == ulog.stat().st_size > 10_000
    assert e.num_logs == 1 and e.last_log_num == 1  # PX4: end 0xFFFF → the number of logs
    assert abs(e.time_utc - time.time()) < 600
    got = qgc_download(c, 0, e.size)
    assert got == ulog.read_bytes()
    out = tmp_path / "downloaded.ulg"
    out.write_bytes(got)
    u = pyulog.ULog(str(out))
    lp = u.get_dataset("vehicle_local_position").data
    assert len(lp["x"]) >= FLIGHT_MS / 100 - 2  # 10 Hz
    assert max(lp["x"]) - min(lp["x"]) > 20.0  # it flew


def test_requests_px4_ignores_get_no_data_and_the_vehicle_lives_on(logged_flight):
    proc, _, c, ulog = logged_flight
    c.mav.log_request_data_send(1, 1, 0, 0, 0xFFFFFFFF)  # before any LOG_REQUEST_LIST
    assert c.wait("LOG_DATA", 1.0) is None
    (e,) = _list(c)
    for log_id, ofs, count in ((1, 0, 90), (0xFFFF, 0, 0xFFFFFFFF), (0, e.size, 90),
                               (0, 0xFFFFFFFF, 0xFFFFFFFF)):  # fmt: skip
        c.mav.log_request_data_send(1, 1, log_id, ofs, count)
        assert c.wait("LOG_DATA", 1.0) is None, (log_id, ofs, count)
    c.mav.log_request_data_send(1, 1, 0, e.size - 10, 0xFFFFFFFF)  # the last bytes, wrapped
    m = c.wait("LOG_DATA", 3.0)
    assert m is not None and (m.ofs, m.count) == (e.size - 10, 10)
    assert bytes(m.data[:10]) == ulog.read_bytes()[-10:]
    c.mav.log_request_end_send(1, 1)
    c.mav.log_erase_send(1, 9)  # another component: not for the autopilot, dropped
    assert ulog.exists()
    assert c.heartbeat(5.0) is not None and proc.proc is not None and proc.proc.poll() is None
    c.mav.log_erase_send(1, 1)
    assert c.heartbeat(5.0) is not None
    deadline = time.monotonic() + 5.0
    while ulog.exists() and time.monotonic() < deadline:
        c.wait("HEARTBEAT", 0.5)
    assert not ulog.exists()
    c.mav.log_request_list_send(1, 1, 0, 0xFFFF)
    assert c.wait("LOG_ENTRY", 1.0) is None  # v1.16: no logs, no entry


def test_mavproxy_log_list_and_download_fetch_the_ulog(logged_flight, tmp_path):
    if importlib.util.find_spec("MAVProxy") is None:
        pytest.skip("MAVProxy is not installed (pip install 'mavproxy>=1.8.70,<1.9')")
    _, base, _, ulog = logged_flight
    size = ulog.stat().st_size
    cmd = [
        sys.executable, "-m", "MAVProxy.mavproxy", f"--master=udpin:127.0.0.1:{base + 10}",
        "--target-system=1", "--source-system=245", "--no-state",
        "--default-modules=link,log",
    ]  # fmt: skip
    mp = subprocess.Popen(cmd, cwd=tmp_path, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT, text=True, bufsize=1)  # fmt: skip
    try:
        con = _Console(mp)
        assert con.expect(r"Detected vehicle 1:1", STARTUP_S), con.transcript()
        m = con.ask("log list", r"Log 0\s+numLogs 1 lastLog 1 size (\d+)", attempts=5, wait=3.0)
        assert m is not None and int(m.group(1)) == size, con.transcript()
        out = tmp_path / "mavproxy.ulg"
        con.send(f"log download 0 {out}")
        # MAVProxy 1.8.75 prints "Finished" only if the short last LOG_DATA arrives when no
        # bin before it is missing; PX4 (and so the emulator) sends no count-0 end marker,
        # so when bins were lost and re-requested, MAVProxy's `log status` shows the
        # download complete ("0 missing") and `log cancel` closes (flushes) the file.
        # When the transfer stalls (no LOG_DATA for 0.7 s: a loaded machine), MAVProxy asks
        # for the rest with count 0xFFFFFFFF, which PX4 v1.16 answers with one LOG_DATA (the
        # uint32 end wraps): a user then starts the download again, as this does (≤ 3 times)
        deadline = time.monotonic() + 120.0
        status = rf"(Finished downloading|No download)|- (\d+)/{size} bytes .*\b(\d+) missing"
        progress, since, restarts = -1, time.monotonic(), 0
        while time.monotonic() < deadline:
            con.send("log status")  # (its output also ends the unterminated "Finished" line)
            m = con.expect(status, 1.0)
            if m is None:
                continue
            if m.group(1):
                break
            got, missing = int(m.group(2)), int(m.group(3))
            if got == size and missing == 0:
                con.send("log cancel")
                con.ask("log status", r"No download", attempts=10, wait=1.0)  # file closed
                break
            if got > progress:
                progress, since = got, time.monotonic()
            elif time.monotonic() - since > 5.0 and missing == 0 and restarts < 3:
                restarts += 1
                con.send(f"log download 0 {out}")
                progress, since = -1, time.monotonic()
        assert out.exists() and out.read_bytes() == ulog.read_bytes(), con.transcript()
        assert pyulog.ULog(str(out)).get_dataset("vehicle_attitude") is not None
    finally:
        mp.kill()
        mp.wait(5.0)
