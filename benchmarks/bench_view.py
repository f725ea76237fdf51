"""What ``evade fly --view`` costs the episode loop: decision lateness with and without the view.

Two emulated PX4s at K = 25 (configs/emulated.yaml) stay up; fixed-rule runs of ``episodes``
episodes alternate between the :data:`ARMS` — no view, a headless Chromium on about:blank
without the view, the view with nobody watching, the view with its event stream read by
another process (curl), the view with a headless Chromium showing the page the whole run —
``rounds`` times, so slow drifts of the machine's load hit every arm alike. Reported per arm:
decision lateness (f's autopilot time at the decision minus the time it was due, s; one
telemetry period, 0.1 s, is the resolution), real-time factor, CPU time of this process (the
ground station; unlike lateness it hardly depends on the machine's load) per autopilot second;
for the view its hook's own cost in the event loop (µs of wall time per call, calls per wall
s), the samples it dropped, the CPU of the view's own process (harness/flight/live_view_server.py,
per autopilot second) and the CPU the browser used (cores).

``python -m benchmarks view`` (``EVADE_BENCH_VIEW_EPISODES``, ``EVADE_BENCH_VIEW_ROUNDS``).
"""

from __future__ import annotations

import asyncio
import os
import shutil
import subprocess
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from common.ports import free_port_base
from harness.config import load_config, with_overrides
from harness.flight.fly import fly
from harness.flight.live_view import LiveView
from harness.flight.provision import emulated_vehicles
from harness.runs.store import RunStore


