"""Write docs/conformance.md — the emulator, PX4 v1.16 and PX4 v1.17, behaviour by behaviour.

``python -m tests.conformance.report`` runs the differential suite
(``tests/conformance/test_differential.py``, all three autopilots) with its observations written
to a JSON file, then writes the table and its rows as ``docs/results/conformance.json`` (whose
blocks ``evade report --all-docs`` renders again); ``--json PATH`` builds both from an earlier run's
JSON instead. ``--update-expected`` also stores each PX4 line's observations as the suite's
expectations (``tests/conformance/px4_v1_16.json``, ``px4_v1_17.json``).

Each row: behaviour | PX4 v1.16 | PX4 v1.17 | emulated | emulated = v1.16? | emulated as v1.17 =
v1.17? | v1.17 = v1.16? | PX4 v1.16 source. "emulated = v1.16?" is ``yes``, ``yes — fixed in
<commit>`` (a commit whose message carries ``[conformance: <key>, …]``), or ``no — intentional:
<reason>``; "emulated as v1.17" is the emulator run with ``--px4-version 1.17``
(sim_bridge/px4emu/px4_release.py), ``yes`` or ``no — intentional``; "v1.17 = v1.16?" is
``same`` or ``differs — <the PX4 change>`` (``Behaviour.changed``). Anything else is unexplained
and the command exits 1.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import os
import re
import subprocess
import sys
from pathlib import Path

from tests.conformance.behaviours import BEHAVIOURS
from tests.conformance.conftest import PX4_LINES
from tests.conformance.test_differential import expected_path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "conformance.md"
SNAPSHOT = ROOT / "docs" / "results" / "conformance.json"
_TAG = re.compile(r"\[conformance: ([^\]]+)\]")


def run_suite(json_path: Path, timeout_s: float = 900.0) -> int:
    """Run the differential suite with its observations going to ``json_path``."""
    env = dict(os.environ, EVADE_CONFORMANCE_JSON=str(json_path))
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider",
           str(ROOT / "tests" / "conformance" / "test_differential.py")]  # fmt: skip
    return subprocess.run(cmd, cwd=ROOT, env=env, timeout=timeout_s, check=False).returncode


def fixed_commits() -> dict[str, str]:
    """Behaviour key → short hash of the newest commit tagged ``[conformance: key]``."""
    try:
        log = subprocess.run(
            ["git", "log", "--format=%h %B%x00", "--", "sim_bridge/px4emu"], cwd=ROOT,
            capture_output=True, text=True, timeout=30, check=True,
        ).stdout  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return {}
    out: dict[str, str] = {}
    for entry in log.split("\0"):
        entry = entry.strip()
        if not entry:
            continue
        sha = entry.split()[0]
        for m in _TAG.finditer(entry):
            for key in (k.strip() for k in m.group(1).split(",")):
                out.setdefault(key, sha)
    return out


def _emulator_version() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        rev = "?"
    return f"sim_bridge.px4emu at git {rev or '?'}"


def build_snapshot(data: dict) -> dict:
    """A run's JSON as ``docs/results/conformance.json``: per behaviour its observations on the
    four autopilots and the three verdicts, the run's autopilots, and the number of unexplained
    differences (the emulator against PX4 v1.16 without a reason, PX4 v1.17 against v1.16
    without a PX4 change named). :func:`harness.report.px4_pages.conformance_blocks` renders it."""
    obs = data.get("observations", {})
    old, new, emu = obs.get("px4-1.16", {}), obs.get("px4-1.17", {}), obs.get("emulator", {})
    emu17 = obs.get("emulator-1.17", {})
    fixed = fixed_commits()
    rows: list[dict] = []
    unexplained = 0
    for b in BEHAVIOURS:
        if b.key not in old and b.key not in new and b.key not in emu:
            continue
        p, p17, e = old.get(b.key), new.get(b.key), emu.get(b.key)
        if b.key not in old:
            same = "not run on PX4 v1.16"
            unexplained += 1
        elif p == e:
            same = f"yes — fixed in {fixed[b.key]}" if b.key in fixed else "yes"
        elif b.intentional:
            same = f"no — intentional: {b.intentional}"
        else:
            unexplained += 1
            same = "**NO — unexplained**"
        e17 = emu17.get(b.key)
        if not emu17:
            same17 = "not run"
        elif b.key not in new:
            same17 = "not run on PX4 v1.17"
        elif e17 == p17:
            same17 = "yes"
        elif b.intentional:
            same17 = "no — intentional (as emulated v1.16)"
        else:
            unexplained += 1
            same17 = "**NO — unexplained**"
        change = b.changed.get("1.17")
        if b.key not in new or b.key not in old:
            v17 = "not run on both"
            unexplained += 1
        elif p17 == p:
            v17 = "same" if change is None else f"**same, but a change is named**: {change}"
            unexplained += change is not None
        elif change is not None:
            v17 = f"differs — {change}"
        else:
            unexplained += 1
            v17 = "**differs — unexplained**"
        rows.append({"key": b.key, "title": b.title, "px4-1.16": p, "px4-1.17": p17,
                     "emulator": e, "emulator-1.17": e17, "same": same, "same17": same17,
                     "v17": v17, "source": b.source})  # fmt: skip
    return {
        "conformance": {
            "date": data.get("date") or dt.date.today().isoformat(),
            "k": data.get("k"),
            "autopilots": data.get("autopilots", {}),
            "emulator_version": data.get("emulator_version", _emulator_version()),
            "unexplained": unexplained,
            "rows": rows,
        }
    }


def build_table(data: dict) -> tuple[str, int]:
    """The Markdown document (its two blocks rendered from :func:`build_snapshot`) and the
    number of unexplained differences."""
    from harness.report.docs import END_MARKER, MARKER
    from harness.report.px4_pages import conformance_blocks

    snap = build_snapshot(data)
    blocks = conformance_blocks(snap)

    def block(name: str) -> list[str]:
        return [MARKER.format(name=name), blocks[name], END_MARKER]

    head = [
        "# The emulator against PX4 v1.16 and v1.17 — differential conformance",
        "",
        "Written by `python -m tests.conformance.report` from a run of "
        "`tests/conformance/test_differential.py`: every behaviour below was probed, with the "
        "same raw-MAVLink client, on a real PX4 v1.16 SITL, a real PX4 v1.17 SITL and the "
        "emulated PX4 (`sim_bridge/px4emu`) as each release (`--px4-version 1.16`, and `1.17`, "
        "the default: what differs is one table, `sim_bridge/px4emu/px4_release.py`), all "
        "started by the suite at the same speed factor. Do not edit by hand: the two blocks "
        "below are rendered from `docs/results/conformance.json`, which the same command writes "
        "(`evade report --all-docs` renders them again).",
        "",
        *block("conformance-run"),
        "",
        "Observations are what the probe saw (ACK results in order, modes, STATUSTEXTs, types, "
        "rates binned to PX4's configured rates); timings are checked against PX4's constants "
        "in autopilot time, never compared raw. Client: `sysid 255`, `compid 190` "
        "(MAV_COMP_ID_MISSIONPLANNER, for which PX4 prints its mode-rejection STATUSTEXT). "
        "Before the takeoff the client does what evade's ground station does "
        "(`groundstation/px4_lines.py`): on v1.17, `2 s` of autopilot time in MANUAL "
        "(`Px4Line.tecs_reset_s`), which re-initializes TECS's altitude reference "
        '(docs/px4_sitl.md, "PX4 v1.16 and v1.17"); without it a runway takeoff soon after boot '
        "dives on v1.17 "
        "(`tests/test_px4_takeoff.py`).",
        "",
        *block("conformance-table"),
    ]
    return "\n".join(head) + "\n", snap["conformance"]["unexplained"]


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(prog="python -m tests.conformance.report", description=__doc__)
    ap.add_argument("--json", type=Path, help="build from this run's JSON (default: run it)")
    ap.add_argument("--out", type=Path, default=OUT)
    ap.add_argument("--snapshot", type=Path, default=SNAPSHOT,
                    help="the rows as JSON (evade report --all-docs renders them)")  # fmt: skip
    ap.add_argument("--update-expected", action="store_true",
                    help="store PX4's observations as the suite's expectations")  # fmt: skip
    a = ap.parse_args(argv)
    path = a.json
    if path is None:
        path = ROOT / "runs" / "conformance.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.unlink(missing_ok=True)
        run_suite(path)
    if not path.exists():
        print(f"no results at {path}", file=sys.stderr)
        return 2
    data = json.loads(path.read_text())
    data.setdefault("date", dt.date.today().isoformat())
    if a.update_expected:
        for line in PX4_LINES:
            px4 = data.get("observations", {}).get(f"px4-{line}", {})
            if px4:
                px4 = {k: v for k, v in px4.items() if "__attempt" not in k}
                text = json.dumps(px4, indent=1, sort_keys=True) + "\n"
                expected_path(line).write_text(text)
    text, unexplained = build_table(data)
    a.out.write_text(text)
    a.snapshot.write_text(json.dumps(build_snapshot(data), indent=1, ensure_ascii=False) + "\n")
    print(f"wrote {a.out} ({unexplained} unexplained differences)")
    return 1 if unexplained else 0


if __name__ == "__main__":
    sys.exit(main())
