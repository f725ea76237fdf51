"""groundstation/clock_hold.py and the router's clock hold: two SITL worlds with clocks of their
own (PX4's SIH) kept together by stopping the one that leads, never for longer than the bound,
and never left stopped."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from groundstation.clock_hold import ClockHold, frame_clock
from groundstation.router_client import ClockHoldSpec, LinkRouter, RouteSpec

WAIT = 30.0  # wall s: a bound, never reached when the code is right


# -- the decision, on readings ----------------------------------------------------------------


def test_the_leader_is_stopped_past_the_lead_and_let_go_at_resume() -> None:
    h = ClockHold(["f", "e"], lead_s=0.2, resume_s=0.05, max_hold_wall_s=0.5)
    assert h.observe("f", 100.0, 0.0) == []  # e not seen yet: no base
    assert h.observe("e", 40.0, 0.0) == []  # the base: f 60 s ahead is the offset, not a lead
    assert h.observe("f", 101.0, 0.0) == []  # e's clock has not moved yet: no hold
    assert h.observe("e", 40.1, 0.0) == []  # both run: the lead counts from here
    assert h.observe("f", 101.15, 0.01) == []  # a lead of 0.15: not past 0.2
    assert h.observe("f", 101.3, 0.02) == [("f", True)]
    assert h.held() == ["f"]
    assert h.observe("e", 40.2, 0.03) == []  # lead 0.2: still held
    assert h.observe("e", 40.36, 0.04) == [("f", False)]  # lead 0.04: let go
    assert h.holds == {"f": 1, "e": 0}
    assert h.held_wall_s["f"] == pytest.approx(0.02)


def _running(h: ClockHold, t: float = 10.0) -> None:
    for x in (t, t + 0.1):
        h.observe("f", x, 0.0)
        h.observe("e", x, 0.0)


def test_a_hold_past_its_wall_bound_lets_go_and_waits_for_the_partner() -> None:
    h = ClockHold(["f", "e"], lead_s=0.2, resume_s=0.05, max_hold_wall_s=0.5)
    _running(h)
    assert h.observe("f", 11.0, 0.1) == [("f", True)]
    assert h.due() == pytest.approx(0.6)
    assert h.tick(0.5) == []
    assert h.tick(0.6) == [("f", False)]  # e's clock never came: f goes on
    assert h.rebases == 1 and h.held() == []
    assert h.observe("f", 30.0, 0.7) == []  # e still silent: f runs free, not held again
    assert h.observe("e", 10.2, 0.8) == []  # e back: the lead counts from now
    assert h.observe("f", 30.1, 0.9) == []
    assert h.observe("f", 30.3, 1.0) == [("f", True)]


def test_a_clock_that_goes_back_is_a_reboot_rebase() -> None:
    h = ClockHold(["f", "e"], lead_s=0.2, resume_s=0.05)
    _running(h, 50.0)
    assert h.observe("f", 51.0, 0.1) == [("f", True)]
    assert h.observe("e", 3.0, 0.2) == [("f", False)]  # e rebooted
    assert h.rebases == 1


@pytest.mark.parametrize(
    ("lead", "resume", "bound"), [(0.2, 0.2, 0.5), (0.2, -0.1, 0.5), (0.2, 0.05, 0.0)]
)
def test_a_bad_hold_is_refused(lead: float, resume: float, bound: float) -> None:
    with pytest.raises(ValueError, match="need"):
        ClockHold(["f", "e"], lead_s=lead, resume_s=resume, max_hold_wall_s=bound)


def test_the_clock_is_read_off_attitude_and_global_position_frames() -> None:
    m = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    att = m.attitude_encode(123456, 0, 0, 0, 0, 0, 0)
    att.pack(m)
    assert frame_clock(30, att.get_payload()) == pytest.approx(123.456)
    assert frame_clock(33, b"\x10\x27") == pytest.approx(10.0)  # MAVLink 2 trimmed zeros
    assert frame_clock(0, b"\x10\x27\x00\x00") is None


# -- the router holding two processes ----------------------------------------------------------

FAKE = r"""
import socket, sys, time
from pymavlink.dialects.v20 import common as mavlink
port, sysid, pause = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
m = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
t_ms = 0
while True:  # a world with its own clock: 20 ms of it a loop, as fast as it runs (SIH)
    t_ms += 20
    s.sendto(m.attitude_encode(t_ms, 0, 0, 0, 0, 0, 0).pack(m), ("127.0.0.1", port))
    time.sleep(pause)
