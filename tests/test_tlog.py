"""Telemetry logs: `evade fly --start-sim` leaves a QGroundControl-style tlog per vehicle.

The tlogs are read back with pymavlink as ``mavlogdump.py`` reads them: the vehicle's
HEARTBEATs under its sysid, the ground station's own SET_ATTITUDE_TARGET and COMMAND_LONG
frames, and capture times (big-endian µs since the Unix epoch) monotonic and within the run.
"""

from __future__ import annotations

import json
import struct
import time
from collections import Counter
from pathlib import Path

import pytest

from groundstation.tlog import TlogWriter, split_frames
from tests.emulated_config import emulated_config

pytest.importorskip("mavsdk.asyncio")
mavutil = pytest.importorskip("pymavlink.mavutil")


def _frames(n: int, signed: bool = False) -> list[bytes]:
    """MAVLink 2 HEARTBEATs packed by pymavlink (sysid 7)."""
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, srcSystem=7, srcComponent=1)
    if signed:
        mav.signing.secret_key = bytes(32)
        mav.signing.sign_outgoing = True
    return [mav.heartbeat_encode(2, 12, 0, i, 4).pack(mav) for i in range(n)]


def test_datagrams_are_cut_into_frames_and_stamped(tmp_path: Path) -> None:
    plain, signed = _frames(3), _frames(1, signed=True)
    assert split_frames(b"".join(plain) + signed[0]) == [*plain, *signed]
    assert split_frames(b"\x00\x01" + plain[0]) == [plain[0]]  # leading garbage skipped
    w = TlogWriter(tmp_path / "x.tlog")
    t0 = time.time_ns() // 1000
    w.write(b"".join(plain))
    w.close()
    data = (tmp_path / "x.tlog").read_bytes()
    stamps = [struct.unpack(">Q", data[i : i + 8])[0] for i in (0, 8 + len(plain[0]))]
    assert t0 <= stamps[0] <= stamps[1] <= t0 + 10_000_000
    log = mavutil.mavlink_connection(str(tmp_path / "x.tlog"))
    got = [log.recv_match(type="HEARTBEAT") for _ in range(3)]
    assert [m.custom_mode for m in got] == [0, 1, 2] and got[0].get_srcSystem() == 7


def _read(path: Path) -> tuple[Counter[tuple[str, int]], list[float]]:
    log = mavutil.mavlink_connection(str(path))
    seen: Counter[tuple[str, int]] = Counter()
    stamps: list[float] = []
    while (m := log.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            continue
        seen[(m.get_type(), m.get_srcSystem())] += 1
        stamps.append(m._timestamp)
    return seen, stamps


@pytest.mark.network
@pytest.mark.process
def test_fly_start_sim_leaves_a_tlog_per_vehicle(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.cli.main import main

    config = emulated_config(tmp_path / "c.yaml", speed_factor=10.0)
    store = tmp_path / "runs" / "s.sqlite"
    t0 = time.time()
    argv = ["fly", "--config", str(config), "--start-sim", "--episodes", "1",
            "--store", str(store), "--json", "--tlog"]  # fmt: skip
    rc = main(argv)
    t1 = time.time()
    summary = json.loads(capsys.readouterr().out)
    assert rc == (1 if summary["not_counted"] else 0)  # an aborted episode is still logged
    (run_dir,) = [d for d in store.parent.iterdir() if d.is_dir()]
    assert summary["tlogs"] == [str(run_dir / "e.tlog"), str(run_dir / "f.tlog")]
    for name, sysid in (("f", 1), ("e", 2)):
        seen, stamps = _read(run_dir / f"{name}.tlog")
        assert seen[("HEARTBEAT", sysid)] >= 1, seen
        assert seen[("ATTITUDE", sysid)] > 10
        assert {s for _, s in seen} <= {sysid, 245}  # the vehicle and MAVSDK's GCS sysid only
        assert seen[("SET_ATTITUDE_TARGET", 245)] > 0 and seen[("COMMAND_LONG", 245)] > 0
        assert seen[("HEARTBEAT", 245)] >= 1
        assert stamps == sorted(stamps) and t0 - 1 <= stamps[0] and stamps[-1] <= t1 + 1
