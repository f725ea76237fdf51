"""The vocabulary of one vehicle link: its settings (URL, sysid, timeouts, the router's endpoint,
signing, tlog), the telemetry picture it keeps, and its errors."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field

from common.signing import SigningKey


class LinkError(RuntimeError):
    """A vehicle that did not answer or refused; the message names it and its URL."""


class ImplausibleStateError(LinkError):
    """Telemetry no aircraft can produce (a jump in position, height, speed or time)."""


CLOCK_LOG_LEN = 32
"""ATTITUDE arrivals kept per vehicle for the clocks' offset (3.2 autopilot s at PX4's 10 Hz)."""
TRACK_LEN = 256
"""Positions kept per vehicle for a deferred gap's sweep (25.6 autopilot s at 10 Hz)."""


@dataclass
class Telemetry:
    """The latest telemetry of one vehicle (None until first received)."""

    time: float | None = None  # autopilot time of the last ATTITUDE, s
    lat: float | None = None
    lon: float | None = None
    alt: float | None = None  # AMSL, m
    vn: float = 0.0  # m/s North
    ve: float = 0.0  # m/s East
    airspeed: float | None = None  # m/s
    yaw: float = 0.0  # deg
    mode: str = "UNKNOWN"  # MAVSDK FlightMode name
    armed: bool = False
    in_air: bool = False
    wall: float = 0.0  # time.monotonic() of the last message
    pos_time: float | None = None  # autopilot time (``time``) when the newest position came, s
    clock_log: deque[tuple[float, float]] = field(
        default_factory=lambda: deque(maxlen=CLOCK_LOG_LEN)
    )  # (time.monotonic() s, autopilot s) of the newest ATTITUDEs: groundstation/gap_sweep.py
    track: deque[tuple[float, float, float]] = field(
        default_factory=lambda: deque(maxlen=TRACK_LEN)
    )  # (autopilot s, x North m, y East m) of the newest judged positions: gap_sweep.py

    @property
    def complete(self) -> bool:
        """True once time, position and airspeed have all arrived."""
        return None not in (self.time, self.lat, self.lon, self.alt, self.airspeed)


@dataclass(frozen=True)
class LinkSettings:
    """How to reach one vehicle and how patient to be (wall-clock seconds)."""

    name: str
    url: str
    sysid: int
    connect_timeout: float = 30.0
    command_timeout: float = 10.0
    retries: int = 3
    backoff: float = 0.5
    tlog: str | None = None  # record the link's MAVLink to this .tlog (the link router's)
    link_timeout: float = 3.0  # wall s a latched UDP partner must be silent before a re-latch
    signing: SigningKey | None = field(default=None, repr=False)  # sign, verify (the router)
    # MAVSDK connects here instead of ``url``: the link router's endpoint for this vehicle
    # (``tcpout://127.0.0.1:P``, groundstation/link_router.py), which owns ``url``
    via: str | None = None
