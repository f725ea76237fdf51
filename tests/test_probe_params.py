"""harness/autopilots/probe.py: the start probe sets PX4's parameters as a ground station does,
PARAM_SET until PX4's PARAM_VALUE echoes the value, retrying until the start attempt's deadline
(a booting PX4 on a busy host answers late), against a fake PX4 on 127.0.0.1."""

from __future__ import annotations

import socket
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest
from pymavlink.dialects.v20 import common as mavlink

from harness.autopilots import probe as probe_mod
from harness.autopilots.probe import Probe, Px4ParamError, Px4SitlError, f32, set_param

pytestmark = pytest.mark.network

SYSID = 3
WAIT = 20.0  # wall s: a bound, never reached when the code is right


class FakePx4:
    """PX4's side of the link: HEARTBEATs and ATTITUDE floods to the probe's port; PARAM_SET
    ignored ``ignore`` times, then answered with PARAM_VALUE: the value set, or ``answer``."""

    def __init__(self, port: int, ignore: int, answer: float | None = None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.02)
        self.dest = ("127.0.0.1", port)
        self.mav = mavlink.MAVLink(None, srcSystem=SYSID, srcComponent=1)
        self.ignore, self.answer = ignore, answer
        self.sets = 0
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        parser = mavlink.MAVLink(None)
        while not self.stop.is_set():
            hb = self.mav.heartbeat_encode(1, 12, 0, 0, 3).pack(self.mav)
            att = self.mav.attitude_encode(0, 0, 0, 0, 0, 0, 0).pack(self.mav)
            self.sock.sendto(hb + att * 20, self.dest)  # one datagram of many frames, as PX4
            try:
                data = self.sock.recv(4096)
            except TimeoutError:
                continue
            for msg in parser.parse_buffer(data) or []:
                if msg.get_type() != "PARAM_SET":
                    continue
                self.sets += 1
                if self.sets <= self.ignore:
                    continue
                value = msg.param_value if self.answer is None else self.answer
                pv = self.mav.param_value_encode(
                    msg.param_id.encode(), value, msg.param_type, 1000, 7
                ).pack(self.mav)
                self.sock.sendto(pv, self.dest)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(WAIT)
        self.sock.close()


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture
def link(tmp_path: Path, monkeypatch: pytest.MonkeyPatch):
    monkeypatch.setattr(probe_mod, "PARAM_WAIT_S", (0.05, 0.05, 0.1, 0.1, 0.2))
    log = tmp_path / "px4.log"
    log.write_text("")
    inst = SimpleNamespace(api_port=_free_port(), sysid=SYSID, proc=None, log_path=log)
    made: list[tuple[Probe, FakePx4]] = []

    def make(ignore: int, answer: float | None = None) -> tuple[Probe, FakePx4]:
        p = Probe(inst, threading.Event())  # type: ignore[arg-type]
        px4 = FakePx4(inst.api_port, ignore, answer)
        assert p.recv(["HEARTBEAT"], time.monotonic() + WAIT) is not None
        made.append((p, px4))
        return p, px4

    yield make
    for p, px4 in made:
        px4.close()
        p.close()


def test_a_late_echo_is_waited_for_past_five_tries(link) -> None:
    probe, px4 = link(ignore=8)  # the old probe gave up after 5 tries
    set_param(probe, "FW_AIRSPD_MIN", 10.0, False, time.monotonic() + WAIT)
    assert px4.sets >= 9  # more when an echo came after its wait (a busy host)


def test_no_echo_before_the_deadline_is_a_retryable_error(link) -> None:
    probe, px4 = link(ignore=10**9)
    with pytest.raises(Px4SitlError, match=r"PARAM_SET FW_AIRSPD_MIN=10.0: no PARAM_VALUE echo"):
        set_param(probe, "FW_AIRSPD_MIN", 10.0, False, time.monotonic() + 1.0)
    assert px4.sets >= 1


def test_another_value_echoed_is_a_refusal_after_five_tries(link) -> None:
    probe, px4 = link(ignore=0, answer=12.5)
    with pytest.raises(Px4ParamError, match=r"PX4 echoed 12.5"):
        set_param(probe, "FW_AIRSPD_MIN", 10.0, False, time.monotonic() + WAIT)
    assert px4.sets >= 5


def test_an_int_parameter_is_echoed_as_int32(link) -> None:
    probe, _ = link(ignore=0)
    set_param(probe, "NAV_DLL_ACT", 2, True, time.monotonic() + WAIT)  # the int's bits: 2 == 2


def test_a_float_is_compared_at_real32_as_px4_holds_it(link) -> None:
    probe, px4 = link(ignore=0)
    set_param(probe, "FW_THR_TRIM", 0.49, False, time.monotonic() + WAIT)  # 0.49 has no f32
    assert px4.sets >= 1 and f32(0.49) != 0.49


def test_a_refusal_in_px4_log_is_a_param_error(link, tmp_path: Path) -> None:
    probe, _ = link(ignore=10**9)
    (tmp_path / "px4.log").write_text("ERROR [mavlink] unknown param: NO_SUCH\n")
    with pytest.raises(Px4ParamError, match=r"NO_SUCH.*unknown param"):
        set_param(probe, "NO_SUCH", 1.0, False, time.monotonic() + WAIT)


def test_the_probe_asks_for_a_large_receive_buffer(link) -> None:
    probe, _ = link(ignore=0)
    got = probe.conn.port.getsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF)
    rmem_max = int(Path("/proc/sys/net/core/rmem_max").read_text())
    assert got >= min(probe_mod.RCVBUF_BYTES, rmem_max)  # Linux reports twice what it keeps
