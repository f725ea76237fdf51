"""The live view (`evade fly --view`, harness/flight/live_view.py): what the ground station sees, in
a browser.

Unit tests drive the view's observer hook with a stand-in station (the model in this process, or
the view's own process through its update socket); the end-to-end tests fly
emulated episodes with the view on, load the page in headless Chromium (tests/browser.py,
DevTools protocol), check the screenshot's pixels against the positions the page shows, and
the page's tracks against the ground station's own picture, sample by sample.
"""

from __future__ import annotations

import asyncio
import http.client
import io
import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
import types
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from agent.mdp import ACTION_NAMES, Scenario
from common.types import VehicleState
from groundstation.episode_types import Phase, Transition
from harness.flight.live_view import NOT_COUNTED, LiveView, LiveViewError, attack_radii, encode
from harness.flight.live_view_model import ViewModel, static_of
from tests.browser import Chromium, require_chromium

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

F_COLOUR, E_COLOUR, REGION_COLOUR = (31, 119, 180), (214, 39, 40), (0x36, 0x45, 0x4F)


class _Link:
    def __init__(self) -> None:
        self.st: VehicleState | None = None
        self.tel = types.SimpleNamespace(complete=False, mode="MISSION")

    def state(self) -> VehicleState:
        assert self.st is not None
        return self.st


class LocalView:
    """The hook's encoding applied to the view's model in this process (no view process)."""

    def __init__(self, scn: Scenario) -> None:
        self.model = ViewModel(static_of(scn, attack_radii(scn.attack_scale)))

    def observe(self, kind: str, gs: Any) -> None:
        msg = encode(kind, gs)
        if msg is not None:
            self.model.apply(json.loads(msg))

    def snapshot(self) -> dict[str, Any]:
        return self.model.snapshot()


class FakeStation:
    """What the view reads of a GroundStation: f, e (tel, state()), transitions, agent."""

    def __init__(self, view: Any) -> None:
        self.view, self.f, self.e = view, _Link(), _Link()
        self.transitions: list[Transition] = []
        self.agent: Any = None

    def phase(self, phase: Phase, detail: str = "", t: float = 0.0) -> None:
        self.transitions.append(Transition(t, time.monotonic(), phase, detail))
        self.view.observe("phase", self)  # type: ignore[arg-type]

    def sample(self, t: float, f: tuple[float, float], e: tuple[float, float]) -> None:
        for link, (x, y) in ((self.f, f), (self.e, e)):
            link.st = VehicleState(x, y, 100.0, 15.0, 90.0, t)
            link.tel.complete = True
        self.view.observe("sample", self)  # type: ignore[arg-type]

    def decide(self, steps: int, action: int) -> None:
        if self.agent is None:
            self.agent = types.SimpleNamespace(stats=types.SimpleNamespace(steps=0), action=0)
        self.agent.stats.steps, self.agent.action = steps, action


