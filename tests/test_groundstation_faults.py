"""A link lost mid-episode: the episode is marked link_lost (not counted), the run waits for
the vehicles, sets them up again and goes on."""

import asyncio
import threading

import pytest

from common.ports import free_port_base
from groundstation.episode_types import Phase
from harness.flight.fly import fly
from harness.flight.provision import emulated_vehicles
from harness.flight.result import summary
from harness.runs.store import RunStore
from tests.emulated_config import emulated_evade_config
from tests.load_aborts import is_load_abort
from tests.store_poll import EPISODES_SQL, poll_store

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pytest.importorskip("mavsdk.asyncio")

BASE_CTRL_C = free_port_base()


def test_link_loss_aborts_the_episode_and_the_run_goes_on(tmp_path):
    cfg = emulated_evade_config(speed_factor=10.0, connect_timeout=30.0)
    sim = emulated_vehicles(cfg)
    sim.__enter__()
    state = {"cut": False, "thread": None}
    noticed = threading.Event()

    def cut_and_restore():
        sim.__exit__(None, None, None)  # the vehicles vanish mid-episode ...
        # ... until the ground station has noticed (link_timeout, 3 s wall: the episode aborts)
        noticed.wait(120.0)
        state["sim"] = emulated_vehicles(cfg)
        state["sim"].__enter__()  # ... and come back (rebooted, loitering at home)

    def log(tr):
        if tr.phase is Phase.ABORT and state["cut"]:
            noticed.set()
        if tr.phase is Phase.DECIDE and not state["cut"]:
            state["cut"] = True
            state["thread"] = threading.Thread(target=cut_and_restore)
            state["thread"].start()

    try:
        with RunStore(tmp_path / "s.sqlite") as store:
            res = asyncio.run(
                asyncio.wait_for(fly(cfg, policy="to-goal", episodes=2, store=store, log=log), 400)
            )
            rows = store.episodes(res.run_id)
    finally:
        if state["thread"] is not None:
            state["thread"].join(60)
        if "sim" in state:
            state["sim"].__exit__(None, None, None)
    endings = [ep.stats.ending.name for ep in res.episodes]
    assert endings[0] == "LINK_LOST"
    # the run went on; its next episode counted, or aborted because the ground station fell
    # behind its own telemetry on a loaded machine (groundstation/freshness.py)
    last = res.episodes[1].transitions[-1].detail
    assert endings[1] in ("GOAL", "COLLISION", "ATTACK", "OUT", "TIMEOUT") or is_load_abort(
        endings[1], last
    ), last
    assert rows[0]["ending"] == "link_lost"
    s = summary(res)
    assert s["episodes"] == 2 and s["counted"] == (1 if endings[1] != "ABORT" else 0)
    row = s["not_counted"][0]  # the aborted episode is not counted, and the summary says why
    assert row["episode"] == 0 and row["ending"] == "link_lost"
    assert "no telemetry" in row["reason"] or "rebooted" in row["reason"]
    phases = [t.phase for t in res.episodes[0].transitions]
    assert phases[-1] is Phase.ABORT


def test_ctrl_c_holds_the_vehicles_flushes_the_store_and_summarises(tmp_path):
    import os
    import signal
    import subprocess
    import sys

    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        "link:\n"
        f"  f: {{url: 'udpin://127.0.0.1:{BASE_CTRL_C}', sysid: 1}}\n"
        f"  e: {{url: 'udpin://127.0.0.1:{BASE_CTRL_C + 1}', sysid: 2}}\n"
        "  speed_factor: 10.0\n"
    )
    store = tmp_path / "s.sqlite"
    proc = subprocess.Popen(
        [sys.executable, "-m", "harness.cli", "fly", "--config", str(cfg), "--start-sim",
         "--episodes", "50", "--policy", "to-goal", "--store", str(store)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=dict(os.environ),
        # Ctrl-C as a terminal's foreground job gets it: a test runner started in the
        # background (`cmd &` in a script) ignores SIGINT, children inherit SIG_IGN, and
        # Python then installs no KeyboardInterrupt handler (the run flew on: a CI clone)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )  # fmt: skip
    try:
        n = poll_store(store, EPISODES_SQL, 1, 180, proc, interval=0.5)
        assert n >= 1, "no episode finished in time"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10)
    assert proc.returncode == 130, err[-2000:]
    assert "interrupted after" in err and "Traceback" not in err
    with RunStore(store) as st:
        (run,) = st.runs()
        assert run.status == "interrupted" and run.summary["episodes"] >= 1
        assert len(st.episodes(run.run_id)) >= 1


def test_mission_refused_after_mission_start_fails_fast():
    """PX4 v1.16 acks MISSION_START, then its navigator may refuse the mission and hold
    (MIS_TKO_LAND_REQ 2: "Landing waypoint/pattern required"): the return phase fails after
    MISSION_GRACE_S of autopilot time with the reason, not after the whole phase timeout."""
    from types import SimpleNamespace

    from groundstation.episode_types import PhaseTimeoutError
    from groundstation.station import GroundStation

    def link(name: str, mode: str) -> SimpleNamespace:
        return SimpleNamespace(tel=SimpleNamespace(mode=mode, time=0.0),
                               where=lambda: f"{name} (test)")  # fmt: skip

    gs = GroundStation.__new__(GroundStation)
    gs.f, gs.e = link("f", "MISSION"), link("e", "HOLD")
    watch = gs._mission_watch()
    for t in range(int(GroundStation.MISSION_GRACE_S) + 1):  # 15 s in HOLD: still waiting
        gs.f.tel.time = gs.e.tel.time = float(t)
        watch()
    gs.e.tel.mode = "MISSION"  # back in the mission: the clock restarts
    gs.f.tel.time = gs.e.tel.time = 100.0
    watch()
    gs.e.tel.mode = "HOLD"
    for t in range(101, 116):
        gs.f.tel.time = gs.e.tel.time = float(t)
        watch()
    gs.f.tel.time = gs.e.tel.time = 116.5
    with pytest.raises(PhaseTimeoutError, match=r"e \(test\): in HOLD, not AUTO\.MISSION"):
        watch()
