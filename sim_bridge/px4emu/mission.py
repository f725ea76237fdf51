"""The MAVLink mission protocol as PX4 runs it (``src/modules/mavlink/mavlink_mission.cpp``).

Upload: MISSION_COUNT → we send MISSION_REQUEST_INT(0), (1), … and on the last item
MISSION_ACK(ACCEPTED); as PX4's ``_int_mode`` (false at boot, then following the partner's last
item or request type) the request is MISSION_REQUEST until the partner has used the int messages,
and a MISSION_ACK(UNSUPPORTED) from the partner during an upload (MAVSDK's answer to a
MISSION_REQUEST) switches the request type and asks again. A stored mission is then checked for
MIS_TKO_LAND_REQ (:func:`.mission_control.feasibility`): the upload is ACCEPTED either way, as
PX4's, but an infeasible mission cannot be started. As PX4, while an upload is running the current
request is re-sent after 250 ms without an answer (``MAVLINK_MISSION_RETRY_TIMEOUT_DEFAULT``), and
the transfer is abandoned after 5 s of silence (``MAVLINK_MISSION_PROTOCOL_TIMEOUT_DEFAULT``). An
item one behind the expected one is taken as a duplicate and ignored; any other wrong sequence
number ends the transfer with MAV_MISSION_INVALID_SEQUENCE. Items are checked on arrival:
unsupported commands get MAV_MISSION_UNSUPPORTED, unsupported frames MAV_MISSION_UNSUPPORTED_FRAME,
latitude/longitude out of range MAV_MISSION_INVALID_PARAM5_X / 6_Y; the stored mission is replaced
only when the whole upload succeeds.

Download: MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT(n) → MISSION_ITEM_INT(n)
(MISSION_REQUEST → MISSION_ITEM with float lat/lon); the partner's MISSION_ACK ends it.
MISSION_CLEAR_ALL → MISSION_ACK(ACCEPTED). MISSION_SET_CURRENT → MISSION_CURRENT.
Mission, geofence and rally lists are kept apart by ``mission_type``; only the mission is flown.
These replies go out at once, on the wall clock.

A transfer belongs to the partner (link, sysid, compid) that started it, as PX4's
``_transfer_partner_sysid/compid``: during an upload a MISSION_COUNT from anyone else gets
MISSION_ACK(MAV_MISSION_ERROR) and the upload goes on ("Request from another partner while
receiving. Ignore" in ``handle_mission_count``); a repeated MISSION_COUNT from the partner
before item 0 re-sends the request, after it is answered MAV_MISSION_ERROR ("busy"), never a
restart; during a download another partner's MISSION_COUNT is answered MAV_MISSION_ERROR. Items,
requests, acks, MISSION_REQUEST_LIST and MISSION_CLEAR_ALL of another partner during a transfer
are ignored ("partner id mismatch", "Mission download request ignored, already active", "IGN
CLEAR CMD: Busy"); so are the partner's own MISSION_REQUEST_LIST and MISSION_CLEAR_ALL during
its upload. The partner's MISSION_ACK(OPERATION_CANCELLED) ends an upload. Mission items must
be finite and in range (z within [``ALT_MIN_M``, ``ALT_MAX_M``], params NaN or
|p| ≤ ``PARAM_MAX``), else MAV_MISSION_INVALID_PARAM7 / _PARAMn.
"""

from __future__ import annotations

import math
import zlib
from collections.abc import Callable
from dataclasses import astuple, dataclass

from pymavlink.dialects.v20 import common as mavlink

RETRY_TIMEOUT_S = 0.25
PROTOCOL_TIMEOUT_S = 5.0
MAX_ITEMS = 500
ALT_MIN_M = -1000.0
"""Lowest item altitude (AMSL or relative), m."""
ALT_MAX_M = 50_000.0
"""Highest item altitude (AMSL or relative), m."""
PARAM_MAX = 1e6
"""Largest |param1..4| of an item (radii m, times s, turns); NaN means "default"."""

SUPPORTED_COMMANDS = frozenset(
    {
        mavlink.MAV_CMD_NAV_WAYPOINT,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM,
        mavlink.MAV_CMD_NAV_LOITER_TURNS,
        mavlink.MAV_CMD_NAV_LOITER_TIME,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_NAV_TAKEOFF,
        mavlink.MAV_CMD_NAV_LAND,
        mavlink.MAV_CMD_DO_LAND_START,
        mavlink.MAV_CMD_DO_CHANGE_SPEED,
        # geofence and rally item commands
        mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
        mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
        mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
        mavlink.MAV_CMD_NAV_RALLY_POINT,
    }
)
SUPPORTED_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_MISSION,
    }
)
_POSITIONLESS = frozenset(
    {
        mavlink.MAV_CMD_DO_CHANGE_SPEED,
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
        mavlink.MAV_CMD_DO_LAND_START,
    }
)