def test_the_model_follows_the_station_phases_samples_and_decisions() -> None:
    view = LocalView(Scenario())
    gs = FakeStation(view)
    gs.phase(Phase.SETUP)
    gs.sample(1.0, (225.0, -100.0), (225.0, 700.0))  # before the first episode: episode 0
    gs.phase(Phase.MISSION_LOITER, t=2.0)
    gs.sample(2.0, (200.0, -120.0), (230.0, 690.0))
    gs.decide(4, 2)  # the agent still holds an old episode's decision: not shown outside DECIDE
    gs.sample(2.1, (201.0, -119.0), (231.0, 689.0))
    gs.phase(Phase.OFFBOARD, "entries", t=3.0)
    gs.phase(Phase.DECIDE, t=10.0)
    for i in range(30):  # three decisions, 10 samples each
        gs.decide(i // 10, (1, 3, 5)[i // 10])
        gs.sample(10.0 + 0.1 * i, (200.0, 1.5 * i), (250.0, 600.0 - 1.5 * i))
    gs.phase(Phase.END, "goal", t=13.0)
    snap = view.snapshot()
    assert snap["episode"] == 1 and snap["phase"]["name"] == "end"
    assert [p[0] for p in snap["track"]["f"]] == pytest.approx(
        [2.0, 2.1] + [10.0 + 0.1 * i for i in range(30)]
    )  # the episode's track only: the sample before MISSION_LOITER is episode 0's
    assert snap["track"]["e"][-1] == [pytest.approx(12.9), 250.0, pytest.approx(556.5)]
    assert [d[3] for d in snap["decisions"]] == [1, 3, 5]  # one point per decision, at f
    assert [d[2] for d in snap["decisions"]] == pytest.approx([0.0, 15.0, 30.0])
    assert snap["action"] == {"name": ACTION_NAMES[5], "index": 5, "decision": 3,
                              "time": pytest.approx(12.0)}  # fmt: skip
    assert snap["tally"] == {"goal": 1} and snap["ended"] == 1
    assert snap["now"]["f"]["x"] == 200.0 and snap["now"]["e"]["y"] == pytest.approx(556.5)
    assert snap["scenario"]["length"] == 600.0
    assert list(snap["scenario"]["attack_radii"][0]) == [1.0, 30.0]  # eq. 4: P = 1 within 30 m
    gs.phase(Phase.MISSION_LOITER, t=20.0)  # the next episode starts empty
    gs.phase(Phase.ABORT, "e: no telemetry for 3.1 s (wall)", t=25.0)
    snap = view.snapshot()
    assert snap["episode"] == 2 and snap["track"] == {"f": [], "e": []}
    assert snap["decisions"] == [] and snap["action"] is None
    assert snap["tally"] == {"goal": 1, NOT_COUNTED: 1} and snap["ended"] == 2
    assert [line["phase"] for line in snap["log"]][-3:] == ["end", "mission_loiter", "abort"]


def test_the_hook_drops_samples_rather_than_wait_and_never_raises() -> None:
    with LiveView(Scenario()) as view:
        assert view.pid is not None and view.pid != os.getpid()
        gs = FakeStation(view)
        gs.phase(Phase.MISSION_LOITER)
        os.kill(view.pid, signal.SIGSTOP)  # the view stops reading: its socket fills
        try:
            n = 0
            while not view.dropped:  # bounded: the socket's buffer holds < 10,000 updates
                assert n < 10_000, "the update socket never filled"
                gs.sample(0.1 * n, (100.0, 100.0), (200.0, 200.0))
                n += 1
                view.flush()
            for _ in range(500):  # every call returns at once: dropped, not waited for
                gs.sample(0.1 * n, (100.0, 100.0), (200.0, 200.0))
                n += 1
            assert not view.flush() and view.dropped >= 501
            gs.phase(Phase.END, "out")  # a phase is kept, and sent before the next sample
        finally:
            os.kill(view.pid, signal.SIGCONT)
        snap = view.snapshot()
        assert snap["tally"] == {"out": 1}
        assert len(snap["track"]["f"]) == n - view.dropped  # each sample shown or counted
        assert snap["dropped"] == view.dropped
        broken = types.SimpleNamespace(f=None, e=None, transitions=[], agent=None)
        view.observe("sample", broken)  # type: ignore[arg-type]
        view.observe("phase", broken)  # type: ignore[arg-type]
        assert view.errors == 2
        gs.f.tel.complete = gs.e.tel.complete = False  # an incomplete picture: skipped
        view.observe("sample", gs)  # type: ignore[arg-type]
        assert view.errors == 2 and not view.dead


def _sse(conn: http.client.HTTPConnection) -> Any:
    """The messages of an open /events response, one JSON object per data line."""
    resp = conn.getresponse()
    assert resp.status == 200 and resp.getheader("Content-Type") == "text/event-stream"
    for raw in resp:
        line = raw.decode().rstrip("\n")
        if line.startswith("data: "):
            yield json.loads(line[6:])


def test_the_event_stream_adds_up_to_the_state_and_serves_only_the_loopback() -> None:
    with LiveView(Scenario()) as view:
        port = view.port
        assert view.url == f"http://127.0.0.1:{port}/" and view.status()["pid"] == view.pid
        gs = FakeStation(view)
        gs.phase(Phase.MISSION_LOITER)
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        conn.request("GET", "/events")
        stream = _sse(conn)
        first = next(stream)
        assert first["reset"] and first["scenario"]["width"] == 450.0
        got = {"f": list(first["track"]["f"]), "e": list(first["track"]["e"])}
        sent = 0
        for batch in range(5):  # bounded: 5 batches, each waits for its own message
            for _ in range(20):
                gs.sample(0.1 * sent, (sent * 1.0, 2.0 * sent), (3.0, -float(sent)))
                sent += 1
            view.flush()  # no event loop here to time the batch's send
            while sum(len(v) for v in got.values()) < 2 * sent:
                m = next(stream)
                assert not m["reset"] and m["episode"] == 1, batch
                for k in got:
                    got[k] += m["track"][k]
        snap = view.snapshot()
        assert got == snap["track"] and len(got["f"]) == sent
        assert got["f"][7] == [pytest.approx(0.7), 7.0, 14.0] and got["e"][7][2] == -7.0
        for path, code in (("/", 200), ("/state.json", 200), ("/nothing", 404)):
            c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
            c.request("GET", path)
            r = c.getresponse()
            body = r.read()
            assert r.status == code, path
            if path == "/":
                assert b"<svg" in body and b"EventSource" in body and b"http" not in body.split(
                    b"<script>")[1].replace(b"http://www.w3.org/2000/svg", b"")  # fmt: skip
        c = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
        c.request("GET", "/state.json", headers={"Host": f"attacker.example:{port}"})
        assert c.getresponse().status == 403  # a rebound DNS name gets nothing
    last = None
    for m in stream:  # close() ends the stream with a last message
        last = m
    assert last is not None and last["closed"]


def test_a_taken_port_is_one_line_and_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from harness.cli.main import main

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        with pytest.raises(LiveViewError, match=f"--view-port {port}: cannot serve"):
            LiveView(Scenario(), port).start()
        rc = main(["fly", "--config", "configs/emulated.yaml", "--view-port", str(port),
                   "--store", str(tmp_path / "s.sqlite")])  # fmt: skip
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and f"--view-port {port}" in err[0], err
    assert main(["fly", "--config", "configs/emulated.yaml", "--view-port", "70000",
                 "--store", str(tmp_path / "s.sqlite")]) == 2  # fmt: skip


# -- end to end ------------------------------------------------------------------------------

FREEZE = """(() => {
  const ph = document.getElementById("phase").textContent;
  if (!last || last.phase.name !== "decide" || last.episode < %d || nDec < %d || !last.now.f
      || !last.now.e) return null;
  es.close();  // the picture stops here: what follows is read from one frozen page
  const box = e => { const r = document.getElementById(e).getBoundingClientRect();
                     return [r.left, r.top, r.width, r.height]; };
  return {phase: ph, now: last.now, tracks: tracks, nDec: nDec, action: last.action,
          actionText: document.getElementById("action").textContent,
          tally: last.tally, episode: last.episode, region: box("region"),
          f: box("uav-f"), e: box("uav-e")};
})()"""


def _pixels(png: bytes, colour: tuple[int, int, int]) -> np.ndarray:
    from PIL import Image

    a = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    ys, xs = np.nonzero((a == colour).all(axis=-1))
    return np.stack([xs, ys], axis=1)


def _check_screenshot(png: bytes, page: dict[str, Any], scn: Scenario) -> None:
    """The region drawn where the page put it, both UAV markers where their positions are."""
    region = _pixels(png, REGION_COLOUR)
    assert len(region) > 1000, "region outline not drawn"
    x0, y0 = region.min(axis=0)
    x1, y1 = region.max(axis=0)
    assert (x1 - x0) / (y1 - y0) == pytest.approx(scn.length / scn.width, rel=0.03)
    left, top, w, _ = page["region"]
    assert abs(x0 - left) <= 2 and abs(y0 - top) <= 2 and abs(x1 - (left + w)) <= 2
    px_per_m = (x1 - x0) / scn.length
    f, e = page["now"]["f"], page["now"]["e"]
    apart = np.hypot(f["x"] - e["x"], f["y"] - e["y"]) > 45.0  # else f's marker covers e's
    for name, colour in (("f", F_COLOUR), ("e", E_COLOUR)):
        pts = _pixels(png, colour)
        assert len(pts) > (80 if apart or name == "f" else 10), f"no {name} marker ({len(pts)} px)"
        if not apart and name == "e":
            continue
        st = page["now"][name]  # East right, North up, from the region's own pixel box
        want = np.array([x0 + st["y"] * px_per_m, y1 - st["x"] * px_per_m])
        got = pts.mean(axis=0)
        assert np.hypot(*(got - want)) < 12.0, (name, got, want, st)  # marker: ~30 px long


@pytest.fixture()
def emulated_cfg() -> Any:
    pytest.importorskip("mavsdk.asyncio")
    pytest.importorskip("PIL.Image")
    from tests.emulated_config import emulated_evade_config

    return emulated_evade_config(speed_factor=10.0, connect_timeout=30.0)


def test_the_page_in_chromium_shows_what_the_ground_station_sees(
    emulated_cfg: Any, tmp_path: Path
) -> None:
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles
    from harness.runs.store import RunStore

    require_chromium()
    scn = emulated_cfg.scenario_tuple()
    seen: dict[str, list[list[float]]] = {"f": [], "e": []}  # every sample, in order

    view = LiveView(scn)

    def observer(kind: str, gs: Any) -> None:  # the view, and a record of the station's picture
        view.observe(kind, gs)
        if kind == "sample":
            for name, link in (("f", gs.f), ("e", gs.e)):
                if link.tel.complete:
                    st = link.state()
                    seen[name].append([st.time, round(st.x, 2), round(st.y, 2)])

    page: dict[str, Any] = {}
    failure: list[BaseException] = []
    save = os.environ.get("EVADE_SAVE_LIVE_VIEW")  # docs/img/live_view.png: later in the run
    at = (2, 8) if save else (1, 4)  # (episode, decisions) at which the page is frozen

    def watch(browser: Chromium) -> None:  # a thread: the page, frozen mid-run
        try:
            page.update(browser.wait_for(FREEZE % at, timeout=240.0) or {})
            if page:
                page["png"] = browser.screenshot()
        except BaseException as exc:  # re-raised in the test's thread
            failure.append(exc)

    with view, Chromium(view.url) as browser, emulated_vehicles(emulated_cfg), \
            RunStore(tmp_path / "s.sqlite") as store:  # fmt: skip
        t = threading.Thread(target=watch, args=(browser,), daemon=True)
        t.start()
        res = asyncio.run(asyncio.wait_for(
            fly(emulated_cfg, policy="fixed-rule", episodes=3, store=store, observer=observer),
            300))  # fmt: skip
        t.join(timeout=60)
        final = view.snapshot()
    assert page, f"the page never showed episode {at[0]}'s decision {at[1]} ({failure})"
    assert not failure, failure
    assert page["phase"] == "decide" and page["nDec"] >= at[1]
    assert page["actionText"] == page["action"]["name"] in ACTION_NAMES
    # the page's tracks are the ground station's picture, sample by sample
    assert view.dropped == 0
    for name in ("f", "e"):  # the episode's samples so far, none missing, none added
        track, rec = page["tracks"][name], seen[name]
        assert len(track) > 20
        starts = [i for i in range(len(rec)) if rec[i : i + len(track)] == track]
        assert starts, f"{name}'s track on the page is not a run of the station's samples"
    _check_screenshot(page["png"], page, scn)
    if save:
        Path(save).write_bytes(page["png"])
    # the tally is the run's endings
    want = Counter(ep.stats.ending.name.lower() for ep in res.episodes)
    lost = want.pop("abort", 0) + want.pop("link_lost", 0)
    assert final["tally"] == dict(want) | ({NOT_COUNTED: lost} if lost else {})
    assert final["episode"] == 3 and view.errors == 0


def test_fly_view_serves_the_run_until_it_ends(emulated_cfg: Any, tmp_path: Path) -> None:
    cfg = emulated_cfg.model_dump()
    (tmp_path / "c.yaml").write_text(yaml.safe_dump({"link": cfg["link"]}))
    env = {**os.environ, "PYTHONPATH": str(Path.cwd())}
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "fly", "--config", str(tmp_path / "c.yaml"),
         "--start-sim", "--episodes", "1", "--store", str(tmp_path / "s.sqlite"), "--json",
         "--view", "--tolerate", "1"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        assert proc.stderr is not None
        first = proc.stderr.readline()  # printed before the vehicles start
        assert first.startswith("live view: http://127.0.0.1:"), first
        port = int(first.rsplit(":", 1)[1].strip(" /\n"))
        conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
        conn.request("GET", "/events")
        msgs = list(_sse(conn))  # until the run ends and the view closes
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    summary = json.loads(out)
    last = msgs[-1]
    assert last["closed"] and last["episode"] == 1
    ends = dict(summary["endings"])
    lost = ends.pop("abort", 0) + ends.pop("link_lost", 0)
    assert last["tally"] == ends | ({NOT_COUNTED: lost} if lost else {})
    names = {line["phase"] for m in msgs for line in m["log"]}
    assert {"setup", "mission_loiter", "offboard", "decide", "end", "return"} <= names, names
    assert sum(len(m["track"]["f"]) for m in msgs if m["episode"] == 1) > 50
    assert proc.returncode in (0, 1), err
