"""``evade doctor``: installed versions, the ports a run needs, serial devices, a test flight of
the emulator's handshake (MAVSDK through one link router process, as ``evade fly``'s: the line
says how many foreign frames it dropped), every PX4 SITL build found (with its version) and
which one would be used (``--px4-dir``, ``--px4-version``: :mod:`harness.autopilots.locate`).

Ports are read from the kernel's socket tables (``/proc/net/udp``, ``/proc/net/tcp`` and their
IPv6 twins), so a port some process holds — a running PX4, emulator or ground station — is
reported in use without doctor binding it; only where those tables are missing (not Linux)
does doctor fall back to a bind probe. Without ``--config`` it checks PX4 SITL's default ports
(``common/ports.py``); with ``--config C`` it checks the ports of the config's ``link``
section: for ``udpin://H:P`` (the ground station's end) a port in use is reported with no
bind, a free one is listened on for up to ``--listen`` s for the vehicle's HEARTBEAT (its
sysid checked against the config), as the ground station would; ``udpout``/``tcpout`` to this
machine are checked for a listener; serial devices for existence.

Exit status 0 when everything needed is there, 1 otherwise; 2 for an unknown ``--px4-version``.
"""

from __future__ import annotations

import argparse
import asyncio
import glob
import os
import socket
import time
from pathlib import Path

from rich.console import Console
from rich.table import Table

from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, GCS_PORT, SIM_PORT, free_port_base
from harness.cli.commands.common import CliError, Subparsers, add_command, port, px4_places
from harness.config import EvadeConfig, load_config

out = Console()
PACKAGES = ("mavsdk", "jsbsim", "pymavlink", "numpy", "numba")
LOOPBACK = ("127.0.0.1", "localhost", "0.0.0.0", "::1")

EXAMPLES = """examples:
  .venv/bin/evade doctor
  .venv/bin/evade doctor --config configs/px4_sitl.yaml --no-emulator
  .venv/bin/evade doctor --px4-probe --px4-instance 7
  .venv/bin/evade doctor --px4-version 1.17 --no-emulator"""


def register(sub: Subparsers) -> None:
    """Add ``doctor``."""
    p = add_command(
        sub,
        "doctor",
        run,
        examples=EXAMPLES,
        help="installed versions, free ports, serial devices, emulator",
    )
    p.add_argument(
        "--config",
        help="check the ports and devices of this config's link section (default: PX4 SITL's "
        "default ports)",
    )
    p.add_argument(
        "--listen",
        type=float,
        default=2.0,
        metavar="S",
        help="--config: wall s to listen on a free udpin port for a vehicle's HEARTBEAT (2)",
    )
    p.add_argument("--no-emulator", action="store_true", help="skip starting emulated PX4s")
    p.add_argument(
        "--port-base",
        type=port,
        metavar="P",
        help="port block of the emulator check (default: a free one, common.ports)",
    )
    p.add_argument("--px4-dir", default=None, help="PX4 SITL build (bin/px4 + etc/) to use")
    p.add_argument(
        "--px4-version",
        default=None,
        metavar="V",
        help="PX4 SITL release line to pick: 1.16 or 1.17 (default: EVADE_PX4_VERSION, else "
        "EVADE_PX4_DIR, else 1.16; harness/autopilots/locate.py)",
    )
    p.add_argument(
        "--px4-probe", action="store_true", help="boot one PX4 SITL (SIH), print its version"
    )
    p.add_argument("--px4-instance", type=int, default=0, help="PX4 instance for --px4-probe")


# -- ports, read from the kernel ---------------------------------------------------------------


def bound_ports(proto: str) -> set[int] | None:
    """Local ports with a socket bound (UDP) or listening (TCP) on this machine, any address;
    None where ``/proc/net`` is not there."""
    ports: set[int] = set()
    found = False
    for name in (proto, proto + "6"):
        try:
            lines = Path("/proc/net", name).read_text().splitlines()[1:]
        except OSError:
            continue
        found = True
        for line in lines:
            cols = line.split()
            if len(cols) < 4:
                continue
            if proto == "tcp" and cols[3] != "0A":  # TCP_LISTEN
                continue
            ports.add(int(cols[1].rsplit(":", 1)[1], 16))
    return ports if found else None


