"""A ``fly`` run's flight logs: the autopilots' ULogs collected into the run folder, read back
and drawn as the flown tracks.

Layout, the same for the emulated PX4 and PX4 SITL: ``runs/<run-id>/ulog/<i>/<date>/<time>.ulg``
for PX4 instance i (vehicle sysid i + 1; f is instance 0, e instance 1 at the default ports).
PX4 SITL's files are copied from its working directory by :mod:`harness.autopilots.sitl`; the
emulator's are written to ``runs/<run-id>/px4emu/<i>/`` (its ``--log-dir``) while it flies and
moved into ``ulog/<i>/`` when it stops (:func:`collect_emulator_ulogs`).

``evade report RUN`` for a fly run (:func:`write_fly_report`) reads them with pyulog (the
``logs`` extra; in ``dev`` too): the positions are ``vehicle_global_position`` (lat, lon, alt)
taken into the scenario frame with the run's ``link.origin`` (so emulator and PX4 logs, whose
local frames have different origins, land in the same frame), episodes are the OFFBOARD spans of
``vehicle_status.nav_state`` (the ground station flies every episode in OFFBOARD), paired with the
store's episodes in order.
"""

from __future__ import annotations

import json
import shutil
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from common.geodesy import GeoOrigin

NAV_STATE_OFFBOARD = 14
"""vehicle_status.nav_state of OFFBOARD (PX4 v1.16 VehicleStatus.msg)."""
EMULATOR_LOG_DIR = "px4emu"
"""Sub-folder of the run folder the emulated vehicles log into while they fly."""
MAX_EPISODE_PANELS = 6
"""Episodes drawn one per panel (the first ones); the overview shows every sample."""


class FlightLogError(RuntimeError):
    """The run has no logs to read, or pyulog is missing (one line for the CLI)."""


def emulator_log_dir(run_dir: Path) -> Path:
    """Where the emulated vehicles of a run keep their logs while they fly."""
    return run_dir / EMULATOR_LOG_DIR


def collect_emulator_ulogs(run_dir: Path) -> list[Path]:
    """Move the emulator's ULogs (``px4emu/<i>/<date>/*.ulg``) to ``ulog/<i>/<date>/``, as PX4
    SITL's are collected; the moved files, sorted. The emptied ``px4emu`` folder is removed."""
    src_root = emulator_log_dir(run_dir)
    out: list[Path] = []
    for src in sorted(src_root.glob("*/*/*.ulg")):
        dst = run_dir / "ulog" / src.relative_to(src_root)
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.move(src, dst)
        out.append(dst)
    shutil.rmtree(src_root, ignore_errors=True)
    return sorted(out)


def run_ulogs(run_dir: Path) -> dict[int, list[Path]]:
    """The run's ULogs per PX4 instance, oldest first."""
    out: dict[int, list[Path]] = {}
    for p in sorted((run_dir / "ulog").glob("*/**/*.ulg")):
        inst = p.relative_to(run_dir / "ulog").parts[0]
        if inst.isdigit():
            out.setdefault(int(inst), []).append(p)
    return out


@dataclass
class Flight:
    """What one vehicle's logs say: time (s of its autopilot clock), position in the scenario
    frame (x North, y East, height up; m) and whether it was in OFFBOARD at each sample."""

    t: np.ndarray
    x: np.ndarray
    y: np.ndarray
    height: np.ndarray
    offboard: np.ndarray

    def spans(self) -> list[tuple[int, int]]:
        """[start, end) sample indices of each OFFBOARD span."""
        ob = np.concatenate([[False], self.offboard, [False]]).astype(np.int8)
        edges = np.flatnonzero(np.diff(ob))
        return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


def _pyulog() -> Any:
    try:
        import pyulog
    except ImportError:
        raise FlightLogError(
            "reading ULogs needs pyulog: pip install 'evade[logs]' (or pip install pyulog)"
        ) from None
    return pyulog


def read_flight(paths: list[Path], origin: GeoOrigin) -> Flight:
    """The samples of ``vehicle_global_position`` in ``paths`` (in order) in the frame of
    ``origin``, each marked OFFBOARD or not by the latest ``vehicle_status`` before it."""
    pyulog = _pyulog()
    parts: list[tuple[np.ndarray, ...]] = []
    for p in paths:
        try:
            u = pyulog.ULog(str(p), ["vehicle_global_position", "vehicle_status"])
            gp = u.get_dataset("vehicle_global_position").data
        except (ValueError, IndexError, OSError, KeyError):
            continue  # a truncated or foreign file: skipped
        t = gp["timestamp"].astype(np.int64)
        try:
            st = u.get_dataset("vehicle_status").data
            idx = np.searchsorted(st["timestamp"], t, side="right") - 1
            nav = np.where(idx >= 0, st["nav_state"][np.clip(idx, 0, None)], -1)
        except (ValueError, IndexError, KeyError):
            nav = np.full(t.shape, -1)
        # PX4's projection (common.geodesy) point by point, as PX4 converts each sample
        local = [
            origin.to_local(float(a), float(o), float(h))
            for a, o, h in zip(gp["lat"], gp["lon"], gp["alt"], strict=True)
        ]
        x, y, h = (
            (np.array(c, dtype=np.float64) for c in zip(*local, strict=True))
            if local
            else (np.empty(0), np.empty(0), np.empty(0))
        )
        parts.append((t * 1e-6, x, y, h, nav == NAV_STATE_OFFBOARD))
    if not parts:
        return Flight(*(np.zeros(0) for _ in range(4)), np.zeros(0, dtype=bool))
    return Flight(*(np.concatenate(c) for c in zip(*parts, strict=True)))


