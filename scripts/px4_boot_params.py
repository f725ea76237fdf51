"""Derive the parameter values PX4 SITL boots with, by running the build's own start-up scripts.

Writes ``sim_bridge/px4emu/px4_params/v<line>.boot.json``: for every parameter of the committed
table ``v<line>.json.gz`` (what PX4 lists on PARAM_REQUEST_LIST, :mod:`scripts.px4_param_table`)
whose value after boot is not PX4's compiled default, that value, as evade starts PX4 SITL
(``harness/autopilots/sitl.py``: a fresh work dir, env ``PX4_SYS_AUTOSTART`` = the airframe,
``PX4_SIM_SPEED_FACTOR`` = K, instance ``-i i``). Default airframe 10041 ``sihsim_airplane``,
the one the emulator is (its SIH path); evade's JSBSim HIL path boots 1033 ``jsbsim_rascal``
(``--airframe 1033 --sim-model jsbsim_rascal --out FILE``, not committed: the emulator is not
that one; its values are then given for the SIH set's names only, and v1.16's are 90, with 3
set by modules: CAL_BARO0_ID, CAL_BARO0_PRIO, CAL_BARO1_ID).

How: the build's ``etc/init.d-posix/rcS`` is run by ``/bin/sh`` as PX4 runs it (``px4 -i i``:
``sh etc/init.d-posix/rcS i`` in the work dir, the build's ``bin/px4-alias.sh`` on PATH), with
every ``px4-<module>`` command a stub. The stubs start nothing and succeed, except
``px4-replay`` (it fails outside a replay, as PX4's does, so ``px4-rc.simulator`` runs) and
``px4-param``, which keeps PX4's parameter layers (compiled defaults from the build's
``etc/extras/parameters.json.xz``, defaults set by ``param set-default``, values set by
``param set``) as ``src/systemcmds/param/param.cpp`` and ``src/lib/parameters/parameters.cpp``
(PX4 v1.16.0; the same in v1.17.0) do: ``set`` only when the value differs, ``set-default`` of
the compiled default drops the runtime default, ``reset_all`` with exclusions, ``compare``,
``greater`` and ``show -q`` on the current value, floats as float32. So everything rcS, the
airframe file, rc.fw_defaults, px4-rc.simulator / px4-rc.sihsim, rc.vehicle_setup, rc.logging
and px4-rc.mavlink set is found, in PX4's order, without reading them by hand.

rcS makes some values depend on the start: ``param set MAV_SYS_ID $((px4_instance+1))`` (and
UXRCE_DDS_KEY), and with ``PX4_SIM_SPEED_FACTOR`` K set (evade always sets it) COM_DL_LOSS_T =
10 K, COM_RC_LOSS_T = K, COM_OF_LOSS_T = K, COM_OBC_LOSS_T = 5 K (``bc``, then PX4's
``strtol``/``strtod``). Those are found by running rcS again at K = 2 and 5 and at instance 1,
and written as a coefficient of K and an offset of the instance.

A few values are set by a PX4 module at run time, not by a script (the sensors module's
barometer calibration id and priority, ekf2's magnetic declination at the home position). They
can only be known from a running PX4: with ``--ulog`` (a ULog of that build booted as the
airframe; PX4's logger writes the parameters at its start, ``logger.cpp`` ``write_parameters``)
every listed parameter is compared with the derivation at that ULog's K and instance, and the
ones that differ are written as ``set_by_modules`` with the ULog's value. Without ``--ulog``
those rows are kept from the committed file.

Regenerate (one release per call; ``--check`` only compares with the committed file)::

    .venv/bin/python scripts/px4_boot_params.py --line 1.16 \\
        --px4-dir ~/.cache/evade/px4/v1.16.0-4722fec6cc8c/px4_sitl_v1.16.0 [--ulog <SIH ULog>]
"""

from __future__ import annotations

import argparse
import gzip
import json
import lzma
import math
import re
import shutil
import struct
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT_DIR = ROOT / "sim_bridge" / "px4emu" / "px4_params"
METADATA = "etc/extras/parameters.json.xz"
SIH_AIRPLANE = 10041
RUN_TIMEOUT_S = 120.0
"""Wall s one stubbed rcS run may take (about 130 ``param`` calls, a Python start each)."""
K_BASE, K_CHECKS = 1.0, (2.0, 5.0)
"""The K of the base derivation, and the K of the runs that find K-scaled values."""
_DECIMAL = re.compile(r"[+-]?(\d+\.?\d*|\.\d+)([eE][+-]?\d+)?")
LICENCE = (
    "PX4 start-up scripts and parameter metadata, Copyright (c) PX4 Development Team, BSD "
    "3-Clause licence (https://github.com/PX4/PX4-Autopilot/blob/main/LICENSE); derived data "
    "(names and values) only"
)


