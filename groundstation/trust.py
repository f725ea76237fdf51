"""What the ground station believes of a link: its partner, its frames, its state (issue 13, 4).

Two independent lines of defence, both free of sockets and threads so they are unit-testable:

:class:`PartnerFilter` — which datagrams reach MAVSDK. PX4 v1.16 latches its UDP partner
(``src/modules/mavlink/mavlink_receiver.cpp``, ``MavlinkReceiver::run``, the ``Protocol::UDP``
branch): until ``get_client_source_initialized()`` it parses nothing; the first datagram (any
bytes, when the configured partner is localhost, or any after 3 s) sets ``_src_addr`` to the
sender's address and port, "partner IP: …" is logged, and from then on every message PX4 sends
goes to that address (``mavlink_main.cpp``, ``Mavlink::send_finish``: ``sendto(…, &_src_addr,
…)``); the partner is never re-latched while the instance runs. The filter does the same and
more, because PX4 still *parses* datagrams from any address once latched and latches on bytes
it has not checked (one 8-byte datagram would do):

* ``udpin://`` latches on the first datagram carrying a CRC-valid frame from the expected
  system's autopilot (sysid of the link, component 1, ``MAV_COMP_ID_AUTOPILOT1``); datagrams
  before it are dropped (counted), as PX4 parses nothing before its latch.
* After the latch, datagrams from any other address are dropped and counted; only the partner
  is ever sent to (:meth:`PartnerFilter.destination`).
* Of the partner's frames only CRC-valid ones of the expected sysid *and component 1* are
  passed on (frames of message ids pymavlink does not know cannot be CRC-checked here: they
  never latch, and from the partner they are passed on for MAVSDK, which checks the CRC of the
  ids it knows and ignores the rest). Other components of the vehicle's sysid (camera,
  gimbal, companion) are dropped and counted: MAVSDK's telemetry handlers take HEARTBEAT,
  GLOBAL_POSITION_INT, ATTITUDE, … from any component of a system, so a gimbal's or
  companion's frames would feed the picture and the flight mode; the ground station uses no
  such component, so passing them is not harmless.
* A re-latch only when the partner has been silent for longer than the link timeout and a
  HEARTBEAT of the expected autopilot arrives from the new address (an autopilot restarted on a
  new port); it is logged at WARNING. ``udpout://`` never re-latches: its partner is the URL's.

With a signing key (``link.signing``, :mod:`common.signing`) the filter also verifies every
frame's MAVLink 2 signature before anything else looks at it: an unsigned, wrongly signed,
replayed or stale frame is dropped and counted (``frames unsigned``, ``frames with bad
signature``, ...), can latch nothing and never reaches MAVSDK — MAVSDK 4.1 itself cannot verify
(its Configuration and its C API have no signing; the MAVLink C library it embeds accepts signed
frames without checking them when no key is set up).

:class:`StateCheck` — which states are physically possible: position jumps beyond what the
aircraft can fly in the gap of autopilot time between the two samples (docs/link_router.md, "The
jump allowance": the fastest ground speed, 3 × the fastest airspeed, times the gap plus the
stamp's uncertainty, plus a margin; never scaled by the speed factor K or by wall time), ground
or airspeed above 3 × the scenario's maximum airspeed, height jumps, and the autopilot clock
going back by more than a jitter tolerance (scaled by the speed factor K: a datagram delayed by
wall seconds). A reboot is the clock restarting near
zero (below ``reboot_below`` s) after having been well above it, seen on 2 consecutive samples,
so neither jitter nor reordering at any K looks like one.
"""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass

from common.mavlink_crc import crc_extras, frame_crc
from common.signing import UNSIGNED, Verifier

log = logging.getLogger("evade.trust")

AUTOPILOT_COMPID = 1  # MAV_COMP_ID_AUTOPILOT1
GROUND_SPEED_FACTOR = 3.0
"""The fastest ground speed, as a multiple of the fastest airspeed flown: the airspeed plus a
tailwind of up to twice it (40 m/s in the paper's scenario: more than a small fixed-wing flies
in). docs/link_router.md, "The jump allowance"."""
JUMP_MARGIN_M = 50.0
"""Metres added to every position step's allowance (GPS noise and a position reset of PX4's EKF)."""
STAMP_SLACK_S = 1.0
"""Autopilot s of uncertainty of a position's time when it is not the frame's own
``time_boot_ms`` (MAVSDK's position stream has none: the picture stamps it with the newest
ATTITUDE time, both streams at the same rate of autopilot time, in the link's order)."""
HEARTBEAT, ATTITUDE, GLOBAL_POSITION_INT, VFR_HUD = 0, 30, 33, 74
_MAGIC_V1, _MAGIC_V2 = 0xFE, 0xFD
_SIGNED = 0x01  # MAVLink 2 incompat flag: a 13-byte signature follows the checksum