"""


def _free_udp() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _state(pid: int) -> str:
    text = Path(f"/proc/{pid}/stat").read_text()
    return text[text.rindex(")") + 2]


class _Reader:
    """MAVSDK's side of one route: the newest ATTITUDE clock that came through."""

    def __init__(self, url: str) -> None:
        host, port = url.removeprefix("tcpout://").rsplit(":", 1)
        self.sock = socket.create_connection((host, int(port)), timeout=WAIT)
        self.sock.setblocking(False)
        self.parser = mavlink.MAVLink(None)
        self.clock: float | None = None

    def poll(self) -> None:
        try:
            data = self.sock.recv(1 << 16)
        except BlockingIOError:
            return
        for msg in self.parser.parse_buffer(data) or []:
            if msg.get_type() == "ATTITUDE":
                self.clock = msg.time_boot_ms * 1e-3


@pytest.fixture
def worlds():
    """A fast and a slow fake SITL world (4× apart), each sending ATTITUDE to its port."""
    ports = [_free_udp(), _free_udp()]
    procs = [
        subprocess.Popen([sys.executable, "-c", FAKE, str(ports[0]), "1", "0.005"]),
        subprocess.Popen([sys.executable, "-c", FAKE, str(ports[1]), "2", "0.02"]),
    ]
    yield ports, procs
    for p in procs:
        p.kill()  # SIGKILL ends a stopped process too
        p.wait(WAIT)


def _router(ports: list[int], procs: list[subprocess.Popen[bytes]], tmp_path: Path) -> LinkRouter:
    routes = [
        RouteSpec(n, f"udpin://127.0.0.1:{port}", sysid, hold_pid=p.pid)
        for n, port, sysid, p in zip(("f", "e"), ports, (1, 2), procs, strict=True)
    ]
    hold = ClockHoldSpec(lead_s=0.2, resume_s=0.05, max_hold_wall_s=0.5)
    return LinkRouter(routes, log_path=tmp_path / "router.log", hold=hold)


@pytest.mark.network
@pytest.mark.process
def test_the_router_keeps_two_worlds_clocks_together(worlds, tmp_path: Path) -> None:
    ports, procs = worlds
    router = _router(ports, procs, tmp_path)
    urls = router.start()
    try:
        f, e = _Reader(urls["f"]), _Reader(urls["e"])
        base: tuple[float, float] | None = None
        drift: list[float] = []
        deadline = time.monotonic() + WAIT
        while time.monotonic() < deadline:  # until e's world has run 3 s of its clock
            f.poll()
            e.poll()
            if f.clock is None or e.clock is None:
                continue
            if base is None:
                base = (f.clock, e.clock)
            drift.append((f.clock - base[0]) - (e.clock - base[1]))
            if e.clock - base[1] >= 3.0:
                break
            time.sleep(0.001)
        assert base is not None, "no clock came through the router"
        assert e.clock is not None and e.clock - base[1] >= 3.0  # e's world went on
        # without the hold f's world runs 4× e's: 9 s ahead by now; a 4-frame-per-lead world
        # stays within the lead but for what a descheduled router lets through meanwhile
        assert max(drift) < 1.5, f"f's clock led e's by {max(drift):.2f} s"
    finally:
        router.stop()
    hold = router.final_stats["f"]["clock_hold"]
    assert hold["holds"] >= 1 and hold["held_wall_s"] > 0
    assert router.final_stats["e"]["clock_hold"]["holds"] == 0
    assert all(_state(p.pid) != "T" for p in procs)  # never left stopped


@pytest.mark.network
@pytest.mark.process
def test_a_world_that_stops_does_not_stop_the_other_past_the_bound(worlds, tmp_path) -> None:
    ports, procs = worlds
    router = _router(ports, procs, tmp_path)
    urls = router.start()
    try:
        f, e = _Reader(urls["f"]), _Reader(urls["e"])
        deadline = time.monotonic() + WAIT
        while (e.clock or 0.0) < 1.0 and time.monotonic() < deadline:  # both run, held
            f.poll()
            e.poll()
            time.sleep(0.001)
        assert e.clock is not None and e.clock >= 1.0
        os.kill(procs[1].pid, signal.SIGSTOP)  # e's world hangs (a debugger, a stall)
        deadline = time.monotonic() + WAIT
        f.poll()
        held_at = f.clock
        assert held_at is not None
        while time.monotonic() < deadline and (f.clock or 0.0) - held_at <= 5.0:
            f.poll()
            time.sleep(0.001)
        assert f.clock - held_at > 5.0, "f stayed held behind a world that stopped"
    finally:
        os.kill(procs[1].pid, signal.SIGCONT)
        router.stop()
    assert router.final_stats["f"]["clock_hold"]["rebases"] >= 1
    assert all(_state(p.pid) != "T" for p in procs)
