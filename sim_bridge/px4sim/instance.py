"""One JSBSim vehicle as PX4's simulator, serving one PX4 connection at a time.

Per session (one PX4 connection) instance i: resets ``aerosonde_mini`` at its start condition,
then per step of ``dt = 1 / rate_hz`` (250 Hz default: PX4 sets ``IMU_INTEG_RATE 250``, "Simulator
IMU data provided at 250 Hz", in ``init.d-posix/rcS``/``px4-rc.simulator``):

1. sends HIL_SENSOR (every step; mag / baro / airspeed on their rates), HIL_GPS (10 Hz),
   HIL_STATE_QUATERNION (SITL: 50 Hz, or the interval PX4 asks for with
   MAV_CMD_SET_MESSAGE_INTERVAL — ``SimulatorMavlink::request_hil_state_quaternion`` asks for
   5 ms and only logs it as ground truth; HITL: only when asked, because PX4's
   ``MavlinkReceiver::handle_message_hil_state_quaternion`` publishes it as the vehicle's
   attitude, position, airspeed and a second IMU, overriding EKF2), and at 1 Hz of simulation
   time HEARTBEAT (MAV_TYPE_GENERIC, from component 200) and SYSTEM_TIME (UTC epoch + simulation
   time, ``time_boot_ms`` = simulation time). PX4 SITL ignores both
   (``SimulatorMavlink::handle_message`` has no case for them); in HITL SYSTEM_TIME sets the
   board's clock if it has none (``MavlinkReceiver::handle_message_system_time``);
2. reads PX4's messages until the lockstep rule and the pacing let it step (:mod:`.lockstep`);
3. steps the model ``dt`` with the mapped actuator command (:mod:`.actuators`). Before that, by
   ``prearm``: ``"launcher"`` (default) — the aircraft stands at rest on a catapult rail until
   PX4, armed in Takeoff mode, runs the motor up; then the catapult fires and PX4 flies the
   climb-out (:mod:`.launcher`; a bench flight's start, so PX4's preflight checks see a vehicle
   at rest); ``"hold"`` — already flying, held in trimmed level flight at the start course,
   height and airspeed by the model's own PX4-like loops until PX4 arms (as on a tow);
   ``"free"`` — already flying on PX4's (zero) disarmed outputs.

A FlightEnvelopeError (PX4 lost the aircraft) respawns it at the start condition and is logged;
simulation time runs on. Every session's counters are in :class:`InstanceStats`.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.cpu_pinning import pin_this_thread
from sim_bridge.autopilot import ActuatorCommand
from sim_bridge.dynamics import Envelope, FlightEnvelopeError, JSBSimVehicle
from sim_bridge.navigation import HoldController
from sim_bridge.px4sim.actuators import ARMED_FLAG, LOCKSTEP_FLAG
from sim_bridge.px4sim.config import Px4SimConfig
from sim_bridge.px4sim.frames import ActuatorReader
from sim_bridge.px4sim.gps import GpsModel
from sim_bridge.px4sim.hil_link import StreamLink, TcpListener
from sim_bridge.px4sim.launcher import LaunchPhase, RailState
from sim_bridge.px4sim.lockstep import Lockstep, Pacer
from sim_bridge.px4sim.sensors import SensorModel
from sim_bridge.px4sim.step_frames import StepFrames
from sim_bridge.px4sim.world_clock import WorldClock

log = logging.getLogger("sim_bridge.px4sim")

SIM_SYSID, SIM_COMPID = 1, 200
"""Source ids of the simulator's messages (as PX4's Gazebo and JSBSim bridges use)."""

LOOSE_ENVELOPE = Envelope(
    min_airspeed_mps=2.0,
    max_airspeed_mps=60.0,
    max_abs_roll_deg=180.0,
    max_abs_pitch_deg=89.0,
    max_abs_alpha_deg=45.0,
    max_height_change_m=3000.0,
)
"""PX4 flies the model anywhere it likes; only a numerically broken state respawns it."""


@dataclass
class InstanceStats:
    """Counters of the current (or last) session of one instance."""

    sessions: int = 0
    steps: int = 0
    actuator_messages: int = 0
    lockstep_stalls: int = 0
    respawns: int = 0
    launches: int = 0
    ground_contacts: int = 0
    armed: bool = False
    connected: bool = False


class Px4SimInstance:
    """One vehicle serving one PX4 at a time.

    Args:
        config: the shared settings.
        index: instance number i.
        listener: the TCP listener (SITL) — or ``serial_link`` for HITL.
        world: the world clock shared with the other instances (:mod:`.world_clock`); None
            steps this instance on its own.
    """

    def __init__(
        self,
        config: Px4SimConfig,
        index: int,
        *,
        listener: TcpListener | None = None,
        serial_link: StreamLink | None = None,
        world: WorldClock | None = None,
    ) -> None:
        self.cfg = config
        self.world = world
        self.index = index
        self.listener = listener
        self.serial_link = serial_link
        self.dt = 1.0 / config.rate_hz
        self.stats = InstanceStats()
        self.vehicle = JSBSimVehicle(
            origin_lat_deg=config.origin.lat,
            origin_lon_deg=config.origin.lon,
            origin_alt_m=config.origin.alt,
            fdm_rate_hz=config.rate_hz,
            weather=config.weather_of(index),
            envelope=LOOSE_ENVELOPE,
        )
        seq = np.random.SeedSequence([config.seed, index]).spawn(3)
        self._rng_model, rng_sensors, rng_gps = (np.random.default_rng(s) for s in seq)
        self.sensors = SensorModel(
            field=config.mag_field, noise=config.sensor_noise, rng=rng_sensors
        )
        self.gps = GpsModel(
            noise=config.gps_noise, rng=rng_gps, utc_epoch_usec=int(time.time() * 1e6)
        )
        self._frames = StepFrames(config, self.sensors, self.gps, SIM_SYSID, SIM_COMPID)
        self._parser = ActuatorReader()
        self.step_index = 0
        self.lockstep = Lockstep()
        self._hold = HoldController()
        self._hold_target = (config.start_speed, config.start_heading, config.start_height)
        self._controls: list[float] = [0.0] * 16
        # HITL: HIL_STATE_QUATERNION would override PX4's estimate (see the module docstring).
        self._state_every = 0 if config.serial is not None else config.every(config.state_hz)
        self._armed_last = False
        self.phase = LaunchPhase.FLYING
        self._rail: RailState | None = None
        self._wrecked = False
        self._released_us = 0  # simulation time of the last catapult release, µs

    # -- session ------------------------------------------------------------------------------
    @property
    def time_usec(self) -> int:
        """Simulation time of the current step, µs."""
        return int(round(self.step_index * self.dt * 1e6))

    def run(self, stop: threading.Event) -> None:
        """Serve PX4 sessions until ``stop`` is set (on the core of its PX4 with
        ``pin_cores``: :mod:`common.cpu_pinning`)."""
        if self.cfg.pin_cores:
            pin_this_thread(self.index)
        while not stop.is_set():
            link = self.serial_link
            if link is None:
                assert self.listener is not None
                link = self.listener.accept(0.2)
                if link is None:
                    continue
            log.info("instance %d: %s connected", self.index, link.name)
            try:
                self._session(link, stop)
            except ConnectionError as exc:
                log.info("instance %d: %s", self.index, exc)
            finally:
                self.stats.connected = False
                if self.serial_link is None:
                    link.close()
            if self.serial_link is not None:
                return

    @property
    def home(self) -> tuple[float, float]:
        """Where instance i starts: (x m North, y m East) of the origin."""
        return 0.0, self.index * self.cfg.homes_spacing_m

    def _reset(self) -> None:
        c = self.cfg
        x, y = self.home
        self._wrecked = False
        if c.prearm == "launcher":
            self._to_rail()
            return
        self.vehicle.reset(
            x=x,
            y=y,
            height=c.start_height,
            speed=c.start_speed,
            heading=c.start_heading,
            rng=self._rng_model,
        )
        self.phase = LaunchPhase.FLYING
        self._hold.reset()
        self._hold_target = (c.start_speed, c.start_heading, c.start_height)

    def _to_rail(self, at: tuple[float, float, float] | None = None) -> None:
        """At rest on the catapult rail at home (the model reset there at the release speed);
        ``at`` = (x m North, y m East, heading deg): at rest there instead (a wreck where it hit
        the ground, :meth:`_check_ground`)."""
        c = self.cfg
        x, y, heading = at if at is not None else (*self.home, c.start_heading)
        lc = c.launcher
        self.vehicle.reset(
            x=x,
            y=y,
            height=lc.height_m,
            speed=lc.speed_mps,
            heading=heading,
            rng=self._rng_model,
        )
        self._rail = RailState(self.vehicle, lc, heading)
        self.phase = LaunchPhase.REST

    def _release(self) -> None:
        """End of the stroke: JSBSim flies from the rail's end at the release speed."""
        c, (x, y) = self.cfg, self.home
        lc, psi = c.launcher, math.radians(c.start_heading)
        d = lc.stroke_m
        self.vehicle.reset(
            x=x + d * math.cos(psi),
            y=y + d * math.sin(psi),
            height=lc.height_m,
            speed=lc.speed_mps,
            heading=c.start_heading,
            rng=self._rng_model,
        )
        self._rail = None
        self.phase = LaunchPhase.FLYING
        self._released_us = self.time_usec
        self.stats.launches += 1
        log.info(
            "instance %d: catapult release at %.1f m/s, t = %.3f s",
            self.index,
            lc.speed_mps,
            self.time_usec / 1e6,
        )

    @property
    def sensed(self):
        """What the sensors see: the vehicle on the rail, or the flying JSBSim model."""
        return self._rail if self._rail is not None else self.vehicle

    def _session(self, link: StreamLink, stop: threading.Event) -> None:
        cfg = self.cfg
        self._reset()
        self.step_index = 0
        self._controls = [0.0] * 16
        self._armed_last = False
        self.lockstep = Lockstep(enabled=cfg.serial is None, timeout_s=cfg.lockstep_timeout_s)
        self._parser = ActuatorReader()  # a new connection starts a new byte stream
        self.stats = InstanceStats(
            sessions=self.stats.sessions + 1,
            connected=True,
            respawns=self.stats.respawns,
            launches=self.stats.launches,
            ground_contacts=self.stats.ground_contacts,
        )
        pacer = Pacer(cfg.speed_factor, self.dt, slack_s=cfg.pace_slack_s)
        pacer.start(0)
        if self.world is not None:
            self.world.join(self.index)
        try:
            while not stop.is_set():
                self._emit(link)
                self._wait(link, pacer, stop)
                if self.world is not None and not self.world.wait_turn(self.index, stop):
                    self._world_stall()
                self._step()
                if self.world is not None:
                    self.world.stepped(self.index)
        finally:
            if self.world is not None:
                self.world.leave(self.index)

    def _wait(self, link: StreamLink, pacer: Pacer, stop: threading.Event) -> None:
        """Read PX4 until lockstep allows step n+1 and it is due (or the lockstep timeout)."""
        ls = self.lockstep
        nxt = self.step_index + 1
        deadline = time.monotonic() + ls.timeout_s
        while not stop.is_set():
            if ls.may_step():
                delay = pacer.delay(nxt)
                if delay <= 0.0:
                    break
                self._receive(link.recv(delay))
                continue
            remaining = deadline - time.monotonic()
            if remaining <= 0.0:
                self.stats.lockstep_stalls = ls.count_stall()
                if ls.stalls == 1 or ls.stalls % 10 == 0:
                    log.warning(
                        "instance %d: no HIL_ACTUATOR_CONTROLS for %.2f s at t = %.3f s "
                        "(%d stalls); stepping on",
                        self.index,
                        ls.timeout_s,
                        self.time_usec / 1e6,
                        ls.stalls,
                    )
                break
            self._receive(link.recv(min(remaining, 0.2)))
        if not ls.engaged:  # before PX4's first answer (and in HITL) read what is there
            self._receive(link.recv(0.0))
        ls.stepped()

    def _world_stall(self) -> None:
        """The slowest instance did not step within the timeout: step on, and say so."""
        assert self.world is not None
        n = self.world.stalls
        if n == 1 or n % 10 == 0:
            log.warning(
                "instance %d: the slowest instance has not stepped for %.2f s at t = %.3f s "
                "(%d world stalls); stepping on",
                self.index,
                self.world.timeout_s,
                self.time_usec / 1e6,
                n,
            )

    def _receive(self, data: bytes) -> None:
        """Handle PX4's bytes: HIL_ACTUATOR_CONTROLS and SET_MESSAGE_INTERVAL of
        HIL_STATE_QUATERNION. Nothing a frame carries can raise here: a frame that does not
        parse is dropped, a non-finite interval is ignored (as PX4's ``set_message_interval``
        ignores what it cannot use), an absurd one is capped."""
        if not data:
            return
        try:
            msgs = self._parser.parse(data)
        except Exception as exc:  # robust mode returns BAD_DATA instead; anything else: resync
            log.debug("instance %d: bad frame: %s", self.index, exc)
            self._parser = ActuatorReader()
            return
        for msg in msgs:
            kind = msg.get_type()
            if kind == "HIL_ACTUATOR_CONTROLS":
                self._controls = list(msg.controls)  # NaN/inf: the actuator map clamps them
                self.stats.armed = bool(msg.mode & ARMED_FLAG)
                hitl = self.cfg.serial is not None  # HITL: ``flags`` is a motor-channel bitfield
                self.lockstep.on_actuators(None if hitl else bool(msg.flags & LOCKSTEP_FLAG))
                self.stats.actuator_messages = self.lockstep.received
            elif kind == "COMMAND_LONG" and self._is_state_interval(msg):
                us = float(msg.param2)  # -1 off, 0 default, else the interval in microseconds
                if not math.isfinite(us):
                    log.warning(
                        "instance %d: SET_MESSAGE_INTERVAL with a non-finite interval (%r) ignored",
                        self.index,
                        us,
                    )
                elif us < 0:
                    self._state_every = 0
                elif us > 0:
                    steps = min(us * 1e-6, 3600.0) / self.dt  # at most one an hour
                    self._state_every = max(1, round(steps))

    @staticmethod
    def _is_state_interval(msg) -> bool:
        """True for SET_MESSAGE_INTERVAL of HIL_STATE_QUATERNION (message id in param1 as PX4
        reads it, ``(int)(param1 + 0.5f)``; a non-finite param1 is no message id)."""
        if msg.command != mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return False
        p1 = float(msg.param1)
        return math.isfinite(p1) and int(p1 + 0.5) == mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION

    # -- messages -----------------------------------------------------------------------------
    def _emit(self, link: StreamLink) -> None:
        """Step n's frames to PX4 in one send (:mod:`.step_frames`)."""
        v = self.sensed
        link.send(self._frames.step(v, self.step_index, self.time_usec, self._state_every))

    # -- physics ------------------------------------------------------------------------------
    def command(self) -> ActuatorCommand:
        """The model command of PX4's latest outputs."""
        return self.cfg.actuator_map.command(self._controls)

    def _step(self) -> None:
        v = self.vehicle
        try:
            if self.phase is LaunchPhase.REST:
                throttle = self.command().throttle
                if (
                    self.stats.armed
                    and not self._wrecked
                    and throttle >= self.cfg.launcher.trigger_throttle
                ):
                    self.phase = LaunchPhase.STROKE
                    log.info(
                        "instance %d: catapult fired (PX4 armed, throttle %.2f), t = %.3f s",
                        self.index,
                        throttle,
                        self.time_usec / 1e6,
                    )
            elif self.phase is LaunchPhase.STROKE:
                assert self._rail is not None
                self._rail.advance(self.dt)
                if self._rail.t >= self.cfg.launcher.stroke_s:
                    self._release()
            elif self.stats.armed or self.cfg.prearm != "hold":
                v.run_actuators(self.command(), self.dt)
            else:
                speed, heading, height = self._hold_target
                sp = self._hold.update(
                    v.state(), speed=speed, heading=heading, height=height, dt=self.dt
                )
                v.step(sp, self.dt)
            if self.cfg.prearm == "launcher" and self.phase is LaunchPhase.FLYING:
                self._check_ground()
        except FlightEnvelopeError as exc:
            self.stats.respawns += 1
            log.warning("instance %d: %s — respawning at the start condition", self.index, exc)
            self._reset()
        self._track_arming()
        self.step_index += 1
        self.stats.steps = self.step_index

    def _check_ground(self) -> None:
        """Below the ground (the origin's altitude): a ground contact. Within
        ``launcher.retry_within_s`` of the release it is a failed launch: back on the rail, and
        the catapult fires again at PX4's takeoff throttle (the crew's retry). Later, with PX4
        still armed, the aircraft lies at rest where it hit, and the catapult stays locked until
        PX4 disarms (then the crew carries it
        back to the launcher, :meth:`_track_arming`): an aircraft PX4 still flies armed, in
        offboard or a mission, is never launched again behind its back — a launch would put it
        back at home at the release speed, a position jump the ground station sees as
        impossible, and PX4 would fly it into the ground again (seen on the PX4 ladder rung:
        three contacts in 7 s of an armed, offboard PX4)."""
        s = self.vehicle.state()
        if s.height < 0.0:
            self.stats.ground_contacts += 1
            flown_s = (self.time_usec - self._released_us) / 1e6
            crashed = self.stats.armed and flown_s >= self.cfg.launcher.retry_within_s
            log.warning(
                "instance %d: ground contact at (%.0f, %.0f) m, %.1f m/s, t = %.3f s (PX4 %s) — %s",
                self.index,
                s.x,
                s.y,
                s.speed,
                self.time_usec / 1e6,
                "armed" if self.stats.armed else "disarmed",
                "at rest where it hit; the launcher waits for PX4 to disarm"
                if crashed
                else "back on the launcher, at rest"
                + (
                    f" (a failed launch, {flown_s:.1f} s after the release)"
                    if self.stats.armed
                    else ""
                ),
            )
            if crashed:
                self._wrecked = True
                self._to_rail(at=(s.x, s.y, s.heading))
            else:
                self._to_rail()

    def _track_arming(self) -> None:
        armed = self.stats.armed
        if self._armed_last and not armed and self.cfg.prearm == "hold":
            # disarmed in flight: hold where it is now
            s = self.vehicle.state()
            self._hold.reset()
            self._hold_target = (max(s.speed, 12.0), s.heading, s.height)
        if self._armed_last and not armed and self._wrecked:
            self._wrecked = False
            self._to_rail()
            log.info(
                "instance %d: PX4 disarmed after a ground contact: back on the launcher, at rest",
                self.index,
            )
        if armed != self._armed_last:
            log.info(
                "instance %d: PX4 %s at t = %.3f s",
                self.index,
                "armed" if armed else "disarmed",
                self.time_usec / 1e6,
            )
        self._armed_last = armed