def f32(x: float) -> float:
    """``x`` as PX4 stores a float parameter (IEEE float32)."""
    return float(struct.unpack("<f", struct.pack("<f", x))[0])


def c_strtol(text: str) -> int:
    """C ``strtol(text, &end, 10)``: the leading integer, 0 if none (``25.0`` → 25)."""
    s = text.strip()
    i = 1 if s[:1] in "+-" else 0
    while i < len(s) and s[i].isdigit():
        i += 1
    digits = s[:i]
    return int(digits) if digits.lstrip("+-") else 0


def c_strtod(text: str) -> float:
    """C ``strtod`` of a decimal: the longest leading number, 0.0 if none (``.5`` → 0.5)."""
    m = _DECIMAL.match(text.strip())
    return float(m.group(0)) if m else 0.0


# ---- the px4-param stub: PX4's parameter layers in a JSON state file -------------------------


def _stub_param(state_path: Path, argv: list[str]) -> int:
    """One ``px4-param [--instance i] <cmd> ...`` call of the stubbed rcS; its exit code."""
    state = json.loads(state_path.read_text())
    types: dict[str, str] = state["types"]
    fw: dict[str, float] = state["fw"]
    rt: dict[str, float] = state["rt"]
    user: dict[str, float] = state["user"]
    if argv[:1] == ["--instance"]:
        argv = argv[2:]
    if not argv:
        return 1

    def conv(name: str, text: str) -> float:
        return float(c_strtol(text)) if types[name] == "Int32" else f32(c_strtod(text))

    def default(name: str) -> float:
        return rt.get(name, fw[name])

    def value(name: str) -> float:
        return user.get(name, default(name))

    def save() -> None:
        state_path.write_text(json.dumps(state))

    cmd, args = argv[0], argv[1:]
    silent = args[:1] == ["-s"]
    if silent:
        args = args[1:]
    if cmd == "set" and len(args) >= 2:
        name = args[0]
        if name not in types:
            return 1 if args[2:3] == ["fail"] else 0  # "not found", scripts go on
        new = conv(name, args[1])
        if value(name) != new:  # param.cpp do_set: param_set only on a change
            user[name] = new
            save()
        return 0
    if cmd == "set-default" and len(args) >= 2:
        name = args[0]
        if name not in types:
            return 0 if silent else 1
        new = conv(name, args[1])
        if default(name) != new:  # param.cpp do_set_custom_default
            if (types[name] == "Int32" and fw[name] == new) or (
                types[name] == "Float" and abs(fw[name] - new) <= 1.1920929e-07  # FLT_EPSILON
            ):
                rt.pop(name, None)  # parameters.cpp param_set_default_value: static default
            else:
                rt[name] = new
            save()
        return 0
    if cmd in ("compare", "greater") and len(args) >= 2:
        name = args[0]
        if name not in types:
            return 1
        have = value(name)
        for text in args[1:]:
            want = conv(name, text)
            if cmd == "greater" and have > want:
                return 0
            if cmd == "compare" and (
                have == want if types[name] == "Int32" else abs(have - want) < 1e-7
            ):
                return 0
        return 1
    if cmd == "show" and args[:1] == ["-q"] and len(args) >= 2:
        name = args[1]
        if name in types:
            v = value(name)
            print(int(v) if types[name] == "Int32" else f"{v:.4f}")
        return 0
    if cmd == "reset_all":
        keep = args

        def excluded(name: str) -> bool:
            return any((k.endswith("*") and name.startswith(k[:-1])) or name == k for k in keep)

        state["user"] = {n: v for n, v in user.items() if excluded(n)}
        save()
        return 0
    if cmd == "reset" and args:
        state["user"] = {
            n: v
            for n, v in user.items()
            if not any((k.endswith("*") and n.startswith(k[:-1])) or n == k for k in args)
        }
        save()
        return 0
    # select, select-backup, import, status, touch, ...: nothing to do on a fresh work dir
    return 0


# ---- running rcS with stubs -------------------------------------------------------------------