def _bind_free(port_: int, proto: str, host: str = "127.0.0.1") -> bool:
    kind = socket.SOCK_DGRAM if proto == "udp" else socket.SOCK_STREAM
    with socket.socket(socket.AF_INET, kind) as s:
        try:
            s.bind((host, port_))
        except OSError:
            return False
    return True


def port_free(port_: int, proto: str, tables: dict[str, set[int] | None]) -> bool:
    """Whether nothing holds ``port_`` (``proto`` "udp" or "tcp"): from the socket tables, or
    by a bind probe where there are none."""
    bound = tables.get(proto)
    return port_ not in bound if bound is not None else _bind_free(port_, proto)


def _tables() -> dict[str, set[int] | None]:
    return {"udp": bound_ports("udp"), "tcp": bound_ports("tcp")}


def _px4_ports(vehicles: int = 2) -> list[tuple[str, int, str, bool]]:
    """PX4 SITL's default ports (px4-rc.mavlink, px4-rc.simulator): (use, port, proto, free)."""
    t = _tables()
    rows = [("GCS link (QGroundControl)", GCS_PORT, "udp", port_free(GCS_PORT, "udp", t))]
    for i in range(vehicles):
        rows += [
            (f"offboard API, instance {i}", API_PORT + i, "udp", port_free(API_PORT + i, "udp", t)),
            (
                f"PX4 bind onboard, instance {i}",
                API_BIND_PORT + i,
                "udp",
                port_free(API_BIND_PORT + i, "udp", t),
            ),
            (
                f"PX4 bind GCS, instance {i}",
                GCS_BIND_PORT + i,
                "udp",
                port_free(GCS_BIND_PORT + i, "udp", t),
            ),
            (
                f"simulator (HIL), instance {i}",
                SIM_PORT + i,
                "tcp",
                port_free(SIM_PORT + i, "tcp", t),
            ),
        ]
    return rows


def heartbeat_sysid(datagram: bytes) -> int | None:
    """The sender's sysid if ``datagram`` holds a MAVLink v1 or v2 HEARTBEAT (msgid 0), else
    None (header layout: mavlink.io, "Packet Serialization")."""
    i = 0
    while i < len(datagram):
        magic = datagram[i]
        if magic == 0xFD and i + 10 <= len(datagram):  # v2: len incompat compat seq sys comp id
            length, incompat = datagram[i + 1], datagram[i + 2]
            sysid = datagram[i + 5]
            msgid = int.from_bytes(datagram[i + 7 : i + 10], "little")
            if msgid == 0:
                return sysid
            i += 10 + length + 2 + (13 if incompat & 0x01 else 0)
        elif magic == 0xFE and i + 6 <= len(datagram):  # v1: len seq sys comp id
            length, sysid, msgid = datagram[i + 1], datagram[i + 3], datagram[i + 5]
            if msgid == 0:
                return sysid
            i += 6 + length + 2
        else:
            return None
    return None


