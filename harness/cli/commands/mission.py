"""``evade mission upload|show``: each vehicle's loiter mission (the config's loiter point,
height and radius), through one link router process (as ``evade fly``'s: partner latch,
signing, ``--tlog DIR``); the last line says how many foreign frames it dropped. Exit status 0
the mission matches the config, 1 it differs, 2 bad input or an unreachable vehicle."""

from __future__ import annotations

import argparse
from typing import Any

from rich.table import Table

from harness.cli.commands.common import Subparsers, add_command
from harness.cli.commands.vehicles import (
    add_vehicle_options,
    chosen,
    each_link,
    field_links,
    out,
    router_line,
    run_async,
)
from harness.config import load_config


def register(sub: Subparsers) -> None:
    """Add ``mission``."""
    p = add_command(sub, "mission", run, help="the loiter missions of both vehicles")
    p.add_argument("action", choices=("upload", "show"))
    add_vehicle_options(p)


def run(args: argparse.Namespace) -> int:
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
        for col in (
            "#",
            "command",
            "lat deg",
            "lon deg",
            "alt m",
            "radius m",
            "x m",
            "y m",
            "height m",
        ):
            t.add_column(col, justify="right")
        for r in gm.describe(items, origin):
            t.add_row(
                str(r.seq),
                r.command,
                f"{r.lat:.7f}",
                f"{r.lon:.7f}",
                f"{r.alt:.1f}",
                f"{r.radius:g}",
                f"{r.x:.1f}",
                f"{r.y:.1f}",
                f"{r.height:.1f}",
            )
        out.print(t)
        same = gm.matches(items, want, origin)
        out.print(
            f"vehicle {v}: {'matches' if same else 'differs from'} the configured loiter "
            f"(x {want.x:g}, y {want.y:g}, height {want.height:g}, radius {want.radius:g} m)"
        )
        return same

    with field_links(cfg, chosen(args), args) as (settings, router):
        code = run_async(each_link(cfg, settings, act))
    out.print(f"mission {args.action}: " + router_line(router), markup=False, soft_wrap=True)
    return code
