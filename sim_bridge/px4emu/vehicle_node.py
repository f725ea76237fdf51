"""One emulated PX4 fixed-wing: its parts wired together, its tasks and its physics step.

Parts (each owns its state; they talk through the methods named here):

* :class:`.outbox.Outbox` sends on both links (STATUSTEXT as PX4 chunks it);
  :class:`.recorder.FlightRecorder` writes the ULog of each arming (``VehicleConfig.log_dir``).
* :class:`.airframe.Airframe`: the flight model and the ground truth; :class:`.flight.
  FlightController`: what each mode flies.
* :class:`.commander.Commander`: arming, modes, launch, home and the HEARTBEAT
  (:class:`.heartbeat.Heartbeat`); :class:`.failsafe.Failsafe`: offboard loss and geofence
  breach (:class:`.geofence.FenceMonitor`).
* :class:`.mission.MissionManager`: the mission protocol; :class:`.mission_control.
  MissionControl`: its validity and progress reports.
* :class:`.streams.TelemetryStreams`: the streams of each link and REQUEST_MESSAGE answers.
* :class:`.receiver.Receiver` routes what arrives: commands to :class:`.commands.
  CommandHandler`, setpoints to :class:`.offboard.OffboardMonitor` and the flight, parameters to
  :class:`.params.ParamStore`, LOG_* to :class:`.log_handler.LogService`.

The parts' events (a mission changed, an item reached, the flight changed its mode by itself)
come back here and go on to the part that reacts.

Tasks (all on one asyncio loop, none blocking): one receiver per link; the physics loop (fixed
steps of simulation time paced by :class:`~sim_bridge.px4emu.clock.SimClock`, streams emitted on
simulation time); a 20 Hz wall-clock loop for HEARTBEAT (at least every 1 s of wall time) and the
offboard-loss check; the log task, which sends what the links' log handlers have to send. Mission
retries (250 ms) and MISSION_CURRENT (1 Hz) run in the physics loop on simulation time, as PX4
SITL's on its (lockstep) clock. ``VehicleConfig.airborne`` starts the vehicle armed and
loitering, as the harness wants between episodes.

Supervision: every task runs under :meth:`EmulatedVehicle._supervise`. A task that ends with an
exception (or ends at all: they are endless loops) is a vehicle failure: its traceback is logged,
STATUSTEXT "Emulator failure: <task>: <error>" with severity CRITICAL goes out on every link
(PX4 reports critical failures with ``mavlink_log_critical``, MAV_SEVERITY_CRITICAL), every other
task of the vehicle is cancelled (no frozen vehicle that keeps sending heartbeats) and
:attr:`EmulatedVehicle.failed` is set; :func:`~sim_bridge.px4emu.emulator.serve` then ends the
process with a non-zero exit status. A physics step whose model raises or whose state is not
finite is a crash (as a JSBSim envelope error): STATUSTEXT EMERGENCY and the vehicle disarms.
"""

from __future__ import annotations

import asyncio
import logging
import time
from collections.abc import Callable

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from common.px4_modes import FlightMode
from common.types import VehicleState
from sim_bridge.px4emu.airframe import Airframe
from sim_bridge.px4emu.clock import SimClock
from sim_bridge.px4emu.commander import Commander
from sim_bridge.px4emu.commands import CommandHandler
from sim_bridge.px4emu.failsafe import Failsafe
from sim_bridge.px4emu.flight import FlightController
from sim_bridge.px4emu.flight_log import FlightLogger
from sim_bridge.px4emu.geofence import FenceMonitor
from sim_bridge.px4emu.lockstep import SharedSteps
from sim_bridge.px4emu.log_handler import LogService
from sim_bridge.px4emu.mission import MissionManager
from sim_bridge.px4emu.mission_control import MissionControl
from sim_bridge.px4emu.offboard import OffboardMonitor
from sim_bridge.px4emu.outbox import Outbox
from sim_bridge.px4emu.params import ParamStore, boot_overrides, px4_params
from sim_bridge.px4emu.px4_release import release
from sim_bridge.px4emu.receiver import Receiver
from sim_bridge.px4emu.recorder import FlightRecorder
from sim_bridge.px4emu.signing import LinkSigning
from sim_bridge.px4emu.state_log import StateLog, log_path
from sim_bridge.px4emu.streams import TelemetryStreams
from sim_bridge.px4emu.telemetry import Snapshot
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
WALL_LOOP_S = 0.05
"""Period of the wall-clock loop (heartbeat floor, offboard-loss check), wall s."""
HELD_POLL_S = 0.0005
"""Wall s the physics loop sleeps while a partner in another process holds it back
(:mod:`.lockstep`; epoll makes it about 1 ms), after HELD_SPINS passes of the event loop."""
HELD_SPINS = 8
"""Passes of the event loop (``asyncio.sleep(0)``: I/O handled, tens of µs each) a held vehicle
waits before it sleeps: a partner running on the other core publishes its next step within
them, and a sleep of a whole wake-up (10 steps at K = 100) would cost K."""