def load_metadata(px4_dir: Path) -> dict[str, tuple[str, float]]:
    """Every compiled parameter of the build: name → (PX4 type "Int32"/"Float", default)."""
    meta = json.loads(lzma.decompress((px4_dir / METADATA).read_bytes()))
    out = {}
    for p in meta["parameters"]:
        d = p.get("default", 0)
        out[p["name"]] = (p["type"], float(int(d)) if p["type"] == "Int32" else f32(float(d)))
    return out


def run_rcs(
    px4_dir: Path,
    meta: dict[str, tuple[str, float]],
    *,
    airframe: int,
    instance: int,
    speed_factor: float,
    sim_model: str | None = None,
) -> dict[str, float]:
    """Every parameter's value after the stubbed boot (see the module docstring).

    Raises:
        RuntimeError: rcS failed or timed out (its output's tail in the message).
    """
    with tempfile.TemporaryDirectory(prefix="px4boot_") as tmp:
        base = Path(tmp)
        stub, work = base / "bin", base / "work"
        stub.mkdir()
        work.mkdir()
        (work / "etc").symlink_to((px4_dir / "etc").resolve())
        shutil.copy(px4_dir / "bin" / "px4-alias.sh", stub / "px4-alias.sh")
        state = base / "params.json"
        state.write_text(
            json.dumps(
                {
                    "types": {n: t for n, (t, _) in meta.items()},
                    "fw": {n: d for n, (_, d) in meta.items()},
                    "rt": {},
                    "user": {},
                }
            )
        )
        me = Path(__file__).resolve()
        for module in sorted((px4_dir / "bin").glob("px4-*")):
            if module.name == "px4-alias.sh":
                continue
            if module.name == "px4-param":
                body = f'exec "{sys.executable}" -S "{me}" _param "{state}" "$@"\n'
            elif module.name == "px4-replay":
                # not replaying: tryapplyparams / trystart fail; rcS's last line is
                # "replay trystart", so its call marks a boot script that ran to the end
                body = f'echo "$@" >> "{base / "replay.calls"}"\nexit 1\n'
            else:
                body = "exit 0\n"
            path = stub / module.name
            path.write_text("#!/bin/sh\n" + body)
            path.chmod(0o755)
        env = {
            "PATH": f"{stub}:/usr/bin:/bin",
            "HOME": str(base),
            "PX4_SYS_AUTOSTART": str(airframe),
            "PX4_SIM_SPEED_FACTOR": f"{speed_factor:g}",
        }
        if sim_model:
            env["PX4_SIM_MODEL"] = sim_model
        try:
            proc = subprocess.run(
                ["/bin/sh", "etc/init.d-posix/rcS", str(instance)],
                cwd=work,
                env=env,
                capture_output=True,
                text=True,
                timeout=RUN_TIMEOUT_S,
            )
        except subprocess.TimeoutExpired as exc:
            raise RuntimeError(f"rcS did not finish in {RUN_TIMEOUT_S:g} s") from exc
        calls = base / "replay.calls"
        ended = calls.is_file() and "trystart" in calls.read_text()
        if not ended:  # (rcS's own exit code is replay's, 1)
            tail = " | ".join((proc.stdout + proc.stderr).strip().splitlines()[-3:])
            raise RuntimeError(f"rcS stopped before its end (code {proc.returncode}): {tail}")
        final = json.loads(state.read_text())
    values = {n: d for n, (_, d) in meta.items()}
    values.update(final["rt"])
    values.update(final["user"])
    return values


def k_scaled(mav_int: bool, coef: float, speed_factor: float) -> float:
    """``coef`` × K as rcS computes it (``bc``, then PX4's strtol for an INT32)."""
    v = coef * speed_factor
    return float(math.trunc(v)) if mav_int else f32(v)