def _browser(url: str, profile: str) -> subprocess.Popen[bytes] | None:
    exe = shutil.which("chromium") or shutil.which("chromium-browser")
    if exe is None:
        return None
    return subprocess.Popen(
        [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
         f"--user-data-dir={profile}", "--remote-debugging-port=0", url],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip


def _stream_reader(url: str) -> subprocess.Popen[bytes] | None:
    """Another process reading the event stream as a page would, without rendering it."""
    exe = shutil.which("curl")
    if exe is None:
        return None
    return subprocess.Popen([exe, "-sN", "-o", os.devnull, url + "events"])


def _stop(proc: subprocess.Popen[bytes] | None) -> None:
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(timeout=10)


def _arm(late: list[float], per_episode: list[float], rtf: list[float]) -> dict[str, Any]:
    a = np.asarray(late)
    return {
        "decisions": int(a.size), "episodes": len(per_episode),
        "lateness_mean_s": float(a.mean()), "lateness_p50_s": float(np.median(a)),
        "lateness_p95_s": float(np.percentile(a, 95)), "lateness_max_s": float(a.max()),
        "episode_means_s": [round(x, 4) for x in per_episode],
        "realtime_factor_mean": float(np.mean(rtf)),
    }  # fmt: skip


def _tree_cpu_s(pid: int) -> float:
    """CPU s (user + system) used so far by process ``pid`` and its live descendants (/proc)."""
    parent: dict[int, int] = {}
    times: dict[int, float] = {}
    tick = os.sysconf("SC_CLK_TCK")
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        parent[int(d.name)] = int(fields[1])
        times[int(d.name)] = (int(fields[11]) + int(fields[12])) / tick
    tree, grew = {pid}, True
    while grew:
        more = {p for p, pp in parent.items() if pp in tree} - tree
        tree |= more
        grew = bool(more)
    return sum(times.get(p, 0.0) for p in tree)


ARMS = ("without", "browser-only", "view", "view+stream", "view+browser")
"""No view; no view but a headless Chromium on about:blank (what a browser costs the machine);
the view with nobody watching; the view with its event stream read by another process (curl,
no rendering); the view with a headless Chromium showing the page."""


def run(episodes: int | None = None, rounds: int | None = None, k: float = 25.0) -> dict[str, Any]:
    """Alternate ``rounds`` × the three :data:`ARMS` of ``episodes`` episodes; their numbers."""
    episodes = episodes or int(os.environ.get("EVADE_BENCH_VIEW_EPISODES", "3"))
    rounds = rounds or int(os.environ.get("EVADE_BENCH_VIEW_ROUNDS", "3"))
    base = free_port_base()
    cfg = with_overrides(load_config("configs/emulated.yaml"), {
        "link.f.url": f"udpin://127.0.0.1:{base}", "link.e.url": f"udpin://127.0.0.1:{base + 1}",
        "link.speed_factor": k})  # fmt: skip
    arms: dict[str, dict[str, list[float]]] = {
        a: {"late": [], "ep": [], "rtf": [], "cpu": [], "ap": []} for a in ARMS
    }
    hook = {"calls": 0, "s": 0.0, "wall": 0.0, "dropped": 0, "errors": 0, "view_cpu": 0.0,
            "view_ap": 0.0}  # fmt: skip
    browser_cpu = {"cpu_s": 0.0, "wall_s": 0.0, "clients": 0}
    load0 = os.getloadavg()
    with tempfile.TemporaryDirectory() as d, emulated_vehicles(cfg), \
            RunStore(Path(d) / "s.sqlite") as store:  # fmt: skip
        for r in range(rounds):
            for arm in ARMS:
                view = browser = None
                observer = None
                if arm == "browser-only":
                    browser = _browser("about:blank", tempfile.mkdtemp(dir=d))
                if arm not in ("without", "browser-only"):
                    view = LiveView(cfg.scenario_tuple())
                    view.start()
                if arm in ("view+stream", "view+browser"):
                    assert view is not None
                    browser = (_browser(view.url, tempfile.mkdtemp(dir=d)) if arm == "view+browser"
                               else _stream_reader(view.url))  # fmt: skip
                    deadline = time.monotonic() + 60.0
                    clients = 0
                    while browser is not None and not clients:  # bounded: the page connects
                        if time.monotonic() > deadline:
                            raise TimeoutError("the headless browser did not open the page")
                        time.sleep(0.1)
                        clients = view.status()["clients"]
                    browser_cpu["clients"] = max(browser_cpu["clients"], clients)
                if view is not None:

                    def observer(kind: str, gs: Any, v: LiveView = view) -> None:
                        t0 = time.perf_counter()
                        v.observe(kind, gs)
                        hook["s"] += time.perf_counter() - t0
                        hook["calls"] += 1

                t0, own0 = time.monotonic(), time.process_time()
                view_cpu0 = _tree_cpu_s(view.pid) if view is not None and view.pid else 0.0
                cpu0 = _tree_cpu_s(browser.pid) if browser is not None else 0.0
                try:
                    res = asyncio.run(fly(cfg, policy="fixed-rule", episodes=episodes,
                                          store=store, observer=observer))  # fmt: skip
                finally:
                    if view is None:
                        _stop(browser)
                    if view is not None:
                        hook["wall"] += time.monotonic() - t0
                        if browser is not None and arm == "view+browser":
                            browser_cpu["cpu_s"] += _tree_cpu_s(browser.pid) - cpu0
                            browser_cpu["wall_s"] += time.monotonic() - t0
                        _stop(browser)
                        hook["dropped"] += view.dropped
                        hook["errors"] += view.errors
                        if view.pid:  # the view's own process (before close() ends it)
                            hook["view_cpu"] += _tree_cpu_s(view.pid) - view_cpu0
                        view.close()
                if view is not None:
                    hook["view_ap"] += res.autopilot_s
                a = arms[arm]
                a["cpu"].append(time.process_time() - own0)  # this process: the station
                a["ap"].append(res.autopilot_s)
                for ep in res.episodes:
                    if ep.decision_lateness:
                        a["late"] += ep.decision_lateness
                        a["ep"].append(float(np.mean(ep.decision_lateness)))
                a["rtf"].append(res.realtime_factor)
                late = [x for ep in res.episodes for x in ep.decision_lateness] or [np.nan]
                print(f"round {r + 1}/{rounds}, {arm}: {len(res.episodes)} episodes, "
                      f"mean lateness {np.mean(late):.4f} s, {res.realtime_factor:.1f}x, "
                      f"load {os.getloadavg()[0]:.1f}", flush=True)  # fmt: skip
    out = {name: _arm(a["late"], a["ep"], a["rtf"]) for name, a in arms.items()}
    for name, a in arms.items():  # CPU of the ground station's process per autopilot second
        out[name]["process_cpu_ms_per_autopilot_s"] = 1e3 * sum(a["cpu"]) / max(sum(a["ap"]), 1e-9)
    wo = np.asarray(arms["without"]["ep"])
    diffs = {}
    for name in ARMS[1:]:  # Welch interval over per-episode mean lateness
        w = np.asarray(arms[name]["ep"])
        diff = float(w.mean() - wo.mean())
        se = float(np.sqrt(w.var(ddof=1) / w.size + wo.var(ddof=1) / wo.size))
        diffs[name] = {"mean_lateness_minus_without_s": diff,
                       "welch_95ci_s": [diff - 1.96 * se, diff + 1.96 * se]}  # fmt: skip
    return {
        "speed_factor": k, "episodes_per_run": episodes, "rounds": rounds,
        "arms": out, "vs_without": diffs,
        "hook_us_per_call": 1e6 * hook["s"] / max(hook["calls"], 1),
        "hook_calls_per_wall_s": hook["calls"] / max(hook["wall"], 1e-9),
        "hook_share_of_wall": hook["s"] / max(hook["wall"], 1e-9),
        "dropped_samples": hook["dropped"], "hook_errors": hook["errors"],
        "view_process_cpu_ms_per_autopilot_s": 1e3 * hook["view_cpu"] / max(hook["view_ap"], 1e-9),
        "browser_cores": browser_cpu["cpu_s"] / max(browser_cpu["wall_s"], 1e-9),
        "browser_connected": browser_cpu["clients"] > 0,
        "loadavg_before": load0, "loadavg_after": os.getloadavg(),
    }  # fmt: skip
