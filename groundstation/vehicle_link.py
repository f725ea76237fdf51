"""One vehicle over MAVSDK (native binding 4.x): connect, telemetry picture, commands.

Every wait has a wall-clock deadline; commands are retried with exponential backoff and then
fail with a clear :class:`LinkError` naming the vehicle and its URL. Plugins are destroyed
before the Mavsdk object (:meth:`VehicleLink.close`), or the native library can abort.

Telemetry kept per vehicle: :class:`groundstation.telemetry_picture.TelemetryPicture` (which
PX4 message feeds which MAVSDK stream, and the waits on the autopilot clock).

Trust (issue 23): a link goes through the link router process (``settings.via``,
:mod:`groundstation.router_client`), which latches the vehicle's address and passes MAVSDK only
frames of the configured sysid's autopilot (:class:`groundstation.trust.PartnerFilter`), signs
and verifies, and writes the tlog. The telemetry MAVSDK's streams deliver is checked by a
:class:`groundstation.trust.StateCheck` (stamped with the last ATTITUDE time); an impossible
state is raised by the ground station as :class:`ImplausibleStateError`, and the reboot count
comes from there too.
"""

from __future__ import annotations

import asyncio
import contextlib
import functools
import time
from collections.abc import Awaitable, Callable
from typing import Any, TypeVar

from common.gc_pauses import freeze_heap
from common.geodesy import GeoOrigin
from common.types import AttitudeSetpoint, VehicleState
from groundstation.link_types import LinkError, LinkSettings
from groundstation.mavsdk_system import open_system, retry_call
from groundstation.px4_lines import Px4Line, Version, px4_line
from groundstation.telemetry_inbox import TelemetryInbox
from groundstation.telemetry_picture import TelemetryPicture

T = TypeVar("T")
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
STREAMS_OFF: dict[str, int] = {
    "ATTITUDE_TARGET": 83,  # onboard default 10 Hz; MAVSDK's Telemetry has no rate for it
    "GPS_RAW_INT": 24,  # MAVSDK sends set_rate_raw_gps(-1) as interval 0: "the default rate"
    # what real PX4 v1.16 / v1.17 SITL streams on its onboard-mode API link and the picture
    # never reads (PX4 src/modules/mavlink/mavlink_main.cpp, configure_streams, case
    # MAVLINK_MODE_ONBOARD; counted in a tlog of `evade fly --start-px4 --tlog`, rates per
    # autopilot s): 168 of 219 frames and 15.9 of 17.7 kB of every autopilot second on a link
    "HIGHRES_IMU": 105,  # 50 Hz
    "ODOMETRY": 331,  # 30 Hz, 244 bytes each: half of the link's bytes
    "ESC_INFO": 290,  # 20 Hz
    "ESC_STATUS": 291,  # 20 Hz
    "SERVO_OUTPUT_RAW": 36,  # 10 Hz
    "WIND_COV": 231,  # 10 Hz
    "NAV_CONTROLLER_OUTPUT": 62,  # 7 Hz
    "POSITION_TARGET_LOCAL_NED": 85,  # 7 Hz
    "POSITION_TARGET_GLOBAL_INT": 87,  # 7 Hz
    "ORBIT_EXECUTION_STATUS": 360,  # 3 Hz
    "ESTIMATOR_STATUS": 230,  # 1 Hz
    "SCALED_PRESSURE": 29,  # 1 Hz
    "OPEN_DRONE_ID_LOCATION": 12901,  # 1 Hz
    "OPEN_DRONE_ID_SYSTEM": 12904,  # 1 Hz
    "VIBRATION": 241,  # 0.5 Hz
    # 10 Hz: PX4's own timesync requests (streams/TIMESYNC.hpp), each answered by MAVSDK, so
    # 10 frames up too; PX4's offset only converts the stamps of vision, mocap, odometry and
    # landing-target messages (mavlink_receiver.cpp sync_stamp), none of which evade sends.
    # MAVSDK's own requests are still answered (MavlinkReceiver → Timesync::handle_message)
    "TIMESYNC": 111,
}
"""Streams :meth:`VehicleLink.set_rates` turns off itself with SET_MESSAGE_INTERVAL −1."""
MSG_IDS_OFF = tuple(STREAMS_OFF.values())