def derive(
    px4_dir: Path, line: str, airframe: int, sim_model: str | None
) -> tuple[dict[str, Any], dict[str, tuple[str, float]], list[str]]:
    """The boot table for release ``line`` (no ``set_by_modules`` yet), the metadata, the listed
    names.

    Raises:
        ValueError: the committed parameter table is missing, or rcS's K- or instance-dependent
            values are not ``coef × K`` / ``offset + instance``.
        RuntimeError: a stubbed rcS run failed.
    """
    table_path = OUT_DIR / f"v{line}.json.gz"
    if not table_path.is_file():
        raise ValueError(f"no parameter table {table_path} (run scripts/px4_param_table.py)")
    table = json.loads(gzip.decompress(table_path.read_bytes()))
    listed = [row[0] for row in table["params"]]
    meta = load_metadata(px4_dir)
    missing = [n for n in listed if n not in meta]
    if missing:
        raise ValueError(f"{px4_dir / METADATA} lacks listed parameters {missing[:5]}")

    def run(instance: int, k: float) -> dict[str, float]:
        return run_rcs(
            px4_dir, meta, airframe=airframe, instance=instance, speed_factor=k, sim_model=sim_model
        )

    base = run(0, K_BASE)
    runs = {k: run(0, k) for k in K_CHECKS}
    per_k = {n: base[n] / K_BASE for n in listed if any(r[n] != base[n] for r in runs.values())}
    for k, other in runs.items():  # every K-dependent value must be coef × K
        for name, coef in per_k.items():
            if other[name] != k_scaled(meta[name][0] == "Int32", coef, k):
                raise ValueError(f"{name} at K = {k:g} is {other[name]}, not {coef:g} × K")
    one = run(1, K_BASE)
    per_instance = {n: base[n] for n in listed if one[n] != base[n]}
    for name, offset in per_instance.items():
        if one[name] != offset + 1:
            raise ValueError(f"{name} at instance 1 is {one[name]}, not {offset:g} + 1")
    values = [
        [name, _plain(meta[name][0], base[name])]
        for name in listed
        if base[name] != meta[name][1] and name not in per_k and name not in per_instance
    ]
    boot = {
        "source": f"PX4 v{line}.0 SITL build: etc/init.d-posix/rcS run by /bin/sh with stubbed "
        f"modules (scripts/px4_boot_params.py), airframe {airframe}; compiled defaults from "
        f"{METADATA}",
        "licence": LICENCE,
        "regenerate": f"python scripts/px4_boot_params.py --line {line} --px4-dir <build> "
        "[--ulog <ULog of that build booted as the airframe>]",
        "px4_version": f"v{line}.0",
        "airframe": airframe,
        "start": "fresh work dir; env PX4_SYS_AUTOSTART, PX4_SIM_SPEED_FACTOR = K"
        + (", PX4_SIM_MODEL" if sim_model else "")
        + "; instance i (harness/autopilots/sitl.py)",
        "values": values,
        "per_speed_factor": [[n, _plain(meta[n][0], c)] for n, c in sorted(per_k.items())],
        "per_instance": [[n, _plain(meta[n][0], o)] for n, o in sorted(per_instance.items())],
        "modules_source": "",
        "set_by_modules": [],
    }
    return boot, meta, listed


def _plain(kind: str, value: float) -> float | int:
    """An INT32 as an int; a float32 as the shortest decimal that is the same float32."""
    if kind == "Int32":
        return int(value)
    for digits in range(1, 18):
        short = float(f"{value:.{digits}g}")
        if f32(short) == value:
            return short
    return value


def expected_at(boot: dict[str, Any], meta: dict[str, tuple[str, float]], name: str,
                speed_factor: float, instance: int) -> float:  # fmt: skip
    """What the derivation says ``name`` is at boot with K = ``speed_factor``, ``instance``."""
    for n, coef in boot["per_speed_factor"]:
        if n == name:
            return k_scaled(meta[name][0] == "Int32", float(coef), speed_factor)
    for n, offset in boot["per_instance"]:
        if n == name:
            return float(offset) + instance
    for n, v in boot["values"]:
        if n == name:
            return float(v) if meta[name][0] == "Int32" else f32(float(v))
    return meta[name][1]


