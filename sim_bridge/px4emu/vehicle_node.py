"""One emulated PX4 fixed-wing: two MAVLink links, the mode logic and the physics loop.

Tasks (all on one asyncio loop, none blocking): one receiver per link; the physics loop (fixed
steps of simulation time paced by :class:`~sim_bridge.px4emu.clock.SimClock`, streams emitted on
simulation time); a 20 Hz wall-clock loop for HEARTBEAT (1 Hz, and at once on every arm or mode
change) and the offboard-loss check; the log task, which sends what the links' log handlers
(:mod:`.log_handler`) have to send. With ``VehicleConfig.log_dir`` each arming is logged to a
ULog (:mod:`.flight_log`) from the physics loop. Mission retries (250 ms) and MISSION_CURRENT (1
Hz) run in the physics loop on simulation time, as PX4 SITL's on its (lockstep) clock.

Ground handling: a disarmed vehicle sits at home (landed). Arming in AUTO.TAKEOFF, AUTO.MISSION
or OFFBOARD launches it (see :mod:`.flight`). ``VehicleConfig.airborne`` instead starts it armed
and loitering, as the harness wants between episodes.

What arrives is routed by :mod:`.receiver`; commands are executed by :mod:`.commands`, which
calls the ``try_*`` methods here; what each mode flies is :mod:`.flight`.

Supervision: every task runs under :meth:`EmulatedVehicle._supervise`. A task that ends with an
exception (or ends at all: they are endless loops) is a vehicle failure: its traceback is logged,
STATUSTEXT "Emulator failure: <task>: <error>" with severity CRITICAL goes out on every link
(PX4 reports critical failures with ``mavlink_log_critical``, MAV_SEVERITY_CRITICAL), every other
task of the vehicle is cancelled (no frozen vehicle that keeps sending heartbeats) and
:attr:`EmulatedVehicle.failed` is set; :func:`~sim_bridge.px4emu.emulator.serve` then ends the
process with a non-zero exit status. A physics step whose model state is not finite is a crash
(as a JSBSim envelope error): STATUSTEXT EMERGENCY and the vehicle disarms.
"""

from __future__ import annotations

import asyncio
import logging
import math
import os
import struct
import time

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode, base_mode
from common.types import VehicleState
from sim_bridge.px4emu import geofence, receiver, telemetry
from sim_bridge.px4emu.clock import SimClock, speed_factor_from_env
from sim_bridge.px4emu.flight import LAUNCH_HEIGHT_M, FlightController
from sim_bridge.px4emu.flight_log import FlightLogger
from sim_bridge.px4emu.log_handler import LogHandler
from sim_bridge.px4emu.mission import MissionManager, feasibility
from sim_bridge.px4emu.offboard import OffboardMonitor
from sim_bridge.px4emu.params import ParamStore
from sim_bridge.px4emu.signing import LinkSigning
from sim_bridge.px4emu.state_log import StateLog
from sim_bridge.px4emu.udp_link import MavlinkLink
from sim_bridge.px4emu.vehicle_config import VehicleConfig, make_model

log = logging.getLogger(__name__)
R = mavlink
COMPID = R.MAV_COMP_ID_AUTOPILOT1
MAX_CATCHUP_STEPS = 10
"""Physics steps run back to back before the event loop gets to receive and send again: when
the emulator is late it catches up in chunks this long (0.1 s simulated at dt = 0.01), so
setpoints and commands are handled between chunks. (200 here once froze the receiver for 2 s of
simulated time at K = 25: the setpoint stream looked broken and OFFBOARD was refused.)"""
MAX_LAG_WALL_S = 0.5
"""Wall seconds behind schedule after which the schedule is rebased (as the PX4-simulator
mode's Pacer does): a machine that cannot keep K runs slower instead of racing later."""
_LAUNCH_MODES = {FlightMode.AUTO_TAKEOFF, FlightMode.AUTO_MISSION, FlightMode.OFFBOARD}
_STATUSTEXT_MAX = 127
"""Longest STATUSTEXT text, bytes (PX4's mavlink_log_s.text is char[127])."""
LOG_PUMP_S = 0.01
"""Wall seconds between bursts of a log transfer (:meth:`.log_handler.LogHandler.pump`)."""


