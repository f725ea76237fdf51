"""benchmarks/tlog_streams.py: a tlog's frames per autopilot s by message, the vehicle's side only
(the ground station's frames left out), against ATTITUDE's clock. No socket, no process."""

from __future__ import annotations

import json
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from benchmarks.tlog_streams import count, main
from groundstation.tlog import TlogWriter


def _tlog(path: Path) -> Path:
    vehicle = mavlink.MAVLink(None, srcSystem=7, srcComponent=1)
    station = mavlink.MAVLink(None, srcSystem=245, srcComponent=190)
    w = TlogWriter(path)
    for i in range(11):  # ATTITUDE at 10 Hz over 1 s of autopilot time, VFR_HUD at 5 Hz
        w.write(vehicle.attitude_encode(i * 100, 0, 0, 0, 0, 0, 0).pack(vehicle))
        if i % 2 == 0:
            w.write(vehicle.vfr_hud_encode(15, 15, 0, 50, 0, 0).pack(vehicle))
        w.write(station.heartbeat_encode(6, 8, 0, 0, 4).pack(station))  # not the vehicle's
    w.close()
    return path


def test_the_vehicle_side_is_counted_per_autopilot_second(tmp_path: Path) -> None:
    res = count(_tlog(tmp_path / "f.tlog"))
    assert res["sysid"] == 7 and res["autopilot_s"] == 1.0
    assert res["messages"]["ATTITUDE"]["frames_per_s"] == 11.0
    assert res["messages"]["VFR_HUD"]["frames_per_s"] == 6.0
    assert "HEARTBEAT" not in res["messages"]  # the ground station's
    assert res["frames_per_s"] == 17.0


def test_labels_are_kept_side_by_side_in_the_json(tmp_path: Path) -> None:
    tlog, out = _tlog(tmp_path / "f.tlog"), tmp_path / "streams.json"
    assert main([str(tlog), "--label", "before", "--json", str(out)]) == 0
    assert main([str(tlog), "--label", "after", "--json", str(out)]) == 0
    assert set(json.loads(out.read_text())) == {"before", "after"}
    assert main([str(tmp_path / "none.tlog")]) == 2  # one line, no traceback
