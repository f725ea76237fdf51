"""Derive the emulator's per-release PX4 parameter table from a PX4 SITL build.

Writes ``sim_bridge/px4emu/px4_params/v<line>.json.gz``: for every parameter that the PX4 build
reports on PARAM_REQUEST_LIST when booted as the SIH airplane (airframe 10041), its name, MAVLink
type (6 INT32, 9 REAL32), compiled default and volatile flag, in PX4's index order (sorted by
name, ``src/lib/parameters/px_generate_params.py``). Data only, no PX4 code. The values PX4
SITL reports after booting (not the compiled defaults) come from ``scripts/px4_boot_params.py``,
written beside the table as ``v<line>.boot.json``.

Sources (both from the same build):

* types, defaults, volatile flags: the build's ``etc/extras/parameters.json.xz`` (PX4's
  parameter metadata; it lists every parameter compiled in, 1821 in v1.16.0, 1789 in v1.17.0);
* which of them PX4 reports: a ULog that build wrote booted as airframe 10041. PX4 lists only
  the parameters marked *used* (``param_count_used``, ``mavlink_parameters.cpp`` skips the
  others), and its logger writes exactly that set at the start of a log (``logger.cpp``
  ``write_parameters``): 973 in v1.16.0, 956 in v1.17.0. Any ULog of a PX4 SITL SIH run
  serves, e.g. ``px4/<i>/log/*/*.ulg`` of ``evade fly --start-px4 --px4-version 1.16`` with
  the SIH airframe, or of the conformance suite's PX4 runs.

Regenerate (one release per call; ``--check`` only compares with the committed file)::

    .venv/bin/python scripts/px4_param_table.py \\
        --px4-dir ~/.cache/evade/px4/v1.16.0-4722fec6cc8c/px4_sitl_v1.16.0 \\
        --ulog <a v1.16.0 SIH ULog> --line 1.16
"""

from __future__ import annotations

import argparse
import gzip
import io
import json
import lzma
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = ROOT / "sim_bridge" / "px4emu" / "px4_params"
METADATA = "etc/extras/parameters.json.xz"
SIH_AIRPLANE = 10041
MAV_TYPES = {"Int32": 6, "Float": 9}  # MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32
LICENCE = (
    "PX4 parameter metadata, Copyright (c) PX4 Development Team, BSD 3-Clause licence "
    "(https://github.com/PX4/PX4-Autopilot/blob/main/LICENSE); derived data (names, types, "
    "defaults) only"
)


def build_table(px4_dir: Path, ulog: Path, line: str) -> dict[str, Any]:
    """The table for release ``line`` ("1.16") from build ``px4_dir`` and one of its ULogs.

    Raises:
        ValueError: the ULog is not of that release, not airframe 10041, or names a parameter
            the metadata lacks.
    """
    from pyulog import ULog

    meta = json.loads(lzma.decompress((px4_dir / METADATA).read_bytes()))
    by_name = {p["name"]: p for p in meta["parameters"]}
    log = ULog(str(ulog), message_name_filter_list=[])
    release = int(log.msg_info_dict.get("ver_sw_release", 0))
    major, minor = (release >> 24) & 0xFF, (release >> 16) & 0xFF
    if f"{major}.{minor}" != line:
        raise ValueError(f"{ulog} is PX4 v{major}.{minor}, not v{line}")
    if log.initial_parameters.get("SYS_AUTOSTART") != SIH_AIRPLANE:
        raise ValueError(f"{ulog} is not airframe {SIH_AIRPLANE} (sihsim_airplane)")
    missing = [n for n in log.initial_parameters if n not in by_name]
    if missing:
        raise ValueError(f"{ulog} has parameters the metadata lacks: {missing[:5]}")
    rows = []
    for name in sorted(log.initial_parameters):
        p = by_name[name]
        default = p.get("default", 0)
        value: float | int = int(default) if p["type"] == "Int32" else float(default)
        rows.append([name, MAV_TYPES[p["type"]], value, int(bool(p.get("volatile")))])
    git = str(log.msg_info_dict.get("ver_sw", ""))[:10]
    return {
        "source": f"PX4 v{line}.0 ({git}) SITL build: {METADATA} (type, default, volatile) and "
        f"the used-parameter set of a ULog booted as airframe {SIH_AIRPLANE} (names)",
        "licence": LICENCE,
        "regenerate": "python scripts/px4_param_table.py --px4-dir <build> --ulog <SIH ULog> "
        f"--line {line}",
        "px4_version": f"v{line}.0",
        "airframe": SIH_AIRPLANE,
        "count": len(rows),
        "columns": ["name", "mav_param_type", "default", "volatile"],
        "params": rows,
    }


def encode(table: dict[str, Any]) -> bytes:
    """Deterministic gzip of the table (no timestamp, one row a line)."""
    head = {k: v for k, v in table.items() if k != "params"}
    text = json.dumps(head, indent=1)[:-2] + ',\n "params": [\n'
    text += ",\n".join(json.dumps(r) for r in table["params"]) + "\n ]\n}\n"
    buf = io.BytesIO()
    with gzip.GzipFile(fileobj=buf, mode="wb", mtime=0, filename="") as f:
        f.write(text.encode())
    return buf.getvalue()


def main(argv: list[str] | None = None) -> int:
    """CLI: write (or ``--check``) one release's table; 0 on success, 2 on bad input."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4-dir", type=Path, required=True, help="unpacked PX4 SITL build root")
    ap.add_argument("--ulog", type=Path, required=True, help="a ULog of that build, SIH 10041")
    ap.add_argument("--line", required=True, help='release line, e.g. "1.16"')
    ap.add_argument("--check", action="store_true", help="compare with the committed file only")
    args = ap.parse_args(argv)
    for path in (args.px4_dir / METADATA, args.ulog):
        if not path.is_file():
            print(f"px4_param_table: no such file: {path}", file=sys.stderr)
            return 2
    try:
        table = build_table(args.px4_dir, args.ulog, args.line)
    except ValueError as exc:
        print(f"px4_param_table: {exc}", file=sys.stderr)
        return 2
    out = OUT_DIR / f"v{args.line}.json.gz"
    data = encode(table)
    if args.check:
        same = out.is_file() and out.read_bytes() == data
        print(f"{out.relative_to(ROOT)}: {'up to date' if same else 'DIFFERS'}")
        return 0 if same else 1
    OUT_DIR.mkdir(parents=True, exist_ok=True)
    out.write_bytes(data)
    print(f"{out.relative_to(ROOT)}: {table['count']} parameters, {len(data)} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
