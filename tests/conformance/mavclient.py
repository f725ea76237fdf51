"""A small raw pymavlink client for the conformance cases (every wait bounded)."""

from __future__ import annotations

import math
import time

from pymavlink import mavutil

M = mavutil.mavlink


class Client:
    """A GCS-like pymavlink endpoint on ``udpin:host:port`` talking to sysid ``target``."""

    def __init__(self, host: str, port: int, target: int = 1, sysid: int = 250) -> None:
        self.conn = mavutil.mavlink_connection(
            f"udpin:{host}:{port}", source_system=sysid, source_component=190, dialect="common"
        )
        self.target = target
        self.mav = self.conn.mav

    def close(self) -> None:
        """Close the socket."""
        self.conn.close()

    def wait(self, mtype: str | list[str], timeout: float = 3.0, cond=None):
        """The next message of ``mtype`` (from the target) satisfying ``cond``, or None."""
        deadline = time.monotonic() + timeout
        while (left := deadline - time.monotonic()) > 0:
            msg = self.conn.recv_match(type=mtype, blocking=True, timeout=min(left, 0.5))
            if msg is None or msg.get_srcSystem() != self.target:
                continue
            if cond is None or cond(msg):
                return msg
        return None

    def heartbeat(self, timeout: float = 5.0):
        """Wait for the target's HEARTBEAT."""
        return self.wait("HEARTBEAT", timeout)

    def command(self, cmd: int, *params: float, timeout: float = 3.0):
        """COMMAND_LONG and its COMMAND_ACK (None if no ack)."""
        p = list(params) + [math.nan] * (7 - len(params))
        self.mav.command_long_send(self.target, 1, cmd, 0, *p)
        return self.wait("COMMAND_ACK", timeout, lambda m: m.command == cmd)

    def set_mode(self, main: int, sub: int = 0):
        """DO_SET_MODE (main, sub) → COMMAND_ACK."""
        return self.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)

    def mode_is(self, custom_mode: int, timeout: float = 3.0) -> bool:
        """True once a HEARTBEAT shows ``custom_mode``."""
        return self.wait("HEARTBEAT", timeout, lambda m: m.custom_mode == custom_mode) is not None

    def attitude_target(self, roll: float = 0.0, thrust: float = 0.5, mask: int = 7) -> None:
        """One SET_ATTITUDE_TARGET (roll deg, level pitch, thrust 0..1)."""
        r = math.radians(roll) / 2
        q = [math.cos(r), math.sin(r), 0.0, 0.0]
        self.mav.set_attitude_target_send(0, self.target, 1, mask, q, 0, 0, 0, thrust)

    def param_set(self, name: str, value: float, ptype: int):
        """PARAM_SET (INT32 bytewise) → PARAM_VALUE."""
        import struct

        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0] if ptype == 6 else value
        self.mav.param_set_send(self.target, 1, name.encode(), wire, ptype)
        return self.wait("PARAM_VALUE", 3.0, lambda m: m.param_id == name)
