"""The telemetry of one emulated vehicle: its streams on each link and the one-off answers.

Each link has its own :class:`~sim_bridge.px4emu.telemetry.StreamScheduler` (PX4 sets rates per
MAVLink instance: the API link at ``onboard`` rates, the GCS link at ``normal`` rates, see
:mod:`.telemetry`), driven on simulation time by the physics loop. Every message of a step is
built from one :class:`~sim_bridge.px4emu.telemetry.Snapshot` of the vehicle, made only when
something is due. REQUEST_MESSAGE answers AUTOPILOT_VERSION, HEARTBEAT, MISSION_CURRENT and any
streamed message once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from pymavlink.dialects.v20 import common as mavlink

from common.geodesy import GeoOrigin
from sim_bridge.px4emu import telemetry
from sim_bridge.px4emu.airframe import Airframe
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.commander import Commander
from sim_bridge.px4emu.flight import FlightController
from sim_bridge.px4emu.mission_control import MissionControl
from sim_bridge.px4emu.params import ParamStore
from sim_bridge.px4emu.udp_link import MavlinkLink

R = mavlink
_ONCE_ONLY = (
    R.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
    R.MAVLINK_MSG_ID_HEARTBEAT,
    R.MAVLINK_MSG_ID_MISSION_CURRENT,
)
"""Messages REQUEST_MESSAGE can ask for besides the streamed ones."""


class TelemetryStreams:
    """Streams and REQUEST_MESSAGE answers of one vehicle (see the module docstring).

    Args:
        links: the vehicle's links by name ("api", "gcs").
        gcs_scale: the divisor of the GCS link's default rates
            (:meth:`.vehicle_config.VehicleConfig.gcs_stream_scale`).
        sysid: the vehicle's MAVLink system id (AUTOPILOT_VERSION).
        clock: its simulation clock.
        params: its parameters (SIM_BAT_PCT, SIM_GPS_FIX, SIM_GPS_USED).
        geo: the local frame's origin.
        airframe: the vehicle's state and attitude.
        commander: armed, home, the heartbeat.
        flight: the attitude setpoint it flies.
        mission_control: MISSION_CURRENT.
        flight_sw_version: AUTOPILOT_VERSION's (the emulated release's, :mod:`.px4_release`).
    """

    def __init__(
        self,
        links: Mapping[str, MavlinkLink],
        *,
        gcs_scale: float,
        sysid: int,
        clock: SimClock,
        params: ParamStore,
        geo: GeoOrigin,
        airframe: Airframe,
        commander: Commander,
        flight: FlightController,
        mission_control: MissionControl,
        flight_sw_version: int = telemetry.FLIGHT_SW_VERSION,
    ) -> None:
        self._links = links
        self._flight_sw_version = flight_sw_version
        self._schedulers = {
            "api": telemetry.StreamScheduler(onboard=True),
            "gcs": telemetry.StreamScheduler(onboard=False, default_scale=gcs_scale),
        }
        self._sysid = sysid
        self._clock = clock
        self._params = params
        self._geo = geo
        self._airframe = airframe
        self._commander = commander
        self._flight = flight
        self._mission = mission_control
        self._home_local: tuple[float, float, float] | None = None
        self._home_global = (0.0, 0.0, 0.0)
        self._sim_params_version = -1  # ParamStore.version of _sim_params
        self._sim_params = (100, 3, 10)  # SIM_BAT_PCT, SIM_GPS_FIX, SIM_GPS_USED

    def scheduler(self, link_name: str) -> telemetry.StreamScheduler:
        """The stream scheduler of link ``link_name``."""
        return self._schedulers[link_name]

    # -- per physics step -----------------------------------------------------------------
    def send_due(self, sim_time: float, snapshot: Callable[[], telemetry.Snapshot]) -> None:
        """Send every stream due at ``sim_time`` s on its link; ``snapshot()`` gives this
        step's snapshot (made at most once a step by the caller)."""
        for name, sched in self._schedulers.items():
            link = self._links[name]

            def emit(stream: str, link: MavlinkLink = link) -> None:
                s = snapshot()
                packed = telemetry.build_payload(stream, s)
                if packed is None:  # a value to mend or clamp: the message path does both
                    link.send(telemetry.build(stream, s))
                else:
                    link.send_payload(*packed)

            sched.due(sim_time, emit)

    def snapshot(self) -> telemetry.Snapshot:
        """What the streams report now (on the ground: speed, attitude and thrust 0)."""
        air = self._airframe
        launched = air.launched
        s = air.state
        roll, pitch = air.attitude() if launched else (0.0, 0.0)
        speed = s.speed if launched else 0.0
        cp = math.cos(math.radians(pitch))
        psi = math.radians(s.heading)
        lat, lon, alt = self._geo.to_global(s.x, s.y, s.height)
        home = self._commander.home
        if home != self._home_local:  # home moves at arming only: its lat/lon/alt once a move
            self._home_local, self._home_global = home, self._geo.to_global(*home)
        home_g = self._home_global
        sp = self._flight.last_setpoint
        p = self._params
        if p.version != self._sim_params_version:  # re-read only after a parameter changed
            self._sim_params = (int(p["SIM_BAT_PCT"]), int(p["SIM_GPS_FIX"]),
                                int(p["SIM_GPS_USED"]))  # fmt: skip
            self._sim_params_version = p.version
        battery, gps_fix, satellites = self._sim_params
        return telemetry.Snapshot(
            self._clock.time_boot_ms,
            lat,
            lon,
            alt,
            s.x,
            s.y,
            s.height,
            speed * cp * math.cos(psi),
            speed * cp * math.sin(psi),
            -speed * math.sin(math.radians(pitch)),
            speed,
            roll,
            pitch,
            s.heading,
            0.0,
            0.0,
            air.yawspeed,
            sp.thrust if launched else 0.0,
            self._commander.armed,
            launched,
            home_g,
            home,
            (sp.roll, sp.pitch, sp.yaw, sp.thrust),
            battery,
            gps_fix,
            satellites,
        )

    # -- requests -------------------------------------------------------------------------
    def can_send_once(self, msg_id: int) -> bool:
        """True if REQUEST_MESSAGE can answer ``msg_id``."""
        return msg_id in telemetry.STREAM_BY_ID or msg_id in _ONCE_ONLY

    def send_once(self, msg_id: int, link: MavlinkLink) -> None:
        """Answer REQUEST_MESSAGE for ``msg_id`` on ``link`` (HEARTBEAT: on every link)."""
        if msg_id == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.send(telemetry.autopilot_version(self._sysid, self._flight_sw_version))
        elif msg_id == R.MAVLINK_MSG_ID_HEARTBEAT:
            self._commander.heartbeat.send()
        elif msg_id == R.MAVLINK_MSG_ID_MISSION_CURRENT:
            link.send(self._mission.current_msg())
        else:
            link.send(telemetry.build(telemetry.STREAM_BY_ID[msg_id], self.snapshot()))

    def set_message_interval(self, link: MavlinkLink, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL on ``link`` (PX4 sets it per link); False for no such stream."""
        now = self._clock.sim_time
        return self._schedulers[link.name].set_interval_us(msg_id, interval_us, now)

    def interval_us(self, link: MavlinkLink, msg_id: int) -> int | None:
        """GET_MESSAGE_INTERVAL on ``link``: the interval µs (-1 off), None for no stream."""
        return self._schedulers[link.name].interval_us(msg_id)
