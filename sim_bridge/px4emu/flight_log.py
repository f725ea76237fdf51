"""The emulated PX4's flight log: one ULog file per arming, at PX4's topic and field names.

As PX4 v1.16's logger with its default ``SDLOG_MODE`` 0 (``src/modules/logger/logger.cpp``:
``LogMode::while_armed``): a file is opened when the vehicle arms and closed when it disarms
(or when the emulator stops), named by the UTC time it was opened,
``<log dir>/<YYYY-MM-DD>/<HH_MM_SS>.ulg`` (``get_log_file_name``, ``create_log_dir``;
SDLOG_UTC_OFFSET 0). Where PX4 would reuse the name of a file opened in the same second, a
suffix ``_1``, ``_2`` … keeps both (PX4 truncates).

Topics are the uORB topics PX4 logs by default (``logged_topics.cpp``,
``add_default_topics``), at its default intervals of the autopilot clock (simulation time here,
as PX4 SITL in lockstep), with the fields of PX4 v1.16's ``msg/*.msg`` definitions that the
emulator has values for — same names, same types, a subset of each message (ULog is
self-describing, so readers such as pyulog, PlotJuggler or Flight Review take the fields that
are there):

==========================  ========  ===================================================
topic                       interval  fields
==========================  ========  ===================================================
vehicle_attitude            50 ms     q (w, x, y, z; body FRD → NED)
vehicle_attitude_setpoint   50 ms     q_d, thrust_body (in the air only)
vehicle_angular_velocity    20 ms     xyz (rad/s body rates from the Euler rates)
vehicle_local_position      100 ms    x, y, z, vx, vy, vz (NED m, m/s), ax, ay, az, heading,
                                      ref_lat/lon/alt, valid flags
vehicle_global_position     200 ms    lat, lon (deg), alt (AMSL m)
airspeed                    1000 ms   indicated/true airspeed (m/s; no wind: ground speed)
airspeed_validated          200 ms    indicated/calibrated/true airspeed
vehicle_status              500 ms    nav_state, arming_state, … (and on every change, as
                                      ``Commander::run`` publishes it)
home_position               change    lat, lon, alt, x, y, z, yaw, valid flags
==========================  ========  ===================================================

Every STATUSTEXT the vehicle sends is also logged as a LOGGING message (level = MAV_SEVERITY,
as ``mavlink_log_*`` reaches PX4's log), parameters are written at the start and on change
(``write_changed_parameters``), and a SYNC message every 500 ms.
"""

from __future__ import annotations

import datetime as _dt
import math
import platform
from pathlib import Path

from common.px4_modes import FlightMode
from sim_bridge.px4emu.geo import GeoOrigin
from sim_bridge.px4emu.offboard import euler_deg_to_quaternion
from sim_bridge.px4emu.params import INT32, ParamStore
from sim_bridge.px4emu.px4_release import DEFAULT_LINE, RELEASES, Px4Release
from sim_bridge.px4emu.telemetry import Snapshot
from sim_bridge.px4emu.ulog_writer import Topic, ULogWriter

U64, F32, F64, U8, B = "uint64_t", "float", "double", "uint8_t", "bool"

