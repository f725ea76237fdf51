"""PX4 fixed-wing offboard rules.

What PX4 accepts in OFFBOARD on a fixed-wing (PX4 user guide "Offboard Mode", fixed-wing
section; handlers ``handle_message_set_attitude_target`` and
``handle_message_set_position_target_local_ned/_global_int`` in
``src/modules/mavlink/mavlink_receiver.cpp``):

* ``SET_ATTITUDE_TARGET`` with a quaternion and thrust (ATTITUDE_IGNORE clear), or body rates
  and thrust (ATTITUDE_IGNORE set, some rate bit clear). A frame with THROTTLE_IGNORE set is
  not a valid fixed-wing setpoint here and is no keep-alive.
* ``SET_POSITION_TARGET_LOCAL_NED`` (MAV_FRAME_LOCAL_NED) and
  ``SET_POSITION_TARGET_GLOBAL_INT`` (GLOBAL_INT / GLOBAL_RELATIVE_ALT_INT) as *position only*:
  x/y/z used, every velocity and acceleration bit set (``0b0000_1101_1111_1000`` = 3576 with
  yaw and yaw rate ignored; MAVSDK sends 2552). The PX4 fixed-wing type extension in bits
  12–14 selects 0x3000 = loiter around the point; a plain position is flown to and then
  circled at NAV_LOITER_RAD, as PX4's fixed-wing position controller does.
* Velocity or acceleration setpoints are not supported for fixed-wing: ignored, no keep-alive.

Switching into OFFBOARD needs a setpoint stream faster than 2 Hz for more than 1 s ("the
vehicle must be receiving a stream of setpoints > 2 Hz … for > 1 s" in the same guide; in
Commander ``offboardCheck`` and the offboard-available hysteresis). In OFFBOARD, no valid
setpoint for COM_OF_LOSS_T seconds triggers the COM_OBL_RC_ACT action. These timers run on
simulation time, as PX4 SITL's do in lockstep (``hrt_absolute_time`` is the simulator's clock):
at speed factor K a ground station must stream K times faster in wall time, which MAVSDK's
fixed 20 Hz wall-clock repeat alone does not do above K = 10 — the ground station paces its
own setpoints in autopilot time (``groundstation/translator.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from common.types import AttitudeSetpoint

STREAM_MAX_GAP_S = 0.5
"""A gap longer than this (i.e. slower than 2 Hz) breaks the setpoint stream, sim s."""
STREAM_MIN_AGE_S = 1.0
"""The stream must have lasted this long before OFFBOARD may be entered, sim s."""

_RATE_IGNORE = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE
)
_VEL_ACC_IGNORE = 0b1_1111_1000  # VX, VY, VZ, AX, AY, AZ ignore bits (3..8)
_POS_IGNORE = 0b111  # X, Y, Z ignore bits
FW_SETPOINT_TYPE_MASK = 0x7000
"""PX4's fixed-wing setpoint type bits of type_mask."""
FW_SETPOINT_LOITER = 0x3000


class SetpointKind(Enum):
    """What an offboard setpoint commands."""

    ATTITUDE = "attitude"
    RATES = "rates"
    POSITION = "position"
    LOITER = "loiter"


@dataclass(frozen=True)
class OffboardSetpoint:
    """One accepted offboard setpoint.

    Attributes:
        kind: what it commands.
        attitude: roll/pitch/yaw (deg) and thrust (0..1) for ATTITUDE; thrust also for RATES.
        rates: body rates (roll, pitch, yaw) deg/s for RATES.
        position: local (x North m, y East m, height m) for POSITION/LOITER.
    """

    kind: SetpointKind
    attitude: AttitudeSetpoint | None = None
    rates: tuple[float, float, float] | None = None
    position: tuple[float, float, float] | None = None


class Rejected(Enum):
    """Why a setpoint frame was not accepted."""

    IGNORED = "no usable field (e.g. THROTTLE_IGNORE, velocity or acceleration only)"
    OUT_OF_RANGE = "non-finite or out-of-range values"


