"""Write docs/conformance.md — the emulator, PX4 v1.16 and PX4 v1.17, behaviour by behaviour.

``python -m tests.conformance.report`` runs the differential suite
(``tests/conformance/test_differential.py``, all three autopilots) with its observations written
to a JSON file, then writes the table; ``--json PATH`` builds the table from an earlier run's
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


def _cell(obs: object) -> str:
    if obs is None:
        return "—"
    text = obs if isinstance(obs, str) else json.dumps(obs, sort_keys=False, ensure_ascii=False)
    return text.replace("|", "\\|").replace("\n", " ")


def _emulator_version() -> str:
    try:
        rev = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT,
                             capture_output=True, text=True, timeout=10).stdout.strip()  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        rev = "?"
    return f"sim_bridge.px4emu at git {rev or '?'}"


def _line_info(aps: dict, name: str) -> str:
    i = aps.get(name, {})
    return (
        f"{i.get('version', '?')} (git {i.get('git_hash', '?')}), {i.get('what', '?')}; boot "
        f"{i.get('boot_s', '?')} s, cases {i.get('cases_s', '?')} s wall"
    )


def build_table(data: dict) -> tuple[str, int]:
    """The Markdown document and the number of unexplained differences (the emulator against
    PX4 v1.16 without a reason, PX4 v1.17 against v1.16 without a PX4 change named)."""
    obs = data.get("observations", {})
    old, new, emu = obs.get("px4-1.16", {}), obs.get("px4-1.17", {}), obs.get("emulator", {})
    emu17 = obs.get("emulator-1.17", {})
    aps = data.get("autopilots", {})
    fixed = fixed_commits()
    rows: list[str] = []
    unexplained = same_n = fixed_n = intent_n = changed_n = same17_n = intent17_n = 0
    for b in BEHAVIOURS:
        if b.key not in old and b.key not in new and b.key not in emu:
            continue
        p, p17, e = old.get(b.key), new.get(b.key), emu.get(b.key)
        if b.key not in old:
            same = "not run on PX4 v1.16"
            unexplained += 1
        elif p == e:
            same_n += 1
            same = f"yes — fixed in {fixed[b.key]}" if b.key in fixed else "yes"
            fixed_n += b.key in fixed
        elif b.intentional:
            intent_n += 1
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
            same17_n += 1
            same17 = "yes"
        elif b.intentional:
            intent17_n += 1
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
            changed_n += 1
            v17 = f"differs — {change}"
        else:
            unexplained += 1
            v17 = "**differs — unexplained**"
        rows.append(
            f"| {b.title} (`{b.key}`) | {_cell(p)} | {_cell(p17)} | {_cell(e)} | {same} "
            f"| {_cell(e17)} | {same17} | {v17} | {b.source} |"
        )
    e_info, e17_info = aps.get("emulator", {}), aps.get("emulator-1.17", {})
    k = data.get("k")
    head = [
        "# The emulator against PX4 v1.16 and v1.17 — differential conformance",
        "",
        "Written by `python -m tests.conformance.report` from a run of "
        "`tests/conformance/test_differential.py`: every behaviour below was probed, with the "
        "same raw-MAVLink client, on a real PX4 v1.16 SITL, a real PX4 v1.17 SITL and the "
        "emulated PX4 (`sim_bridge/px4emu`) as each release (`--px4-version 1.16`, and `1.17`, "
        "the default: what differs is one table, `sim_bridge/px4emu/px4_release.py`), all "
        "started by the suite at the same speed factor. Do not edit by hand.",
        "",
        f"* date: {data.get('date') or dt.date.today().isoformat()}",
        f"* PX4 v1.16: {_line_info(aps, 'px4-1.16')}",
        f"* PX4 v1.17: {_line_info(aps, 'px4-1.17')}",
        f"* emulator: {data.get('emulator_version', _emulator_version())}, reports "
        f"flight_sw_version {e_info.get('flight_sw_version', '?')}; boot "
        f"{e_info.get('boot_s', '?')} s, cases {e_info.get('cases_s', '?')} s wall; as v1.17 "
        f"it reports {e17_info.get('flight_sw_version', '?')}",
        f"* speed factor K = {k} for all three (PX4_SIM_SPEED_FACTOR; PX4's rcS then sets "
        f"COM_OF_LOSS_T = K s, COM_DL_LOSS_T = 10 K s)",
        f"* {len(rows)} behaviours. Emulator against PX4 v1.16: {same_n} the same ({fixed_n} of "
        f"them after a fix in the emulator), {intent_n} intentional differences. PX4 v1.17 "
        f"against v1.16: {len(rows) - changed_n} the same, {changed_n} different, each with "
        f"the PX4 change behind it. Emulator as v1.17 against PX4 v1.17: {same17_n} the same, "
        f"{intent17_n} intentional differences. {unexplained} unexplained.",
        "",
        "Observations are what the probe saw (ACK results in order, modes, STATUSTEXTs, types, "
        "rates binned to PX4's configured rates); timings are checked against PX4's constants "
        "in autopilot time, never compared raw. Client: sysid 255, compid 190 "
        "(MAV_COMP_ID_MISSIONPLANNER, for which PX4 prints its mode-rejection STATUSTEXT). "
        "Before the takeoff the client does what evade's ground station does "
        "(`groundstation/px4_lines.py`): on v1.17, 2 s of autopilot time in MANUAL, which "
        "re-initializes TECS's altitude reference (docs/px4_sitl.md, \"PX4 v1.16 and "
        'v1.17"); without it a runway takeoff soon after boot dives on v1.17 '
        "(`tests/test_px4_takeoff.py`).",
        "",
        "| behaviour | PX4 v1.16 | PX4 v1.17 | emulated | emulated = v1.16? | emulated as v1.17 "
        "| emulated as v1.17 = v1.17? | v1.17 = v1.16? | PX4 v1.16 source |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    return "\n".join(head + rows) + "\n", unexplained


def main(argv: list[str] | None = None) -> int:
    """CLI entry point."""
    ap = argparse.ArgumentParser(prog="python -m tests.conformance.report", description=__doc__)
    ap.add_argument("--json", type=Path, help="build from this run's JSON (default: run it)")
    ap.add_argument("--out", type=Path, default=OUT)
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
    print(f"wrote {a.out} ({unexplained} unexplained differences)")
    return 1 if unexplained else 0


if __name__ == "__main__":
    sys.exit(main())