class VehicleLink:
    """One autopilot reached through its own MAVSDK instance."""

    def __init__(self, settings: LinkSettings, origin: GeoOrigin) -> None:
        self.settings, self.origin = settings, origin
        self.picture = TelemetryPicture(origin, where=self.where)
        self.tel = self.picture.tel  # the newest of each stream (the picture's, shared)
        self.check = self.picture.check  # impossible states and reboots (GroundStation's limits)
        self._sdk: Any = None
        self._plugins: list[Any] = []
        self._subscriptions: list[tuple[Any, str, Any]] = []  # (native plugin, stream, handle)
        self._direct: Any = None  # MAVSDK MavlinkDirect, made when a raw command is needed
        self._closing = False
        self._inbox = TelemetryInbox(self._on_update)
        self.picture.on_woken = self._inbox.yield_now  # every sample judged, bursts or not
        self.failure: LinkError | None = None
        """The first failure of a telemetry handler or stream (see :meth:`raise_failure`)."""
        self.version: Version | None = None
        """The autopilot's release (AUTOPILOT_VERSION, read by :meth:`connect`), or None."""
        self.px4: Px4Line = px4_line(None)
        """What this PX4 line needs (:mod:`groundstation.px4_lines`), from :attr:`version`."""

    def where(self) -> str:
        s = self.settings
        return f"vehicle {s.name} (sysid {s.sysid}, {s.url}{' via the router' if s.via else ''})"

    @property
    def samples(self) -> int:
        """ATTITUDE messages received."""
        return self.picture.samples

    @property
    def reboots(self) -> int:
        """Times the autopilot clock was seen to restart (:meth:`StateCheck.clock`)."""
        return self.check.reboots

    # -- lifecycle ---------------------------------------------------------------------------

    async def connect(self) -> None:
        """Connect, check PX4 fixed-wing and the sysid, start telemetry tasks."""
        from mavsdk.asyncio import Autopilot, Vehicle
        from mavsdk.asyncio.plugins.action import ActionAsync
        from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync
        from mavsdk.asyncio.plugins.offboard import OffboardAsync
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        # before any telemetry flows: collect and freeze what the imports made (~150,000
        # objects), so no later full collection holds the GIL long enough to overflow
        # MAVSDK's callback queue (common/gc_pauses.py); a second link's call is cheap
        freeze_heap()
        s = self.settings
        self._sdk, system = await open_system(s, self.where())
        sysid = await system.get_system_id()
        if sysid != s.sysid:
            raise LinkError(f"{self.where()}: found sysid {sysid}, configured {s.sysid}")
        if await system.autopilot_type() != Autopilot.PX4:
            raise LinkError(f"{self.where()}: the autopilot is not PX4")
        if await system.vehicle_type() != Vehicle.FIXED_WING:
            raise LinkError(f"{self.where()}: the vehicle is not a fixed-wing")
        self.system = system
        self.telemetry = TelemetryAsync(system)
        self.action = ActionAsync(system)
        self.offboard = OffboardAsync(system)
        self.mission = MissionRawAsync(system)
        self._plugins = [self.offboard, self.mission, self.action, self.telemetry]
        self.version = await self._read_version()
        self.px4 = px4_line(self.version)
        for stream, handler in (
            ("attitude_euler", self.picture.on_attitude),
            ("position", self.picture.on_position),
            ("velocity_ned", self.picture.on_velocity),
            ("fixedwing_metrics", self.picture.on_airspeed),
            ("flight_mode", self.picture.on_mode),
            ("armed", self.picture.on_armed),
            ("in_air", self.picture.on_in_air),
        ):
            self._subscribe(stream, handler)

    async def _read_version(self) -> Version | None:
        """The autopilot's (major, minor, patch) from AUTOPILOT_VERSION (MAVSDK asks for it on
        discovery), waited for up to ``command_timeout`` wall s; None if it never came."""
        from mavsdk.asyncio.plugins.info import InfoAsync

        info = InfoAsync(self.system)
        self._plugins.append(info)
        deadline = time.monotonic() + self.settings.command_timeout
        while True:
            try:
                async with asyncio.timeout(max(0.1, deadline - time.monotonic())):
                    v = await info.get_version()
                return (v.flight_sw_major, v.flight_sw_minor, v.flight_sw_patch)
            except Exception:  # InfoError: not received yet; TimeoutError: the deadline
                if time.monotonic() >= deadline:
                    return None
                await asyncio.sleep(0.25)

    def _subscribe(self, stream: str, handler: Callable[[Any], None]) -> None:
        """``handler(data)`` on this event loop for every update of MAVSDK's ``stream``.

        Straight from the native plugin (``TelemetryAsync._plugin``, mavsdk 4.x's ctypes
        binding): MAVSDK's callback thread puts each update into the link's
        :class:`~groundstation.telemetry_inbox.TelemetryInbox`, which wakes the loop once per
        burst of updates, not once per update. The binding's own async generators put every
        update through an asyncio.Queue and a task switch as well, which at K = 100 (~4,000
        updates a wall second per vehicle) cost the ground station about as much CPU as the
        emulator.
        """
        native = getattr(self.telemetry, "_plugin", None)
        loop = asyncio.get_running_loop()
        self._inbox.bind(loop)
        if native is None:  # another binding: its async generator, in a task
            gen = getattr(self.telemetry, f"subscribe_{stream}")

            async def pump() -> None:
                async for data in gen():
                    handler(data)

            task = loop.create_task(pump(), name=f"{self.settings.name}-{stream}")
            task.add_done_callback(lambda t: self._on_stream_done(t, stream))
            self._subscriptions.append((None, stream, task))
            return

        inbox = self._inbox

        def callback(data: Any, _user_data: Any) -> None:
            inbox.put(stream, handler, data)

        handle = getattr(native, f"subscribe_{stream}")(callback)
        self._subscriptions.append((native, stream, handle))

    def _on_update(self, stream: str, handler: Callable[[Any], None], data: Any) -> None:
        """One telemetry update on the loop (:attr:`_inbox`): ``handler(data)``; a handler's
        exception is kept (:meth:`raise_failure`), never dropped."""
        if self._closing:
            return
        try:
            handler(data)
        except Exception as exc:
            self._fail(stream, exc)

    def _fail(self, stream: str, exc: BaseException | None) -> None:
        """Keep the first telemetry failure (:attr:`failure`), raised by :meth:`raise_failure`."""
        if self.failure is None:
            what = f"{type(exc).__name__}: {exc}" if exc is not None else "the stream ended"
            self.failure = LinkError(f"{self.where()}: telemetry {stream} failed: {what}")
            self.failure.__cause__ = exc

    def _on_stream_done(self, task: asyncio.Task[None], stream: str) -> None:
        """A fallback stream's task ended: unless :meth:`close` cancelled it, the link failed."""
        if task.cancelled() or self._closing:
            return
        self._fail(stream, task.exception())

    def raise_failure(self) -> None:
        """Raise the first failure of a telemetry handler or stream (a :class:`LinkError`)."""
        if self.failure is not None:
            raise self.failure

    async def set_rates(self, hz: float) -> None:
        """Telemetry rates of the streams the picture uses (Hz of autopilot time).

        ATTITUDE (the clock) and GLOBAL_POSITION_INT at ``hz``; VFR_HUD (airspeed, which
        changes slowly) at half of it. Every other stream MAVSDK does not need stays at PX4's
        default: the picture subscribes to nothing else.
        """
        t = self.telemetry
        for setter, rate in (
            (t.set_rate_attitude_euler, hz),
            (t.set_rate_position, hz),
            (t.set_rate_fixedwing_metrics, hz / 2),
        ):
            await self._retry(f"set telemetry rate {rate:g} Hz", functools.partial(setter, rate))
        # PX4's onboard-mode defaults send ~300 messages/s of streams the picture does not use
        # (ATTITUDE_QUATERNION 50 Hz, LOCAL_POSITION_NED 30 Hz, ...): stop them on this link
        # (SET_MESSAGE_INTERVAL −1); at high speed factors they only cost both ends time.
        # EXTENDED_SYS_STATE (in_air, wanted only around takeoff) from 5 Hz to 1 Hz: each one
        # is a Python callback, 500 a wall second at K = 100.
        for setter, rate in (
            (t.set_rate_attitude_quaternion, -1.0),
            (t.set_rate_position_velocity_ned, -1.0),
            (t.set_rate_altitude, -1.0),
            (t.set_rate_in_air, 1.0),
        ):
            with contextlib.suppress(Exception):  # best effort: not every autopilot has all
                async with asyncio.timeout(self.settings.command_timeout):
                    await setter(rate)
        # Stopped with SET_MESSAGE_INTERVAL −1 of our own (best effort: an autopilot that
        # refuses, or has no such stream — the emulator streams only what the picture and
        # MAVSDK use — keeps sending what it sends, nothing else changes): STREAMS_OFF, none
        # read by the picture. ATTITUDE_TARGET and GPS_RAW_INT were 20 of ~58 frames per
        # autopilot s on the emulated link; real PX4's onboard mode adds 12 streams more.
        for msg_id in MSG_IDS_OFF:
            with contextlib.suppress(Exception):
                async with asyncio.timeout(self.settings.command_timeout):
                    await self._command_long(MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, -1.0)

    async def close(self) -> None:
        """Stop telemetry, destroy plugins, then the Mavsdk object."""
        self._closing = True
        tasks = []
        for native, stream, handle in self._subscriptions:
            if native is None:
                handle.cancel()
                tasks.append(handle)
            else:
                with contextlib.suppress(Exception):  # idempotent in the binding
                    getattr(native, f"unsubscribe_{stream}")(handle)
        self._subscriptions = []
        await asyncio.gather(*tasks, return_exceptions=True)
        self.picture.cancel_waiters()
        for p in self._plugins:
            p.destroy()
        self._plugins = []
        self._direct = None
        if self._sdk is not None:
            self._sdk.destroy()
            self._sdk = None

    # -- telemetry ---------------------------------------------------------------------------

    async def sample_after(self, t: float | None) -> float:
        """Wait for the next ATTITUDE newer than autopilot time ``t`` (None: any); its time."""
        await self.picture.wait_for(
            lambda: self.tel.time is not None and (t is None or self.tel.time > t)
        )
        newest = self.tel.time
        assert newest is not None  # what the wait waited for
        return newest

    async def wait_samples(self, n: int, timeout: float) -> None:
        """Until ``n`` more ATTITUDE messages arrived (wall ``timeout`` s)."""
        target = self.samples + n
        try:
            async with asyncio.timeout(timeout):
                await self.picture.wait_for(lambda: self.samples >= target)
        except TimeoutError:
            raise LinkError(f"{self.where()}: no telemetry within {timeout:g} s") from None

    async def wait_telemetry(self, timeout: float) -> None:
        """Until the picture is complete (wall ``timeout`` s)."""
        try:
            async with asyncio.timeout(timeout):
                while not self.tel.complete:
                    await self.sample_after(self.tel.time)
        except TimeoutError:
            raise LinkError(f"{self.where()}: no telemetry within {timeout:g} s") from None

    def state(self) -> VehicleState:
        """The vehicle in the agent's frame (:meth:`TelemetryPicture.state`)."""
        return self.picture.state()

    def silent_for(self) -> float:
        """Wall seconds since the last telemetry message."""
        return self.picture.silent_for()

    # -- commands ----------------------------------------------------------------------------

    async def _retry(self, what: str, call: Callable[[], Awaitable[T]]) -> T:
        return await retry_call(self.settings, self.where(), what, call)

    async def prepare_takeoff(self) -> None:
        """Before a takeoff from the ground, disarmed: what this PX4 line needs
        (:attr:`px4`, :mod:`groundstation.px4_lines`); nothing on v1.16.

        With ``tecs_reset_s`` > 0 (v1.17): MANUAL (DO_SET_MODE, PX4 custom main mode 1) for
        that long in autopilot time, then AUTO.LOITER, so PX4's TECS re-initializes its
        altitude reference at the AMSL altitude. Every wait is bounded in wall time
        (``command_timeout`` per mode change; the dwell at most ``tecs_reset_s`` wall s more
        than it takes at K = 1). LinkError if a mode is refused or not reached.
        """
        dwell = self.px4.tecs_reset_s
        if dwell <= 0 or self.tel.armed or self.tel.in_air:
            return
        try:
            await self._retry("MANUAL (TECS reset before takeoff)", self._set_manual)
        except LinkError as exc:  # e.g. a Pixhawk refusing MANUAL without stick input
            raise LinkError(
                f"{exc}. {self.px4.name} needs it before a takeoff soon after boot "
                "(groundstation/px4_lines.py): give PX4 a manual control source, or wait "
                "home AMSL / FW_T_CLMB_R_SP s after the home is set and take off by hand"
            ) from None
        await self._until_mode("MANUAL", self.settings.command_timeout)
        t0 = await self.sample_after(None)
        try:
            async with asyncio.timeout(self.settings.command_timeout + dwell):
                await self.picture.wait_for(lambda: (self.tel.time or t0) - t0 >= dwell)
        except TimeoutError:
            raise LinkError(
                f"{self.where()}: no {dwell:g} s of autopilot time in MANUAL within "
                f"{self.settings.command_timeout + dwell:g} s"
            ) from None
        await self.hold()
        await self._until_mode("HOLD", self.settings.command_timeout)

    async def _set_manual(self) -> None:
        """DO_SET_MODE MANUAL (base mode CUSTOM_MODE_ENABLED, PX4 main mode 1, sub 0,
        ``commander/px4_custom_mode.h``) through MAVSDK's MavlinkDirect; raises unless
        ACCEPTED."""
        result = await self._command_long(MAV_CMD_DO_SET_MODE, 1.0, 1.0)
        if result != 0:
            raise LinkError(f"DO_SET_MODE MANUAL: MAV_RESULT {result}")

    async def _command_long(self, command: int, *params: float) -> int | None:
        """COMMAND_LONG ``command`` (param1, param2, ... as given, the rest 0) to the autopilot
        through MAVSDK's MavlinkDirect (made on first use); the ACK's MAV_RESULT."""
        import json

        from mavsdk.asyncio.plugins.mavlink_direct import MavlinkDirectAsync
        from mavsdk.plugins.mavlink_direct import MavlinkMessage

        if self._direct is None:
            self._direct = MavlinkDirectAsync(self.system)
            self._plugins.insert(0, self._direct)
        sysid = self.settings.sysid
        values = [*params, *(0.0,) * (7 - len(params))]
        fields: dict[str, float | int] = {
            "target_system": sysid, "target_component": 1, "command": command, "confirmation": 0
        }  # fmt: skip
        fields.update({f"param{i + 1}": float(v) for i, v in enumerate(values)})
        cmd = MavlinkMessage("COMMAND_LONG", 0, 0, sysid, 1, json.dumps(fields))
        ack = await self._direct.send_command(cmd)
        return json.loads(ack.fields_json or "{}").get("result")

    async def _until_mode(self, mode: str, timeout: float) -> None:
        """Until MAVSDK reports flight mode ``mode`` (wall ``timeout`` s), else LinkError."""
        try:
            async with asyncio.timeout(timeout):
                await self.picture.wait_for(lambda: self.tel.mode == mode)
        except TimeoutError:
            raise LinkError(
                f"{self.where()}: not in {mode} within {timeout:g} s (in {self.tel.mode})"
            ) from None

    async def arm(self) -> None:
        """Arm (retried)."""
        await self._retry("arm", self.action.arm)

    async def takeoff(self) -> None:
        """AUTO.TAKEOFF (retried)."""
        await self._retry("takeoff", self.action.takeoff)

    async def hold(self) -> None:
        """AUTO.LOITER around the current position (retried)."""
        await self._retry("hold (AUTO.LOITER)", self.action.hold)

    async def upload_loiter(self, x: float, y: float, height: float, radius: float) -> None:
        """A one-item mission: NAV_LOITER_UNLIM at local (x, y, height) m, radius m (cw)."""
        from mavsdk.plugins.mission_raw import MissionItem

        lat, lon, alt = self.origin.to_global(x, y, height)
        item = MissionItem(0, 0, 17, 1, 1, 0.0, 0.0, float(radius), float("nan"),
                           round(lat * 1e7), round(lon * 1e7), float(alt), 0)  # fmt: skip
        # frame 0 = MAV_FRAME_GLOBAL (altitude AMSL, independent of where home is),
        # command 17 = MAV_CMD_NAV_LOITER_UNLIM, param3 = radius (positive: clockwise)
        await self._retry("mission upload", lambda: self.mission.upload_mission([item]))

    async def start_mission(self) -> None:
        """AUTO.MISSION from the current item (retried)."""
        await self._retry("start mission (AUTO.MISSION)", self.mission.start_mission)

    async def set_attitude(self, sp: AttitudeSetpoint) -> None:
        """Send one offboard attitude setpoint (MAVSDK keeps repeating it at 20 Hz wall).

        Called on the native plugin directly when there is one (mavsdk 4.x: it queues one
        SET_ATTITUDE_TARGET and returns at once): the binding's async call goes through a
        thread of the default executor each time, 1,000 thread hand-offs a wall second at
        K = 100. That path (other bindings) is bounded: a call that does not return within
        ``command_timeout`` wall s is a LinkError.
        """
        from mavsdk.plugins.offboard import Attitude

        att = Attitude(sp.roll, sp.pitch, sp.yaw, sp.thrust)
        native = getattr(self.offboard, "_plugin", None)
        if native is not None:
            native.set_attitude(att)
            return
        try:
            async with asyncio.timeout(self.settings.command_timeout):
                await self.offboard.set_attitude(att)
        except TimeoutError:
            raise LinkError(
                f"{self.where()}: set_attitude did not return within "
                f"{self.settings.command_timeout:g} s"
            ) from None

    async def start_offboard(self) -> None:
        """Switch to OFFBOARD (the setpoint stream must already run > 1 s at > 2 Hz)."""
        await self._retry("start offboard", self.offboard.start)

    async def stop_offboard(self) -> None:
        """Stop the offboard stream (MAVSDK commands AUTO.LOITER as it stops)."""
        await self._retry("stop offboard", self.offboard.stop)

    # -- field preparation ---------------------------------------------------------------------

    async def download_mission(self) -> list[Any]:
        """The mission the vehicle holds, as raw mission items (retried)."""
        return list(await self._retry("mission download", self.mission.download_mission))
