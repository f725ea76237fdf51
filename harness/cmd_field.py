"""Field preparation: ``evade preflight | fence | mission | export | policy-check | doctor``.

    evade doctor       [--no-emulator]
    evade preflight    --config C [--vehicle f|e|all] [--fix [--yes]]
    evade fence        upload|show|clear --config C [--vehicle f|e|all] [--margin M] [--region-only]
    evade mission      upload|show --config C [--vehicle f|e|all]
    evade export       WEIGHTS --out FILE [--config C]
    evade policy-check FILE

Each talks MAVLink through MAVSDK to the URLs of the config's ``link`` section (serial, UDP,
the emulated PX4). Exit status: 0 ok, 1 a check failed or the vehicle differs from the
config, 2 bad input or an unreachable vehicle.
"""

from __future__ import annotations

import argparse
import asyncio
import glob
import hashlib
import socket
import sys
from collections.abc import Awaitable, Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.prompt import Confirm
from rich.table import Table

from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, GCS_PORT, free_port_base, udp_free
from harness.cli import CliError
from harness.config import EvadeConfig, load_config

out = Console()
STATUS_STYLE = {"PASS": "green", "WARN": "yellow", "FAIL": "bold red"}


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register the field-preparation subcommands."""

    def vehicle_arg(p: argparse.ArgumentParser) -> None:
        p.add_argument("--config", help="YAML config with a link section")
        p.add_argument("--vehicle", choices=("f", "e", "all"), default="all")

    p = sub.add_parser("preflight", help="check the vehicles' setup before a flight")
    vehicle_arg(p)
    p.add_argument("--fix", action="store_true", help="set the parameters that are off")
    p.add_argument("--yes", action="store_true", help="with --fix: do not ask")
    p.set_defaults(func=cmd_preflight)
    p = sub.add_parser("fence", help="the region as a PX4 inclusion geofence")
    p.add_argument("action", choices=("upload", "show", "clear"))
    vehicle_arg(p)
    p.add_argument("--margin", type=_metres, default=50.0, help="m around the fence (50)")
    p.add_argument(
        "--region-only", action="store_true", help="fence the region only, not the loiters"
    )
    p.set_defaults(func=cmd_fence)
    p = sub.add_parser("mission", help="the loiter missions of both vehicles")
    p.add_argument("action", choices=("upload", "show"))
    vehicle_arg(p)
    p.set_defaults(func=cmd_mission)
    p = sub.add_parser("export", help="a learned policy as one file for a companion computer")
    p.add_argument("weights", help="weights file (.npz) from evade train / fly --train")
    p.add_argument("--out", required=True, help="policy file to write (.npz)")
    p.add_argument("--config", help="check the weights against this config first")
    p.set_defaults(func=cmd_export)
    p = sub.add_parser("policy-check", help="validate a policy file, print reference decisions")
    p.add_argument("file")
    p.set_defaults(func=cmd_policy_check)
    p = sub.add_parser("doctor", help="installed versions, free ports, serial devices, emulator")
    p.add_argument("--no-emulator", action="store_true", help="skip starting emulated PX4s")
    p.add_argument("--px4-dir", default=None, help="PX4 SITL build (bin/px4 + etc/) to use")
    p.add_argument(
        "--px4-probe", action="store_true", help="boot one PX4 SITL (SIH), print its version"
    )
    p.add_argument("--px4-instance", type=int, default=0, help="PX4 instance for --px4-probe")
    p.set_defaults(func=cmd_doctor)


def _metres(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not 0.0 <= v <= 10_000.0:
        raise argparse.ArgumentTypeError(f"must be 0..10000 m, got {v:g}")
    return v


def _vehicles(args: argparse.Namespace) -> list[str]:
    return ["f", "e"] if args.vehicle == "all" else [args.vehicle]


def _run(coro: Awaitable[int]) -> int:
    from groundstation.link import LinkError

    try:
        return asyncio.run(coro)  # type: ignore[arg-type]
    except LinkError as exc:
        raise CliError(str(exc)) from None
    except ExceptionGroup as group:  # from a TaskGroup: report the first link error
        link = [e for e in group.exceptions if isinstance(e, LinkError)]
        if link:
            raise CliError(str(link[0])) from None
        raise


# -- preflight ---------------------------------------------------------------------------------


def _check_table(rows: list[Any], title: str) -> Table:
    t = Table(title=title)
    for col in ("vehicle", "check", "status", "seen", "expected"):
        t.add_column(col)
    for r in rows:
        s = r.status.value
        t.add_row(r.vehicle, r.name, f"[{STATUS_STYLE[s]}]{s}[/]", r.seen, r.expected)
    return t


def cmd_preflight(args: argparse.Namespace) -> int:
    """evade preflight."""
    from groundstation.preflight import passed, preflight

    cfg = load_config(args.config)
    if args.yes and not args.fix:
        raise CliError("--yes only goes with --fix")

    def confirm(todo: list[Any]) -> bool:
        out.print(_check_table(todo, f"vehicle {todo[0].vehicle}: parameters to set"))
        for r in todo:
            out.print(f"  {r.vehicle}: {r.fix.name}: {r.seen} -> {r.fix.value:g}", markup=False)
        if args.yes:
            return True
        try:
            return Confirm.ask(f"Set these on vehicle {todo[0].vehicle}?", default=False)
        except EOFError:
            return False

    rows = asyncio.run(preflight(cfg, _vehicles(args), confirm=confirm if args.fix else None))
    out.print(_check_table(rows, "preflight"))
    ok = passed(rows)
    n = {s: sum(r.status.value == s for r in rows) for s in STATUS_STYLE}
    out.print(
        f"{n['PASS']} pass, {n['WARN']} warn, {n['FAIL']} fail: {'ready' if ok else 'NOT ready'}"
    )
    unreachable = [r.vehicle for r in rows if r.name == "connection" and r.status.value == "FAIL"]
    if unreachable:  # exit 2 as the module docstring says: an unreachable vehicle
        names = ", ".join(unreachable)
        print(f"evade preflight: error: vehicle {names}: no autopilot answering", file=sys.stderr)
        return 2
    return 0 if ok else 1


# -- fence and mission ---------------------------------------------------------------------------


async def _each_link(
    cfg: EvadeConfig, vehicles: list[str], fn: Callable[[str, Any], Awaitable[bool]]
) -> int:
    """Connect to each vehicle in turn (checked: PX4, fixed-wing, sysid) and run ``fn``."""
    from groundstation.fence import origin_of
    from groundstation.link import VehicleLink
    from groundstation.preflight import settings_for

    ok = True
    for v in vehicles:
        link = VehicleLink(settings_for(cfg, v), origin_of(cfg))
        try:
            await link.connect()
            ok = await fn(v, link) and ok
        finally:
            await link.close()
    return 0 if ok else 1


def _vertex_table(title: str, vertices: list[Any]) -> Table:
    t = Table(title=title)
    for col in ("#", "x North m", "y East m", "lat deg", "lon deg"):
        t.add_column(col, justify="right")
    for i, p in enumerate(vertices):
        t.add_row(str(i), f"{p.x:.2f}", f"{p.y:.2f}", f"{p.lat:.7f}", f"{p.lon:.7f}")
    return t


def cmd_fence(args: argparse.Namespace) -> int:
    """evade fence upload|show|clear."""
    from groundstation import fence as gf

    cfg = load_config(args.config)
    origin = gf.origin_of(cfg)
    want = gf.to_vertices(
        gf.fence_polygon(cfg, margin=args.margin, region_only=args.region_only), origin
    )

    async def act(v: str, session: Any) -> bool:
        if args.action == "upload":
            await gf.upload(session, want)
        elif args.action == "clear":
            await gf.clear(session)
        items = await gf.download(session)
        polys, other = gf.polygons_from_items(items, origin)
        for k, poly in enumerate(polys):
            kind = "inclusion" if poly.inclusion else "exclusion"
            out.print(_vertex_table(f"vehicle {v}: fence polygon {k} ({kind})", poly.vertices))
        if other:
            out.print(f"vehicle {v}: {other} other fence items (circles, return points)")
        if args.action == "clear":
            out.print(f"vehicle {v}: fence {'cleared' if not items else 'NOT cleared'}")
            return not items
        same = len(polys) == 1 and polys[0].inclusion and gf.same_polygon(polys[0].vertices, want)
        if not polys:
            out.print(f"vehicle {v}: no fence")
        out.print(f"vehicle {v}: {'matches' if same else 'differs from'} the config's fence")
        if not polys:
            return same
        # PX4 drops a polygon without home / the flying vehicle (navigator/geofence.cpp)
        where = await gf.where_vehicle_is(session, origin)
        if where.home is None:
            out.print(f"vehicle {v}: home not set yet; PX4 checks the fence against it once set")
        problems = [
            p for poly in polys if poly.inclusion for p in gf.load_problems(poly.vertices, where)
        ]
        for p in problems:
            out.print(f"vehicle {v}: [bold red]{p}[/]")
        return same and not problems

    return _run(_each_session(cfg, _vehicles(args), act))


async def _each_session(
    cfg: EvadeConfig, vehicles: list[str], fn: Callable[[str, Any], Awaitable[bool]]
) -> int:
    """Open a MAVSDK session to each vehicle in turn (sysid checked) and run ``fn``."""
    from groundstation.link import SystemSession
    from groundstation.preflight import settings_for

    ok = True
    for v in vehicles:
        async with SystemSession(settings_for(cfg, v)) as session:
            await session.check_sysid()
            ok = await fn(v, session) and ok
    return 0 if ok else 1


def cmd_mission(args: argparse.Namespace) -> int:
    """evade mission upload|show."""
    from groundstation import missions as gm
    from groundstation.fence import origin_of

    cfg = load_config(args.config)
    origin = origin_of(cfg)

    async def act(v: str, link: Any) -> bool:
        want = gm.loiter_of(cfg, v)
        if args.action == "upload":
            await link.upload_loiter(want.x, want.y, want.height, want.radius)
        items = await link.download_mission()
        t = Table(title=f"vehicle {v}: mission")
        for col in ("#", "command", "lat deg", "lon deg", "alt m", "radius m", "x m", "y m",
                    "height m"):  # fmt: skip
            t.add_column(col, justify="right")
        for r in gm.describe(items, origin):
            t.add_row(str(r.seq), r.command, f"{r.lat:.7f}", f"{r.lon:.7f}", f"{r.alt:.1f}",
                      f"{r.radius:g}", f"{r.x:.1f}", f"{r.y:.1f}", f"{r.height:.1f}")  # fmt: skip
        out.print(t)
        same = gm.matches(items, want, origin)
        out.print(
            f"vehicle {v}: {'matches' if same else 'differs from'} the configured loiter "
            f"(x {want.x:g}, y {want.y:g}, height {want.height:g}, radius {want.radius:g} m)"
        )
        return same

    return _run(_each_link(cfg, _vehicles(args), act))


# -- policy export ---------------------------------------------------------------------------------


def cmd_export(args: argparse.Namespace) -> int:
    """evade export WEIGHTS --out FILE."""
    from agent.policy_file import PolicyFileError, write_policy
    from agent.sarsa import read_weights

    src = Path(args.weights)
    meta, w = read_weights(src)
    if args.config:
        from harness.components import make_learner, weights_meta

        cfg = load_config(args.config)
        coder, learner = make_learner(cfg)
        learner.load(src, weights_meta(cfg), coder)  # ConfigMismatchError names the difference
    if "tiles" not in meta or "scenario" not in meta:
        raise CliError(f"{src}: the weights file does not describe its tile coder and MDP")
    prov = {
        "source": src.name,
        "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest(),
        "exported_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    try:
        info = write_policy(
            args.out, w, meta["tiles"], meta["scenario"], sarsa=meta.get("sarsa"), provenance=prov
        )
    except PolicyFileError as exc:
        raise CliError(f"{src}: {exc}") from None
    except OSError as exc:
        raise CliError(f"{args.out}: cannot write ({exc.strerror})") from None
    out.print(f"wrote {args.out}: sha256 {info['sha256']}", markup=False, highlight=False)
    return 0


def cmd_policy_check(args: argparse.Namespace) -> int:
    """evade policy-check FILE."""
    from agent.policy_file import ACTION_NAMES, PolicyFileError, load_policy, reference_states

    try:
        policy = load_policy(args.file)
    except PolicyFileError as exc:
        raise CliError(str(exc)) from None
    m = policy.meta
    t = m["tiles"]
    out.print(f"{args.file}: valid {m['format']} v{m['version']}", markup=False)
    out.print(f"sha256 {policy.sha256}", markup=False, highlight=False)
    out.print(
        f"tile coder: {t['n_tilings']} tilings × 8 variables, {t['n_features']} features; "
        f"weights {tuple(m['weights_shape'])}; exported {m['provenance'].get('exported_utc', '?')}",
        markup=False,
    )
    table = Table(title="decisions on the reference states")
    for col in ("#", *m["state_names"], "action", "Q best", "Q margin"):
        table.add_column(col, justify="right")
    for i, s in enumerate(reference_states(m["scenario"])):
        q = policy.q_values(s)
        a = int(q.argmax())
        margin = q[a] - max(q[k] for k in range(len(q)) if k != a)
        cells = [f"{v:.1f}" for v in s]
        table.add_row(str(i), *cells, ACTION_NAMES[a], f"{q[a]:.3f}", f"{margin:.3f}")
    out.print(table)
    return 0


# -- doctor ----------------------------------------------------------------------------------------

PACKAGES = ("mavsdk", "jsbsim", "pymavlink", "numpy", "numba")


def _tcp_free(port: int, host: str = "127.0.0.1") -> bool:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        try:
            s.bind((host, port))
        except OSError:
            return False
    return True


def _versions() -> list[tuple[str, str]]:
    from importlib import metadata

    rows = []
    for name in PACKAGES:
        try:
            rows.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            rows.append((name, "not installed"))
    return rows


def _px4_ports(vehicles: int = 2) -> list[tuple[str, int, str, bool]]:
    rows = [("GCS link (QGroundControl)", GCS_PORT, "udp", udp_free(GCS_PORT))]
    for i in range(vehicles):
        rows += [
            (f"offboard API, instance {i}", API_PORT + i, "udp", udp_free(API_PORT + i)),
            (
                f"PX4 bind onboard, instance {i}",
                API_BIND_PORT + i,
                "udp",
                udp_free(API_BIND_PORT + i),
            ),
            (f"PX4 bind GCS, instance {i}", GCS_BIND_PORT + i, "udp", udp_free(GCS_BIND_PORT + i)),
            (f"simulator (HIL), instance {i}", 4560 + i, "tcp", _tcp_free(4560 + i)),
        ]
    return rows


async def _emulator_answers(timeout: float = 20.0) -> list[tuple[str, str]]:
    """Start two emulated PX4s on free ports; each one's sysid and mode over MAVSDK."""
    from common.geodesy import GeoOrigin
    from groundstation.link import LinkSettings, SystemSession
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.runner import with_ports

    base = free_port_base()
    emu = with_ports(EmulatorConfig(vehicles=2, origin=GeoOrigin(), speed_factor=1.0), base)
    results = []
    with EmulatorProcess(emu, timeout=timeout):
        for i in range(2):
            s = LinkSettings(f"emulated {i}", f"udpin://127.0.0.1:{base + i}", i + 1,
                             connect_timeout=timeout)  # fmt: skip
            async with SystemSession(s) as session:
                sysid = await session.system.get_system_id()
                results.append(
                    (f"emulated vehicle {i} (udp {base + i})", f"answers, sysid {sysid}")
                )
    return results