def flown_tracks(run_dir: Path, origin: GeoOrigin) -> dict[int, Flight]:
    """Every vehicle's flight from the run's ULogs (instance → :class:`Flight`)."""
    logs = run_ulogs(run_dir)
    if not logs:
        raise FlightLogError(f"no ULogs in {run_dir}/ulog (fly with --start-sim or --start-px4)")
    return {i: read_flight(paths, origin) for i, paths in logs.items()}


def episode_tracks(flights: dict[int, Flight], endings: list[str]) -> list[dict[str, Any]]:
    """The k-th OFFBOARD span of f (instance 0) and of e (instance 1) as episode k, in the
    form :func:`harness.report.plots.fig_tracks` draws."""
    f, e = flights.get(0), flights.get(1)
    if f is None:
        return []
    f_spans = f.spans()
    e_spans = e.spans() if e is not None else []
    out = []
    for k, (a, b) in enumerate(f_spans):
        tr: dict[str, Any] = {"episode": k, "f": np.column_stack([f.x[a:b], f.y[a:b]])}
        if e is not None and k < len(e_spans):
            c, d = e_spans[k]
            tr["e"] = np.column_stack([e.x[c:d], e.y[c:d]])
        else:
            tr["e"] = tr["f"][:1]
        tr["ending"] = endings[k] if k < len(endings) else "?"
        out.append(tr)
    return out


def fig_overview(
    scenario: dict[str, Any], flights: dict[int, Flight], title: str, path: Path
) -> None:
    """Both vehicles' whole flights to scale: OFFBOARD (the episodes) bold, the rest thin."""
    from harness.report.plots import _plt, _save

    plt = _plt()
    from matplotlib.patches import Circle, Rectangle

    s = scenario
    fig, ax = plt.subplots(figsize=(7.5, 5.5))
    ax.add_patch(Rectangle((0, 0), s["length"], s["width"], fill=False, lw=1.2))
    ax.add_patch(
        Circle(
            (s["goal_f_y"], s["goal_f_x"]),
            s["goal_radius"],
            fill=False,
            ls="--",
            color="tab:green",
            label="f's goal radius",
        )
    )
    for i, fl in sorted(flights.items()):
        name, color = {0: ("f", "tab:blue"), 1: ("e", "tab:red")}.get(i, (f"#{i}", "0.3"))
        ax.plot(fl.y, fl.x, color=color, lw=0.5, alpha=0.5)
        masked = np.where(fl.offboard, fl.x, np.nan)
        ax.plot(fl.y, masked, color=color, lw=1.6, label=f"{name} (instance {i}), OFFBOARD")
    ax.set_aspect("equal")
    ax.set(xlabel="East y (m)", ylabel="North x (m)", title=title)
    ax.legend(loc="lower left", fontsize=7)
    _save(fig, path)


def write_fly_report(store: Any, run_id: str) -> Path:
    """``report.md`` of a fly run with its flown tracks drawn from the ULogs; its path.

    Raises:
        FlightLogError: no ULogs in the run folder, or pyulog missing.
    """
    from harness.report.plots import fig_tracks

    info = store.run(run_id)
    run_dir = store.artefact_dir(run_id)
    cfg = info.config
    o = cfg["link"]["origin"]
    flights = flown_tracks(run_dir, GeoOrigin(o["lat"], o["lon"], o["alt"]))
    rows = sorted(store.episodes(run_id), key=lambda r: r["episode"])
    endings = [str(r["ending"]).lower() for r in rows]  # the store keeps ending names
    scenario = cfg["scenario"]
    fig_overview(
        scenario,
        flights,
        f"fly run {run_id}: both flights from the ULogs",
        run_dir / "flown_overview.png",
    )
    tracks = episode_tracks(flights, endings)
    figures = ["flown_overview.png"]
    if tracks:
        fig_tracks(
            scenario,
            tracks[:MAX_EPISODE_PANELS],
            f"fly run {run_id}: episodes (OFFBOARD spans) from the ULogs",
            run_dir / "flown_episodes.png",
        )
        figures.append("flown_episodes.png")
    s = info.summary or {}
    ap = info.autopilot or {}
    logs = run_ulogs(run_dir)
    lines = [
        f"# evade fly — run {run_id}",
        "",
        f"{s.get('episodes', len(rows))} episodes through MAVLink, autopilot "
        f"{ap.get('kind', '?')} {ap.get('version', '')}, status {info.status}; endings: "
        + (", ".join(f"{k} {v}" for k, v in sorted((s.get("endings") or {}).items())) or "none")
        + ".",
        "",
        "Flown tracks from the autopilots' ULogs (`vehicle_global_position` in the scenario "
        "frame; bold: OFFBOARD, i.e. the episodes). ULogs: "
        + ", ".join(f"instance {i}: {len(p)} file(s)" for i, p in sorted(logs.items()))
        + ".",
        "",
        "| instance | samples | OFFBOARD spans | flown (km) |",
        "|---|---|---|---|",
    ]
    for i, fl in sorted(flights.items()):
        km = float(np.nansum(np.hypot(np.diff(fl.x), np.diff(fl.y)))) / 1000 if fl.x.size else 0
        lines.append(f"| {i} | {fl.x.size} | {len(fl.spans())} | {km:.2f} |")
    lines.append("")
    lines += [f"![{name}]({name})" for name in figures]
    path = run_dir / "report.md"
    path.write_text("\n".join(lines) + "\n")
    (run_dir / "flown_tracks.json").write_text(
        json.dumps(
            {
                str(i): {"samples": int(fl.x.size), "offboard_spans": fl.spans()}
                for i, fl in flights.items()
            },
            indent=1,
        )
    )
    return path
