"""sim_bridge.px4sim against a fake PX4 written with pymavlink, on 127.0.0.1 only.

The fake connects as PX4 SITL does (TCP client of 4560+i; here a free port), reads HIL_* and
answers each HIL_SENSOR with HIL_ACTUATOR_CONTROLS (lockstep). Checks against the model's state
are made while the server waits for that answer, i.e. on a frozen JSBSim state.

Tolerances (noise on, default models): accelerometer and gyro within 5 σ of the noise-free
sample; level flight reads (0, 0, −g) within 0.3 m/s² of the attitude-rotated −g; gyro within
0.005 rad/s of the model's p, q, r; barometric pressure altitude within 1 m of the model's
altitude AMSL (both ISA); GPS within 2.5 m horizontally / 4 m vertically (Gauss–Markov
σ 0.4 / 0.6 m) and 0.3 m/s of the model's velocity.
"""

from __future__ import annotations

import math
import select
import socket
import threading
import time

import pytest
from pymavlink.dialects.v20 import common as mavlink

from common.geodesy import GeoOrigin
from common.ports import connect_tcp
from sim_bridge.__main__ import main as sim_main
from sim_bridge.px4sim import (
    ActuatorMap,
    PortInUseError,
    Px4SimConfig,
    SerialDeviceError,
    serve,
)
from sim_bridge.px4sim.hil_link import TcpListener
from sim_bridge.px4sim.launcher import Launcher
from sim_bridge.px4sim.server import open_instances
from tests.waiting import wait_for

pytestmark = [pytest.mark.network]  # tiers: tests/conftest.py

