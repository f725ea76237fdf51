"""``evade fence upload|show|clear``: the region (and the loiters) as a PX4 inclusion geofence on
each vehicle, checked as PX4's navigator/geofence.cpp would load it, through one link router
process (as ``evade fly``'s; the last line says how many foreign frames it dropped). Exit status
0 the fence matches the config, 1 it differs, 2 bad input or an unreachable vehicle."""

from __future__ import annotations

import argparse
from typing import Any

from rich.table import Table

from harness.cli.commands.common import Subparsers, add_command
from harness.cli.commands.vehicles import (
    add_vehicle_options,
    chosen,
    each_session,
    field_links,
    out,
    router_line,
    run_async,
)
from harness.config import load_config


def register(sub: Subparsers) -> None:
    """Add ``fence``."""
    p = add_command(sub, "fence", run, help="the region as a PX4 inclusion geofence")
    p.add_argument("action", choices=("upload", "show", "clear"))
    add_vehicle_options(p)
    p.add_argument("--margin", type=_metres, default=50.0, help="m around the fence (50)")
    p.add_argument(
        "--region-only", action="store_true", help="fence the region only, not the loiters"
    )


def _metres(text: str) -> float:
    """An argparse type: metres, 0–10,000."""
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected metres, got {text!r}") from None
    if not 0.0 <= v <= 10_000.0:
        raise argparse.ArgumentTypeError(f"must be 0..10000 m, got {v:g}")
    return v


def _vertex_table(title: str, vertices: list[Any]) -> Table:
    """A fence polygon's vertices: x North, y East (m) and latitude, longitude (degrees)."""
    t = Table(title=title)
    for col in ("#", "x North m", "y East m", "lat deg", "lon deg"):
        t.add_column(col, justify="right")
    for i, p in enumerate(vertices):
        t.add_row(str(i), f"{p.x:.2f}", f"{p.y:.2f}", f"{p.lat:.7f}", f"{p.lon:.7f}")
    return t


def run(args: argparse.Namespace) -> int:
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

    with field_links(cfg, chosen(args), args) as (settings, router):
        code = run_async(each_session(settings, act))
    out.print(f"fence {args.action}: " + router_line(router), markup=False, soft_wrap=True)
    return code