def _frame_size(data: bytes) -> int:
    """Size of the frame at the start of ``data`` by its header (0 if no magic there)."""
    if data[0] == _MAGIC_V2:
        return 12 + data[1] + (13 if data[2] & _SIGNED else 0)
    return 8 + data[1] if data[0] == _MAGIC_V1 else 0


def split_frames(data: bytes) -> list[bytes]:
    """The MAVLink 1/2 frames in a datagram (PX4 packs several into one), garbage skipped.

    A frame is cut by its header's length field; a truncated tail is returned as is, so no
    byte of a malformed datagram is silently lost from the log.
    """
    n = len(data)
    if n >= 3 and _frame_size(data) == n:
        return [data]  # the usual case: one frame a datagram
    frames: list[bytes] = []
    i = 0
    while i < n:
        magic = data[i]
        if magic not in (_MAGIC_V1, _MAGIC_V2):
            j = i + 1
            while j < n and data[j] not in (_MAGIC_V1, _MAGIC_V2):
                j += 1
            i = j
            continue
        if i + 3 > n:
            frames.append(data[i:])
            break
        length = data[i + 1]
        if magic == _MAGIC_V2:
            size = 12 + length + (13 if data[i + 2] & _SIGNED else 0)
        else:
            size = 8 + length
        frames.append(data[i : i + size])
        i += size
    return frames


@dataclass(frozen=True)
class Frame:
    """One MAVLink 1/2 frame (payload as on the wire: MAVLink 2 may trim zeros).

    ``checked`` False: a message id pymavlink does not know (PX4 v1.16 sends a few, e.g.
    CURRENT_EVENT_SEQUENCE 411, ESC_INFO 290), so its CRC could not be checked here.
    """

    sysid: int
    compid: int
    msgid: int
    payload: bytes
    raw: bytes
    checked: bool = True


def check_frame(raw: bytes) -> Frame | str:
    """The frame in ``raw`` if its length and CRC are right (or its id unknown, so its CRC
    cannot be checked: ``Frame.checked`` False), else why not (a short reason)."""
    n = len(raw)
    if n < 8:
        return "truncated"
    if raw[0] == _MAGIC_V2:
        if n < 12:
            return "truncated"
        length, head = raw[1], 10
        size = 12 + length + (13 if raw[2] & _SIGNED else 0)
        sysid, compid = raw[5], raw[6]
        msgid = raw[7] | raw[8] << 8 | raw[9] << 16
    elif raw[0] == _MAGIC_V1:
        length, head = raw[1], 6
        size = 8 + length
        sysid, compid, msgid = raw[3], raw[4], raw[5]
    else:
        return "no magic"
    if n != size:
        return "truncated"
    extra = crc_extras().get(msgid)
    end = head + length
    if extra is None:  # no CRC_EXTRA: MAVSDK checks it if it knows the id, else ignores it
        return Frame(sysid, compid, msgid, raw[head:end], raw, checked=False)
    crc = frame_crc(raw[1:end], extra)
    if crc != raw[end] | raw[end + 1] << 8:
        return "bad CRC"
    return Frame(sysid, compid, msgid, raw[head:end], raw)