def quaternion_to_euler_deg(q: tuple[float, float, float, float]) -> tuple[float, float, float]:
    """(w, x, y, z) Hamilton quaternion (body→NED) to (roll, pitch, yaw) degrees, yaw in [0,360)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return math.degrees(roll), math.degrees(pitch), math.degrees(yaw) % 360.0


def euler_deg_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """(roll, pitch, yaw) degrees to a (w, x, y, z) quaternion."""
    cr, sr = math.cos(math.radians(roll) / 2), math.sin(math.radians(roll) / 2)
    cp, sp = math.cos(math.radians(pitch) / 2), math.sin(math.radians(pitch) / 2)
    cy, sy = math.cos(math.radians(yaw) / 2), math.sin(math.radians(yaw) / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def parse_attitude_target(msg: mavlink.MAVLink_message) -> OffboardSetpoint | Rejected:
    """A SET_ATTITUDE_TARGET frame as a fixed-wing offboard setpoint."""
    mask = int(msg.type_mask)
    if mask & mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE:
        # PX4 v1.16 handle_message_set_attitude_target: still an attitude/rates setpoint and a
        # keep-alive (offboard_control_mode is published); the thrust is left at 0
        msg = _with_thrust(msg, 0.0)
    thrust = float(msg.thrust)
    if not (math.isfinite(thrust) and -1e-6 <= thrust <= 1.0 + 1e-6):
        return Rejected.OUT_OF_RANGE
    thrust = min(1.0, max(0.0, thrust))
    if not mask & mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE:
        q = tuple(float(v) for v in msg.q)
        norm = math.sqrt(sum(v * v for v in q)) if all(math.isfinite(v) for v in q) else 0.0
        if not 0.9 < norm < 1.1:
            return Rejected.OUT_OF_RANGE
        roll, pitch, yaw = quaternion_to_euler_deg(tuple(v / norm for v in q))  # type: ignore[arg-type]
        return OffboardSetpoint(SetpointKind.ATTITUDE, AttitudeSetpoint(roll, pitch, yaw, thrust))
    if not mask & (
        mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        | mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
    ):
        # PX4 v1.16: body rates count only with both roll and pitch rates (yaw may be ignored)
        rates = [
            0.0 if mask & bit else float(v)
            for bit, v in (
                (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE, msg.body_roll_rate),
                (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE, msg.body_pitch_rate),
                (mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE, msg.body_yaw_rate),
            )
        ]
        if not all(math.isfinite(r) and abs(r) < 20.0 for r in rates):
            return Rejected.OUT_OF_RANGE
        deg = tuple(math.degrees(r) for r in rates)
        return OffboardSetpoint(
            SetpointKind.RATES,
            AttitudeSetpoint(0.0, 0.0, 0.0, thrust),
            rates=deg,  # type: ignore[arg-type]
        )
    return Rejected.IGNORED


def _with_thrust(msg: mavlink.MAVLink_message, thrust: float) -> mavlink.MAVLink_message:
    """A copy of a SET_ATTITUDE_TARGET with ``thrust``."""
    return mavlink.MAVLink_set_attitude_target_message(
        time_boot_ms=msg.time_boot_ms,
        target_system=msg.target_system,
        target_component=msg.target_component,
        type_mask=msg.type_mask,
        q=msg.q,
        body_roll_rate=msg.body_roll_rate,
        body_pitch_rate=msg.body_pitch_rate,
        body_yaw_rate=msg.body_yaw_rate,
        thrust=thrust,
    )


def _position_kind(mask: int) -> SetpointKind | Rejected:
    if mask & _POS_IGNORE or (mask & _VEL_ACC_IGNORE) != _VEL_ACC_IGNORE:
        return Rejected.IGNORED  # velocity/acceleration: not supported on fixed-wing
    if mask & FW_SETPOINT_TYPE_MASK == FW_SETPOINT_LOITER:
        return SetpointKind.LOITER
    return SetpointKind.POSITION


def parse_position_local(msg: mavlink.MAVLink_message) -> OffboardSetpoint | Rejected:
    """A SET_POSITION_TARGET_LOCAL_NED frame (MAV_FRAME_LOCAL_NED only)."""
    kind = _position_kind(int(msg.type_mask))
    if isinstance(kind, Rejected):
        return kind
    if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
        return Rejected.IGNORED
    x, y, z = float(msg.x), float(msg.y), float(msg.z)
    if not all(math.isfinite(v) and abs(v) < 1e6 for v in (x, y, z)):
        return Rejected.OUT_OF_RANGE
    return OffboardSetpoint(kind, position=(x, y, -z))


def parse_position_global(
    msg: mavlink.MAVLink_message, to_local, home_alt: float
) -> OffboardSetpoint | Rejected:
    """A SET_POSITION_TARGET_GLOBAL_INT frame.

    ``to_local(lat, lon, alt_amsl)`` converts to the local frame; ``home_alt`` (AMSL m) turns
    GLOBAL_RELATIVE_ALT_INT heights into AMSL.
    """
    kind = _position_kind(int(msg.type_mask))
    if isinstance(kind, Rejected):
        return kind
    lat, lon, alt = msg.lat_int * 1e-7, msg.lon_int * 1e-7, float(msg.alt)
    if not (abs(lat) <= 90 and abs(lon) <= 180 and math.isfinite(alt)):
        return Rejected.OUT_OF_RANGE
    if msg.coordinate_frame == mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT:
        alt += home_alt
    elif msg.coordinate_frame != mavlink.MAV_FRAME_GLOBAL_INT:
        return Rejected.IGNORED
    return OffboardSetpoint(kind, position=to_local(lat, lon, alt))


class OffboardMonitor:
    """Tracks the offboard setpoint stream on simulation time (seconds)."""

    def __init__(self) -> None:
        self.last: OffboardSetpoint | None = None
        self.last_time = -math.inf
        self.stream_start = -math.inf
        self.accepted = 0
        self.ignored = 0

    def on_setpoint(self, sp: OffboardSetpoint, now: float) -> None:
        """Record an accepted setpoint received at simulation time ``now``."""
        if now - self.last_time > STREAM_MAX_GAP_S:
            self.stream_start = now
        self.last, self.last_time = sp, now
        self.accepted += 1

    def count_ignored(self) -> None:
        """Count a setpoint frame with no usable field (no keep-alive, :attr:`Rejected.IGNORED`)."""
        self.ignored += 1

    def switch_allowed(self, now: float, loss_timeout: float = 1.0) -> bool:
        """True if a valid setpoint arrived within ``loss_timeout`` (COM_OF_LOSS_T) s of ``now``.

        PX4 v1.16 ``HealthAndArmingChecks/checks/offboardCheck.cpp``: offboard is available
        while the last offboard_control_mode (attitude or body rates) is younger than
        COM_OF_LOSS_T — one setpoint is enough; the user guide's "> 2 Hz for > 1 s" is advice,
        not a check (measured against PX4 v1.16 SITL, docs/conformance.md).
        """
        return self.accepted > 0 and now - self.last_time < loss_timeout

    def describe(self, now: float) -> str:
        """The stream's state at ``now`` (sim s), for the log line of a refused switch."""
        if self.accepted == 0:
            return "no setpoint received yet"
        return (
            f"last setpoint {now - self.last_time:.3f} s ago (max gap {STREAM_MAX_GAP_S} s), "
            f"stream {self.last_time - self.stream_start:.3f} s old (needs "
            f"{STREAM_MIN_AGE_S} s), {self.accepted} accepted, {self.ignored} ignored"
        )

    def lost(self, now: float, loss_timeout: float) -> bool:
        """True if no setpoint arrived for more than ``loss_timeout`` (COM_OF_LOSS_T) s."""
        return now - self.last_time > loss_timeout
