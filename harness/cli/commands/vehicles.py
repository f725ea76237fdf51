"""What the commands that talk to the config's vehicles share (``preflight``, ``fence``,
``mission``): the ``--config``/``--vehicle`` options, one link or MAVSDK session per vehicle in
turn, link errors as one line (exit 2)."""

from __future__ import annotations

import argparse
import asyncio
from collections.abc import Awaitable, Callable
from typing import Any

from rich.console import Console

from harness.cli.commands.common import CliError
from harness.config import EvadeConfig

out = Console()
STATUS_STYLE = {"PASS": "green", "WARN": "yellow", "FAIL": "bold red"}


def add_vehicle_options(p: argparse.ArgumentParser) -> None:
    """``--config C --vehicle f|e|all``."""
    p.add_argument("--config", help="YAML config with a link section")
    p.add_argument("--vehicle", choices=("f", "e", "all"), default="all")


def chosen(args: argparse.Namespace) -> list[str]:
    """The vehicles ``--vehicle`` names: ``["f", "e"]`` for ``all``."""
    return ["f", "e"] if args.vehicle == "all" else [args.vehicle]


def run_async(coro: Awaitable[int]) -> int:
    """Run ``coro``; a link error (also from inside a TaskGroup) is one line, exit 2."""
    from groundstation.link_types import LinkError

    try:
        return asyncio.run(coro)  # type: ignore[arg-type]
    except LinkError as exc:
        raise CliError(str(exc)) from None
    except ExceptionGroup as group:  # from a TaskGroup: report the first link error
        link = [e for e in group.exceptions if isinstance(e, LinkError)]
        if link:
            raise CliError(str(link[0])) from None
        raise


async def each_link(
    cfg: EvadeConfig, vehicles: list[str], fn: Callable[[str, Any], Awaitable[bool]]
) -> int:
    """Connect to each vehicle in turn (checked: PX4, fixed-wing, sysid) and run ``fn``."""
    from groundstation.fence import origin_of
    from groundstation.preflight import settings_for
    from groundstation.vehicle_link import VehicleLink

    ok = True
    for v in vehicles:
        link = VehicleLink(settings_for(cfg, v), origin_of(cfg))
        try:
            await link.connect()
            ok = await fn(v, link) and ok
        finally:
            await link.close()
    return 0 if ok else 1


async def each_session(
    cfg: EvadeConfig, vehicles: list[str], fn: Callable[[str, Any], Awaitable[bool]]
) -> int:
    """Open a MAVSDK session to each vehicle in turn (sysid checked) and run ``fn``."""
    from groundstation.mavsdk_system import SystemSession
    from groundstation.preflight import settings_for

    ok = True
    for v in vehicles:
        async with SystemSession(settings_for(cfg, v)) as session:
            await session.check_sysid()
            ok = await fn(v, session) and ok
    return 0 if ok else 1
