"""What real PX4 v1.16 SITL does with MAVLink 2 signing: nothing (issue 13, item 3).

PX4 v1.16 has no signing code (``git grep -i signing v1.16.0 -- src/modules/mavlink`` is empty;
signing arrived with PR #25284 after v1.16). This test shows it on the real binary: after a
SETUP_SIGNING with a key, PX4 still signs none of its frames and still obeys unsigned frames
and frames with a garbage signature, from any sysid. So evade's signing cannot protect a PX4
v1.16 link (docs/signing.md): with ``link.signing`` the ground station would refuse all of
PX4 v1.16's (unsigned) telemetry.
"""

from __future__ import annotations

import socket
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.signing import Signer, SigningKey, is_signed, timestamp_now
from groundstation.trust import split_frames
from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig
from tests.px4_helpers import instance_or_skip, px4_build_or_skip

pytestmark = [pytest.mark.network, pytest.mark.process, pytest.mark.px4]  # tiers: tests/conftest.py

KEY = SigningKey(bytes(range(100, 132)), "test")
OTHER = SigningKey(bytes(range(1, 33)), "other")


@pytest.fixture(scope="module")
def px4(tmp_path_factory):
    cfg = Px4SitlConfig(build=px4_build_or_skip(), run_dir=tmp_path_factory.mktemp("sign"),
                        instances=[instance_or_skip(0)], simulator="sih",
                        boot_timeout=90.0)  # fmt: skip
    sitl = Px4Sitl(cfg)
    sitl.start()
    yield sitl.instances[0]
    sitl.stop()


def _acked(sock: socket.socket, frames: list[bytes], cmd: int, seconds: float = 5.0):
    """The COMMAND_ACK for ``cmd`` (and every frame seen) within ``seconds``, bounded."""
    parser = mavlink.MAVLink(None)
    parser.robust_parsing = True
    deadline = time.monotonic() + seconds
    for _ in range(100_000):
        if time.monotonic() >= deadline:
            return None
        try:
            data = sock.recv(65536)
        except TimeoutError:
            continue
        frames.append(data)
        for m in parser.parse_buffer(data) or []:
            if m.get_type() == "COMMAND_ACK" and m.command == cmd:
                return m
    return None


@pytest.mark.slow
def test_px4_v1_16_ignores_signing(px4) -> None:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", px4.api_port))  # PX4 sends its onboard link here (14540 + i)
    sock.settimeout(0.2)
    dest = ("127.0.0.1", 14580 + px4.index)
    gcs = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    foe = mavlink.MAVLink(None, srcSystem=77, srcComponent=1)
    seen: list[bytes] = []
    try:
        sock.sendto(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3).pack(gcs), dest)
        setup = mavlink.MAVLink_setup_signing_message(px4.sysid, 1, list(KEY.secret),
                                                      timestamp_now())  # fmt: skip
        sock.sendto(setup.pack(gcs), dest)
        time.sleep(0.5)
        # REQUEST_MESSAGE AUTOPILOT_VERSION from sysid 77: unsigned, then with a garbage
        # signature (signed with another key) — PX4 v1.16 obeys both
        req = mavlink.MAVLink_command_long_message(px4.sysid, 1, 512, 0, 148, 0, 0, 0, 0, 0, 0)
        signer = Signer(OTHER, link_id=0)
        for frame in (lambda: req.pack(foe), lambda: signer.sign(req.pack(foe))):
            ack = None
            for _ in range(6):  # a busy machine: PX4 may answer late; ask again (bounded)
                data = frame()
                assert data is not None
                sock.sendto(data, dest)
                ack = _acked(sock, seen, 512)
                if ack is not None:
                    break
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        assert is_signed(signer.sign(req.pack(foe)))
        # and after SETUP_SIGNING not one frame PX4 sent is signed
        frames = [f for d in seen for f in split_frames(d) if f[:1] == b"\xfd"]
        assert len(frames) > 20
        assert not any(is_signed(d) for d in frames)
    finally:
        sock.close()
