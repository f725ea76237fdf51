"""``evade preflight``: check the vehicles' setup against the config before a flight
(``groundstation/preflight.py``); ``--fix`` sets the parameters that are off. Both vehicles go
through one link router process (as ``evade fly``'s: partner latch, signing, ``--tlog DIR``);
the summary line says how many foreign frames it dropped. Exit status 0 ready, 1 a check
failed, 2 bad input or an unreachable vehicle."""

from __future__ import annotations

import argparse
import asyncio
import sys
from typing import Any

from rich.prompt import Confirm
from rich.table import Table

from harness.cli.commands.common import CliError, Subparsers, add_command
from harness.cli.commands.vehicles import (
    STATUS_STYLE,
    add_vehicle_options,
    chosen,
    field_links,
    out,
    router_line,
)
from harness.config import load_config


def register(sub: Subparsers) -> None:
    """Add ``preflight``."""
    p = add_command(sub, "preflight", run, help="check the vehicles' setup before a flight")
    add_vehicle_options(p)
    p.add_argument("--fix", action="store_true", help="set the parameters that are off")
    p.add_argument("--yes", action="store_true", help="with --fix: do not ask")


def _check_table(rows: list[Any], title: str) -> Table:
    """The check rows as a table, status coloured."""
    t = Table(title=title)
    for col in ("vehicle", "check", "status", "seen", "expected"):
        t.add_column(col)
    for r in rows:
        s = r.status.value
        t.add_row(r.vehicle, r.name, f"[{STATUS_STYLE[s]}]{s}[/]", r.seen, r.expected)
    return t


def run(args: argparse.Namespace) -> int:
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

    vehicles = chosen(args)
    # the sysid row reports what answers: the router latches the first autopilot of any sysid
    with field_links(cfg, vehicles, args, any_sysid=True) as (settings, router):
        fix = confirm if args.fix else None
        rows = asyncio.run(preflight(cfg, vehicles, confirm=fix, settings=settings))
    out.print(_check_table(rows, "preflight"))
    ok = passed(rows)
    n = {s: sum(r.status.value == s for r in rows) for s in STATUS_STYLE}
    out.print(
        f"{n['PASS']} pass, {n['WARN']} warn, {n['FAIL']} fail: {'ready' if ok else 'NOT ready'}; "
        + router_line(router),
        markup=False,
        soft_wrap=True,  # one line, whatever the terminal's width
    )
    unreachable = [r.vehicle for r in rows if r.name == "connection" and r.status.value == "FAIL"]
    if unreachable:  # exit 2 as the module docstring says: an unreachable vehicle
        names = ", ".join(unreachable)
        print(f"evade preflight: error: vehicle {names}: no autopilot answering", file=sys.stderr)
        return 2
    return 0 if ok else 1
