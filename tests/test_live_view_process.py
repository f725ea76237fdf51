"""The live view runs in a process of its own (issue 23, item 3; docs/live_view.md).

* The HTTP server is another PID than the ground station's: its listening socket is in the view
  process's file descriptors, not in this one's.
* Killing the view process mid-flight does not stop the flight: every episode is flown, the run
  says so once, the hook does nothing more.

The clients' side (connection cap, deadlines, bounded queues) is in tests/test_security.py.
"""

from __future__ import annotations

import asyncio
import os
import signal
from pathlib import Path
from typing import Any

import pytest

from agent.mdp import Scenario
from groundstation.episode_types import Phase
from harness.flight.live_view import LiveView

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py


def _listening_inode(port: int) -> str:
    """The inode of the TCP socket listening on 127.0.0.1:``port`` (/proc/net/tcp)."""
    want = f"0100007F:{port:04X}"
    for line in Path("/proc/net/tcp").read_text().splitlines()[1:]:
        cols = line.split()
        if cols[1] == want and cols[3] == "0A":  # 0A: TCP_LISTEN
            return cols[9]
    raise AssertionError(f"nothing listens on 127.0.0.1:{port}")


def _socket_inodes(pid: int) -> set[str]:
    out = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:  # closed meanwhile
            continue
        if target.startswith("socket:["):
            out.add(target[8:-1])
    return out


def test_the_view_serves_from_a_process_of_its_own() -> None:
    with LiveView(Scenario()) as view:
        assert view.pid is not None and view.pid != os.getpid()
        ppid = Path(f"/proc/{view.pid}/stat").read_text().rsplit(")", 1)[1].split()[1]
        assert int(ppid) == os.getpid()  # started by this process (common.processes.spawn)
        inode = _listening_inode(view.port)
        assert inode in _socket_inodes(view.pid)
        assert inode not in _socket_inodes(os.getpid())  # the ground station serves nobody
        assert view.status()["pid"] == view.pid
        assert view.get("/state.json")["pid"] == view.pid
    assert not Path(f"/proc/{view.pid}").exists()  # stopped and reaped by close()


@pytest.fixture()
def emulated_cfg() -> Any:
    pytest.importorskip("mavsdk.asyncio")
    from tests.emulated_config import emulated_evade_config

    return emulated_evade_config(speed_factor=10.0, connect_timeout=30.0)


def test_killing_the_view_process_does_not_stop_a_flight(emulated_cfg: Any, tmp_path: Path) -> None:
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.runs.store import RunStore

    said: list[str] = []
    view = LiveView(emulated_cfg.scenario_tuple(), say=said.append)
    killed: dict[str, Any] = {}

    def observer(kind: str, gs: Any) -> None:  # kill the view at episode 1's first decision
        view.observe(kind, gs)
        if not killed and kind == "sample" and gs.transitions[-1].phase == Phase.DECIDE:
            assert view.pid is not None
            os.kill(view.pid, signal.SIGKILL)
            killed["at"] = gs.f.tel.time

    with view, emulated_vehicles(emulated_cfg), RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(asyncio.wait_for(
            fly(emulated_cfg, policy="fixed-rule", episodes=2, store=store, observer=observer),
            300))  # fmt: skip
    assert killed, "the flight never reached a decision"
    assert len(res.episodes) == 2  # both flown (an ABORT of a loaded machine is still flown)
    assert view.dead and len(said) == 1, said  # said once
    assert said[0].startswith("live view: the view process ended"), said
    assert view.errors == 0
