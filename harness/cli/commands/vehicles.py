"""What the commands that talk to the config's vehicles share (``preflight``, ``fence``,
``mission``): the ``--config``/``--vehicle``/``--tlog``/``--no-router`` options, one link router
per tool run between MAVSDK and the vehicles (:func:`field_links`, as ``evade fly`` has), one
link or MAVSDK session per vehicle in turn, the router's count of foreign frames for the
summary line, link errors as one line (exit 2)."""

from __future__ import annotations

import argparse
import asyncio
import contextlib
from collections.abc import Awaitable, Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from rich.console import Console

from harness.cli.commands.common import CliError
from harness.config import EvadeConfig

if TYPE_CHECKING:
    from groundstation.link_types import LinkSettings

out = Console()
STATUS_STYLE = {"PASS": "green", "WARN": "yellow", "FAIL": "bold red"}


def add_vehicle_options(p: argparse.ArgumentParser) -> None:
    """``--config C --vehicle f|e|all --tlog DIR --no-router``."""
    p.add_argument("--config", help="YAML config with a link section")
    p.add_argument("--vehicle", choices=("f", "e", "all"), default="all")
    p.add_argument(
        "--tlog",
        metavar="DIR",
        help="record DIR/f.tlog, DIR/e.tlog (in the link router)",
    )
    p.add_argument(
        "--no-router",
        action="store_true",
        help="MAVSDK's own UDP socket instead of the link router (takes any local sender; no "
        "tlog, no signing; docs/link_router.md)",
    )


def refuse_without_router(cfg: EvadeConfig, *, tlog: bool = False, faults: bool = False) -> None:
    """A one-line :class:`CliError` when a tlog, signing or faults are asked for without the
    link router (``--no-router``, ``link.router: false``): they are its features, and MAVSDK's
    own socket has none of them."""
    wanted = (
        ("--tlog", tlog or cfg.link.tlog),
        ("signing (link.signing)", cfg.link.signing is not None),
        ("--faults", faults or cfg.link.faults.active),
    )
    asked = [what for what, on in wanted if on]
    if asked:
        raise CliError(
            f"{' and '.join(asked)} without the link router: tlogs, signing and faults are "
            "applied by the link router (drop --no-router)"
        )


@contextlib.contextmanager
def field_links(
    cfg: EvadeConfig, vehicles: list[str], args: argparse.Namespace, *, any_sysid: bool = False
) -> Iterator[tuple[dict[str, LinkSettings], Any]]:
    """The link settings of ``vehicles`` for one tool run, and the link router they go
    through (None with ``--no-router`` / ``link.router: false``, which refuse a tlog and
    signing). The router (one process, :func:`groundstation.router_client.routed_settings`,
    started with :mod:`common.processes` as ``fly``'s) latches each vehicle (its configured
    sysid; ``any_sysid``: the first autopilot, for a tool that reports the sysid it finds),
    drops and counts every other sender's frames, signs with ``link.signing`` and records
    ``--tlog DIR``/<vehicle>.tlog; it is stopped on exit (its counters: ``final_stats``)."""
    from groundstation.preflight import settings_for
    from groundstation.router_client import RouterError, routed_settings

    tlog = getattr(args, "tlog", None)
    direct = getattr(args, "no_router", False) or not cfg.link.router
    if direct:
        refuse_without_router(cfg, tlog=tlog is not None)
    settings = [settings_for(cfg, v) for v in vehicles]  # link.signing is loaded here
    if direct:
        yield {s.name: s for s in settings}, None
        return
    tlog_dir = Path(tlog) if tlog else None
    with contextlib.ExitStack() as stack:
        try:
            routed, router = stack.enter_context(
                routed_settings(settings, tlog_dir=tlog_dir, any_sysid=any_sysid)
            )
        except (RouterError, OSError) as exc:  # e.g. the port is taken: one line
            raise CliError(f"the link router: {exc}") from None
        yield routed, router


def router_line(router: Any) -> str:
    """The summary's words on the router: the foreign frames it dropped, per vehicle."""
    from groundstation.router_client import foreign_dropped

    if router is None:
        return "no link router (--no-router): foreign frames not filtered"
    per = foreign_dropped(router.final_stats)
    each = ", ".join(f"{v} {n}" for v, n in per.items())
    return f"link router: {sum(per.values())} foreign frames dropped ({each})"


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
    cfg: EvadeConfig,
    settings: dict[str, LinkSettings],
    fn: Callable[[str, Any], Awaitable[bool]],
) -> int:
    """Connect to each vehicle of ``settings`` (:func:`field_links`) in turn (checked: PX4,
    fixed-wing, sysid) and run ``fn``."""
    from groundstation.fence import origin_of
    from groundstation.vehicle_link import VehicleLink

    ok = True
    for v, s in settings.items():
        link = VehicleLink(s, origin_of(cfg))
        try:
            await link.connect()
            ok = await fn(v, link) and ok
        finally:
            await link.close()
    return 0 if ok else 1


async def each_session(
    settings: dict[str, LinkSettings], fn: Callable[[str, Any], Awaitable[bool]]
) -> int:
    """Open a MAVSDK session to each vehicle of ``settings`` (:func:`field_links`) in turn
    (sysid checked) and run ``fn``."""
    from groundstation.mavsdk_system import SystemSession

    ok = True
    for v, s in settings.items():
        async with SystemSession(s) as session:
            await session.check_sysid()
            ok = await fn(v, session) and ok
    return 0 if ok else 1
