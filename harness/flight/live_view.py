"""``evade fly --view``: the ground station's picture live in a browser (loopback only).

:class:`LiveView` is an observer of :class:`groundstation.station.GroundStation` (its
``observer`` hook): it sees exactly what the ground station sees — each of f's telemetry
samples (both UAVs as :meth:`groundstation.vehicle_link.VehicleLink.state` converts them to the
scenario frame: X North, Y East, metres; heading in degrees from North), each phase
transition, and f's decisions (the action its :class:`agent.episode.EpisodeAgent` chose) —
so it works the same against the emulator, PX4 SITL or a Pixhawk.

Costs to the episode loop: the hook runs in the event loop and only converts the two
telemetry pictures (what the station does on every sample anyway) and appends one tuple to a
deque. Everything else — the model, JSON, HTTP — runs in the server's own threads. When more
than :data:`INBOX_CAP` samples wait for the server thread, new samples are dropped (counted
in ``dropped``), never waited for; phase transitions are never dropped.

Open point (``python -m benchmarks view``, docs/live_view.md): the server's threads take the
GIL about 10 times per wall second (draining the inbox, one SSE message per client). On a
saturated machine a thread that holds the GIL and is then descheduled by the OS stalls the
event loop until it runs again; measured at load averages of 20–38 on 2 cores the view with
no page open was not distinguishable from no view, with a reader on ``/events`` the lateness
estimates were worse but their intervals held 0. If a quiet machine shows the stream costing
the loop, the next step is the server in its own process fed through a non-blocking pipe
(the hook: one ``os.write``, EAGAIN counted as a dropped sample).

The server (``http.server`` in a thread) binds 127.0.0.1 only and answers requests whose
``Host`` header names the loopback (no DNS rebinding):

* ``/`` — one self-contained HTML page (inline SVG and script, nothing from a CDN): the
  region, both goal circles, both loiter circles, both UAVs with heading and track, e's
  collision circle and attack circles (eq. 4: attack probability 1 and 0.5), f's decision
  points, the phase, f's last action, the tally of endings;
* ``/events`` — Server-Sent Events, at most one message per :data:`PUMP_S` wall s: the
  state plus the track points and decisions new since the previous message (``reset`` when
  a new episode began);
* ``/state.json`` — the whole state now (the current episode's tracks in full).
"""

from __future__ import annotations

import json
import math
import threading
import time
from collections import Counter, deque
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path
from typing import Any

from agent.mdp import ACTION_NAMES, Scenario
from groundstation.episode_types import Phase, Transition
from groundstation.station import GroundStation

HOST = "127.0.0.1"
INBOX_CAP = 4096
"""Samples that may wait for the server thread; further samples are dropped until it drains."""
TRACK_CAP = 20_000
"""Track points kept per vehicle and episode (10 Hz of autopilot time: > 30 min)."""
PUMP_S = 0.1
"""Wall s between the server thread's drains of the inbox (and SSE messages)."""
LOG_LINES = 12
"""Phase transitions shown on the page."""
NOT_COUNTED = "not counted"
"""The tally's name for aborted / link-lost episodes (ABORT transitions)."""


class LiveViewError(RuntimeError):
    """The view could not start (the port is taken or not allowed)."""


def attack_radii(scale: float) -> list[tuple[float, float]]:
    """(probability, distance m) of eq. 4, P = min(1, exp(1 − d / scale)), for P = 1 and 0.5."""
    return [(1.0, scale), (0.5, scale * (1.0 + math.log(2.0)))]