def rcs_speed_factor_params() -> dict[str, float]:
    """What PX4 v1.16's ``ROMFS/px4fmu_common/init.d-posix/rcS`` sets on every boot when
    ``PX4_SIM_SPEED_FACTOR`` = K is in the environment: COM_OF_LOSS_T = K × 1.0 s (of the link
    loss timeouts it rescales, the only one the emulator has)."""
    if os.environ.get("PX4_SIM_SPEED_FACTOR") is None:
        return {}
    return {"COM_OF_LOSS_T": min(60.0, speed_factor_from_env() * 1.0)}


class EmulatedVehicle:
    """One emulated PX4 fixed-wing (see module docstring). Use :meth:`start` / :meth:`stop`."""

    def __init__(self, cfg: VehicleConfig) -> None:
        self.cfg = cfg
        self.sysid = cfg.sysid
        self.geo = cfg.origin
        self.params = ParamStore(**{"MAV_SYS_ID": cfg.sysid, **rcs_speed_factor_params(),
                                    **cfg.params})  # fmt: skip
        h = (cfg.bind_host, cfg.remote_host)
        mode = lambda: int(self.params["MAV_SIGN_CFG"])  # noqa: E731 (read per frame, as PX4)
        # link ids as PX4 SITL's instances: GCS link first (instance 0), offboard API second
        self.links = {
            "api": MavlinkLink("api", sysid=self.sysid, compid=COMPID,
                               bind=(h[0], cfg.api_bind_port), remote=(h[1], cfg.api_port),
                               signing=LinkSigning(cfg.signing_key, 1, mode)),
            "gcs": MavlinkLink("gcs", sysid=self.sysid, compid=COMPID,
                               bind=(h[0], cfg.gcs_bind_port), remote=(h[1], cfg.gcs_port),
                               signing=LinkSigning(cfg.signing_key, 0, mode)),
        }  # fmt: skip
        self.streams = {
            "api": telemetry.StreamScheduler(onboard=True),
            "gcs": telemetry.StreamScheduler(onboard=False, default_scale=cfg.gcs_stream_scale()),
        }
        self.clock = SimClock(cfg.speed_factor, cfg.dt)
        self.mission = MissionManager(self.sysid, on_mission_changed=self._mission_changed)
        self.offboard = OffboardMonitor()
        self.model, trim = make_model(cfg)
        self.home = (cfg.home[0], cfg.home[1], 0.0)
        self.flight = FlightController(
            self.params, self.mission, self.geo.to_local, self.home, trim,
            on_reached=self._item_reached, on_mode=self._mode_changed_by_flight,
        )  # fmt: skip
        self.armed = False
        self.launched = False
        self.crashes = 0
        self.terminated = False  # GF_ACTION 4: flight termination until restart
        self.fence = geofence.FenceMonitor(self.geo, (self.home[0], self.home[1]))
        self._rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, cfg.instance]))
        self._state = VehicleState(*self.home, 0.0, cfg.home_heading % 360.0, 0.0)
        self._prev_heading = self._state.heading
        self._yawspeed = 0.0
        self._model_time = math.nan  # the model's own time at the last heading sample, s
        self._ticks = 0  # physics steps since the model last advanced
        self._tasks: list[asyncio.Task] = []
        self.failed = asyncio.Event()
        """Set when a task of this vehicle failed (see the module docstring)."""
        self.failure: str | None = None
        """What failed: "<task>: <exception>" (None while healthy)."""
        self._mc_sim = 0.0
        self._mission_checked = (0, True)
        """(mission_id, valid) of the last feasibility check (PX4's mission_result.valid)."""
        self.state_log = StateLog.from_env(self.sysid)  # ground truth, EVADE_EMU_STATE_LOG
        self.flight.enter(FlightMode.AUTO_LOITER, None)
        self.flight_log = (
            FlightLogger(cfg.log_dir, sysid=self.sysid, origin=self.geo, params=self.params,
                         dynamics=cfg.dynamics)
            if cfg.log_dir is not None else None
        )  # fmt: skip
        """The ULog of each arming (:mod:`.flight_log`), None without ``cfg.log_dir``."""
        self.log_handlers = {n: LogHandler(cfg.log_dir, lk.send) for n, lk in self.links.items()}
        """The MAVLink log protocol of each link (:mod:`.log_handler`)."""
        self.log_work = asyncio.Event()
        """Set when a log request arrived (wakes the log task)."""

    # -- lifecycle ------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind both links (PortInUseError names a taken port) and start the tasks."""
        opened = []
        try:
            for link in self.links.values():
                await link.open()
                opened.append(link)
        except BaseException:
            for link in opened:
                link.close()
            raise
        self.clock.restart()
        if self.cfg.airborne:
            x, y = self.cfg.home
            self._launch(x, y, self.cfg.start_height)
            self.armed = True
            self._start_flight_log()
            self.flight.enter(FlightMode.AUTO_LOITER, self._state)
        self._tasks = [self._supervise(self._rx(link), f"rx-{n}") for n, link in self.links.items()]
        self._tasks += [self._supervise(self._physics(), "physics"),
                        self._supervise(self._wall_loop(), "wall"),
                        self._supervise(self._serve_logs(), "logs")]  # fmt: skip
        self.send_heartbeat()

    def _supervise(self, coro, name: str) -> asyncio.Task:
        """Start ``coro`` as task ``name`` with :meth:`_on_task_done` watching it."""
        task = asyncio.get_running_loop().create_task(coro, name=f"vehicle{self.sysid}-{name}")
        task.add_done_callback(lambda t, n=name: self._on_task_done(t, n))
        return task

    def _on_task_done(self, task: asyncio.Task, name: str) -> None:
        """A task ended: unless cancelled by :meth:`stop`, the vehicle has failed."""
        if task.cancelled() or self.failure is not None:
            return
        exc = task.exception()
        what = f"{type(exc).__name__}: {exc}" if exc is not None else "ended"
        self.failure = f"{name}: {what}"
        log.critical(
            "vehicle %d: task %s failed, the vehicle stops: %s", self.sysid, name, what,
            exc_info=(type(exc), exc, exc.__traceback__) if exc is not None else None,
        )  # fmt: skip
        try:  # best effort: the link itself may be what failed
            self.statustext(f"Emulator failure: {self.failure}"[:50], R.MAV_SEVERITY_CRITICAL)
        except Exception:
            log.exception("vehicle %d: could not send the failure's STATUSTEXT", self.sysid)
        for t in self._tasks:
            if t is not task:
                t.cancel()
        self.failed.set()

    async def stop(self) -> None:
        """Cancel the tasks and close the sockets (a failure was logged when it happened)."""
        for t in self._tasks:
            t.cancel()
        for t in self._tasks:
            try:
                await t
            except asyncio.CancelledError:
                current = asyncio.current_task()
                if current is not None and current.cancelling():
                    raise  # the stopper itself was cancelled (common.aio.cancel_and_wait)
            except Exception:  # already logged by _on_task_done unless it failed while stopping
                if self.failure is None:
                    log.exception("vehicle %d: task %s failed while stopping", self.sysid,
                                  t.get_name())  # fmt: skip
        self._tasks = []
        self._stop_flight_log()
        for h in self.log_handlers.values():
            h.close()
        for link in self.links.values():
            link.close()
        if self.state_log is not None:
            self.state_log.close()
        await asyncio.sleep(0)  # let the transports finish closing, so the ports are free

    # -- public state ---------------------------------------------------------------------
    @property
    def mode(self) -> FlightMode:
        """Current flight mode."""
        return self.flight.mode

    def state(self) -> VehicleState:
        """Current state in the local frame (time = simulation s)."""
        return self._state

    def stats(self) -> dict[str, dict[str, int]]:
        """Counters per link plus the simulation's."""
        out = {n: dict(vars(link.stats)) for n, link in self.links.items()}
        out["sim"] = {
            "steps": self.clock.steps,
            "max_lag_ms": int(self.clock.max_lag * 1000),
            "rebases": self.clock.rebases,
            "slipped_ms": int(self.clock.slipped * 1000),
            "mission_retries": self.mission.retries_sent,
            "offboard_accepted": self.offboard.accepted,
            "offboard_ignored": self.offboard.ignored,
            "crashes": self.crashes,
        }
        return out

    # -- sending --------------------------------------------------------------------------
    def send_all(self, msg: mavlink.MAVLink_message) -> None:
        """Send ``msg`` on every link."""
        for link in self.links.values():
            link.send(msg)

    def send_heartbeat(self) -> None:
        """HEARTBEAT on every link, now (PX4 v1.16 streams it at 1 Hz of its own clock, so at
        speed factor K it is K Hz wall; here every 1 s of simulation time, and at least every
        1 s of wall time so a MAVSDK client keeps the link at K < 1 too)."""
        self._hb_wall = time.monotonic()
        self._hb_sim = self.clock.sim_time
        if self.flight_log is not None:  # sent at once on every arm and mode change
            self.flight_log.poke()
        status = R.MAV_STATE_ACTIVE if self.armed else R.MAV_STATE_STANDBY
        if self.terminated:
            status = R.MAV_STATE_FLIGHT_TERMINATION
        self.send_all(
            R.MAVLink_heartbeat_message(
                int(self.params["MAV_TYPE"]), R.MAV_AUTOPILOT_PX4,
                base_mode(self.mode, self.armed), self.mode.custom_mode, status, 3,
            )
        )  # fmt: skip

    def statustext(self, text: str, severity: int = R.MAV_SEVERITY_INFO) -> None:
        """STATUSTEXT on every link, in 50-byte chunks as PX4 v1.16 ``STATUSTEXT.hpp`` sends a
        longer text (one ``id`` per text, counting up; ``chunk_seq`` 0, 1, …)."""
        raw = text.encode()[:_STATUSTEXT_MAX]
        if self.flight_log is not None:
            self._flight_log_call(self.flight_log.message, severity, self.clock.time_usec, text)
        self._statustext_id = (getattr(self, "_statustext_id", 0) + 1) & 0xFFFF
        for seq, i in enumerate(range(0, max(1, len(raw)), 50)):
            self.send_all(R.MAVLink_statustext_message(severity, raw[i : i + 50],
                                                       self._statustext_id, seq))  # fmt: skip

    def can_send_once(self, msg_id: int) -> bool:
        """True if REQUEST_MESSAGE can answer ``msg_id``."""
        return msg_id in telemetry.STREAM_BY_ID or msg_id in (
            R.MAVLINK_MSG_ID_AUTOPILOT_VERSION, R.MAVLINK_MSG_ID_HEARTBEAT,
            R.MAVLINK_MSG_ID_MISSION_CURRENT,
        )  # fmt: skip

    def send_once(self, msg_id: int, link: MavlinkLink) -> None:
        """Answer REQUEST_MESSAGE for ``msg_id`` on ``link``."""
        if msg_id == R.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            link.send(telemetry.autopilot_version(self.sysid))
        elif msg_id == R.MAVLINK_MSG_ID_HEARTBEAT:
            self.send_heartbeat()
        elif msg_id == R.MAVLINK_MSG_ID_MISSION_CURRENT:
            link.send(self._mission_current())
        else:
            link.send(telemetry.build(telemetry.STREAM_BY_ID[msg_id], self._snapshot()))

    def set_message_interval(self, link: MavlinkLink, msg_id: int, interval_us: float) -> bool:
        """SET_MESSAGE_INTERVAL on ``link`` (PX4 sets it per link)."""
        return self.streams[link.name].set_interval_us(msg_id, interval_us, self.clock.sim_time)

    # -- commands (MAV_RESULT) ------------------------------------------------------------
    def try_arm(self) -> int:
        """Arm; refused in OFFBOARD without a setpoint stream, as PX4's offboard check."""
        if self.armed:
            return R.MAV_RESULT_ACCEPTED
        if self.terminated:
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if self.mode is FlightMode.OFFBOARD and not self._offboard_ok():
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self.armed = True
        self._start_flight_log()
        self.statustext("Armed by external command")
        self._maybe_launch()
        self.send_heartbeat()
        return R.MAV_RESULT_ACCEPTED

    def try_disarm(self, *, force: bool) -> int:
        """Disarm; in the air only with the force magic (21196)."""
        if not self.armed:
            return R.MAV_RESULT_ACCEPTED
        if self.launched and not force:
            self.statustext("Disarming denied: not landed", R.MAV_SEVERITY_CRITICAL)
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self._disarm()
        return R.MAV_RESULT_ACCEPTED

    def try_set_mode(self, mode: FlightMode) -> int:
        """Switch mode with PX4's preconditions (offboard stream, a mission to fly).

        As PX4 v1.16 ``UserModeIntention::change``: while disarmed every mode change is
        accepted (arming is refused later); armed, OFFBOARD needs a recent setpoint and
        AUTO.MISSION a valid mission (:meth:`mission_valid`), else "Switching to <mode> is
        currently not available".
        """
        if mode is self.mode:
            return R.MAV_RESULT_ACCEPTED
        if not self.armed:
            self._set_mode(mode)
            return R.MAV_RESULT_ACCEPTED
        if mode is FlightMode.OFFBOARD and not self._offboard_ok():
            log.warning(
                "sysid %d: OFFBOARD refused at sim t = %.3f s: %s",
                self.cfg.sysid,
                self.clock.sim_time,
                self.offboard.describe(self.clock.sim_time),
            )
            self.statustext(
                "Switching to Offboard is currently not available", R.MAV_SEVERITY_CRITICAL
            )
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        if mode is FlightMode.AUTO_MISSION and not self.mission_valid():
            self.statustext(
                "Switching to Mission is currently not available", R.MAV_SEVERITY_CRITICAL
            )
            return R.MAV_RESULT_TEMPORARILY_REJECTED
        self._set_mode(mode)
        return R.MAV_RESULT_ACCEPTED

    def mission_valid(self) -> bool:
        """A mission is stored and passed PX4's feasibility check when it was uploaded
        (``MissionBase::check_mission_valid``: MIS_TKO_LAND_REQ, :func:`.mission.feasibility`);
        False is PX4's ``auto_mission_missing``."""
        return bool(self.mission.items) and self._check_mission()

    def _check_mission(self, *, forced: bool = False) -> bool:
        """Run the feasibility check if the mission changed since the last one (or ``forced``,
        as ``Mission::on_activation``); the result.

        PX4 v1.16 re-checks only for a new mission_id (the items' CRC: an identical upload
        changes nothing) or a new home, never for a parameter change. Its reason for a failure
        goes out only as an event (EVENT, not STATUSTEXT: FeasibilityChecker's mavlink_log_pub
        is never set, so its ``mavlink_log_critical`` sends nothing): here it is logged."""
        mid = self.mission.mission_id
        if forced or self._mission_checked[0] != mid:
            why = None
            if self.mission.items:
                req = int(self.params["MIS_TKO_LAND_REQ"])
                why = feasibility(self.mission.items, req, landed=not self.launched)
            if why is not None:
                log.info("vehicle %d: %s (MIS_TKO_LAND_REQ %d)", self.sysid, why,
                         int(self.params["MIS_TKO_LAND_REQ"]))  # fmt: skip
            self._mission_checked = (mid, why is None)
        return self._mission_checked[1]

    def _offboard_ok(self) -> bool:
        """PX4 v1.16 offboardCheck.cpp: a valid setpoint within COM_OF_LOSS_T."""
        return self.offboard.switch_allowed(self.clock.sim_time, self.params["COM_OF_LOSS_T"])

    def set_mission_current(self, seq: int) -> bool:
        """DO_SET_MISSION_CURRENT / MISSION_SET_CURRENT."""
        ok = self.mission.set_current(seq)
        if ok:
            self.send_all(self._mission_current())
        return ok

    # -- internals ------------------------------------------------------------------------
    def _set_mode(self, mode: FlightMode) -> None:
        self.flight.enter(mode, self._state if self.launched else None)
        self._maybe_launch()
        if mode is FlightMode.AUTO_MISSION and self.armed:
            # Mission::on_activation re-checks; MissionBase::update_mission says what it does
            if self._check_mission(forced=True):
                self.statustext("Executing Mission")
            else:
                self.statustext("No valid mission available, loitering", R.MAV_SEVERITY_CRITICAL)
                self.flight.hold_mission(self._state)
        self.send_heartbeat()

    def _mode_changed_by_flight(self, mode: FlightMode) -> None:
        self.send_heartbeat()

    def _maybe_launch(self) -> None:
        if self.armed and not self.launched and self.mode in _LAUNCH_MODES:
            alt_given = self.flight.consume_takeoff_alt_given()
            if self.mode is FlightMode.AUTO_TAKEOFF and not alt_given:
                # navigator/takeoff.cpp set_takeoff_position: no finite altitude commanded
                alt = self.params["MIS_TAKEOFF_ALT"]
                self.statustext(f"Using default takeoff altitude: {alt:.1f} m")
            self._launch(self.home[0], self.home[1], self.home[2] + LAUNCH_HEIGHT_M)
            self.statustext("Takeoff detected")  # Commander.cpp: land detector says airborne

    def _launch(self, x: float, y: float, height: float) -> None:
        self.model.reset(
            x=x, y=y, height=height, speed=self.params["FW_AIRSPD_TRIM"],
            heading=self.cfg.home_heading, rng=self._rng,
        )  # fmt: skip
        self.flight.reset_guidance()
        self.launched = True
        self._state = self._model_state()
        self.flight.enter(self.mode, self._state)

    def _disarm(self) -> None:
        self.armed = False
        self.launched = False
        self._state = VehicleState(
            *self.home, 0.0, self.cfg.home_heading % 360.0, self.clock.sim_time
        )
        self.statustext("Disarmed by external command")
        self._stop_flight_log()
        self.send_heartbeat()

    def _model_state(self) -> VehicleState:
        s = self.model.state()
        return s._replace(time=self.clock.sim_time)

    def _mission_changed(self) -> None:
        self.flight.restart_mission_item()
        self._check_mission()  # PX4 onMissionUpdate: the new mission is checked at once
        self.send_all(self._mission_current())

    def _mission_current(self) -> mavlink.MAVLink_message:
        return self.mission.current_msg(
            active=self.mode is FlightMode.AUTO_MISSION, finished=self.flight.mission_finished
        )

    def _item_reached(self, seq: int) -> None:
        self.send_all(R.MAVLink_mission_item_reached_message(seq))
        self.send_all(self._mission_current())

    def _attitude(self) -> tuple[float, float]:
        m = self.model
        if hasattr(m, "full_state"):
            fs = m.full_state()
            return fs.roll, fs.pitch
        return float(getattr(m, "roll", 0.0)), float(getattr(m, "pitch", 0.0))

    def _snapshot(self) -> telemetry.Snapshot:
        s = self._state
        roll, pitch = self._attitude() if self.launched else (0.0, 0.0)
        speed = s.speed if self.launched else 0.0
        cp = math.cos(math.radians(pitch))
        psi = math.radians(s.heading)
        lat, lon, alt = self.geo.to_global(s.x, s.y, s.height)
        home_g = self.geo.to_global(*self.home)
        sp = self.flight.last_setpoint
        return telemetry.Snapshot(
            self.clock.time_boot_ms, lat, lon, alt, s.x, s.y, s.height,
            speed * cp * math.cos(psi), speed * cp * math.sin(psi),
            -speed * math.sin(math.radians(pitch)), speed, roll, pitch, s.heading,
            0.0, 0.0, self._yawspeed, sp.thrust if self.launched else 0.0,
            self.armed, self.launched, home_g, self.home, (sp.roll, sp.pitch, sp.yaw, sp.thrust),
            int(self.params["SIM_BAT_PCT"]), int(self.params["SIM_GPS_FIX"]),
            int(self.params["SIM_GPS_USED"]),
        )  # fmt: skip

    # -- tasks ----------------------------------------------------------------------------
    async def _rx(self, link: MavlinkLink) -> None:
        while True:
            msg = await link.recv()
            try:
                receiver.dispatch(self, msg, link)
            except Exception:  # a bad frame must never stop the vehicle
                link.count_out_of_range()
                log.exception("vehicle %d: error handling %s", self.sysid, msg.get_type())

    async def _physics(self) -> None:
        clock = self.clock
        dt = clock.dt
        while True:
            clock.rebase_if_behind(MAX_LAG_WALL_S)
            todo = min(clock.steps_due() - clock.steps, MAX_CATCHUP_STEPS)
            for _ in range(max(0, todo)):
                self._step(dt)
            clock.note_lag()
            delay = clock.wall_delay_to_next()
            await asyncio.sleep(delay if delay > 0 else 0)

    def _step(self, dt: float) -> None:
        if self.launched:
            sp = self.flight.update(self._state, dt)
            try:
                self.model.step(sp, dt)
            except Exception as exc:  # e.g. a flight-envelope error of the JSBSim model
                self.crashes += 1
                self.statustext(f"Crash: {exc}"[:50], R.MAV_SEVERITY_EMERGENCY)
                self.clock.advance()
                self._disarm()
                return
        self.clock.advance()
        if self.launched:
            state = self._model_state()
            # one sum is finite exactly when every term is (a NaN or ±inf anywhere spreads;
            # no state component comes near overflowing a double)
            if not math.isfinite(state.x + state.y + state.height + state.speed + state.heading):
                self.crashes += 1
                log.error("vehicle %d: non-finite model state %s: crash", self.sysid, state)
                self.statustext("Crash: non-finite state", R.MAV_SEVERITY_EMERGENCY)
                self._disarm()
                return
            self._state = state
            if self.state_log is not None:
                self.state_log.write(time.monotonic(), self.clock.time_boot_ms * 1e-3, state.x,
                                     state.y, state.height, self.mode.custom_mode)  # fmt: skip
            # The yaw rate over the model's last frame: a model whose frame is longer than dt
            # (JSBSim at 50 Hz under 0.01 s steps) advances every few steps, and holds between.
            self._ticks += 1
            model_time = self.model.state().time
            if model_time != self._model_time:
                d = (self._state.heading - self._prev_heading + 180.0) % 360.0 - 180.0
                self._yawspeed = d / dt if self._ticks == 1 else d / (dt * self._ticks)
                self._prev_heading = self._state.heading
                self._model_time = model_time
                self._ticks = 0
        else:
            self._state = self._state._replace(time=self.clock.sim_time)
        t = self.clock.sim_time
        if t - getattr(self, "_hb_sim", 0.0) >= 1.0:
            self.send_heartbeat()
        self.mission.tick(t)  # PX4's mission timers run on its clock: every step, not 20 Hz wall
        if t - self._mc_sim >= 1.0:  # PX4 mavlink_mission.cpp: MISSION_CURRENT at 1 Hz (hrt)
            self._mc_sim = t
            self.send_all(self._mission_current())
        self.fence.load(self.mission.lists[1])
        active = self.armed and self.launched
        action = int(self.params["GF_ACTION"])
        if self.fence.check(self._state.x, self._state.y, t, active=active, action=action):
            geofence.on_breach(self)
        if self.flight.consume_landed():
            self.statustext("Landing detected")
            self._disarm()
        snap: list[telemetry.Snapshot] = []
        for name, sched in self.streams.items():
            link = self.links[name]

            def emit(stream: str, link: MavlinkLink = link) -> None:
                if not snap:
                    snap.append(self._snapshot())
                link.send(telemetry.build(stream, snap[0]))

            sched.due(t, emit)
        fl = self.flight_log
        if fl is not None and fl.active and self.clock.time_usec >= fl.next_us:
            self._log_step(snap)

    # -- flight log -----------------------------------------------------------------------
    def _log_step(self, snap: list[telemetry.Snapshot]) -> None:
        """Log what is due this step (the step's snapshot shared with the streams)."""

        def get() -> telemetry.Snapshot:
            if not snap:
                snap.append(self._snapshot())
            return snap[0]

        assert self.flight_log is not None
        self._flight_log_call(
            self.flight_log.step, self.clock.time_usec, get, armed=self.armed, mode=self.mode,
            in_air=self.launched, terminated=self.terminated,
        )  # fmt: skip

    def _start_flight_log(self) -> None:
        if self.flight_log is not None:
            path = self._flight_log_call(self.flight_log.start, self.clock.time_usec)
            if path is not None:
                log.info("vehicle %d: logging to %s", self.sysid, path)

    def _stop_flight_log(self) -> None:
        if self.flight_log is not None:
            self._flight_log_call(self.flight_log.stop)

    def _flight_log_call(self, fn, *args, **kwargs):
        """``fn(*args, **kwargs)``; a log that cannot be written (disk full, a value ULog cannot
        carry) is closed and logging stops, the vehicle flies on."""
        try:
            return fn(*args, **kwargs)
        except (OSError, ValueError, OverflowError, struct.error) as exc:
            log.error("vehicle %d: flight log stopped: %s", self.sysid, exc)
            logger, self.flight_log = self.flight_log, None
            try:
                logger.stop()  # type: ignore[union-attr]
            except OSError as close_exc:
                log.error("vehicle %d: closing the flight log: %s", self.sysid, close_exc)
            return None

    async def _serve_logs(self) -> None:
        """Send what the links' log handlers have to send, a burst every LOG_PUMP_S."""
        handlers = list(self.log_handlers.values())
        while True:
            await self.log_work.wait()
            self.log_work.clear()
            while any(h.busy for h in handlers):
                for h in handlers:
                    h.pump()
                await asyncio.sleep(LOG_PUMP_S)

    async def _wall_loop(self) -> None:
        next_hb = time.monotonic() + 1.0
        while True:
            await asyncio.sleep(0.05)
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0 if now - next_hb < 1.0 else now - next_hb + 1.0
                if now - getattr(self, "_hb_wall", 0.0) >= 1.0:
                    self.send_heartbeat()
            # failsafe/framework.cpp getSelectedAction: no failsafe action while disarmed
            if (
                self.armed
                and self.mode is FlightMode.OFFBOARD
                and self.offboard.lost(self.clock.sim_time, self.params["COM_OF_LOSS_T"])
            ):
                self._offboard_lost()

    def _offboard_lost(self) -> None:
        action = int(self.params["COM_OBL_RC_ACT"])
        self.statustext("Failsafe activated", R.MAV_SEVERITY_CRITICAL)  # failsafe framework.cpp
        if action == 7:
            self.flight.enter(FlightMode.AUTO_LOITER, self._state)
            self._disarm()
            return
        mode = {
            0: FlightMode.POSCTL, 1: FlightMode.ALTCTL, 2: FlightMode.MANUAL,
            3: FlightMode.AUTO_RTL,
        }.get(action, FlightMode.AUTO_LOITER)  # fmt: skip
        self._set_mode(mode)