class PartnerFilter:
    """The partner latch of one UDP link and the frame filter behind it (see the module doc).

    ``sysid`` None: latch on the first autopilot (component 1) of any sysid, then keep to it
    (for tools that report the sysid they find, ``evade preflight``). ``fixed``: the partner
    of a ``udpout://`` link, never re-latched. ``silence``: wall s without a datagram from the
    partner after which a HEARTBEAT of the expected autopilot from a new address re-latches.
    Counters (``dropped``): datagrams for "before latch" and "other address", frames for the
    rest. Not thread-safe: one receive thread calls :meth:`accept`.
    """

    def __init__(
        self,
        sysid: int | None,
        silence: float = 3.0,
        fixed: tuple[str, int] | None = None,
        clock: Callable[[], float] = time.monotonic,
        name: str = "link",
        verifier: Verifier | None = None,
        partner_crc: bool = True,
    ) -> None:
        self.sysid, self.silence, self.clock, self.name = sysid, silence, clock, name
        # False: the latched partner's frames are passed on by their headers (sysid,
        # component, length; the signature when a key is set) without recomputing each CRC
        # in Python — the receiver's own parser checks it (MAVSDK's mavlink_parse_char drops a
        # bad CRC). The latch and every re-latch still need a CRC-valid frame.
        self.partner_crc = partner_crc
        self.verifier = verifier  # MAVLink 2 signatures checked first (None: no signing)
        self.partner: tuple[str, int] | None = fixed
        self.fixed = fixed is not None
        self.dropped: Counter[str] = Counter()
        self.relatches = 0
        self.delivered = 0  # frames passed on
        self.unchecked = 0  # of them, frames of message ids unknown here (MAVSDK checks them)
        self._heard = -math.inf  # clock() of the partner's last datagram

    def destination(self) -> tuple[str, int] | None:
        """Where to send: the latched partner only (None: nobody yet)."""
        return self.partner

    def _drop(self, reason: str, n: int = 1, addr: tuple[str, int] | None = None) -> None:
        first = reason not in self.dropped
        self.dropped[reason] += n
        if first:  # once per reason at WARNING; the counters keep the rest
            log.warning(
                "%s: dropping %s (first from %s; counted from now on)", self.name, reason, addr
            )

    def _verified(self, fr: Frame | str) -> Frame | str:
        """``fr`` if its signature is valid (or no key is set), else the reason to drop it."""
        if self.verifier is None or isinstance(fr, str):
            return fr
        reason = self.verifier.check(fr.raw)
        if reason is None:
            return fr
        return "no signature" if reason == UNSIGNED else reason

    def _autopilot(self, fr: Frame | str, heartbeat: bool = False) -> bool:
        return (
            isinstance(fr, Frame)
            and fr.checked
            and fr.compid == AUTOPILOT_COMPID
            and (self.sysid is None or fr.sysid == self.sysid)
            and (not heartbeat or fr.msgid == HEARTBEAT)
        )

    def accept(self, data: bytes, addr: tuple[str, int]) -> list[Frame]:
        """The frames of one datagram from ``addr`` that MAVSDK may see (maybe none)."""
        if not self.partner_crc and addr == self.partner and data:
            return self._from_partner(data)
        checked = [self._verified(check_frame(raw)) for raw in split_frames(data)] if data else []
        now = self.clock()
        if self.partner is None:
            first = next((fr for fr in checked if self._autopilot(fr)), None)
            if first is None:
                self._drop("datagrams before the partner's first valid frame", addr=addr)
                return []
            assert isinstance(first, Frame)
            self.partner = addr
            if self.sysid is None:
                self.sysid = first.sysid
            log.info(
                "%s: partner %s:%d latched (sysid %d, first valid frame msgid %d)",
                self.name,
                addr[0],
                addr[1],
                first.sysid,
                first.msgid,
            )
        elif addr != self.partner:
            quiet = now - self._heard
            if (
                not self.fixed
                and quiet > self.silence
                and any(self._autopilot(fr, heartbeat=True) for fr in checked)
            ):
                log.warning(
                    "%s: partner re-latched %s:%d -> %s:%d (old partner silent %.1f s "
                    "> %.1f s, HEARTBEAT of sysid %d from the new address: autopilot "
                    "restarted?)",
                    self.name,
                    *self.partner,
                    *addr,
                    quiet,
                    self.silence,
                    self.sysid,
                )
                self.partner = addr
                self.relatches += 1
            else:
                self._drop("datagrams from an address other than the partner", addr=addr)
                return []
        self._heard = now
        out: list[Frame] = []
        for fr in checked:
            if isinstance(fr, str):
                self._drop(f"frames with {fr}", addr=addr)
            elif fr.sysid != self.sysid:
                self._drop(f"frames of sysid {fr.sysid} (not {self.sysid})", addr=addr)
            elif fr.compid != AUTOPILOT_COMPID:
                self._drop(f"frames of component {fr.compid} (not the autopilot)", addr=addr)
            else:
                out.append(fr)
                if not fr.checked:
                    self.unchecked += 1
        self.delivered += len(out)
        return out

    def _from_partner(self, data: bytes) -> list[Frame]:
        """The latched partner's frames by their headers (``partner_crc`` False)."""
        self._heard = self.clock()
        out: list[Frame] = []
        for raw in split_frames(data):
            n = len(raw)
            if n >= 12 and raw[0] == _MAGIC_V2 and n == 12 + raw[1] + (13 if raw[2] & 1 else 0):
                sysid, compid, msgid, head = raw[5], raw[6], raw[7] | raw[8] << 8 | raw[9] << 16, 10
            elif n >= 8 and raw[0] == _MAGIC_V1 and n == 8 + raw[1]:
                sysid, compid, msgid, head = raw[3], raw[4], raw[5], 6
            else:
                self._drop("frames with truncated", addr=self.partner)
                continue
            if self.verifier is not None and (why := self.verifier.check(raw)) is not None:
                self._drop(
                    f"frames with {'no signature' if why == UNSIGNED else why}", addr=self.partner
                )
            elif sysid != self.sysid:
                self._drop(f"frames of sysid {sysid} (not {self.sysid})", addr=self.partner)
            elif compid != AUTOPILOT_COMPID:
                self._drop(f"frames of component {compid} (not the autopilot)", addr=self.partner)
            else:
                out.append(Frame(sysid, compid, msgid, raw[head : head + raw[1]], raw, False))
        self.delivered += len(out)
        return out