def cmd_doctor(args: argparse.Namespace) -> int:
    """evade doctor."""
    ok = True
    t = Table(title="installed")
    t.add_column("package")
    t.add_column("version")
    for name, version in _versions():
        t.add_row(name, version)
        ok = ok and (version != "not installed" or name == "jsbsim")
    out.print(t)
    t = Table(title="PX4 ports on 127.0.0.1")
    for col in ("use", "port", "proto", "state"):
        t.add_column(col)
    for use, port, proto, free in _px4_ports():
        t.add_row(use, str(port), proto, "free" if free else "[yellow]in use[/]")
    out.print(t)
    devices = sorted(glob.glob("/dev/ttyACM*") + glob.glob("/dev/ttyUSB*"))
    out.print(
        "serial devices: "
        + (", ".join(devices) if devices else "none (/dev/ttyACM*, /dev/ttyUSB*)")
    )
    if not args.no_emulator:
        from groundstation.link import LinkError

        try:
            for what, state in asyncio.run(_emulator_answers()):
                out.print(f"{what}: {state}", markup=False)
        except (LinkError, RuntimeError) as exc:
            ok = False
            out.print(f"emulated vehicles: FAILED ({exc})", markup=False)
    return 0 if _doctor_px4(args) and ok else 1


def _doctor_px4(args: argparse.Namespace) -> bool:
    """PX4 SITL lines of ``evade doctor``: which build (path, rule), and with --px4-probe its
    version from AUTOPILOT_VERSION. False if a PX4 was asked for and is missing or fails."""
    import tempfile

    from harness.px4.locate import Px4NotFoundError, require_px4

    asked = bool(args.px4_dir or args.px4_probe)
    try:
        build = require_px4(args.px4_dir)
    except Px4NotFoundError as exc:
        out.print(f"px4 sitl: {exc}", markup=False, soft_wrap=True)
        return not asked
    out.print(f"px4 sitl: {build.root}", markup=False, soft_wrap=True)
    out.print(f"px4 sitl found by: {build.source}", markup=False, soft_wrap=True)
    if build.version_hint:
        out.print(
            f"px4 sitl version (from name): {build.version_hint}", markup=False, soft_wrap=True
        )
    if not args.px4_probe:
        return True
    from harness.px4.sitl import Px4Sitl, Px4SitlConfig, Px4SitlError

    with tempfile.TemporaryDirectory(prefix="evade-px4-probe-") as run_dir:
        cfg = Px4SitlConfig(
            build=build, run_dir=Path(run_dir), instances=[args.px4_instance], simulator="sih"
        )
        try:
            with Px4Sitl(cfg) as sitl:
                inst = sitl.instances[0]
        except Px4SitlError as exc:
            out.print(f"px4 probe: FAILED ({exc})", markup=False, soft_wrap=True)
            return False
    out.print(
        f"px4 probe: instance {inst.index} (SIH), sysid {inst.sysid}", markup=False, soft_wrap=True
    )
    out.print(f"px4 boot to ready: {inst.boot_s:.1f} s", markup=False, soft_wrap=True)
    out.print(f"px4 version (AUTOPILOT_VERSION): {inst.version}", markup=False, soft_wrap=True)
    out.print(f"px4 git: {inst.git_hash}", markup=False, soft_wrap=True)
    return True
