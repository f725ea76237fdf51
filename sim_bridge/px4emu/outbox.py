"""What one emulated vehicle sends on all of its links: any message, and STATUSTEXT as PX4 does.

Every STATUSTEXT is also written to the flight log (:class:`.recorder.FlightRecorder`), as PX4's
``mavlink_log_*`` messages are logged.
"""

from __future__ import annotations

from collections.abc import Mapping

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.recorder import FlightRecorder
from sim_bridge.px4emu.udp_link import MavlinkLink

R = mavlink
STATUSTEXT_MAX = 127
"""Longest STATUSTEXT text, bytes (PX4's mavlink_log_s.text is char[127])."""
STATUSTEXT_CHUNK = 50
"""Bytes of text per STATUSTEXT frame (its ``text`` field is char[50])."""


class Outbox:
    """Sends to every link of one vehicle.

    Args:
        links: the vehicle's links by name (each message goes out on them in this order).
        clock: the vehicle's clock (the flight log's time of a STATUSTEXT).
        recorder: the vehicle's flight log.
    """

    def __init__(
        self, links: Mapping[str, MavlinkLink], clock: SimClock, recorder: FlightRecorder
    ) -> None:
        self._links = links
        self._clock = clock
        self._recorder = recorder
        self._statustext_id = 0

    def send_all(self, msg: mavlink.MAVLink_message) -> None:
        """Send ``msg`` on every link."""
        for link in self._links.values():
            link.send(msg)

    def statustext(self, text: str, severity: int = R.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT on every link, in 50-byte chunks as PX4 v1.16 ``STATUSTEXT.hpp`` sends a
        longer text (one ``id`` per text, counting up; ``chunk_seq`` 0, 1, …)."""
        raw = text.encode()[:STATUSTEXT_MAX]
        self._recorder.message(severity, self._clock.time_usec, text)
        self._statustext_id = (self._statustext_id + 1) & 0xFFFF
        for seq, i in enumerate(range(0, max(1, len(raw)), STATUSTEXT_CHUNK)):
            chunk = raw[i : i + STATUSTEXT_CHUNK]
            self.send_all(R.MAVLink_statustext_message(severity, chunk, self._statustext_id, seq))