TOPICS: dict[str, Topic] = {
    t.name: t
    for t in (
        Topic("vehicle_attitude", ((U64, "timestamp"), (U64, "timestamp_sample"),
                                   ("float[4]", "q"), ("float[4]", "delta_q_reset"),
                                   (U8, "quat_reset_counter"))),
        Topic("vehicle_attitude_setpoint", ((U64, "timestamp"), (F32, "yaw_sp_move_rate"),
                                            ("float[4]", "q_d"), ("float[3]", "thrust_body"),
                                            (B, "reset_integral"), (B, "fw_control_yaw_wheel"))),
        Topic("vehicle_angular_velocity", ((U64, "timestamp"), (U64, "timestamp_sample"),
                                           ("float[3]", "xyz"), ("float[3]", "xyz_derivative"))),
        Topic("vehicle_local_position", (
            (U64, "timestamp"), (U64, "timestamp_sample"), (U64, "ref_timestamp"),
            (F64, "ref_lat"), (F64, "ref_lon"), (F32, "x"), (F32, "y"), (F32, "z"),
            (F32, "vx"), (F32, "vy"), (F32, "vz"), (F32, "z_deriv"), (F32, "ax"), (F32, "ay"),
            (F32, "az"), (F32, "heading"), (F32, "ref_alt"), (B, "xy_valid"), (B, "z_valid"),
            (B, "v_xy_valid"), (B, "v_z_valid"), (B, "xy_global"), (B, "z_global"))),
        Topic("vehicle_global_position", ((U64, "timestamp"), (U64, "timestamp_sample"),
                                          (F64, "lat"), (F64, "lon"), (F32, "alt"),
                                          (B, "lat_lon_valid"), (B, "alt_valid"),
                                          (B, "dead_reckoning"))),
        Topic("airspeed", ((U64, "timestamp"), (U64, "timestamp_sample"),
                           (F32, "indicated_airspeed_m_s"), (F32, "true_airspeed_m_s"),
                           (F32, "confidence"))),
        Topic("airspeed_validated", ((U64, "timestamp"), (F32, "indicated_airspeed_m_s"),
                                     (F32, "calibrated_airspeed_m_s"), (F32, "true_airspeed_m_s"),
                                     (F32, "calibrated_ground_minus_wind_m_s"),
                                     (F32, "true_ground_minus_wind_m_s"),
                                     (B, "airspeed_sensor_measurement_valid"),
                                     ("int8_t", "selected_airspeed_index"))),
        Topic("vehicle_status", ((U64, "timestamp"), (U64, "armed_time"), (U64, "takeoff_time"),
                                 (U64, "nav_state_timestamp"), (U8, "arming_state"),
                                 (U8, "nav_state_user_intention"), (U8, "nav_state"),
                                 (U8, "vehicle_type"), (B, "failsafe"), (U8, "system_type"),
                                 (U8, "system_id"), (U8, "component_id"))),
        Topic("home_position", ((U64, "timestamp"), (F64, "lat"), (F64, "lon"), (F32, "alt"),
                                (F32, "x"), (F32, "y"), (F32, "z"), (F32, "yaw"),
                                (B, "valid_alt"), (B, "valid_hpos"), (B, "valid_lpos"),
                                (B, "manual_home"), ("uint32_t", "update_count"))),
    )
}  # fmt: skip
INTERVAL_US = {
    "vehicle_attitude": 50_000, "vehicle_attitude_setpoint": 50_000,
    "vehicle_angular_velocity": 20_000, "vehicle_local_position": 100_000,
    "vehicle_global_position": 200_000, "airspeed": 1_000_000, "airspeed_validated": 200_000,
    "vehicle_status": 500_000,
}  # fmt: skip
"""Logging interval per topic, µs of the autopilot clock (PX4 v1.16 logged_topics.cpp)."""
SYNC_INTERVAL_US = 500_000
"""SYNC message interval (logger.cpp: ``loop_time - _last_sync_time > 500_ms``)."""

NAV_STATE = {
    FlightMode.MANUAL: 0, FlightMode.ALTCTL: 1, FlightMode.POSCTL: 2,
    FlightMode.AUTO_MISSION: 3, FlightMode.AUTO_LOITER: 4, FlightMode.AUTO_RTL: 5,
    FlightMode.ACRO: 10, FlightMode.OFFBOARD: 14, FlightMode.STABILIZED: 15,
    FlightMode.AUTO_TAKEOFF: 17, FlightMode.AUTO_LAND: 18,
}  # fmt: skip
"""vehicle_status.nav_state of each mode (VehicleStatus.msg NAVIGATION_STATE_*)."""
NAV_STATE_TERMINATION = 13
ARMING_STATE_DISARMED, ARMING_STATE_ARMED = 1, 2
VEHICLE_TYPE_FIXED_WING = 2