def listen_heartbeat(host: str, port_: int, seconds: float) -> tuple[str, int | None]:
    """Bind ``host:port_`` (UDP) and wait up to ``seconds`` for a HEARTBEAT: (state, sysid)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind((host, port_))
        except OSError as exc:
            return f"cannot bind ({exc.strerror})", None
        deadline = time.monotonic() + seconds
        seen = False
        while (left := deadline - time.monotonic()) > 0:
            s.settimeout(left)
            try:
                data, _ = s.recvfrom(2048)
            except TimeoutError:
                break
            seen = True
            sysid = heartbeat_sysid(data)
            if sysid is not None:
                return "vehicle sending", sysid
    quiet = f"free, no vehicle sending ({seconds:g} s)"
    return ("datagrams, no HEARTBEAT" if seen else quiet), None


def _parse_url(url: str) -> tuple[str, str, str]:
    """``udpin://H:P`` → ("udpin", "H", "P"); ``serial:///dev/x:57600`` → ("serial", "/dev/x",
    "57600") (the forms harness/config.py accepts)."""
    scheme, _, rest = url.partition("://")
    where, _, tail = rest.partition(":") if scheme == "serial" else rest.rpartition(":")
    return scheme, where, tail


def config_rows(cfg: EvadeConfig, listen_s: float) -> list[tuple[str, str, str, bool]]:
    """(vehicle, url, state, ok) for each vehicle of the config's link section."""
    tables = _tables()
    rows = []
    for name in ("f", "e"):
        v = getattr(cfg.link, name)
        scheme, host, tail = _parse_url(v.url)
        if scheme == "serial":
            there = os.path.exists(host)
            rows.append((name, v.url, "device present" if there else "no such device", there))
            continue
        p = int(tail)
        proto = "udp" if scheme.startswith("udp") else "tcp"
        if scheme in ("udpin", "tcpin"):  # the ground station's end
            if not port_free(p, proto, tables):
                rows.append(
                    (
                        name,
                        v.url,
                        "in use (a ground station or vehicle holds it; not bound by doctor)",
                        False,
                    )
                )
            elif proto == "udp" and listen_s > 0:
                state, sysid = listen_heartbeat(
                    host if host != "localhost" else "127.0.0.1", p, listen_s
                )
                ok = sysid is None or sysid == v.sysid
                if sysid is not None:
                    state += f", sysid {sysid}" + ("" if ok else f" (config: {v.sysid})")
                rows.append((name, v.url, state, ok))
            else:
                rows.append((name, v.url, "free", True))
        elif host in LOOPBACK:  # udpout/tcpout to this machine: is a vehicle listening?
            listening = not port_free(p, proto, tables)
            rows.append(
                (
                    name,
                    v.url,
                    "a vehicle holds the port"
                    if listening
                    else "nothing listening on this machine",
                    listening,
                )
            )
        else:
            rows.append((name, v.url, "remote (not probed)", True))
    return rows


# -- versions, emulator, PX4 SITL --------------------------------------------------------------


def _versions() -> list[tuple[str, str]]:
    from importlib import metadata

    rows = []
    for name in PACKAGES:
        try:
            rows.append((name, metadata.version(name)))
        except metadata.PackageNotFoundError:
            rows.append((name, "not installed"))
    return rows


async def _emulator_answers(base: int, timeout: float = 20.0) -> list[tuple[str, str]]:
    """Start two emulated PX4s on the port block at ``base``; each one's sysid over MAVSDK,
    through one link router (the foreign frames it dropped on that link, too)."""
    from common.geodesy import GeoOrigin
    from groundstation.link_types import LinkSettings
    from groundstation.mavsdk_system import SystemSession
    from groundstation.router_client import foreign_dropped, routed_settings
    from sim_bridge.px4emu import EmulatorConfig, EmulatorProcess
    from sim_bridge.px4emu.emulator import with_ports

    emu = with_ports(EmulatorConfig(vehicles=2, origin=GeoOrigin(), speed_factor=1.0), base)
    links = [
        LinkSettings(f"emulated {i}", f"udpin://127.0.0.1:{p}", i + 1, connect_timeout=timeout)
        for i, p in enumerate((base, base + 1))
    ]
    sysids = []
    with EmulatorProcess(emu, timeout=timeout), routed_settings(links) as (through, router):
        for s in links:
            async with SystemSession(through[s.name]) as session:
                sysids.append(await session.system.get_system_id())
    dropped = foreign_dropped(router.final_stats)
    return [
        (
            f"emulated vehicle {i} (udp {base + i})",
            f"answers, sysid {sysid} (through the link router; "
            f"{dropped.get(s.name, 0)} foreign frames dropped)",
        )
        for i, (s, sysid) in enumerate(zip(links, sysids, strict=True))
    ]


