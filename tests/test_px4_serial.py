"""The serial path end to end: real PX4 SITL on one end of a pseudo-terminal pair, the ground
station on the other through the link router (``serial://…:57600``), episodes flown.

PX4 SITL has no serial port of its own, so the test makes one as a bench would with a USB
telemetry radio: ``socat`` links two pseudo-terminals, PX4 gets a MAVLink instance on one of them
(``mavlink start -d DEV -b 57600 -m onboard -r 5760``, PX4 v1.16.0
``src/modules/mavlink/mavlink_main.cpp`` usage: ``-d`` device, ``-b`` baud, ``-r`` bytes/s), and
the ground station's f link is ``serial://<other end>:57600`` (the router owns the device; a
serial partner is latched on its first CRC-valid frame and never re-latched). e stays on PX4's
UDP offboard link. Skips without a PX4 build or socat; fails instead under ``CI=true``
(.ci/run installs socat).
"""

from __future__ import annotations

import asyncio
import contextlib
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from common.processes import spawn, terminate
from harness.config import load_config, with_overrides
from harness.flight.fly import fly
from harness.flight.provision import px4_sitl_vehicles
from harness.flight.result import summary
from harness.runs.store import RunStore
from tests.px4_helpers import instance_or_skip, px4_build_or_skip
from tests.waiting import wait_for

pytestmark = [pytest.mark.network, pytest.mark.process, pytest.mark.px4, pytest.mark.slow]

BAUD = 57600


def _socat_or_skip() -> str:
    exe = shutil.which("socat")
    if exe is None:
        if os.environ.get("CI") == "true":
            pytest.fail("socat is missing (.ci/run installs it)")
        pytest.skip("socat is not installed")
    return exe


@contextlib.contextmanager
def pty_pair(socat: str, where: Path) -> Iterator[tuple[Path, Path]]:
    """Two linked pseudo-terminals (raw, no echo): PX4's end and the ground station's end."""
    px4_end, gs_end = where / "px4-tty", where / "gs-tty"
    proc = spawn([socat, "-d", "-d", f"pty,raw,echo=0,link={px4_end}",
                  f"pty,raw,echo=0,link={gs_end}"], log=where / "socat.log")  # fmt: skip
    try:
        wait_for(lambda: px4_end.exists() and gs_end.exists(), 10.0, "socat's two ptys")
        yield px4_end, gs_end
    finally:
        terminate(proc)


def test_episodes_fly_through_a_serial_link_to_px4_sitl(tmp_path: Path) -> None:
    build = px4_build_or_skip()
    socat = _socat_or_skip()
    pytest.importorskip("mavsdk.asyncio")
    i = instance_or_skip(0)
    instance_or_skip(1)
    udp = with_overrides(load_config("configs/px4_sitl.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{14540 + i}", "link.f.sysid": i + 1,
        "link.e.url": f"udpin://127.0.0.1:{14541 + i}", "link.e.sysid": i + 2,
        "link.speed_factor": 3.0, "link.connect_timeout": 60.0, "link.phase_timeout": 300.0,
        "link.max_aborts": 3,
    })  # fmt: skip
    with pty_pair(socat, tmp_path) as (px4_end, gs_end):
        cfg = with_overrides(udp, {"link.f.url": f"serial://{gs_end}:{BAUD}"})
        start_px4 = px4_sitl_vehicles(udp)  # instance numbers, parameters: the UDP layout

        @contextlib.contextmanager
        def vehicles(run_dir: Path) -> Iterator[dict[str, Any]]:
            with start_px4(run_dir) as autopilot:
                client = build.root / "bin" / "px4-mavlink"  # the px4 server's client command
                done = subprocess.run(
                    [str(client), "--instance", str(i), "start", "-d", str(px4_end.resolve()),
                     "-b", str(BAUD), "-m", "onboard", "-r", str(BAUD // 10)],
                    capture_output=True, text=True, timeout=30, check=False,
                )  # fmt: skip
                assert done.returncode == 0, done.stdout + done.stderr
                yield autopilot

        with RunStore(tmp_path / "s.sqlite") as store:
            flight = fly(cfg, policy="fixed-rule", episodes=3, store=store, autopilots=vehicles)
            res = asyncio.run(asyncio.wait_for(flight, 900))
    s = summary(res)
    assert res.autopilot["kind"] == "px4_sitl" and res.autopilot["version"].startswith("v1.1")
    assert s["episodes"] == 3
    # every episode entered the decide phase: decisions flew through PX4 over the serial link
    assert all(any(t.phase.name == "DECIDE" for t in ep.transitions) for ep in res.episodes)
    # each one counted, or aborted with its reason stored (never counted). On a machine whose
    # cores are busy the ground station can fall behind its own telemetry ("… s of autopilot
    # time old … cannot be told": the open finding of tests/test_px4_fly.py, on UDP links alike)
    assert s["counted"] >= 1 or all("cannot be told" in r["reason"] for r in s["not_counted"]), s[
        "not_counted"
    ]
    f_stats = s["router"]["f"]  # the router's serial route: PX4's frames in, MAVSDK's out
    assert f_stats["delivered"] > 0 and f_stats["frames to the vehicle"] > 0, f_stats
    assert f_stats["partner"][0] == "serial" and f_stats["foreign_dropped"] == 0, f_stats