def resolve(host: str, port: int) -> tuple[str, int]:
    """``(host, port)`` with the host as the dotted IPv4 address datagrams come from."""
    return socket.gethostbyname(host), port


# -- the state ----------------------------------------------------------------------------------

_ATTITUDE_T = struct.Struct("<I")
_GPI = struct.Struct("<IiiiihhhH")  # time_boot_ms, lat, lon, alt mm, rel alt, vx vy vz cm/s, hdg
_VFR = struct.Struct("<f")  # airspeed first


def decode(fr: Frame) -> tuple[str, tuple[float, ...]] | None:
    """The fields :class:`StateCheck` needs of an ATTITUDE, GLOBAL_POSITION_INT or VFR_HUD.

    ``("clock", (t,))``, ``("position", (t, lat, lon, alt, vn, ve))`` (s, deg, m AMSL, m/s) or
    ``("airspeed", (v,))``; None for other messages. MAVLink 2 trimmed payloads are re-padded.
    """
    if fr.msgid == ATTITUDE:
        (t,) = _ATTITUDE_T.unpack_from(fr.payload.ljust(28, b"\0"))
        return "clock", (t * 1e-3,)
    if fr.msgid == GLOBAL_POSITION_INT:
        t, lat, lon, alt, _, vx, vy, _, _ = _GPI.unpack(fr.payload.ljust(_GPI.size, b"\0"))
        return "position", (t * 1e-3, lat * 1e-7, lon * 1e-7, alt * 1e-3, vx * 0.01, vy * 0.01)
    if fr.msgid == VFR_HUD:
        (v,) = _VFR.unpack_from(fr.payload.ljust(20, b"\0"))
        return "airspeed", (v,)
    return None