def run(args: argparse.Namespace) -> int:
    """evade doctor."""
    from harness.autopilots.locate import Px4VersionError, asked_version

    try:  # an unknown --px4-version (or EVADE_PX4_VERSION): one line, exit 2, before any check
        asked_version(args.px4_version, px4_places(args))
    except Px4VersionError as exc:
        raise CliError(str(exc)) from None
    ok = True
    t = Table(title="installed")
    t.add_column("package")
    t.add_column("version")
    for name, version in _versions():
        t.add_row(name, version)
        ok = ok and (version != "not installed" or name == "jsbsim")
    out.print(t)
    if args.config:
        cfg = load_config(args.config)
        t = Table(title=f"link ports and devices of {args.config}")
        for col in ("vehicle", "url", "state"):
            t.add_column(col)
        for vehicle, url, state, good in config_rows(cfg, max(args.listen, 0.0)):
            t.add_row(vehicle, url, state if good else f"[yellow]{state}[/]")
            ok = ok and good
        out.print(t)
    else:
        t = Table(title="PX4 ports on 127.0.0.1")
        for col in ("use", "port", "proto", "state"):
            t.add_column(col)
        for use, port_, proto, free in _px4_ports():
            t.add_row(use, str(port_), proto, "free" if free else "[yellow]in use[/]")
        out.print(t)
    out.print(
        "MAVLink signing: the emulated PX4 (--start-sim signs with a per-run key); PX4 v1.16 "
        "and v1.17 have none (first in v1.18): against them the link router latches the "
        "partner only (docs/link_router.md)",
        markup=False,
    )
    devices = sorted(glob.glob("/dev/ttyACM*") + glob.glob("/dev/ttyUSB*"))
    out.print(
        "serial devices: "
        + (", ".join(devices) if devices else "none (/dev/ttyACM*, /dev/ttyUSB*)")
    )
    if not args.no_emulator:
        from groundstation.link_types import LinkError

        try:
            base = args.port_base if args.port_base is not None else free_port_base()
            for what, state in asyncio.run(_emulator_answers(base)):
                out.print(f"{what}: {state}", markup=False)
        except (LinkError, RuntimeError) as exc:
            ok = False
            out.print(f"emulated vehicles: FAILED ({exc})", markup=False)
    return 0 if _doctor_px4(args) and ok else 1


def _doctor_px4(args: argparse.Namespace) -> bool:
    """PX4 SITL lines of ``evade doctor``: every build found with its version, the one picked
    (path, rule), and with --px4-probe its version from AUTOPILOT_VERSION. False if a PX4 was
    asked for and is missing or fails; an unknown --px4-version is a CliError (exit 2)."""
    import tempfile

    from harness.autopilots.locate import Px4NotFoundError, find_builds, require_px4

    build, picked_error = None, ""
    try:
        build = require_px4(args.px4_dir, version=args.px4_version, places=px4_places(args))
    except Px4NotFoundError as exc:  # an unknown version was refused in run()
        picked_error = str(exc)
    builds, problems = find_builds(args.px4_dir, places=px4_places(args))
    out.print(f"px4 sitl builds found: {len(builds)}", markup=False, soft_wrap=True)
    for b in builds:
        mark = " (picked)" if build is not None and b.root == build.root else ""
        out.print(
            f"px4 sitl build {b.version_hint or 'unknown version'}: {b.root} ({b.source}){mark}",
            markup=False,
            soft_wrap=True,
        )
    for why in problems:
        out.print(f"px4 sitl build: none at {why}", markup=False, soft_wrap=True)
    asked = bool(args.px4_dir or args.px4_probe or args.px4_version)
    if build is None:
        out.print(f"px4 sitl: {picked_error}", markup=False, soft_wrap=True)
        return not asked
    out.print(f"px4 sitl: {build.root}", markup=False, soft_wrap=True)
    out.print(f"px4 sitl found by: {build.source}", markup=False, soft_wrap=True)
    if build.version_hint:
        out.print(
            f"px4 sitl version (from name): {build.version_hint}", markup=False, soft_wrap=True
        )
    if not args.px4_probe:
        return True
    from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig, Px4SitlError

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