class _OncePerStep:
    """``snapshot()`` made at most once between two :meth:`clear` calls (one physics step): the
    streams and the flight log of a step report the same snapshot, and a step where nothing is
    due makes none. (A ``functools.cache`` made anew every step did the same at ~3 % of the
    emulator's CPU, docs/performance.md.)"""

    __slots__ = ("_make", "_value")

    def __init__(self, make: Callable[[], Snapshot]) -> None:
        self._make = make
        self._value: Snapshot | None = None

    def clear(self) -> None:
        """Forget the snapshot: the next call makes a new one."""
        self._value = None

    def __call__(self) -> Snapshot:
        value = self._value
        if value is None:
            value = self._value = self._make()
        return value


class EmulatedVehicle:
    """One emulated PX4 fixed-wing (see module docstring). Use :meth:`start` / :meth:`stop`."""

    def __init__(self, cfg: VehicleConfig, lockstep: SharedSteps | None = None) -> None:
        self.cfg = cfg
        self.sysid = sysid = cfg.sysid
        self.geo = geo = cfg.origin
        self.release = rel = release(cfg.px4_version)  # what differs per PX4 release
        self.params = params = ParamStore(  # the release's whole PX4 parameter set, as booted
            px4_params(rel.line),
            **{
                **boot_overrides(rel.line, cfg.speed_factor, cfg.instance),  # rcS: K, instance
                "MAV_SYS_ID": sysid,
                **cfg.params,
            },
        )
        self.clock = clock = SimClock(cfg.speed_factor, cfg.dt)
        self.links = self._make_links(cfg, params)
        logger = (
            FlightLogger(
                cfg.log_dir,
                sysid=sysid,
                origin=geo,
                params=params,
                dynamics=cfg.dynamics,
                release=rel,
            )
            if cfg.log_dir is not None
            else None
        )
        self.recorder = recorder = FlightRecorder(logger, sysid)
        self.outbox = outbox = Outbox(self.links, clock, recorder)
        self.mission = mission = MissionManager(
            sysid, on_mission_changed=self._mission_changed, int_mode=rel.mission_request_int_first
        )
        self.offboard = offboard = OffboardMonitor()
        model, trim = make_model(cfg)
        home = (cfg.home[0], cfg.home[1], 0.0)
        self.flight = flight = FlightController(
            params,
            mission,
            geo.to_local,
            home,
            trim,
            on_reached=self._item_reached,
            on_mode=self._mode_changed_by_flight,
        )
        rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, cfg.instance]))
        self.airframe = air = Airframe(model, rng, home=home, heading=cfg.home_heading, sysid=sysid)
        self.fence = fence = FenceMonitor(geo, (home[0], home[1]))
        self.mission_control = mc = MissionControl(
            mission, flight, air, params, outbox, sysid, report_state=rel.mission_state_reported
        )
        self.commander = commander = Commander(
            sysid=sysid,
            params=params,
            clock=clock,
            flight=flight,
            airframe=air,
            mission_control=mc,
            offboard=offboard,
            fence=fence,
            outbox=outbox,
            recorder=recorder,
            home=home,
        )
        self.failsafe = Failsafe(
            commander=commander,
            fence=fence,
            mission=mission,
            airframe=air,
            offboard=offboard,
            params=params,
            clock=clock,
            outbox=outbox,
            offboard_loss_no_rc=rel.offboard_loss_no_rc,
        )
        self.telemetry = telemetry = TelemetryStreams(
            self.links,
            gcs_scale=cfg.gcs_stream_scale(),
            sysid=sysid,
            clock=clock,
            params=params,
            geo=geo,
            airframe=air,
            commander=commander,
            flight=flight,
            mission_control=mc,
            flight_sw_version=rel.flight_sw_version,
        )
        self._snapshot = _OncePerStep(telemetry.snapshot)
        self.logs = logs = LogService(cfg.log_dir, {n: lk.send for n, lk in self.links.items()})
        self.commands = commands = CommandHandler(
            commander=commander,
            mission_control=mc,
            telemetry=telemetry,
            flight=flight,
            airframe=air,
            outbox=outbox,
            params=params,
            geo=geo,
        )
        self.receiver = Receiver(
            commands=commands,
            mission=mission,
            mission_control=mc,
            offboard=offboard,
            flight=flight,
            params=params,
            logs=logs,
            outbox=outbox,
            clock=clock,
            geo=geo,
            home=commander,
        )
        self.state_log = (  # ground truth (VehicleSettings.state_log_dir)
            StateLog(log_path(cfg.state_log_dir, sysid)) if cfg.state_log_dir else None
        )
        # its partners' steps: in this process (``lockstep``, a LocalSteps of the swarm) or in
        # other processes (VehicleSettings.lockstep_path); :mod:`.lockstep`
        self.lockstep = lockstep
        if lockstep is None and cfg.lockstep_path:
            self.lockstep = SharedSteps(cfg.lockstep_path, cfg.instance)
        flight.enter(FlightMode.AUTO_LOITER, None)
        self._tasks: list[asyncio.Task] = []
        self.failed = asyncio.Event()
        """Set when a task of this vehicle failed (see the module docstring)."""
        self.failure: str | None = None
        """What failed: "<task>: <exception>" (None while healthy)."""

    @staticmethod
    def _make_links(cfg: VehicleConfig, params: ParamStore) -> dict[str, MavlinkLink]:
        """The offboard-API and GCS links; their signing ids are PX4 SITL's instances (GCS
        link 0, API link 1)."""

        def sign_cfg() -> int:
            return int(params["MAV_SIGN_CFG"])  # read per frame, as PX4

        ports = {
            "api": (cfg.api_bind_port, cfg.api_port, 1),
            "gcs": (cfg.gcs_bind_port, cfg.gcs_port, 0),
        }
        return {
            name: MavlinkLink(
                name,
                sysid=cfg.sysid,
                compid=COMPID,
                bind=(cfg.bind_host, bind_port),
                remote=(cfg.remote_host, port),
                signing=LinkSigning(cfg.signing_key, link_id, sign_cfg),
            )
            for name, (bind_port, port, link_id) in ports.items()
        }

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
            self.commander.start_airborne(x, y, self.cfg.start_height)
        self._tasks = [self._supervise(self._rx(link), f"rx-{n}") for n, link in self.links.items()]
        self._tasks += [
            self._supervise(self._physics(), "physics"),
            self._supervise(self._wall_loop(), "wall"),
            self._supervise(self.logs.serve(), "logs"),
        ]
        self.commander.heartbeat.send()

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
            "vehicle %d: task %s failed, the vehicle stops: %s",
            self.sysid,
            name,
            what,
            exc_info=(type(exc), exc, exc.__traceback__) if exc is not None else None,
        )
        try:  # best effort: the link itself may be what failed
            text = f"Emulator failure: {self.failure}"[:50]
            self.outbox.statustext(text, R.MAV_SEVERITY_CRITICAL)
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
                    name = t.get_name()
                    log.exception("vehicle %d: task %s failed while stopping", self.sysid, name)
        self._tasks = []
        self.recorder.stop()
        self.logs.close()
        for link in self.links.values():
            link.close()
        if self.state_log is not None:
            self.state_log.close()
        if self.lockstep is not None:
            self.lockstep.close()
        await asyncio.sleep(0)  # let the transports finish closing, so the ports are free

    # -- public state ---------------------------------------------------------------------
    @property
    def mode(self) -> FlightMode:
        """Current flight mode."""
        return self.commander.mode

    def state(self) -> VehicleState:
        """Current state in the local frame (time = simulation s)."""
        return self.airframe.state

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
            "crashes": self.airframe.crashes,
            "lockstep_waits": self.lockstep.waits if self.lockstep is not None else 0,
        }
        return out

    # -- the parts' events ----------------------------------------------------------------
    def _mission_changed(self) -> None:
        self.mission_control.on_mission_changed()

    def _item_reached(self, seq: int) -> None:
        self.mission_control.on_item_reached(seq)

    def _mode_changed_by_flight(self, mode: FlightMode) -> None:
        self.commander.heartbeat.send()

    # -- tasks ----------------------------------------------------------------------------
    async def _rx(self, link: MavlinkLink) -> None:
        while True:
            msg = await link.recv()
            try:
                self.receiver.dispatch(msg, link)
            except Exception:  # a bad frame must never stop the vehicle
                link.count_out_of_range()
                log.exception("vehicle %d: error handling %s", self.sysid, msg.get_type())

    async def _physics(self) -> None:
        """The steps due, then a sleep until the next one. asyncio's sleep waits at least 1 ms
        under Linux's epoll (``selectors.EpollSelector.select`` rounds its timeout up to whole
        ms), so above K = 10 a wake-up runs the steps that came due meanwhile (at most
        MAX_CATCHUP_STEPS before the loop runs again) and the loop wakes at most ~1,000 times a
        wall second whatever K: a cost per wall second (docs/performance.md, "Cuts made")."""
        clock = self.clock
        dt = clock.dt
        lockstep = self.lockstep
        spins = 0
        while True:
            clock.rebase_if_behind(MAX_LAG_WALL_S)
            todo = min(clock.steps_due() - clock.steps, MAX_CATCHUP_STEPS)
            held = False
            if lockstep is None:
                for _ in range(max(0, todo)):
                    self._step(dt)
            elif todo > 0:
                held = self._steps_in_lockstep(lockstep, todo, dt)
            clock.note_lag()
            delay = clock.wall_delay_to_next()
            if held:  # yield a few times (a running partner moves within µs), then sleep
                spins += 1
                delay = 0.0 if spins <= HELD_SPINS else max(delay, HELD_POLL_S)
            else:
                spins = 0
            await asyncio.sleep(delay if delay > 0 else 0)

    def _steps_in_lockstep(self, lockstep: SharedSteps, todo: int, dt: float) -> bool:
        """Up to ``todo`` steps, each published as it is taken (a partner on the other core sees
        it), none beyond what ``lockstep`` allows; True when a partner held this vehicle back."""
        clock = self.clock
        room = lockstep.allowed(clock.steps)
        for _ in range(todo):
            if room is not None and room <= 0:
                room = lockstep.allowed(clock.steps)  # the partner may have moved on
                if room is not None and room <= 0:
                    return True
            self._step(dt)
            lockstep.publish(clock.steps)
            if room is not None:
                room -= 1
        return False

    def _step(self, dt: float) -> None:
        """One physics step of ``dt`` simulation s: guidance and the model, then everything
        that runs on simulation time (heartbeat, mission timers, geofence, landing, streams,
        flight log)."""
        air, clock, commander = self.airframe, self.clock, self.commander
        if air.launched:
            crash = air.fly(self.flight.update(air.state, dt), dt)
            if crash is not None:
                self.outbox.statustext(f"Crash: {crash}"[:50], R.MAV_SEVERITY_EMERGENCY)
                clock.advance()
                commander.disarm()
                return
        clock.advance()
        if air.launched:
            if not air.sample(clock.sim_time, dt):
                self.outbox.statustext("Crash: non-finite state", R.MAV_SEVERITY_EMERGENCY)
                commander.disarm()
                return
            if self.state_log is not None:
                s = air.state
                t_boot = clock.time_boot_ms * 1e-3
                mode = commander.mode.custom_mode
                self.state_log.write(time.monotonic(), t_boot, s.x, s.y, s.height, mode)
        else:
            air.rest(clock.sim_time)
        t = clock.sim_time
        commander.heartbeat.send_if_due(t)
        self.mission_control.tick(t)
        self.failsafe.check_geofence(t)
        commander.check_landed()
        snapshot = self._snapshot
        snapshot.clear()  # one per step, made only if something is due
        self.telemetry.send_due(t, snapshot)
        t_us = clock.time_usec
        if self.recorder.due(t_us):
            self.recorder.step(
                t_us,
                snapshot,
                armed=commander.armed,
                mode=commander.mode,
                in_air=air.launched,
                terminated=commander.terminated,
            )

    async def _wall_loop(self) -> None:
        next_hb = time.monotonic() + 1.0
        while True:
            await asyncio.sleep(WALL_LOOP_S)
            now = time.monotonic()
            if now >= next_hb:
                next_hb += 1.0 if now - next_hb < 1.0 else now - next_hb + 1.0
                self.commander.heartbeat.send_if_wall_quiet(now)
            # failsafe/framework.cpp getSelectedAction: no failsafe action while disarmed
            self.failsafe.check_offboard_loss()