class LiveView:
    """A live web view of a ground station's episodes; ``observe`` is the station's hook.

    Args:
        scenario: the scenario the station flies (region, goals, loiter points; metres).
        port: TCP port on 127.0.0.1; 0 lets the system choose (see :attr:`url`).
    """

    def __init__(self, scenario: Scenario, port: int = 0) -> None:
        self.scenario, self.port = scenario, port
        self.dropped = 0  # samples dropped because the server thread lagged
        self.errors = 0  # observer calls that failed (never raised into the episode loop)
        self._inbox: deque[tuple[Any, ...]] = deque()
        self._lock = threading.Lock()
        self._cond = threading.Condition(self._lock)
        self._closing = False
        self._server: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        self._clients = 0
        # the model (server side, under _lock)
        self._seq = 0
        self._episode = 0  # MISSION_LOITER transitions seen (0: before the first episode)
        self._phase: dict[str, Any] = {"name": "waiting", "detail": "", "time": None}
        self._tracks: dict[str, list[list[float]]] = {"f": [], "e": []}
        self._decisions: list[list[float]] = []  # [t, x, y, action] at f, this episode
        self._last_decision: tuple[int, int] | None = None
        self._action: dict[str, Any] | None = None
        self._now: dict[str, dict[str, Any] | None] = {"f": None, "e": None}
        self._tally: Counter[str] = Counter()
        self._log: deque[dict[str, Any]] = deque(maxlen=LOG_LINES)
        self._static = {
            **scenario._asdict(),
            "attack_radii": attack_radii(scenario.attack_scale),
            "actions": list(ACTION_NAMES),
        }

    # -- the station's hook (event loop) -----------------------------------------------------

    def observe(self, kind: str, gs: GroundStation) -> None:
        """The ground station's observer: never blocks, never raises into the episode loop."""
        try:
            if kind == "phase":
                self._inbox.append(("phase", gs.transitions[-1]))
                return
            if len(self._inbox) >= INBOX_CAP:
                self.dropped += 1
                return
            f = gs.f.state() if gs.f.tel.complete else None
            e = gs.e.state() if gs.e.tel.complete else None
            agent = gs.agent
            stats = getattr(agent, "stats", None)
            decision = (stats.steps, agent.action) if stats is not None else None
            self._inbox.append(("sample", f, e, gs.f.tel.mode, gs.e.tel.mode, decision))
        except Exception:  # a view must never end an episode
            self.errors += 1

    # -- server lifecycle --------------------------------------------------------------------

    @property
    def url(self) -> str:
        """http://127.0.0.1:PORT/ (the bound port once started)."""
        return f"http://{HOST}:{self.port}/"

    def start(self) -> str:
        """Bind and serve in a daemon thread; the page's URL.

        Raises:
            LiveViewError: the port cannot be bound (one line saying which and why).
        """
        view = self

        class Server(ThreadingHTTPServer):
            daemon_threads = True
            block_on_close = False

            def service_actions(self) -> None:
                view._pump()

        try:
            self._server = Server((HOST, self.port), _handler(self))
        except (OSError, OverflowError) as exc:
            raise LiveViewError(
                f"--view-port {self.port}: cannot serve on {HOST}: "
                f"{getattr(exc, 'strerror', None) or exc}"
            ) from None
        self.port = self._server.server_address[1]
        self._thread = threading.Thread(
            target=self._server.serve_forever,
            kwargs={"poll_interval": PUMP_S},
            name="evade-live-view",
            daemon=True,
        )
        self._thread.start()
        return self.url

    def close(self, linger: float = 1.0) -> None:
        """Stop serving; open pages get a last message saying the run ended (≤ ``linger`` s)."""
        if self._server is None:
            return
        self._pump()
        with self._cond:
            self._closing = True
            self._seq += 1
            self._cond.notify_all()
        deadline = time.monotonic() + linger
        while self._clients and time.monotonic() < deadline:
            time.sleep(0.02)
        self._server.shutdown()
        self._server.server_close()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self._server = None

    def __enter__(self) -> LiveView:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- the model (server threads) ----------------------------------------------------------

    def _pump(self) -> None:
        """Move what the hook queued into the model (in order)."""
        with self._cond:
            changed = False
            while True:
                try:
                    item = self._inbox.popleft()
                except IndexError:
                    break
                changed = True
                if item[0] == "phase":
                    self._on_phase(item[1])
                else:
                    self._on_sample(*item[1:])
            if changed:
                self._seq += 1
                self._cond.notify_all()

    def _on_phase(self, tr: Transition) -> None:
        self._phase = {"name": tr.phase.value, "detail": tr.detail, "time": tr.time}
        self._log.append({"time": tr.time, "phase": tr.phase.value, "detail": tr.detail})
        if tr.phase == Phase.MISSION_LOITER:  # a new episode
            self._episode += 1
            self._tracks = {"f": [], "e": []}
            self._decisions, self._last_decision, self._action = [], None, None
        elif tr.phase == Phase.END:
            self._tally[tr.detail] += 1
        elif tr.phase == Phase.ABORT:
            self._tally[NOT_COUNTED] += 1

    def _on_sample(
        self, f: Any, e: Any, mode_f: str, mode_e: str, decision: tuple[int, int] | None
    ) -> None:
        for name, st, mode in (("f", f, mode_f), ("e", e, mode_e)):
            if st is None:
                continue
            self._now[name] = {
                "time": st.time,
                "x": round(st.x, 2),
                "y": round(st.y, 2),
                "height": round(st.height, 2),
                "speed": round(st.speed, 2),
                "heading": round(st.heading, 1),
                "mode": mode,
            }
            track = self._tracks[name]
            if len(track) < TRACK_CAP:
                track.append([st.time, round(st.x, 2), round(st.y, 2)])
        if (
            self._phase["name"] == Phase.DECIDE.value
            and decision is not None
            and f is not None
            and decision != self._last_decision
        ):
            self._last_decision = decision
            steps, action = decision
            name = ACTION_NAMES[action] if 0 <= action < len(ACTION_NAMES) else "none"
            self._action = {"name": name, "index": action, "decision": steps + 1, "time": f.time}
            self._decisions.append([f.time, round(f.x, 2), round(f.y, 2), action])

    def _message(self, cur: dict[str, int]) -> dict[str, Any]:
        """The state, with the points new since cursor ``cur`` (updated); under the lock."""
        reset = cur.get("episode") != self._episode
        nf, ne, nd = (0, 0, 0) if reset else (cur["f"], cur["e"], cur["d"])
        tf, te = self._tracks["f"], self._tracks["e"]
        msg = {
            "seq": self._seq,
            "episode": self._episode,
            "reset": reset,
            "phase": self._phase,
            "action": self._action,
            "now": self._now,
            "tally": dict(self._tally),
            "ended": sum(self._tally.values()),
            "log": list(self._log),
            "dropped": self.dropped,
            "closed": self._closing,
            "track": {"f": tf[nf:], "e": te[ne:]},
            "decisions": self._decisions[nd:],
        }
        if reset:
            msg["scenario"] = self._static
        cur.update(
            seq=self._seq, episode=self._episode, f=len(tf), e=len(te), d=len(self._decisions)
        )
        return msg

    def snapshot(self) -> dict[str, Any]:
        """The whole state now (as ``/state.json`` serves it)."""
        self._pump()
        with self._cond:
            return self._message({})

    def _next(self, cur: dict[str, int], timeout: float) -> dict[str, Any] | None:
        """The next message for an SSE client at ``cur``, or None after ``timeout`` wall s."""
        with self._cond:
            if cur.get("seq") == self._seq:
                self._cond.wait(timeout)
            if cur.get("seq") == self._seq:
                return None
            return self._message(cur)


