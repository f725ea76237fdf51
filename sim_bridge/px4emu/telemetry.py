"""Telemetry streams at PX4-like rates, changeable with SET_MESSAGE_INTERVAL.

Default rates are PX4 v1.16 SITL's as measured (docs/conformance.md), for the link's mode
(``Mavlink::configure_streams_to_default`` in ``src/modules/mavlink/mavlink_main.cpp``): the
offboard-API link is PX4 SITL's ``onboard`` instance, the GCS link its ``normal`` instance, to
which SITL's ``ROMFS/px4fmu_common/init.d-posix/px4-rc.mavlink`` adds ``mavlink stream -r 50``
for ATTITUDE, ATTITUDE_QUATERNION, ATTITUDE_TARGET, GLOBAL_POSITION_INT and LOCAL_POSITION_NED.
PX4's "unlimited" GPS_RAW_INT (one per GPS update) is 10 Hz here, the simulated GPS rate. Stream
intervals are simulation time, as in PX4 SITL (lockstep): at speed factor K the wall rate is K
times higher. HEARTBEAT is not a stream here; it stays at 1 Hz wall (see :mod:`.clock`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink

from sim_bridge.px4emu.frame_pack import payload_of, payload_packer
from sim_bridge.px4emu.offboard import euler_deg_to_quaternion
from sim_bridge.px4emu.px4_release import RELEASES

M = mavlink
#: stream name → (message id, onboard-mode rate Hz, normal-mode rate Hz)
STREAMS: dict[str, tuple[int, float, float]] = {
    "ATTITUDE": (M.MAVLINK_MSG_ID_ATTITUDE, 100.0, 50.0),
    "ATTITUDE_QUATERNION": (M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, 50.0, 50.0),
    "ATTITUDE_TARGET": (M.MAVLINK_MSG_ID_ATTITUDE_TARGET, 10.0, 50.0),
    "GLOBAL_POSITION_INT": (M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT, 50.0, 50.0),
    "LOCAL_POSITION_NED": (M.MAVLINK_MSG_ID_LOCAL_POSITION_NED, 30.0, 50.0),
    "VFR_HUD": (M.MAVLINK_MSG_ID_VFR_HUD, 10.0, 4.0),
    "ALTITUDE": (M.MAVLINK_MSG_ID_ALTITUDE, 10.0, 1.0),
    "GPS_RAW_INT": (M.MAVLINK_MSG_ID_GPS_RAW_INT, 10.0, 5.0),
    "SYS_STATUS": (M.MAVLINK_MSG_ID_SYS_STATUS, 5.0, 1.0),
    "EXTENDED_SYS_STATE": (M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE, 5.0, 1.0),
    "HOME_POSITION": (M.MAVLINK_MSG_ID_HOME_POSITION, 0.5, 0.5),
    "BATTERY_STATUS": (M.MAVLINK_MSG_ID_BATTERY_STATUS, 0.5, 0.5),
}
STREAM_BY_ID = {v[0]: k for k, v in STREAMS.items()}
MIN_INTERVAL_S = 1e-3
"""Shortest stream interval, simulation s (PX4 sends at most once per MAVLink loop iteration,
1.5..10 ms; an interval of 1 µs asked with SET_MESSAGE_INTERVAL is sent every 1 ms here)."""
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1


def f32(x: float) -> float:
    """``x`` rounded to float32, as a C ``float`` holds it (±inf beyond float32's range)."""
    if not math.isfinite(x):
        return x
    try:
        return struct.unpack("<f", struct.pack("<f", x))[0]
    except OverflowError:
        return math.copysign(math.inf, x)


def c_int(x: float) -> int:
    """C's ``(int)x`` of a float as PX4 SITL (x86-64, ``cvttss2si``) computes it: truncated
    toward zero; NaN, ±inf and values outside int32 give INT32_MIN ("integer indefinite"; the
    conversion is undefined behaviour in C++, this is what the x86 instruction returns)."""
    if not math.isfinite(x) or not INT32_MIN <= x < 2**31:
        return INT32_MIN
    return int(x)


_F32_1E_5 = f32(0.00001)
_F32_1E_6 = f32(0.000001)


def px4_stream_interval_us(interval_us: float) -> int | None:
    """The stream interval (µs) PX4 v1.16 sets for SET_MESSAGE_INTERVAL's param2: None for the
    default rate, 0 for the stream off, else the interval in µs (≥ 1).

    As ``MavlinkReceiver::set_message_interval`` (src/modules/mavlink/mavlink_receiver.cpp):
    ``interval < -0.00001f`` stops the stream (any negative: -1, -1e30, -inf); ``interval >
    0.00001f`` asks for ``rate = 1000000.0f / interval``; anything else (0, ±1e-30, NaN) sets
    the default rate. Then ``Mavlink::configure_stream`` (src/modules/mavlink/mavlink_main.cpp):
    ``rate > 0.000001f`` gives ``interval = (int)(1000000.0f / rate)``, else 0; an interval of
    0 deletes the stream. So 0 < interval < 1 µs (truncated to 0), +inf and intervals above
    ~1e12 µs (rate ≤ 1e-6 Hz) turn the stream off. All in float32, as PX4. One deviation: an
    interval beyond int32 µs (> 2147 s) overflows PX4's cast (undefined; on x86 SITL INT32_MIN,
    i.e. "unlimited", a message every MAVLink loop); here it saturates at INT32_MAX µs, as a
    Pixhawk's FPU saturates it, so no request can turn a stream into a flood.
    """
    if interval_us < -_F32_1E_5:
        return 0
    if not interval_us > _F32_1E_5:  # also NaN: every comparison false → rate -2 (default)
        return None
    rate = f32(1e6 / interval_us)
    if not rate > _F32_1E_6:
        return 0
    return max(0, min(int(f32(1e6 / rate)), INT32_MAX))


CAPABILITIES = (
    M.MAV_PROTOCOL_CAPABILITY_MISSION_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | M.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | M.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | M.MAV_PROTOCOL_CAPABILITY_FLIGHT_TERMINATION
    | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | M.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
"""PX4 v1.16 SITL's 0xe8ff (mavlink_main.cpp get_capabilities) without FTP (0x20): the emulator
has no MAVLink FTP server, and a client that saw the bit would try to use it."""
FLIGHT_SW_VERSION = RELEASES["1.16"].flight_sw_version
"""0x011000FF: "v1.16.0 release", packed as PX4's src/lib/version/version.h (0xAABBCCTT); each
release's is in :mod:`.px4_release`."""


def autopilot_version(
    sysid: int, flight_sw_version: int = FLIGHT_SW_VERSION
) -> mavlink.MAVLink_autopilot_version_message:
    """AUTOPILOT_VERSION as PX4 SITL sends it (capabilities, the emulated release's version
    :attr:`.px4_release.Px4Release.flight_sw_version`; uid from the sysid).

    vendor_id and product_id are 0, as PX4 v1.16 SITL reports them (measured,
    docs/conformance.md: a SITL board has no USB ids; 0x26AC/0x0011 are a Pixhawk's)."""
    return M.MAVLink_autopilot_version_message(
        capabilities=CAPABILITIES,
        flight_sw_version=flight_sw_version,
        middleware_sw_version=0,
        os_sw_version=0,
        board_version=0,
        flight_custom_version=[0] * 8,
        middleware_custom_version=[0] * 8,
        os_custom_version=[0] * 8,
        vendor_id=0,
        product_id=0,
        uid=0x4558_0000_0000 + sysid,
        uid2=[0] * 18,
    )


_SENSORS = (
    M.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | M.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | M.MAV_SYS_STATUS_SENSOR_3D_MAG
    | M.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE
    | M.MAV_SYS_STATUS_SENSOR_GPS
    | M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
    | M.MAV_SYS_STATUS_AHRS
    | M.MAV_SYS_STATUS_SENSOR_BATTERY
    | M.MAV_SYS_STATUS_PREARM_CHECK
)

# without a 3D fix PX4 reports the GPS unhealthy and fails its pre-arm checks
_NO_GPS = M.MAV_SYS_STATUS_SENSOR_GPS | M.MAV_SYS_STATUS_PREARM_CHECK


@dataclass
class Snapshot:
    """What the streams report, in SI units and the local frame (X North, Y East, up).

    Attitude in degrees, rates deg/s, velocities m/s NED, positions m, lat/lon degrees,
    altitudes AMSL m; time_boot_ms is simulation time.
    """

    time_boot_ms: int
    lat: float
    lon: float
    alt_amsl: float
    x: float
    y: float
    height: float
    vn: float
    ve: float
    vd: float
    airspeed: float
    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    throttle: float
    armed: bool
    in_air: bool
    home: tuple[float, float, float]
    home_local: tuple[float, float, float]
    target: tuple[float, float, float, float]
    battery_remaining: int = 100
    gps_fix: int = M.GPS_FIX_TYPE_3D_FIX
    satellites: int = 10


def _u16(v: float) -> int:
    return int(min(65535, max(0, v)))


def _construct(cls: type, *args: Any, **kwargs: Any) -> Any:
    """The pymavlink message ``cls(*args, **kwargs)``."""
    return cls(*args, **kwargs)


def _payload(cls: type, *args: Any, **kwargs: Any) -> tuple[int, bytes, int]:
    """(message id, untruncated payload, CRC_EXTRA) of ``cls(*args, **kwargs)``, without the
    message object (:func:`sim_bridge.px4emu.frame_pack.payload_packer`)."""
    pack = payload_packer(cls)
    if pack is None:
        payload, extra = payload_of(cls(*args, **kwargs))
        return cls.id, payload, extra  # type: ignore[attr-defined]
    return cls.id, pack(*args, **kwargs), cls.crc_extra  # type: ignore[attr-defined]


def build_payload(name: str, s: Snapshot) -> tuple[int, bytes, int] | None:
    """(message id, payload, CRC_EXTRA) of stream ``name`` for ``s``: the bytes
    ``payload_of(build(name, s))`` gives, without the message object (the streams' path:
    :meth:`~sim_bridge.px4emu.udp_link.MavlinkLink.send_payload`). None where :func:`build`
    has to mend a value (non-finite) or the link would clamp a field: send :func:`build`'s
    message then."""
    try:
        return _build(name, s, _payload)
    except (ValueError, OverflowError, TypeError, struct.error):
        return None


def build(name: str, s: Snapshot) -> mavlink.MAVLink_message:
    """The message of stream ``name`` for snapshot ``s``.

    Never raises on a value: a non-finite float in ``s`` (which the vehicle never produces,
    see ``EmulatedVehicle._step``) is reported as 0 rather than ending the physics task; out
    of range integers are clamped by :meth:`~sim_bridge.px4emu.udp_link.MavlinkLink.send`.
    """
    try:
        return _build(name, s)
    except (ValueError, OverflowError):
        return _build(name, _finite_snapshot(s))


def _finite_snapshot(s: Snapshot) -> Snapshot:
    """``s`` with every non-finite float (also inside tuples) replaced by 0, every other float
    limited to ±1e9 (no quantity of a snapshot comes near that in its unit)."""

    def fix(v):
        if isinstance(v, float):
            return min(1e9, max(-1e9, v)) if math.isfinite(v) else 0.0
        if isinstance(v, tuple):
            return tuple(fix(x) for x in v)
        return v

    return Snapshot(**{k: fix(v) for k, v in vars(s).items()})


def _build(name: str, s: Snapshot, make: Callable[..., Any] = _construct) -> Any:
    """Stream ``name``'s message for ``s``, made by ``make(message class, *fields,
    **fields)``: the message object (:func:`build`) or its payload (:func:`build_payload`)."""
    r = math.radians
    t = s.time_boot_ms
    gs = math.hypot(s.vn, s.ve)
    cog = math.degrees(math.atan2(s.ve, s.vn)) % 360.0
    hdg = s.yaw % 360.0
    if name == "ATTITUDE":
        return make(
            M.MAVLink_attitude_message,
            time_boot_ms=t,
            roll=r(s.roll),
            pitch=r(s.pitch),
            yaw=r(_wrap180(s.yaw)),
            rollspeed=r(s.rollspeed),
            pitchspeed=r(s.pitchspeed),
            yawspeed=r(s.yawspeed),
        )
    if name == "ATTITUDE_QUATERNION":
        q = euler_deg_to_quaternion(s.roll, s.pitch, s.yaw)
        return make(
            M.MAVLink_attitude_quaternion_message,
            t,
            *q,
            r(s.rollspeed),
            r(s.pitchspeed),
            r(s.yawspeed),
            [0.0, 0.0, 0.0, 0.0],
        )
    if name == "ATTITUDE_TARGET":
        roll, pitch, yaw, thrust = s.target
        return make(
            M.MAVLink_attitude_target_message,
            time_boot_ms=t,
            type_mask=M.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
            q=euler_deg_to_quaternion(roll, pitch, yaw),
            body_roll_rate=0.0,
            body_pitch_rate=0.0,
            body_yaw_rate=0.0,
            thrust=thrust,
        )
    if name == "GLOBAL_POSITION_INT":
        return make(
            M.MAVLink_global_position_int_message,
            time_boot_ms=t,
            lat=int(s.lat * 1e7),
            lon=int(s.lon * 1e7),
            alt=int(s.alt_amsl * 1000),
            relative_alt=int((s.alt_amsl - s.home[2]) * 1000),
            vx=int(s.vn * 100),
            vy=int(s.ve * 100),
            vz=int(s.vd * 100),
            hdg=int(hdg * 100) % 36000,
        )
    if name == "LOCAL_POSITION_NED":
        return make(M.MAVLink_local_position_ned_message, t, s.x, s.y, -s.height, s.vn, s.ve, s.vd)
    if name == "VFR_HUD":
        return make(
            M.MAVLink_vfr_hud_message,
            s.airspeed,
            gs,
            int(round(hdg)) % 360,
            int(round(s.throttle * 100)),
            s.alt_amsl,
            -s.vd,
        )
    if name == "ALTITUDE":
        rel = s.alt_amsl - s.home[2]
        return make(
            M.MAVLink_altitude_message,
            t * 1000,
            s.alt_amsl,
            s.alt_amsl,
            s.height,
            rel,
            math.nan,
            rel,
        )
    if name == "GPS_RAW_INT":
        return make(
            M.MAVLink_gps_raw_int_message,
            time_usec=t * 1000,
            fix_type=s.gps_fix,
            lat=int(s.lat * 1e7),
            lon=int(s.lon * 1e7),
            alt=int(s.alt_amsl * 1000),
            eph=80,
            epv=120,
            vel=_u16(gs * 100),
            cog=_u16(cog * 100),
            satellites_visible=s.satellites,
        )
    if name == "SYS_STATUS":
        ext = 0
        health = _SENSORS if s.gps_fix >= M.GPS_FIX_TYPE_3D_FIX else _SENSORS & ~_NO_GPS
        return make(
            M.MAVLink_sys_status_message,
            onboard_control_sensors_present=_SENSORS,
            onboard_control_sensors_enabled=_SENSORS,
            onboard_control_sensors_health=health,
            load=150,
            voltage_battery=12150,
            current_battery=500 if s.armed else 50,
            battery_remaining=s.battery_remaining,
            drop_rate_comm=0,
            errors_comm=0,
            errors_count1=0,
            errors_count2=0,
            errors_count3=0,
            errors_count4=0,
            onboard_control_sensors_present_extended=ext,
            onboard_control_sensors_enabled_extended=ext,
            onboard_control_sensors_health_extended=ext,
        )
    if name == "EXTENDED_SYS_STATE":
        landed = M.MAV_LANDED_STATE_IN_AIR if s.in_air else M.MAV_LANDED_STATE_ON_GROUND
        return make(M.MAVLink_extended_sys_state_message, M.MAV_VTOL_STATE_UNDEFINED, landed)
    if name == "HOME_POSITION":
        lat, lon, alt = s.home
        hx, hy, hh = s.home_local
        return make(
            M.MAVLink_home_position_message,
            latitude=int(lat * 1e7),
            longitude=int(lon * 1e7),
            altitude=int(alt * 1000),
            x=hx,
            y=hy,
            z=-hh,
            q=[1.0, 0.0, 0.0, 0.0],
            approach_x=0.0,
            approach_y=0.0,
            approach_z=0.0,
            time_usec=t * 1000,
        )
    if name == "BATTERY_STATUS":
        return make(
            M.MAVLink_battery_status_message,
            id=0,
            battery_function=M.MAV_BATTERY_FUNCTION_ALL,
            type=M.MAV_BATTERY_TYPE_LIPO,
            temperature=2500,
            voltages=[4050, 4050, 4050] + [65535] * 7,
            current_battery=500 if s.armed else 50,
            current_consumed=-1,
            energy_consumed=-1,
            battery_remaining=s.battery_remaining,
            time_remaining=0,
            charge_state=M.MAV_BATTERY_CHARGE_STATE_OK,
            voltages_ext=[0, 0, 0, 0],
            mode=0,
            fault_bitmask=0,
        )
    raise KeyError(name)


def _wrap180(deg: float) -> float:
    return (deg + 180.0) % 360.0 - 180.0


class StreamScheduler:
    """Per-link stream intervals (simulation seconds) and their next due times.

    Args:
        onboard: True for the offboard-API link (PX4 ``onboard`` rates), False for the GCS
            link (``normal`` rates).
        default_scale: the default rates are divided by this (1: PX4's rates in simulation
            time; K: PX4's rates in wall time at speed factor K; ``math.inf``: every default
            stream off). Rates asked with SET_MESSAGE_INTERVAL are honoured as asked; 0 there
            restores the (scaled) default.
    """

    def __init__(self, *, onboard: bool, default_scale: float = 1.0) -> None:
        if not default_scale >= 1.0:
            raise ValueError(f"default_scale must be >= 1, got {default_scale}")
        self._defaults = {
            n: (v[1] if onboard else v[2]) / default_scale for n, v in STREAMS.items()
        }
        self.interval: dict[str, float] = {}
        self._next: dict[str, float] = {}
        self._soonest = 0.0  # no stream is due before this simulation time, s
        self.sent: dict[str, int] = dict.fromkeys(STREAMS, 0)
        for name, hz in self._defaults.items():
            self._set(name, 1.0 / hz if hz > 0 else 0.0, 0.0)

    def _set(self, name: str, interval: float, now: float) -> None:
        self.interval[name] = interval
        self._next[name] = now
        self._soonest = min(self._soonest, now)

    def set_interval_us(self, msg_id: int, interval_us: float, now: float) -> bool:
        """SET_MESSAGE_INTERVAL's param2 as PX4 v1.16 reads it (:func:`px4_stream_interval_us`:
        negative off, 0 / tiny / NaN default, else the interval in µs, at least
        :data:`MIN_INTERVAL_S`). False (nothing changed) if ``msg_id`` has no stream."""
        name = STREAM_BY_ID.get(msg_id)
        if name is None:
            return False
        us = px4_stream_interval_us(interval_us)
        if us is None:
            hz = self._defaults[name]
            self._set(name, 1.0 / hz if hz > 0 else 0.0, now)
        elif us == 0:
            self._set(name, 0.0, now)
        else:
            self._set(name, max(us / 1e6, MIN_INTERVAL_S), now)
        return True

    def interval_us(self, msg_id: int) -> int | None:
        """Current interval µs of a stream (-1 if off), None if unknown."""
        name = STREAM_BY_ID.get(msg_id)
        if name is None:
            return None
        iv = self.interval[name]
        return round(iv * 1e6) if iv > 0 else -1  # 0.2 s is 200000 µs, not 199999

    def due(self, now: float, emit: Callable[[str], None]) -> None:
        """Call ``emit(name)`` for each stream due at simulation time ``now`` (s)."""
        if now + 1e-9 < self._soonest:  # most physics steps: nothing is due
            return
        soonest = math.inf
        for name, iv in self.interval.items():
            if iv <= 0:
                continue
            if now + 1e-9 >= self._next[name]:
                emit(name)
                self.sent[name] += 1
                nxt = self._next[name] + iv
                # keep the phase without a burst after a stall of more than one interval
                self._next[name] = nxt if nxt > now else now + iv
            soonest = min(soonest, self._next[name])
        self._soonest = soonest