G = 9.80665


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class FakePx4:
    """PX4 SITL's side of simulator_mavlink, reduced to what the tests need."""

    def __init__(self, port: int, timeout: float = 5.0) -> None:
        self.sock = connect_tcp(port, timeout_s=timeout)
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
        self.pending: list = []
        self.last: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.send(self.mav.heartbeat_encode(1, 12, 0, 0, 0))
        self.send(self.mav.command_long_encode(0, 0, 511, 0, 115, 5000, 0, 0, 0, 0, 0))

    def send(self, msg) -> None:
        self.sock.sendall(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256

    def _record(self, msg) -> None:
        kind = msg.get_type()
        self.last[kind] = msg
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def quiet(self, seconds: float) -> bool:
        """No further HIL_SENSOR within ``seconds`` (the server waits for our answer).

        Messages of the same step that are already here (GPS, ground truth) are recorded.
        """
        while self.pending and self.pending[0].get_type() != "HIL_SENSOR":
            self._record(self.pending.pop(0))
        return not self.pending and not select.select([self.sock], [], [], seconds)[0]

    def next_sensor(self, timeout: float = 3.0):
        """The next HIL_SENSOR (other messages are recorded in ``last``/``counts``)."""
        deadline = time.monotonic() + timeout
        for _ in range(100_000):
            while self.pending:
                msg = self.pending.pop(0)
                self._record(msg)
                if msg.get_type() == "HIL_SENSOR":
                    return msg
            remaining = deadline - time.monotonic()
            if remaining <= 0 or not select.select([self.sock], [], [], remaining)[0]:
                return None
            data = self.sock.recv(65536)
            assert data, "server closed the connection"
            self.pending.extend(self.mav.parse_buffer(data) or [])
        raise AssertionError("unbounded read")

    def actuate(self, controls=None, armed: bool = True, lockstep: bool = True) -> None:
        """HIL_ACTUATOR_CONTROLS as ``SimulatorMavlink::actuator_controls_from_outputs`` fills
        it: mode 1 (custom) | 128 (armed), flags bit 0 = lockstep."""
        c = list(controls or [0.0] * 16)
        self.send(self.mav.hil_actuator_controls_encode(0, c, 129 if armed else 1, int(lockstep)))

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def server():
    """Start a server (one instance, free port) with the given config changes."""
    stops = []

    def start(**changes):
        # the physics tests below fly from the start (held level while disarmed); the launcher
        # start (the CLI's default) has tests of its own
        changes.setdefault("prearm", "hold")
        cfg = Px4SimConfig(base_port=free_port(), **changes)
        stop, ready, box = threading.Event(), threading.Event(), {}

        def body():
            box["instances"] = serve(cfg, stop, ready)

        th = threading.Thread(target=body, daemon=True)
        th.start()
        assert ready.wait(10.0)
        stops.append((stop, th))
        return cfg

    yield start
    for stop, th in stops:
        stop.set()
        th.join(10.0)


@pytest.fixture
def instance_of(monkeypatch):
    """Capture the Px4SimInstance objects the server creates."""
    import sim_bridge.px4sim.server as srv

    made = []
    real = srv.open_instances

    def spy(config):
        out = real(config)
        made.extend(out)
        return out

    monkeypatch.setattr(srv, "open_instances", spy)
    return made


# -- physics ------------------------------------------------------------------------------------
def test_sensors_match_model_in_level_flight(server, instance_of):
    cfg = server(speed_factor=0.0, start_heading=30.0)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    checked = 0
    try:
        for k in range(750):  # 3 s of simulation, PX4 disarmed: the model holds level flight;
            # checks after the 1.6 s start transient of the hold
            msg = px4.next_sensor()
            assert msg is not None
            if k >= 400 and k % 25 == 0 and px4.quiet(0.02) and inst.time_usec == msg.time_usec:
                v = inst.vehicle
                truth = inst.sensors.truth(v)
                fs = v.full_state()
                n = cfg.sensor_noise
                for got, want in zip((msg.xacc, msg.yacc, msg.zacc), truth.accel, strict=True):
                    assert abs(got - want) < 5 * n.accel_mps2 + 1e-4
                for got, want in zip((msg.xgyro, msg.ygyro, msg.zgyro), truth.gyro, strict=True):
                    assert abs(got - want) < 5 * n.gyro_rps + 1e-4
                # accelerometer = -g rotated into the body (steady level flight)
                th, ph = math.radians(fs.pitch), math.radians(fs.roll)
                want = (G * math.sin(th), -G * math.cos(th) * math.sin(ph),
                        -G * math.cos(th) * math.cos(ph))  # fmt: skip
                for got, w in zip((msg.xacc, msg.yacc, msg.zacc), want, strict=True):
                    assert abs(got - w) < 0.3
                assert abs(msg.zacc + G) < 0.3
                for got, w in zip((msg.xgyro, msg.ygyro, msg.zgyro), (fs.p, fs.q, fs.r),
                                  strict=True):  # fmt: skip
                    assert abs(got - math.radians(w)) < 0.005
                assert abs(msg.pressure_alt - fs.alt_msl_m) < 1.0
                assert 0.0 < msg.temperature < 15.0
                gps = px4.last.get("HIL_GPS")
                if gps is not None:  # the fix is up to 0.1 s old: allow the distance flown
                    x, y, h = GeoOrigin().to_local(gps.lat * 1e-7, gps.lon * 1e-7, gps.alt * 1e-3)
                    age = msg.time_usec % 100_000 * 1e-6  # GPS goes out every 25th step
                    assert math.hypot(x - fs.x, y - fs.y) < 2.5 + fs.groundspeed * age + 1e-3
                    assert abs(h - fs.height) < 4.0
                    assert abs(gps.vn / 100 - fs.vn) < 0.3 and abs(gps.ve / 100 - fs.ve) < 0.3
                checked += 1
            px4.actuate(armed=False)
    finally:
        px4.close()
    assert checked >= 5
    assert px4.counts["HIL_GPS"] >= 29  # 10 Hz over 3 s
    gps = px4.last["HIL_GPS"]
    assert gps.fix_type == 3 and gps.satellites_visible >= 10
    assert gps.eph == 80 and gps.epv == 120 and 0 <= gps.cog < 36000
    assert abs(gps.vel / 100 - 15.0) < 1.0
    assert px4.counts["HIL_STATE_QUATERNION"] >= 700  # PX4 asked for 5 ms
    assert px4.counts["HEARTBEAT"] >= 3 and px4.counts["SYSTEM_TIME"] >= 3


# -- the catapult launcher (the default start) ------------------------------------------------
def _throttle_controls(throttle: float) -> list[float]:
    """PX4 outputs with only the motor at ``throttle`` (the default actuator map's motor)."""
    amap = ActuatorMap()
    for k in range(16):
        c = [0.0] * 16
        c[k] = 1.0
        if amap.command(c).throttle > 0.9:
            c[k] = throttle
            return c
    raise AssertionError("no throttle channel in the default map")


def test_launcher_rest_idle_arm_then_catapult(server, instance_of):
    """At rest while disarmed and while armed at idle (PX4 on the ground in Hold); throttle
    from Takeoff mode fires the catapult: ≥ 2.5 g along x on the stroke, then flying at the
    release speed (uncontrolled here: zero surfaces dive it into the ground within ~1.5 s)."""
    cfg = server(speed_factor=0.0, prearm="launcher")
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        gps0, counts = None, 0
        for k in range(500):  # 1 s disarmed, 1 s armed at idle: never leaves the rail
            msg = px4.next_sensor()
            assert msg is not None
            th = inst.sensed.property("attitude/theta-rad")  # the release speed's trim pitch
            assert abs(msg.xacc - G * math.sin(th)) < 0.1 and abs(msg.yacc) < 0.1
            assert abs(msg.zacc + G * math.cos(th)) < 0.1
            assert max(abs(msg.xgyro), abs(msg.ygyro), abs(msg.zgyro)) < 0.01
            gps = px4.last.get("HIL_GPS")
            if gps is not None:
                gps0 = gps0 or gps
                assert gps.vel < 50 and abs(gps.vn) < 50 and abs(gps.ve) < 50  # cm/s: noise only
                assert abs(gps.lat - gps0.lat) < 100 and abs(gps.lon - gps0.lon) < 150  # ~1 m
                counts += 1
            px4.actuate(_throttle_controls(0.0), armed=k >= 250)
        assert counts >= 15 and inst.stats.launches == 0
        peak = 0.0
        for _ in range(200):  # throttle up: stroke (0.53 s, 134 steps), release, 0.27 s flying
            msg = px4.next_sensor()
            assert msg is not None
            peak = max(peak, msg.xacc)
            px4.actuate(_throttle_controls(0.8), armed=True)
        assert peak > 2.5 * G
        assert inst.stats.launches == 1
        gps = px4.last["HIL_GPS"]
        assert 10.0 < gps.vel / 100 < 22.0  # flying near the 16 m/s release speed
    finally:
        px4.close()


def test_launcher_ground_contact_back_on_the_rail(server, instance_of):
    """Launched, then disarmed (PX4's zero outputs): it glides into the ground and is put back
    on the rail at rest."""
    cfg = server(speed_factor=0.0, prearm="launcher")
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        for k in range(250 * 60):  # 1 s armed at 0.8 throttle, then disarmed (≤ 60 s sim)
            assert px4.next_sensor() is not None
            armed = k < 250
            px4.actuate(_throttle_controls(0.8 if armed else 0.0), armed=armed)
            if inst.stats.ground_contacts:
                break
        assert inst.stats.launches == 1 and inst.stats.ground_contacts == 1
        msg = px4.next_sensor()
        px4.actuate(armed=False)
        assert max(abs(msg.xgyro), abs(msg.ygyro), abs(msg.zgyro)) < 0.01  # at rest again
    finally:
        px4.close()


def test_launcher_ground_contact_armed_is_not_relaunched(server, instance_of):
    """Flown into the ground while PX4 stays armed (offboard or a mission at throttle): the
    wreck lies at rest where it hit and the catapult does not fire again however long PX4
    commands throttle; once PX4 disarms it is back on the launcher at home, and arming with
    throttle launches it again. The old code put it back on the rail at once and, PX4 still
    armed at throttle, fired the catapult: a jump home the ground station flagged, then the
    next crash (three in 7 s on the PX4 ladder rung). (A contact within
    ``retry_within_s`` of the release is a failed launch, retried: 0 here, so this dive counts
    as a crash; the next test has the retry.)"""
    cfg = server(speed_factor=0.0, prearm="launcher", launcher=Launcher(retry_within_s=0.0))
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    hx, hy = inst.home
    try:
        for _ in range(250 * 60):  # armed at 0.8 throttle, zero surfaces: into the ground
            assert px4.next_sensor() is not None
            px4.actuate(_throttle_controls(0.8), armed=True)
            if inst.stats.ground_contacts:
                break
        assert inst.stats.launches == 1 and inst.stats.ground_contacts == 1
        s = inst.vehicle.state()
        assert math.hypot(s.x - hx, s.y - hy) > 2 * cfg.launcher.stroke_m  # where it hit
        for _ in range(250 * 5):  # 5 s more, armed at throttle: stays a wreck at rest
            msg = px4.next_sensor()
            px4.actuate(_throttle_controls(0.8), armed=True)
        assert inst.stats.launches == 1 and inst.stats.ground_contacts == 1
        assert max(abs(msg.xgyro), abs(msg.ygyro), abs(msg.zgyro)) < 0.01
        assert math.hypot(inst.vehicle.state().x - s.x, inst.vehicle.state().y - s.y) < 1.0
        for _ in range(10):  # PX4 disarms: the crew carries it back to the launcher
            px4.next_sensor()
            px4.actuate(armed=False)
        r = inst.vehicle.state()
        assert math.hypot(r.x - hx, r.y - hy) < 1.0 and inst.stats.launches == 1
        for _ in range(250):  # armed again, Takeoff's throttle: a new launch
            px4.next_sensor()
            px4.actuate(_throttle_controls(0.8), armed=True)
            if inst.stats.launches == 2:
                break
        assert inst.stats.launches == 2
    finally:
        px4.close()


def test_launcher_failed_launch_is_retried(server, instance_of):
    """A ground contact right after the release (PX4 armed at takeoff throttle, the zero
    surfaces dive it in ~1.5 s, inside the default ``retry_within_s``) is a failed launch: back
    on the rail, and the catapult fires again at PX4's throttle."""
    cfg = server(speed_factor=0.0, prearm="launcher")
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        for _ in range(250 * 30):
            assert px4.next_sensor() is not None
            px4.actuate(_throttle_controls(0.8), armed=True)
            if inst.stats.launches == 2:
                break
        assert inst.stats.ground_contacts >= 1 and inst.stats.launches == 2
    finally:
        px4.close()


def test_fields_updated_bits_and_rates(server):
    cfg = server(speed_factor=0.0)
    px4 = FakePx4(cfg.base_port)
    bits = []
    try:
        for _ in range(250):
            msg = px4.next_sensor()
            bits.append(msg.fields_updated)
            px4.actuate(armed=False)
    finally:
        px4.close()
    assert all(b & 0b111111 == 0b111111 for b in bits)  # accel + gyro every sample
    assert sum(bool(b & 0b111000000) for b in bits) == 125  # mag 125 Hz
    assert sum(b & 0b1101000000000 == 0b1101000000000 for b in bits) == 50  # baro 50 Hz
    assert sum(bool(b & 0b10000000000) for b in bits) == 50


@pytest.mark.parametrize(
    ("channel_values", "axis", "sign"),
    [
        ({5: -0.3, 6: 0.3}, "roll", +1),  # PX4: left aileron servo -, right + = roll right
        ({5: 0.3, 6: -0.3}, "roll", -1),
        ({7: 0.3}, "q", +1),  # elevator servo + = nose-up torque
        ({2: 0.3}, "r", +1),  # rudder servo + = nose-right torque
    ],
)
def test_actuator_mapping_signs(server, instance_of, channel_values, axis, sign):
    cfg = server(speed_factor=0.0, sensor_noise=Px4SimConfig().sensor_noise)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    controls = [0.0] * 16
    controls[4] = 0.5  # Motor 1
    for ch, value in channel_values.items():
        controls[ch] = value
    try:
        px4.actuate(controls, armed=True)  # lockstep starts with the first actuator message
        for _ in range(100_000):  # drop what the simulator sent while it was free-running
            if px4.quiet(0.1):
                break
            px4.next_sensor()
        gyro = []
        for _ in range(100):  # 0.4 s armed with the surface deflected
            px4.actuate(controls, armed=True)
            msg = px4.next_sensor()
            gyro.append((msg.xgyro, msg.ygyro, msg.zgyro))
        assert px4.quiet(0.02)
        fs = inst.vehicle.full_state()
    finally:
        px4.close()
    if axis == "roll":
        assert sign * fs.roll > 5.0
        assert max(g[0] * sign for g in gyro) > 0.05  # the gyro sees it roll that way
    else:
        index = {"q": 1, "r": 2}[axis]
        assert max(g[index] for g in gyro[:40]) > 0.05


def test_actuator_map_parse_and_default():
    amap = ActuatorMap()
    c = [0.0] * 16
    c[5], c[6], c[7], c[2], c[4] = -0.4, 0.4, 0.2, -0.1, 0.7
    cmd = amap.command(c)
    assert cmd == pytest.approx((0.4, 0.2, -0.1, 0.7))
    assert ActuatorMap.parse("aileron=0;elevator=-1*1;rudder=2;throttle=3").command(
        [0.5, 0.5, 0.5, 2.0] + [0.0] * 12
    ) == pytest.approx((0.5, -0.5, 0.5, 1.0))
    with pytest.raises(ValueError, match="SURFACE"):
        ActuatorMap.parse("flaps=3")


# -- lockstep -----------------------------------------------------------------------------------
def test_lockstep_no_progress_without_actuators(server, instance_of):
    """Once lockstep is engaged, a step needs an answer: each answer gives exactly one step,
    and without answers the simulation does not advance (lockstep timeout 30 s here)."""
    cfg = server(speed_factor=1.0, lockstep_timeout_s=30.0)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        msg = px4.next_sensor()
        px4.actuate(armed=False)  # PX4's first answer: lockstep engages
        wait_for(lambda: inst.lockstep.engaged, 30.0, "lockstep engaged")
        # read through what was paced out before the answer arrived: the last sample sent is
        # the one the server now waits on (it cannot step on for 30 s without an answer)
        last = msg
        for _ in range(10_000):  # bounded: each read waits at most 30 s for the next sample
            if last.time_usec == inst.stats.steps * 4000:
                break
            last = px4.next_sensor(timeout=30.0)
            assert last is not None, "no sample"
        for _ in range(5):
            frozen = inst.stats.steps
            assert last.time_usec == frozen * 4000  # nothing stepped while we read
            px4.actuate(armed=False)
            last = px4.next_sensor(timeout=30.0)
            assert last is not None and last.time_usec == (frozen + 1) * 4000  # one step of 4 ms
            assert inst.stats.steps == frozen + 1
        assert inst.stats.lockstep_stalls == 0
    finally:
        px4.close()


def test_no_lockstep_without_px4s_lockstep_flag(server, instance_of):
    """PX4 built without the lockstep scheduler leaves flags bit 0 clear: do not wait for it."""
    cfg = server(speed_factor=1.0, lockstep_timeout_s=30.0)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        px4.next_sensor()
        px4.actuate(armed=False, lockstep=False)
        wait_for(lambda: inst.lockstep.received >= 1, 30.0, "the answer read")
        steps0 = inst.stats.steps
        # ≈ 125 steps a wall second at 250 Hz, K = 1, no answers sent (30 s: a starved server)
        wait_for(lambda: inst.stats.steps - steps0 >= 50, 30.0, "50 steps without answers")
        assert not inst.lockstep.engaged
        assert inst.stats.lockstep_stalls == 0
    finally:
        px4.close()


def test_hitl_sends_no_ground_truth_unless_asked():
    """In HITL PX4's MavlinkReceiver takes HIL_STATE_QUATERNION as its attitude and position."""
    from sim_bridge.px4sim.hil_link import StreamLink
    from sim_bridge.px4sim.server import Px4SimInstance

    ours, board = socket.socketpair()
    link = StreamLink(ours.fileno(), lambda: ours.recv(65536), ours.sendall, ours.close, "fake")
    inst = Px4SimInstance(Px4SimConfig(serial="/dev/fake"), 0, serial_link=link)
    stop = threading.Event()
    th = threading.Thread(target=inst.run, args=(stop,), daemon=True)
    th.start()
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    counts: dict[str, int] = {}

    def read_until(done, timeout: float = 30.0) -> None:
        """Count the frames until ``done()`` (bounded by ``timeout`` wall s)."""
        end = time.monotonic() + timeout
        while not done():
            left = end - time.monotonic()
            assert left > 0, counts
            if select.select([board], [], [], left)[0]:
                for msg in mav.parse_buffer(board.recv(65536)) or []:
                    counts[msg.get_type()] = counts.get(msg.get_type(), 0) + 1

    try:
        read_until(lambda: counts.get("HIL_SENSOR", 0) >= 150 and counts.get("HIL_GPS", 0) >= 3)
        assert counts.get("HIL_STATE_QUATERNION", 0) == 0  # 0.6 s of simulation: none
        board.sendall(mav.command_long_encode(0, 0, 511, 0, 115, 20_000, 0, 0, 0, 0, 0).pack(mav))
        read_until(lambda: counts.get("HIL_STATE_QUATERNION", 0) >= 1)
        counts.clear()
        read_until(lambda: counts.get("HIL_STATE_QUATERNION", 0) >= 20)
        # asked for 50 Hz: one every 5 samples of the 250 Hz sensor stream (simulation time)
        assert 95 <= counts["HIL_SENSOR"] <= 105, counts
    finally:
        stop.set()
        th.join(5.0)
        board.close()
        link.close()


def lockstep_timeout_run(timeout_s: float, seconds: float) -> tuple[int, float]:
    """(steps, wall s) of a server whose engaged lockstep gets no answers for ``seconds``."""
    cfg = Px4SimConfig(base_port=free_port(), speed_factor=1.0, lockstep_timeout_s=timeout_s,
                       prearm="hold")  # fmt: skip
    stop, ready, box = threading.Event(), threading.Event(), {}
    th = threading.Thread(target=lambda: box.setdefault("i", serve(cfg, stop, ready)), daemon=True)
    th.start()
    assert ready.wait(10.0)
    px4 = FakePx4(cfg.base_port)
    try:
        px4.next_sensor()
        px4.actuate(armed=False)
        t0 = time.monotonic()
        n0 = px4.counts.get("HIL_SENSOR", 0)
        while time.monotonic() - t0 < seconds:
            px4.next_sensor(timeout=seconds)
        return px4.counts.get("HIL_SENSOR", 0) - n0, time.monotonic() - t0
    finally:
        px4.close()
        stop.set()
        th.join(10.0)


def test_lockstep_timeout_steps_once_per_timeout(server, instance_of):
    """Without answers an engaged lockstep steps once per timeout, each such step a counted
    stall: the steps and the stalls advance together, never faster than one per timeout."""
    cfg = server(speed_factor=1.0, lockstep_timeout_s=0.2)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        px4.next_sensor()
        px4.actuate(armed=False)
        wait_for(lambda: inst.stats.lockstep_stalls >= 1, 30.0, "the first stall")
        steps0, stalls0, t0 = inst.stats.steps, inst.stats.lockstep_stalls, time.monotonic()
        wait_for(lambda: inst.stats.lockstep_stalls >= stalls0 + 4, 60.0, "four more stalls")
        steps, stalls = inst.stats.steps - steps0, inst.stats.lockstep_stalls - stalls0
        elapsed = time.monotonic() - t0
    finally:
        px4.close()
    assert abs(steps - stalls) <= 1  # every step without an answer is a stall (read racily: 1)
    assert steps <= elapsed / 0.2 + 2  # never faster than once per timeout


def test_free_running_lockstep_throughput(server, instance_of, capsys):
    """K = 0: lockstep as fast as PX4 answers; 500 steps, each answered, none stalled (the
    steps per second are ``make bench``'s, ``benchmarks/bench_px4.py``)."""
    cfg = server(speed_factor=0.0)
    inst = instance_of[0]
    px4 = FakePx4(cfg.base_port)
    try:
        t0 = time.monotonic()
        for _ in range(500):
            assert px4.next_sensor(timeout=30.0) is not None
            px4.actuate(armed=False)
        rate = 500 / (time.monotonic() - t0)
    finally:
        px4.close()
    with capsys.disabled():
        print(f"\nlockstep K=0 with fake PX4: {rate:.0f} steps/s = {rate / 250:.1f}x real time")
    assert inst.stats.lockstep_stalls == 0


# -- errors -------------------------------------------------------------------------------------
def test_port_in_use_is_a_clear_error():
    taken = TcpListener("127.0.0.1", 0)
    try:
        with pytest.raises(PortInUseError, match=f"{taken.port}.*already in use"):
            open_instances(Px4SimConfig(base_port=taken.port))
        assert sim_main(["--px4", "--sim-port", str(taken.port)]) == 2
    finally:
        taken.close()


def test_missing_serial_device_is_a_clear_error(capsys):
    with pytest.raises(SerialDeviceError, match="does not exist"):
        open_instances(Px4SimConfig(serial="/dev/ttyNO_SUCH_BOARD"))
    assert sim_main(["--px4", "--serial", "/dev/ttyNO_SUCH_BOARD", "--baud", "921600"]) == 2
    assert "/dev/ttyNO_SUCH_BOARD does not exist" in capsys.readouterr().err


def test_hitl_config_rules():
    with pytest.raises(ValueError, match="real time"):
        Px4SimConfig(serial="/dev/ttyACM0", speed_factor=2.0)
    with pytest.raises(ValueError, match="instances"):
        Px4SimConfig(serial="/dev/ttyACM0", instances=2)


# -- pacing -------------------------------------------------------------------------------------
def _pacing_run(k: float, seconds: float) -> dict:
    """In a child process: server at K plus a lockstep fake PX4 for ``seconds`` wall s."""
    cfg = Px4SimConfig(base_port=free_port(), speed_factor=k)
    stop, ready = threading.Event(), threading.Event()
    th = threading.Thread(target=serve, args=(cfg, stop, ready), daemon=True)
    t_start = time.monotonic()  # before the server's pacer starts: an outer bound
    th.start()
    assert ready.wait(10.0)
    px4 = FakePx4(cfg.base_port)
    try:
        first = px4.next_sensor()
        px4.actuate(armed=False)
        w0, s0 = time.monotonic(), first.time_usec
        last, w1 = first, w0
        for _ in range(2_000_000):
            msg = px4.next_sensor()
            w1 = time.monotonic()
            last = msg
            if w1 - w0 >= seconds:
                break
            px4.actuate(armed=False)
    finally:
        px4.close()
        stop.set()
        th.join(10.0)
    sim = (last.time_usec - s0) * 1e-6
    return {
        "k": k,
        "sim_s": sim,
        "wall_s": w1 - w0,
        "error": sim / (k * (w1 - w0)) - 1.0,
        "sim_end_s": last.time_usec * 1e-6,
        "wall_since_start_s": w1 - t_start,
    }


def test_pacing_never_ahead_of_k():
    """Paced at K, simulated time never runs ahead of K × wall (plus the debt the pacer may
    catch up, its ``max_lag_s`` of 0.5 wall s): a bound that holds on a loaded machine. The
    accuracy (within 2 % of K over 30 s on a quiet machine) is ``make bench``'s
    (``benchmarks/bench_timing.py``)."""
    for k in (0.5, 4.0):
        r = _pacing_run(k, 2.0)
        assert r["sim_s"] > 0.0, r
        assert r["sim_end_s"] <= k * (r["wall_since_start_s"] + 0.5) + 0.008, r


def test_instance_weather_per_vehicle_and_bad_spec(capsys):
    """`--instance-weather I:N,E,TURB,SEV` gives instance I its own weather (the config's
    dynamics.jsbsim.f / .e under `fly --start-px4`); a bad spec is one line and exit 2."""
    from sim_bridge.__main__ import parse_px4_args

    cfg = parse_px4_args(["--px4", "--instances", "2", "--instance-weather", "1:0,2,dryden,3"])
    assert cfg.weather_of(0).turbulence == "none"
    w = cfg.weather_of(1)
    assert (w.wind_east_mps, w.turbulence, w.severity) == (2.0, "dryden", 3)
    for bad in ("2:0,0,none,0", "1:0,0,fog,3", "1:0,0", "x:0,0,none,0", "1:nan,0,none,0"):
        with pytest.raises(SystemExit) as exc:
            parse_px4_args(["--px4", "--instances", "2", "--instance-weather", bad])
        assert exc.value.code == 2
        assert "--instance-weather" in capsys.readouterr().err


def test_actuator_messages_behind_garbage_are_all_parsed():
    """Garbage in PX4's byte stream costs the frames it swallows, never the ones after it.

    The parser used to be pymavlink's non-robust mode: after the first bad prefix each read
    consumed one byte, so the HIL_ACTUATOR_CONTROLS behind garbage were never seen and
    lockstep stepped once per timeout (``make fuzz``: 0.32 s of physics in 117 s).
    """
    import random

    from sim_bridge.px4sim.server import Px4SimInstance

    inst = Px4SimInstance(Px4SimConfig(speed_factor=0.0, prearm="free"), 0)
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rng = random.Random(3)
    controls = [0.0] * 16
    n = 200
    for i in range(n):
        garbage = bytes(rng.randrange(256) for _ in range(rng.randrange(1, 60)))
        garbage = garbage.replace(b"\xfd", b"\x00").replace(b"\xfe", b"\x00")  # no fake header
        frame = mavlink.MAVLink_hil_actuator_controls_message(i, controls, 129, 1).pack(mav)
        inst._receive(garbage + frame)
    assert inst.lockstep.received == n
    assert inst._parser.buf_len() == 0  # nothing left behind to parse later
