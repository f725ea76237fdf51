"""``evade fly --view``: the ground station's picture live in a browser (loopback only).

:class:`LiveView` is an observer of :class:`groundstation.station.GroundStation` (its
``observer`` hook): it sees exactly what the ground station sees — each of f's telemetry
samples (both UAVs as :meth:`groundstation.vehicle_link.VehicleLink.state` converts them to the
scenario frame: X North, Y East, metres; heading in degrees from North), each phase
transition, and f's decisions (the action its :class:`agent.episode.EpisodeAgent` chose) —
so it works the same against the emulator, PX4 SITL or a Pixhawk.

The page's server runs in a process of its own (:mod:`harness.flight.live_view_server`, started
and stopped by :func:`common.processes.spawn` / :func:`common.processes.terminate`): its clients
share neither the process nor the event loop (nor the GIL) of the ground station (issue 23).
The hook encodes the sample as one JSON line (:mod:`harness.flight.live_view_model`); every
:data:`BATCH_S` wall s (and at each phase) the lines gathered go with one non-blocking ``send``
on a unix SOCK_SEQPACKET socket: when the socket is full (the view lags) the samples are
dropped and counted (:attr:`LiveView.dropped`, shown on the page), never waited for. Phase
transitions are kept (at most :data:`PENDING_CAP`) and sent, in order, with the next send. If
the view process dies, the run goes on: the hook says so once (``say``) and does nothing more.

The view binds 127.0.0.1 only and answers requests whose ``Host`` header names the loopback
(no DNS rebinding), at most 64 connections at a time, each with deadlines (docs/live_view.md):

* ``/`` — one self-contained HTML page (inline SVG and script, nothing from a CDN): the
  region, both goal circles, both loiter circles, both UAVs with heading and track, e's
  collision circle and attack circles (eq. 4: attack probability 1 and 0.5), f's decision
  points, the phase, f's last action, the tally of endings;
* ``/events`` — Server-Sent Events, at most one message per 0.1 wall s: the state plus the
  track points and decisions new since the previous message (``reset`` when a new episode
  began);
* ``/state.json`` — the whole state now (the current episode's tracks in full).
"""

from __future__ import annotations

import asyncio
import contextlib
import http.client
import json
import math
import os
import select
import shutil
import socket
import subprocess
import sys
import tempfile
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path
from typing import Any

from agent.mdp import Scenario
from common.processes import REGISTRY, spawn, terminate
from groundstation.station import GroundStation
from harness.flight.live_view_model import NOT_COUNTED, static_of

__all__ = ["HOST", "NOT_COUNTED", "LiveView", "LiveViewError", "attack_radii", "encode"]

HOST = "127.0.0.1"
PENDING_CAP = 256
"""Phase transitions kept while the view's socket is full; beyond it they are dropped too."""
BATCH_S = 0.1
"""Wall s the hook gathers samples before one send (a phase is sent at once): the view sends at
most one message per 0.1 wall s anyway; fewer system calls and wake-ups of the view process,
each of which can hand the core to it."""
BATCH_MAX = 64
"""Updates per message on the socket at most."""
SNDBUF = 1 << 20
"""The update socket's send buffer asked for (bytes; the kernel caps it at wmem_max)."""
START_TIMEOUT_S = 60.0
"""Wall s the view process may take to bind and say its port (a loaded machine)."""
DETAIL_CAP = 1000
"""Characters of a transition's detail sent to the view."""


class LiveViewError(RuntimeError):
    """The view could not start (the port is taken or not allowed) or does not answer."""


def attack_radii(scale: float) -> list[tuple[float, float]]:
    """(probability, distance m) of eq. 4, P = min(1, exp(1 − d / scale)), for P = 1 and 0.5."""
    return [(1.0, scale), (0.5, scale * (1.0 + math.log(2.0)))]


def _st(link: Any) -> list[float] | None:
    if not link.tel.complete:
        return None
    st = link.state()
    return [st.time, round(st.x, 2), round(st.y, 2), round(st.height, 2), round(st.speed, 2),
            round(st.heading, 1)]  # fmt: skip


def encode(kind: str, gs: GroundStation, dropped: int = 0) -> bytes | None:
    """The station's picture as one update (:mod:`harness.flight.live_view_model`'s format);
    None for a sample without f's or e's picture complete."""
    if kind == "phase":
        tr = gs.transitions[-1]
        return json.dumps({"k": "p", "phase": tr.phase.value, "detail": tr.detail[:DETAIL_CAP],
                           "time": tr.time, "n": dropped}).encode()  # fmt: skip
    f, e = _st(gs.f), _st(gs.e)
    if f is None and e is None:
        return None
    agent = gs.agent
    stats = getattr(agent, "stats", None)
    decision = [stats.steps, agent.action] if agent is not None and stats is not None else None
    return json.dumps({"k": "s", "f": f, "e": e, "mf": gs.f.tel.mode, "me": gs.e.tel.mode,
                       "d": decision, "n": dropped}).encode()  # fmt: skip