class StateCheck:
    """Physically impossible telemetry and autopilot reboots of one vehicle (thread-safe).

    Fed autopilot-time samples (:meth:`clock`), positions (:meth:`position`) and speeds
    (:meth:`speed`); the first impossible one is kept in :attr:`violation` until
    :meth:`take_violation`. Limits: ground speed and airspeed ≤ 3 × ``max_airspeed``; a
    position step ≤ 3 × ``max_airspeed`` × (dt + slack) + ``margin``, dt being the autopilot
    time between the two samples and slack the uncertainty of their times (autopilot s; both
    independent of K and wall time); a height step ≤
    ``max_climb`` × (dt + slack) + ``height_margin``; the clock back by ≤ ``tolerance`` =
    ``jitter_wall`` × K + 1 s (the age in autopilot time of a datagram delayed or reordered by
    up to ``jitter_wall`` wall s), more only as a reboot (restart below ``reboot_below`` s,
    2 consecutive samples) or, on 2 consecutive samples, a violation.
    """

    def __init__(
        self,
        max_airspeed: float = 30.0,
        speed_factor: float = 1.0,
        jitter_wall: float = 0.5,
        margin: float = JUMP_MARGIN_M,
        max_climb: float = 30.0,
        height_margin: float = 30.0,
        reboot_below: float = 5.0,
    ) -> None:
        self.max_airspeed, self.speed_factor = max_airspeed, speed_factor
        self.jitter_wall = jitter_wall
        self.margin, self.max_climb, self.height_margin = margin, max_climb, height_margin
        self.reboot_below = reboot_below
        self.reboots = 0
        self.epoch = 0  # +1 whenever the clock is re-based (reboot, or a violation's new clock)
        self.violation: str | None = None
        self._lock = threading.Lock()
        self._t: float | None = None  # newest autopilot time of this boot, s
        self._back: list[float] = []  # consecutive samples far behind _t (a reboot?)
        self._pos: tuple[float, float, float, float] | None = None  # t, x, y, h of the newest

    def configure(self, max_airspeed: float, speed_factor: float) -> None:
        """Limits from the scenario (its fastest airspeed) and the expected speed factor K."""
        with self._lock:
            self.max_airspeed, self.speed_factor = max_airspeed, speed_factor

    @property
    def tolerance(self) -> float:
        """How far back (autopilot s) a delayed or reordered sample may be."""
        return self.jitter_wall * self.speed_factor + 1.0

    def _flag(self, reason: str) -> None:
        if self.violation is None:
            self.violation = reason
            log.warning("impossible state: %s", reason)

    def take_violation(self) -> str | None:
        """The pending violation (then cleared)."""
        with self._lock:
            v, self.violation = self.violation, None
            return v

    def clock(self, t: float) -> bool:
        """One autopilot time sample (s); True if it is the newest of its boot."""
        if not math.isfinite(t):
            return False
        with self._lock:
            if self._t is None or t >= self._t:
                self._t, self._back = t, []
                return True
            if self._t - t <= self.tolerance:
                return False  # late or reordered: neither news nor a reset of a reboot run
            self._back.append(t)
            if len(self._back) < 2:
                return False  # one sample far behind may be a stray; wait for the next
            old, new = self._t, max(self._back)
            if all(b < self.reboot_below for b in self._back[-2:]):
                self.reboots += 1
                log.warning(
                    "autopilot clock restarted: %.1f s -> %.1f s (reboot %d)",
                    old,
                    new,
                    self.reboots,
                )
            else:
                self._flag(
                    f"autopilot time went back from {old:.1f} s to {new:.1f} s "
                    f"(more than the {self.tolerance:.1f} s jitter tolerance)"
                )
            self._t, self._back, self._pos = new, [], None  # the new clock from now on
            self.epoch += 1
            return True

    def position(self, t: float, x: float, y: float, h: float, slack: float = 0.0) -> None:
        """A position (local m: X North, Y East, height up) at autopilot time ``t`` (s);
        ``slack``: the uncertainty of ``t`` in autopilot s (0 for a frame's own time_boot_ms,
        :data:`STAMP_SLACK_S` for MAVSDK's stream). The allowance of a step depends on the gap
        of autopilot time and the limits only, never on the speed factor K."""
        if not all(math.isfinite(v) for v in (t, x, y, h)):
            return
        with self._lock:
            if self._back:
                return  # the clock is in doubt (a reboot under way?): no time base for a step
            last = self._pos
            if last is not None and t < last[0]:
                return  # an older sample, reordered: the newer one was checked already
            if last is not None:
                dt = t - last[0] + slack
                step = math.hypot(x - last[1], y - last[2])
                limit = GROUND_SPEED_FACTOR * self.max_airspeed * dt + self.margin
                if step > limit:
                    self._flag(
                        f"position jumped {step:.0f} m in {dt:.2f} s of autopilot time "
                        f"(at most {limit:.0f} m possible)"
                    )
                climb = abs(h - last[3])
                hlimit = self.max_climb * dt + self.height_margin
                if climb > hlimit:
                    self._flag(
                        f"height jumped {climb:.0f} m in {dt:.2f} s of autopilot time "
                        f"(at most {hlimit:.0f} m possible)"
                    )
            self._pos = (t, x, y, h)

    def speed(self, ground: float | None = None, air: float | None = None) -> None:
        """Ground speed and/or airspeed, m/s (above 3 × the maximum airspeed: impossible)."""
        with self._lock:
            top = 3.0 * self.max_airspeed
            for kind, v in (("ground speed", ground), ("airspeed", air)):
                if v is not None and math.isfinite(v) and abs(v) > top:
                    self._flag(
                        f"{kind} {abs(v):.0f} m/s (more than 3 × the maximum airspeed "
                        f"{self.max_airspeed:g} m/s)"
                    )

    def reset(self) -> None:
        """Forget the position history (after a recovery has set the vehicle up again)."""
        with self._lock:
            self._pos, self.violation = None, None