PAGE = Path(__file__).with_name("live_view.html")
"""The page: one self-contained HTML file (inline CSS, SVG and script)."""


def _handler(view: LiveView) -> type[BaseHTTPRequestHandler]:
    page = PAGE.read_bytes()

    class Handler(BaseHTTPRequestHandler):
        server_version = "evade-live-view"

        def log_message(self, format: str, *args: Any) -> None:
            return  # quiet: fly's console is the progress bar

        def _send(self, code: int, body: bytes, ctype: str) -> None:
            self.send_response(code)
            self.send_header("Content-Type", ctype)
            self.send_header("Content-Length", str(len(body)))
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            self.wfile.write(body)

        def do_GET(self) -> None:  # http.server's name
            host = (self.headers.get("Host") or "").rsplit(":", 1)[0]
            if host not in ("127.0.0.1", "localhost"):  # DNS rebinding: only loopback names
                self._send(403, b"loopback only\n", "text/plain")
                return
            path = self.path.split("?", 1)[0]
            if path in ("/", "/index.html"):
                self._send(200, page, "text/html; charset=utf-8")
            elif path == "/state.json":
                self._send(200, json.dumps(view.snapshot()).encode(), "application/json")
            elif path == "/events":
                self._events()
            else:
                self._send(404, b"not found\n", "text/plain")

        def _events(self) -> None:
            self.send_response(200)
            self.send_header("Content-Type", "text/event-stream")
            self.send_header("Cache-Control", "no-store")
            self.end_headers()
            cur: dict[str, int] = {}
            view._pump()
            with view._cond:
                view._clients += 1
            try:
                quiet = time.monotonic()
                while True:
                    msg = view._next(cur, timeout=1.0)
                    if msg is not None:
                        self.wfile.write(b"data: " + json.dumps(msg).encode() + b"\n\n")
                        quiet = time.monotonic()
                        if msg["closed"]:
                            break
                    elif time.monotonic() - quiet > 15.0:
                        self.wfile.write(b": keep-alive\n\n")
                        quiet = time.monotonic()
                    self.wfile.flush()
                    time.sleep(PUMP_S)  # at most one message per PUMP_S wall s per client
            except (BrokenPipeError, ConnectionResetError):
                pass
            finally:
                with view._cond:
                    view._clients -= 1

    return Handler