class LiveView:
    """A live web view of a ground station's episodes; ``observe`` is the station's hook.

    Args:
        scenario: the scenario the station flies (region, goals, loiter points; metres).
        port: TCP port on 127.0.0.1; 0 lets the system choose (see :attr:`url`).
        say: called once, with one line, if the view process dies during the run (default:
            stderr).
        options: more options of the view process (``--max-connections``, ``--header-timeout``,
            ``--write-timeout``, ``--client-queue``, ``--linger``: :mod:`.live_view_server`).
    """

    def __init__(
        self,
        scenario: Scenario,
        port: int = 0,
        say: Callable[[str], None] | None = None,
        options: list[str] | None = None,
    ) -> None:
        self.scenario, self.port = scenario, port
        self.say = say or (lambda line: print(line, file=sys.stderr, flush=True))
        self.options = list(options or [])
        self.dropped = 0  # samples dropped because the view's socket was full
        self.sent = 0  # updates the view's socket took
        self.errors = 0  # observer calls that failed (never raised into the episode loop)
        self.dead = False  # the view process ended during the run (said once)
        self.pid: int | None = None  # the view process
        self._proc: subprocess.Popen[bytes] | None = None
        self._sock: socket.socket | None = None
        self._out: deque[tuple[bytes, bool]] = deque()  # (update, kept?) not sent yet, in order
        self._last = 0.0  # wall s (monotonic) of the last send
        self._timer_at = 0.0  # a flush is scheduled on the event loop until then (wall s)
        self._sync = 0

    # -- the station's hook (event loop) -----------------------------------------------------

    def observe(self, kind: str, gs: GroundStation) -> None:
        """The ground station's observer: never blocks, never raises into the episode loop."""
        if self._sock is None:
            return
        try:
            msg = encode(kind, gs, self.dropped)
        except Exception:  # a view must never end an episode
            self.errors += 1
            return
        if msg is None:
            return
        self._out.append((msg, kind == "phase"))
        due = time.monotonic() - self._last >= BATCH_S
        if kind == "phase" or due or len(self._out) >= BATCH_MAX:
            self.flush()
        elif time.monotonic() > self._timer_at:  # the last samples before a pause: BATCH_S later
            with contextlib.suppress(RuntimeError):  # no event loop: the next call sends
                asyncio.get_running_loop().call_later(BATCH_S, self._timed_flush)
                self._timer_at = time.monotonic() + BATCH_S + 1.0  # (a closed loop's never ran)

    def _timed_flush(self) -> None:
        self._timer_at = 0.0
        if self._out:
            self.flush()

    def flush(self) -> bool:
        """Send what waits, in order, in messages of up to :data:`BATCH_MAX` updates, each with
        one non-blocking ``send``. On a full socket the samples are dropped (counted in
        :attr:`dropped`) and the phases kept (at most :data:`PENDING_CAP`); True if all went."""
        sock = self._sock
        if sock is None:
            return False
        self._last = time.monotonic()
        try:
            while self._out:
                n = min(len(self._out), BATCH_MAX)
                sock.send(b"\n".join(self._out[i][0] for i in range(n)))
                for _ in range(n):
                    self._out.popleft()
                self.sent += n
            return True
        except BlockingIOError:  # full: the view lags; the flight does not wait for it
            kept = deque(item for item in self._out if item[1])
            self.dropped += len(self._out) - len(kept)
            while len(kept) > PENDING_CAP:
                kept.popleft()
                self.dropped += 1
            self._out = kept
        except OSError:  # EPIPE, ECONNRESET: the view process is gone
            self._died()
        return False

    def _died(self) -> None:
        if self.dead:
            return
        self.dead = True
        if self._sock is not None:
            self._sock.close()
            self._sock = None
        rc = self._proc.poll() if self._proc is not None else None
        status = f"exit status {rc}" if rc is not None else "its socket closed"
        self.say(f"live view: the view process ended ({status}); the run goes on without it")

    # -- lifecycle ---------------------------------------------------------------------------

    @property
    def url(self) -> str:
        """http://127.0.0.1:PORT/ (the bound port once started)."""
        return f"http://{HOST}:{self.port}/"

    def start(self) -> str:
        """Start the view process, connect its update socket; the page's URL.

        Raises:
            LiveViewError: the port cannot be bound (one line saying which and why), or the
                view process did not start.
        """
        if not 0 <= self.port <= 65535:
            raise LiveViewError(f"--view-port {self.port}: not a TCP port (0-65535)")
        folder = Path(tempfile.mkdtemp(prefix="evade-view-"))  # 0700: this user only
        ipc = folder / "updates"
        static = static_of(self.scenario, attack_radii(self.scenario.attack_scale))
        argv = [sys.executable, "-m", "harness.flight.live_view_server", "--port", str(self.port),
                "--ipc", str(ipc), "--static", json.dumps(static), *self.options]  # fmt: skip
        try:
            self._proc = spawn(argv, stdout=subprocess.PIPE, env={**os.environ})
            REGISTRY.add(self)
            first = self._first_line()
            if "error" in first:
                raise LiveViewError(str(first["error"]))
            self.port, self.pid = int(first["port"]), int(first["pid"])
            sock = socket.socket(socket.AF_UNIX, socket.SOCK_SEQPACKET)
            with contextlib.suppress(OSError):
                sock.setsockopt(socket.SOL_SOCKET, socket.SO_SNDBUF, SNDBUF)
            sock.connect(str(ipc))
            sock.setblocking(False)
            self._sock = sock
        except BaseException:
            self.close(linger=0.0)
            raise
        finally:
            shutil.rmtree(folder, ignore_errors=True)
        return self.url

    def _first_line(self) -> dict[str, Any]:
        proc = self._proc
        assert proc is not None and proc.stdout is not None
        deadline = time.monotonic() + START_TIMEOUT_S
        buf = b""
        while b"\n" not in buf:
            left = deadline - time.monotonic()
            if left <= 0 or not select.select([proc.stdout], [], [], left)[0]:
                raise LiveViewError(f"the live view did not start within {START_TIMEOUT_S:g} s")
            chunk = os.read(proc.stdout.fileno(), 4096)
            if not chunk:
                raise LiveViewError(
                    f"the live view process ended at its start: {buf.decode(errors='replace')}"
                )
            buf += chunk
        for line in buf.decode(errors="replace").splitlines():
            with contextlib.suppress(ValueError):
                got = json.loads(line)
                if isinstance(got, dict):
                    return got
        raise LiveViewError(f"the live view said {buf[:200]!r}, not its port")

    def close(self, linger: float = 1.0) -> None:
        """End the updates: open pages get a last message saying the run ended (≤ ``linger``
        wall s), then the view process exits (or is stopped)."""
        if self._sock is not None:
            deadline = time.monotonic() + linger
            while not self.flush() and self._sock and self._out and time.monotonic() < deadline:
                time.sleep(0.01)  # the last phases, bounded
        sock, self._sock = self._sock, None
        if sock is not None:
            sock.close()  # EOF: the view sends "closed" and exits
        proc, self._proc = self._proc, None
        if proc is not None:
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.wait(linger + 5.0)
            terminate(proc, grace=2.0)
            if proc.stdout is not None:
                proc.stdout.close()
        REGISTRY.discard(self)

    def stop(self) -> None:
        """:class:`common.processes.Stoppable`: stop the view process (idempotent)."""
        self.close(linger=0.0)

    def __enter__(self) -> LiveView:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- reading the view back (tests, benchmarks) -------------------------------------------

    def get(self, path: str, timeout: float = 10.0) -> Any:
        """GET ``path`` of the view (JSON), as a client on the loopback would."""
        conn = http.client.HTTPConnection(HOST, self.port, timeout=timeout)
        try:
            conn.request("GET", path)
            resp = conn.getresponse()
            body = resp.read()
            if resp.status != 200:
                raise LiveViewError(f"{path}: HTTP {resp.status}")
            return json.loads(body)
        finally:
            conn.close()

    def status(self, timeout: float = 10.0) -> dict[str, Any]:
        """The view process's counters (connections, open, clients, refused, timed_out,
        slow_dropped, write_dropped, ...), asked for on the update socket: no HTTP connection,
        so a full connection cap cannot hide them (tests, benchmarks; not the hook).

        Raises:
            LiveViewError: the view is not running or did not answer within ``timeout`` s.
        """
        sock = self._sock
        if sock is None:
            raise LiveViewError("the live view is not running")
        deadline = time.monotonic() + timeout
        ask = json.dumps({"k": "status"}).encode()
        while True:
            try:
                sock.send(ask)
                break
            except BlockingIOError:
                if time.monotonic() > deadline:
                    raise LiveViewError("the live view's socket stayed full") from None
                time.sleep(0.01)
        while (left := deadline - time.monotonic()) > 0:
            if not select.select([sock], [], [], left)[0]:
                break
            data = sock.recv(1 << 16)
            if not data:
                raise LiveViewError("the live view process ended")
            got = json.loads(data)
            if "status" in got:
                return dict(got["status"])
        raise LiveViewError(f"the live view did not answer within {timeout:g} s")

    def snapshot(self, timeout: float = 30.0) -> dict[str, Any]:
        """The whole state (``/state.json``) once every update sent before this call is in.

        Raises:
            LiveViewError: the view is not running, or did not catch up within ``timeout`` s.
        """
        self._sync += 1
        marker = json.dumps({"k": "sync", "id": self._sync}).encode()
        deadline = time.monotonic() + timeout
        self._out.append((marker, True))  # after every update before it
        while not self.flush():
            if self._sock is None:
                raise LiveViewError("the live view is not running")
            if time.monotonic() > deadline:
                raise LiveViewError("the live view's socket stayed full")
            time.sleep(0.01)
        while True:
            state = dict(self.get("/state.json"))
            if state.get("sync", 0) >= self._sync:
                return state
            if time.monotonic() > deadline:
                raise LiveViewError(f"the live view did not catch up within {timeout:g} s")
            time.sleep(0.01)