class FlightLogger:
    """ULogs of one emulated vehicle in ``log_dir`` (PX4's ``<storage>/log``).

    The vehicle calls :meth:`start` when it arms, :meth:`stop` when it disarms, :meth:`step`
    after every physics step (cheap unless a topic is due) and :meth:`message` for every
    STATUSTEXT. Times are µs of the vehicle's clock (simulation time since boot).
    """

    def __init__(
        self,
        log_dir: str | Path,
        *,
        sysid: int,
        origin: GeoOrigin,
        params: ParamStore,
        dynamics: str = "kinematic",
        release: Px4Release = RELEASES[DEFAULT_LINE],
    ) -> None:
        self.release = release  # the PX4 release emulated: ver_sw, ver_sw_release
        self.log_dir = Path(log_dir)
        self.sysid = sysid
        self.origin = origin
        self.params = params
        self.dynamics = dynamics
        self.path: Path | None = None
        """The file being written (None between armings)."""
        self.files: list[Path] = []
        """Every file this logger wrote, in order."""
        self._w: ULogWriter | None = None
        self._ids: dict[str, int] = {}
        self._due: dict[str, int] = {}
        self.next_us = 0
        """Autopilot time (µs) of the next due topic: :meth:`step` has nothing to do before it,
        unless :meth:`poke` was called."""
        self._status: tuple[bool, int, bool] | None = None
        self._times = [0, 0, 0]  # armed_time, takeoff_time, nav_state_timestamp (µs)
        self._prev_att: tuple[int, float, float] | None = None
        self._prev_vel: tuple[int, float, float, float] | None = None
        self._params: dict[str, float] = {}
        self._params_version = -1
        self._home: tuple[float, float, float] | None = None
        self._home_count = 0
        self._periodic = [
            (name, getattr(self, "_" + name))
            for name in (
                "vehicle_attitude",
                "vehicle_attitude_setpoint",
                "vehicle_angular_velocity",
                "vehicle_local_position",
                "vehicle_global_position",
                "airspeed",
                "airspeed_validated",
            )
        ]

    @property
    def active(self) -> bool:
        """True while a file is open."""
        return self._w is not None

    # -- file --------------------------------------------------------------------------------
    def start(self, t_us: int, *, now: _dt.datetime | None = None) -> Path:
        """Open a new file (closing one left open); its path."""
        self.stop()
        now = now or _dt.datetime.now(_dt.UTC)
        folder = self.log_dir / now.strftime("%Y-%m-%d")
        folder.mkdir(parents=True, exist_ok=True)
        stem = now.strftime("%H_%M_%S")
        path, k = folder / f"{stem}.ulg", 0
        while path.exists():
            k += 1
            path = folder / f"{stem}_{k}.ulg"
        w = ULogWriter(open(path, "wb"), t_us)  # noqa: SIM115  (closed by stop)
        for topic in TOPICS.values():
            w.format(topic)
        self._write_version(w)
        for name in self.params.names():
            value = self.params[name]
            w.parameter(name, int(value) if self.params.spec(name).type == INT32 else value)
            self._params[name] = value
        self._params_version = self.params.version
        self._ids = {name: w.add_logged(topic) for name, topic in TOPICS.items()}
        self._w, self.path = w, path
        self.files.append(path)
        self._due = dict.fromkeys(INTERVAL_US, t_us)
        self._due["sync"] = t_us + SYNC_INTERVAL_US
        self.next_us = t_us
        self._status, self._home, self._prev_att, self._prev_vel = None, None, None, None
        return path

    def stop(self) -> None:
        """Close the file being written (no-op between armings)."""
        if self._w is not None:
            self._w.close()
        self._w, self.path = None, None

    def _write_version(self, w: ULogWriter) -> None:
        """The INFORMATION messages of ``Logger::write_version``, for the emulator."""
        w.info("ver_sw", f"v{self.release.line}.0-px4emu")
        w.info("ver_sw_release", self.release.flight_sw_version, unsigned=True)
        w.info("ver_hw", "EVADE_PX4EMU")
        w.info("sys_name", "PX4")
        w.info("sys_os_name", platform.system() or "Linux")
        w.info("sys_toolchain", platform.python_implementation())
        w.info("sys_toolchain_ver", platform.python_version())
        w.info("ver_data_format", 2, unsigned=True)
        w.info("time_ref_utc", 0)
        w.info(
            "sys_emulator",
            f"evade sim_bridge.px4emu, {self.dynamics} flight model, sysid {self.sysid}",
        )

    # -- data --------------------------------------------------------------------------------
    def message(self, severity: int, t_us: int, text: str) -> None:
        """A STATUSTEXT as a LOGGING message (nothing between armings)."""
        if self._w is not None:
            self._w.logging(severity, t_us, text)

    def poke(self) -> None:
        """Make the next :meth:`step` look at the vehicle's state (arming, mode changed)."""
        self.next_us = 0

    def step(
        self,
        t_us: int,
        snap,
        *,
        armed: bool,
        mode: FlightMode,
        in_air: bool,
        terminated: bool = False,
    ) -> None:
        """Log what is due at ``t_us``; ``snap()`` gives the vehicle's :class:`Snapshot`.

        The vehicle calls it when ``t_us >= next_us`` (after a :meth:`poke` at once): vehicle
        status changes and parameter changes are logged then, within one topic interval."""
        w = self._w
        if w is None:
            return
        nav = NAV_STATE_TERMINATION if terminated else NAV_STATE.get(mode, 4)
        status = (armed, nav, in_air)
        changed = status != self._status
        if changed:
            self._status_changed(status, t_us)
        if self.params.version != self._params_version:
            self._changed_parameters()
        s: Snapshot = snap()
        due = self._due
        if changed or t_us >= due["vehicle_status"]:
            self._vehicle_status(w, t_us, armed, nav)
            due["vehicle_status"] = t_us + INTERVAL_US["vehicle_status"]
        if s.home != self._home:
            self._home_position(w, t_us, s)
        for name, write in self._periodic:
            if t_us >= due[name]:
                due[name] = t_us + INTERVAL_US[name]
                if in_air or name != "vehicle_attitude_setpoint":
                    write(w, t_us, s)
        if t_us >= due["sync"]:
            w.sync()
            due["sync"] = t_us + SYNC_INTERVAL_US
        self.next_us = min(due.values())

    def _status_changed(self, status: tuple[bool, int, bool], t_us: int) -> None:
        old = self._status
        if old is None or status[0] != old[0]:
            self._times[0] = t_us if status[0] else 0
        if old is None or status[2] != old[2]:
            self._times[1] = t_us if status[2] else 0
        if old is None or status[1] != old[1]:
            self._times[2] = t_us
        self._status = status

    def _changed_parameters(self) -> None:
        assert self._w is not None
        for name in self.params.names():
            value = self.params[name]
            if self._params.get(name) != value:
                spec = self.params.spec(name)
                self._w.parameter(name, int(value) if spec.type == INT32 else value)
                self._params[name] = value
        self._params_version = self.params.version

    def _vehicle_status(self, w: ULogWriter, t: int, armed: bool, nav: int) -> None:
        arming = ARMING_STATE_ARMED if armed else ARMING_STATE_DISARMED
        times = (t, *self._times)  # timestamp, armed_time, takeoff_time, nav_state_timestamp
        ids = (int(self.params["MAV_TYPE"]), self.sysid & 0xFF, 1)  # system_type, _id, component
        # arming_state, nav_state_user_intention, nav_state, vehicle_type, failsafe
        state = (arming, nav, nav, VEHICLE_TYPE_FIXED_WING, nav == NAV_STATE_TERMINATION)
        w.data(self._ids["vehicle_status"], (*times, *state, *ids))

    def _home_position(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        self._home = s.home
        self._home_count += 1
        lat, lon, alt = s.home
        x, y, h = s.home_local
        w.data(
            self._ids["home_position"],
            (t, lat, lon, alt, x, y, -h, 0.0, True, True, True, False, self._home_count),
        )

    def _vehicle_attitude(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        q = euler_deg_to_quaternion(s.roll, s.pitch, s.yaw)
        w.data(self._ids["vehicle_attitude"], (t, t, *q, 0.0, 0.0, 0.0, 0.0, 0))

    def _vehicle_attitude_setpoint(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        roll, pitch, yaw, thrust = s.target
        q = euler_deg_to_quaternion(roll, pitch, yaw)
        w.data(self._ids["vehicle_attitude_setpoint"], (t, 0.0, *q, thrust, 0.0, 0.0, False, False))

    def _vehicle_angular_velocity(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        """Body rates p, q, r from the Euler rates (roll and pitch differenced since the last
        sample, yaw rate the vehicle's heading rate)."""
        phi, theta = math.radians(s.roll), math.radians(s.pitch)
        dphi = dtheta = 0.0
        prev = self._prev_att
        if prev is not None and t > prev[0]:
            dt = (t - prev[0]) * 1e-6
            dphi, dtheta = (phi - prev[1]) / dt, (theta - prev[2]) / dt
        self._prev_att = (t, phi, theta)
        dpsi = math.radians(s.yawspeed)
        sf, cf, st, ct = math.sin(phi), math.cos(phi), math.sin(theta), math.cos(theta)
        p = dphi - dpsi * st
        q = dtheta * cf + dpsi * sf * ct
        r = -dtheta * sf + dpsi * cf * ct
        w.data(self._ids["vehicle_angular_velocity"], (t, t, p, q, r, 0.0, 0.0, 0.0))

    def _vehicle_local_position(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        ax = ay = az = 0.0
        prev = self._prev_vel
        if prev is not None and t > prev[0]:
            dt = (t - prev[0]) * 1e-6
            ax, ay, az = (s.vn - prev[1]) / dt, (s.ve - prev[2]) / dt, (s.vd - prev[3]) / dt
        self._prev_vel = (t, s.vn, s.ve, s.vd)
        o = self.origin
        heading = math.radians((s.yaw + 180.0) % 360.0 - 180.0)
        ref = (t, t, 0, o.lat, o.lon)  # timestamp, timestamp_sample, ref_timestamp, ref_lat/lon
        # x, y, z; vx, vy, vz; z_deriv; ax, ay, az (NED, m, m/s, m/s²)
        ned = (s.x, s.y, -s.height, s.vn, s.ve, s.vd, s.vd, ax, ay, az)
        valid = (True,) * 6  # xy_valid, z_valid, v_xy_valid, v_z_valid, xy_global, z_global
        w.data(self._ids["vehicle_local_position"], (*ref, *ned, heading, o.alt, *valid))

    def _vehicle_global_position(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        w.data(
            self._ids["vehicle_global_position"],
            (t, t, s.lat, s.lon, s.alt_amsl, True, True, False),
        )

    def _airspeed(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        w.data(self._ids["airspeed"], (t, t, s.airspeed, s.airspeed, 1.0))

    def _airspeed_validated(self, w: ULogWriter, t: int, s: Snapshot) -> None:
        gs = math.hypot(s.vn, s.ve)
        v = s.airspeed
        w.data(self._ids["airspeed_validated"], (t, v, v, v, gs, gs, True, 1))
