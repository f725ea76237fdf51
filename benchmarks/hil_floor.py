"""The floor of a lockstep HIL simulator's step here: the exchange with PX4 and JSBSim's step, and
nothing else (issue 29 item 3; run by ``python -m benchmarks.bench_hil_step --floor``).

A stand-in for ``python -m sim_bridge --px4`` on the same TCP ports and the same lockstep: for
each instance, at every step, one ``send`` of one step's frames (HIL_SENSOR and
HIL_STATE_QUATERNION every step, HIL_GPS every ``GPS_EVERY`` steps, built once: the bytes of a
compiled step would differ only in their fields), then reads until PX4's HIL_ACTUATOR_CONTROLS
(frames walked by their length bytes), then one ``fdm.run()`` of the HIL's JSBSim model
(``--fdm``; trimmed and free, as :func:`benchmarks.bench_jsbsim.bare_steps_per_s`). No sensor
model, no frame packing, no parsing, no world clock: what no Python change to the simulator could
remove, so its CPU per simulated second is a lower bound for the simulator's.

``--mode threads``: one thread per instance, blocking ``recv`` (the simulator's layout, one
GIL). ``--mode select``: one thread steps every instance: all sends, then ``select`` until every
answer is in, then every FDM step (what a single-threaded simulator would cost).

``python -m benchmarks.hil_floor --port-base P --instances N [--mode threads|select] [--fdm]``
"""

from __future__ import annotations

import argparse
import select
import socket
import sys
import threading

from pymavlink.dialects.v20 import common as mavlink

GPS_EVERY = 25  # 10 Hz of GPS at 250 Hz of steps (sim_bridge/px4sim/config.py)
ACTUATORS_ID = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS


def step_bytes() -> tuple[bytes, bytes]:
    """One step's frames without and with HIL_GPS (MAVLink 2, as the simulator sends them)."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=51)
    mav.robust_parsing = True
    sensor = mav.hil_sensor_encode(
        1_000_000, 0.1, -0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 488.0, 25.0,
        0x1FFF, 0,
    ).pack(mav)  # fmt: skip
    state = mav.hil_state_quaternion_encode(
        1_000_000, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 473_977_000, 85_455_000, 488_000,
        1500, 0, 0, 1500, 1500, 0, 0, -981,
    ).pack(mav)  # fmt: skip
    gps = mav.hil_gps_encode(
        1_000_000, 3, 473_977_000, 85_455_000, 488_000, 100, 100, 1500, 1500, 0, 0, 9000, 10
    ).pack(mav)  # fmt: skip
    return sensor + state, sensor + state + gps


def _fdm():  # a jsbsim.FGFDMExec, trimmed and free
    from benchmarks.bench_jsbsim import _vehicle
    from sim_bridge.dynamics import steady_thrust_for_speed

    fdm = _vehicle("python", 250.0)._fdm
    fdm["fcs/throttle-cmd-norm"] = steady_thrust_for_speed(15.0)
    fdm["fcs/elevator-cmd-norm"] = -0.18
    return fdm


class _Answers:
    """PX4's bytes of one link, walked by the frames' length bytes: whole HIL_ACTUATOR_CONTROLS
    frames counted."""

    def __init__(self) -> None:
        self.buf = b""

    def feed(self, data: bytes) -> int:
        buf = self.buf + data
        i, n, got = 0, len(buf), 0
        while n - i >= 12:
            if buf[i] != 0xFD:  # not a MAVLink 2 frame start: skip a byte
                i += 1
                continue
            end = i + 12 + buf[i + 1] + (13 if buf[i + 2] & 1 else 0)
            if end > n:
                break
            got += buf[i + 7] == ACTUATORS_ID and buf[i + 8] == 0 and buf[i + 9] == 0
            i = end
        self.buf = buf[i:]
        return got


def _serve_threads(conns: list[socket.socket], fdm: bool) -> None:
    plain, with_gps = step_bytes()

    def one(conn: socket.socket) -> None:
        model = _fdm() if fdm else None
        answers, step = _Answers(), 0
        send, recv = conn.send, conn.recv
        while True:
            send(with_gps if step % GPS_EVERY == 0 else plain)
            got = 0
            while not got:
                data = recv(65536)
                if not data:
                    return
                got = answers.feed(data)
            if model is not None:
                model.run()
            step += 1

    threads = [threading.Thread(target=one, args=(c,), daemon=True) for c in conns]
    for t in threads:
        t.start()
    for t in threads:
        t.join()


def _serve_select(conns: list[socket.socket], fdm: bool) -> None:
    plain, with_gps = step_bytes()
    models = [_fdm() if fdm else None for _ in conns]
    answers = {c.fileno(): _Answers() for c in conns}
    by_fd = {c.fileno(): c for c in conns}
    step = 0
    while True:
        out = with_gps if step % GPS_EVERY == 0 else plain
        for c in conns:
            c.send(out)
        waiting = set(by_fd)
        while waiting:
            ready, _, _ = select.select(list(waiting), [], [], 10.0)
            if not ready:
                return
            for fd in ready:
                data = by_fd[fd].recv(65536)
                if not data:
                    return
                if answers[fd].feed(data):
                    waiting.discard(fd)
        for m in models:
            if m is not None:
                m.run()
        step += 1


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m benchmarks.hil_floor", description=__doc__)
    p.add_argument("--port-base", type=int, required=True)
    p.add_argument("--instances", type=int, default=2)
    p.add_argument("--mode", choices=("threads", "select"), default="threads")
    p.add_argument("--fdm", action="store_true", help="one JSBSim step per HIL step")
    a = p.parse_args(argv)
    listeners = []
    for i in range(a.instances):
        ls = socket.socket()
        ls.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        ls.bind(("127.0.0.1", a.port_base + i))
        ls.listen(1)
        listeners.append(ls)
    conns = []
    for ls in listeners:
        ls.settimeout(30.0)
        conn, _ = ls.accept()
        conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        conns.append(conn)
    (_serve_threads if a.mode == "threads" else _serve_select)(conns, a.fdm)
    return 0


if __name__ == "__main__":
    sys.exit(main())