def compare_ulog(
    boot: dict[str, Any], meta: dict[str, tuple[str, float]], listed: list[str], ulog: Path,
    line: str, airframe: int,
) -> tuple[list[list[Any]], str, int, int]:  # fmt: skip
    """Rows ``[name, value]`` where the ULog differs from the derivation at its K and instance
    (set by a module at run time), the ULog named (its release, instance and K), how many
    listed parameters agree, and how many the ULog has.

    Raises:
        ValueError: the ULog is not of that release and airframe.
    """
    from pyulog import ULog

    log = ULog(str(ulog), message_name_filter_list=[])
    release = int(log.msg_info_dict.get("ver_sw_release", 0))
    major, minor = (release >> 24) & 0xFF, (release >> 16) & 0xFF
    if f"{major}.{minor}" != line:
        raise ValueError(f"{ulog} is PX4 v{major}.{minor}, not v{line}")
    got = log.initial_parameters
    if got.get("SYS_AUTOSTART") != airframe:
        raise ValueError(f"{ulog} is airframe {got.get('SYS_AUTOSTART')}, not {airframe}")
    instance = int(got["MAV_SYS_ID"]) - 1  # rcS: MAV_SYS_ID = px4_instance + 1
    coefs = dict((n, float(c)) for n, c in boot["per_speed_factor"])
    k = float(got["COM_OF_LOSS_T"]) / coefs["COM_OF_LOSS_T"] if "COM_OF_LOSS_T" in coefs else 1.0
    git = str(log.msg_info_dict.get("ver_sw", ""))[:10]
    rows, same, compared = [], 0, 0
    for name in listed:
        if name not in got:  # another airframe lists another set (1033: 949 in v1.16)
            continue
        compared += 1
        have = float(got[name]) if meta[name][0] == "Int32" else f32(float(got[name]))
        if have == expected_at(boot, meta, name, k, instance):
            same += 1
        else:
            rows.append([name, _plain(meta[name][0], have)])
    source = (
        f"{ulog.name}: PX4 v{line}.0 ({git}), airframe {airframe}, instance {instance}, K {k:g}"
    )
    return rows, source, same, compared


def encode(boot: dict[str, Any]) -> str:
    """The file's text: the header, then one row a line (stable for ``--check``)."""
    lists = ("values", "per_speed_factor", "per_instance", "set_by_modules")
    head = {k: v for k, v in boot.items() if k not in lists}
    text = json.dumps(head, indent=1)[:-2]
    for key in lists:
        rows = ",\n".join("  " + json.dumps(r) for r in boot[key])
        text += f',\n "{key}": [\n{rows}\n ]' if rows else f',\n "{key}": []'
    return text + "\n}\n"


def main(argv: list[str] | None = None) -> int:
    """CLI: write (or ``--check``) one release's boot values; 0 on success, 1 if ``--check``
    differs, 2 on bad input."""
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["_param"]:  # the px4-param stub of a running derivation
        return _stub_param(Path(argv[1]), argv[2:])
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--px4-dir", type=Path, required=True, help="unpacked PX4 SITL build root")
    ap.add_argument("--line", required=True, help='release line, e.g. "1.16"')
    ap.add_argument("--airframe", type=int, default=SIH_AIRPLANE, help="SYS_AUTOSTART")
    ap.add_argument("--sim-model", help="PX4_SIM_MODEL (evade sets it for airframe 1033)")
    ap.add_argument("--ulog", type=Path, help="a ULog of that build booted as the airframe")
    ap.add_argument("--out", type=Path, help="write here instead of the committed file")
    ap.add_argument("--check", action="store_true", help="compare with the committed file only")
    args = ap.parse_args(argv)
    for path in [args.px4_dir / METADATA, args.px4_dir / "etc/init.d-posix/rcS"] + (
        [args.ulog] if args.ulog else []
    ):
        if not path.is_file():
            print(f"px4_boot_params: no such file: {path}", file=sys.stderr)
            return 2
    out = args.out or OUT_DIR / f"v{args.line}.boot.json"
    try:
        boot, meta, listed = derive(args.px4_dir, args.line, args.airframe, args.sim_model)
        if args.ulog:
            rows, source, same, compared = compare_ulog(
                boot, meta, listed, args.ulog, args.line, args.airframe
            )
            boot["set_by_modules"], boot["modules_source"] = rows, source
            print(
                f"{source}: {same} of {compared} as derived (of {len(listed)} listed); "
                f"{len(rows)} set by modules: "
                f"{', '.join(r[0] for r in rows)}"
            )
        elif out.is_file():
            old = json.loads(out.read_text())
            boot["set_by_modules"] = old.get("set_by_modules", [])
            boot["modules_source"] = old.get("modules_source", "")
    except (ValueError, RuntimeError, OSError) as exc:
        print(f"px4_boot_params: {exc}", file=sys.stderr)
        return 2
    text = encode(boot)
    shown = out.relative_to(ROOT) if out.is_relative_to(ROOT) else out
    if args.check:
        same_file = out.is_file() and out.read_text() == text
        print(f"{shown}: {'up to date' if same_file else 'DIFFERS'}")
        return 0 if same_file else 1
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(text)
    print(
        f"{shown}: {len(boot['values'])} values, {len(boot['per_speed_factor'])} × K, "
        f"{len(boot['per_instance'])} + instance, {len(boot['set_by_modules'])} set by modules"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