@dataclass(frozen=True)
class MissionItem:
    """One stored item, in MISSION_ITEM_INT form (lat/lon degE7, z m, frame as sent)."""

    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float
    mission_type: int

    @property
    def lat(self) -> float:
        """Latitude, degrees."""
        return self.x * 1e-7

    @property
    def lon(self) -> float:
        """Longitude, degrees."""
        return self.y * 1e-7

    @property
    def relative_alt(self) -> bool:
        """True if z is relative to home."""
        return self.frame in (
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
            mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        )


Send = Callable[[mavlink.MAVLink_message], None]


class MissionManager:
    """Mission storage and the upload/download state machine of one vehicle."""

    def __init__(
        self,
        sysid: int,
        on_mission_changed: Callable[[], None] | None = None,
        *,
        int_mode: bool = False,
    ) -> None:
        """``int_mode``: PX4's ``_int_mode`` at boot (v1.16 false, v1.17 true: .px4_release)."""
        self.sysid = sysid
        self.lists: dict[int, list[MissionItem]] = {0: [], 1: [], 2: []}
        self.current = 0
        self.on_mission_changed = on_mission_changed
        self.retries_sent = 0
        self.mission_id = 0
        """CRC32 of the stored mission's items, 0 for none (PX4's mission_id)."""
        self.int_mode = int_mode
        self.reported_state = (0, 0)
        """MISSION_CURRENT's (mission_state, mission_mode), kept by
        :class:`.mission_control.MissionControl` (0, 0 = UNKNOWN on PX4 v1.16)."""
        """PX4's ``_int_mode``: request items with MISSION_REQUEST_INT (else MISSION_REQUEST)."""
        self._state = "idle"  # idle | getlist | sendlist
        self._send: Send | None = None
        self._partner = (0, 0)
        self._type = 0
        self._count = 0
        self._seq = 0
        self._buffer: list[MissionItem] = []
        self._last_sent = 0.0
        self._last_recv = 0.0

    @property
    def items(self) -> list[MissionItem]:
        """The stored mission (mission_type 0)."""
        return self.lists[0]

    @property
    def state(self) -> str:
        """Transfer state: "idle", "getlist" (upload) or "sendlist" (download)."""
        return self._state

    # -- messages -------------------------------------------------------------------------
    def handle(self, msg: mavlink.MAVLink_message, send: Send, now: float) -> bool:
        """Handle one mission-protocol frame at wall time ``now``; False if out of range."""
        kind = msg.get_type()
        partner = (msg.get_srcSystem(), msg.get_srcComponent())
        mtype = int(getattr(msg, "mission_type", 0))
        if mtype not in self.lists and kind != "MISSION_SET_CURRENT":
            self._ack(send, partner, mavlink.MAV_MISSION_UNSUPPORTED, mtype)
            return False
        if kind == "MISSION_COUNT":
            return self._start_upload(msg, send, partner, mtype, now)
        if kind in ("MISSION_ITEM_INT", "MISSION_ITEM"):
            return self._item(msg, send, partner, now)
        busy = self._state != "idle"
        if busy and not self._owns(send, partner):
            return False  # another partner's request, item or ack during a transfer: ignored
        if kind == "MISSION_REQUEST_LIST":
            if self._state == "getlist":
                return False  # PX4: "Mission download request ignored, already active"
            self._state, self._send, self._partner, self._type = "sendlist", send, partner, mtype
            self._last_recv = now
            send(mavlink.MAVLink_mission_count_message(*partner, len(self.lists[mtype]), mtype))
            return True
        if kind in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
            self.int_mode = kind == "MISSION_REQUEST_INT"
            return self._send_item(msg, send, partner, mtype, kind == "MISSION_REQUEST_INT", now)
        if kind == "MISSION_ACK":
            cancelled = msg.type == mavlink.MAV_MISSION_OPERATION_CANCELLED
            if self._state == "getlist" and msg.type == mavlink.MAV_MISSION_UNSUPPORTED:
                # PX4 v1.16 handle_mission_ack (GETLIST): "INT or float mode is not
                # supported": switch _int_mode and send the current request again
                self.int_mode = not self.int_mode
                self._last_recv = now
                self._request(now)
                return True
            if self._state == "sendlist" or cancelled:
                self._state = "idle"
            return True
        if kind == "MISSION_CLEAR_ALL":
            if self._state == "getlist":
                return False  # PX4: "WPM: IGN CLEAR CMD: Busy"
            self._clear(send, partner, mtype)
            return True
        if kind == "MISSION_SET_CURRENT":
            if not self.set_current(int(msg.seq)):
                return False
            send(self.current_msg(active=False))
            return True
        return True

    def set_current(self, seq: int) -> bool:
        """Make ``seq`` the current mission item; False if out of range."""
        if not 0 <= seq < len(self.items):
            return False
        self.current = seq
        self._changed()
        return True

    def advance_current(self) -> None:
        """Make the next item current as the flight reaches one (no change notification: the
        mission itself is unchanged); the caller checks that there is a next item."""
        self.current += 1

    def current_msg(self, *, active: bool, finished: bool = False) -> mavlink.MAVLink_message:
        """MISSION_CURRENT with total, mission_state and mission_mode."""
        # PX4 send_mission_current: total = count or UINT16_MAX when there is no mission;
        # mission_state and mission_mode: :attr:`reported_state` (v1.16 leaves both 0)
        n = len(self.items)
        state, mode = self.reported_state
        return mavlink.MAVLink_mission_current_message(self.current, n if n else 65535, state, mode)

    def tick(self, now: float) -> None:
        """Re-request a lost item after 250 ms; give up after 5 s of silence (simulation s,
        PX4's hrt clock in lockstep)."""
        if self._state == "idle":
            return
        if now - self._last_recv > PROTOCOL_TIMEOUT_S:
            self._state = "idle"
            return
        if self._state == "getlist" and now - self._last_sent > RETRY_TIMEOUT_S:
            self.retries_sent += 1
            self._request(now)

    # -- internals ------------------------------------------------------------------------
    def _owns(self, send: Send, partner: tuple[int, int]) -> bool:
        """True if (``send``'s link, ``partner``) started the running transfer."""
        return partner == self._partner and send == self._send

    def _start_upload(self, msg, send: Send, partner, mtype: int, now: float) -> bool:
        count = int(msg.count)
        if self._state != "idle" and not self._owns(send, partner):
            self._ack(send, partner, mavlink.MAV_MISSION_ERROR, mtype)  # another partner: busy
            return False
        if self._state == "sendlist":
            # PX4 v1.16 handle_mission_count: a download still open (no MISSION_ACK yet) makes
            # the partner's own upload "busy" too
            self._ack(send, partner, mavlink.MAV_MISSION_ERROR, mtype)
            return False
        if self._state == "getlist":
            if self._seq == 0:
                self._request(now)  # our MISSION_REQUEST was lost: the current request again
                return True
            self._ack(send, partner, mavlink.MAV_MISSION_ERROR, mtype)  # PX4: "REJ. CMD: Busy"
            return False
        if count > MAX_ITEMS:
            self._ack(send, partner, mavlink.MAV_MISSION_NO_SPACE, mtype)
            return False
        if count == 0:
            self._clear(send, partner, mtype)
            return True
        self._state, self._send, self._partner, self._type = "getlist", send, partner, mtype
        self._count, self._seq, self._buffer = count, 0, []
        self._last_recv = now
        self._request(now)
        return True

    def _clear(self, send: Send, partner, mtype: int) -> None:
        # PX4 v1.16 handle_mission_clear_all and handle_mission_count with count 0 both empty
        # the list (update_active_mission with no items) and answer MISSION_ACK(ACCEPTED)
        self.lists[mtype] = []
        if mtype == 0:
            self.current = 0
            self.mission_id = 0
            self._changed()
        self._state = "idle"
        self._ack(send, partner, mavlink.MAV_MISSION_ACCEPTED, mtype)

    def _request(self, now: float) -> None:
        assert self._send is not None
        # PX4 v1.16 send_mission_request: MISSION_REQUEST_INT only in _int_mode, which starts
        # false and follows the partner's last MISSION_ITEM(_INT)/MISSION_REQUEST(_INT). MAVSDK
        # answers a MISSION_REQUEST with MISSION_ACK(UNSUPPORTED), on which PX4 toggles
        # _int_mode and asks again (handle_mission_ack, see :meth:`handle`)
        cls = (
            mavlink.MAVLink_mission_request_int_message
            if self.int_mode
            else mavlink.MAVLink_mission_request_message
        )
        self._send(cls(*self._partner, self._seq, self._type))
        self._last_sent = now

    def _item(self, msg, send: Send, partner, now: float) -> bool:
        if self._state != "getlist" or not self._owns(send, partner):
            return False
        self._last_recv = now
        seq = int(msg.seq)
        if seq == self._seq - 1:
            return True  # duplicate of the item we already have, as PX4: ignore
        if seq != self._seq:
            return False  # PX4 v1.16 handle_mission_item_both: "seq was not the expected", ignored
        is_int = msg.get_type() == "MISSION_ITEM_INT"
        self.int_mode = is_int
        x = int(msg.x) if is_int else _deg_e7(msg.x)
        y = int(msg.y) if is_int else _deg_e7(msg.y)
        error = self._check(int(msg.command), int(msg.frame), x, y, float(msg.z))
        if error is None:
            error = _check_params((msg.param1, msg.param2, msg.param3, msg.param4))
        if error is not None:
            self._state = "idle"
            self._ack(send, partner, error, self._type)
            return False
        self._buffer.append(
            MissionItem(
                seq=seq,
                frame=int(msg.frame),
                command=int(msg.command),
                autocontinue=int(msg.autocontinue),
                param1=float(msg.param1),
                param2=float(msg.param2),
                param3=float(msg.param3),
                param4=float(msg.param4),
                x=x,
                y=y,
                z=float(msg.z),
                mission_type=self._type,
            )
        )
        self._seq += 1
        if self._seq < self._count:
            self._request(now)
            return True
        self._state = "idle"
        crc = _crc(self._buffer)
        if self._type != 0:
            self.lists[self._type] = self._buffer
        elif crc != self.mission_id or not self.items:
            # PX4 v1.16 handle_mission_item_both: "Only need to update if the mission actually
            # changed" (its CRC32); an identical upload keeps the current item and is not
            # checked again
            self.lists[0], self.current, self.mission_id = self._buffer, 0, crc
            self._changed()
        self._ack(send, partner, mavlink.MAV_MISSION_ACCEPTED, self._type)
        return True

    @staticmethod
    def _check(command: int, frame: int, x: int, y: int, z: float) -> int | None:
        if command not in SUPPORTED_COMMANDS:
            return mavlink.MAV_MISSION_UNSUPPORTED
        if command in _POSITIONLESS:
            return None
        if frame not in SUPPORTED_FRAMES:
            return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        # PX4 v1.16 parse_mavlink_mission_item stores any latitude/longitude (an item at 91° is
        # ACCEPTED; only the feasibility check at mission start looks at it): only values that
        # do not fit the int32 degE7 field (or were not finite) are refused here
        if not -(2**31) <= x < 2**31:
            return mavlink.MAV_MISSION_INVALID_PARAM5_X
        if not -(2**31) <= y < 2**31:
            return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        if not (math.isfinite(z) and ALT_MIN_M <= z <= ALT_MAX_M):
            return mavlink.MAV_MISSION_INVALID_PARAM7
        return None

    def _send_item(self, msg, send: Send, partner, mtype: int, as_int: bool, now: float) -> bool:
        items = self.lists[mtype]
        seq = int(msg.seq)
        if not 0 <= seq < len(items):
            # PX4 v1.16 handle_mission_request_both: "seq out of bound" → MAV_MISSION_ERROR
            self._ack(send, partner, mavlink.MAV_MISSION_ERROR, mtype)
            return False
        self._last_recv = now
        it = items[seq]
        current = int(mtype == 0 and seq == self.current)
        if as_int:
            cls, x, y = mavlink.MAVLink_mission_item_int_message, it.x, it.y
        else:
            cls, x, y = mavlink.MAVLink_mission_item_message, it.lat, it.lon
        out = cls(
            target_system=partner[0],
            target_component=partner[1],
            seq=seq,
            frame=it.frame,
            command=it.command,
            current=current,
            autocontinue=it.autocontinue,
            param1=it.param1,
            param2=it.param2,
            param3=it.param3,
            param4=it.param4,
            x=x,
            y=y,
            z=it.z,
            mission_type=mtype,
        )
        send(out)
        return True

    def _ack(self, send: Send, partner, result: int, mtype: int) -> None:
        send(mavlink.MAVLink_mission_ack_message(*partner, result, mtype))

    def _changed(self) -> None:
        if self.on_mission_changed is not None:
            self.on_mission_changed()


_PARAM_ERRORS = (
    mavlink.MAV_MISSION_INVALID_PARAM1,
    mavlink.MAV_MISSION_INVALID_PARAM2,
    mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4,
)


def _check_params(params: tuple[float, float, float, float]) -> int | None:
    """MAV_MISSION_INVALID_PARAMn for the first infinite or too large param1..4 (NaN: ok)."""
    for value, error in zip(params, _PARAM_ERRORS, strict=True):
        v = float(value)
        if not math.isnan(v) and not abs(v) <= PARAM_MAX:
            return error
    return None


def _crc(items: list[MissionItem]) -> int:
    """A CRC32 of the items (never 0, PX4's id of no mission)."""
    return zlib.crc32(repr([astuple(it) for it in items]).encode()) or 1


def _deg_e7(value: float) -> int:
    v = float(value)
    if not math.isfinite(v):
        return 2**31  # out of the int32 range on purpose; rejected by _check
    return int(round(v * 1e7))
