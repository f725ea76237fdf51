"""``evade sim``: emulated PX4 vehicles, the same as ``python -m sim_bridge`` (every flag after
``sim`` is sim_bridge's; ``evade sim --help`` shows them)."""

from __future__ import annotations

import argparse

from harness.cli.commands.common import Subparsers, add_command


def register(sub: Subparsers) -> None:
    """Add ``sim``: its arguments are passed through to :func:`sim_bridge.__main__.main`."""
    p = add_command(
        sub, "sim", run, help="run emulated PX4 vehicles (python -m sim_bridge)", add_help=False
    )
    p.set_defaults(passthrough=True)


def run(args: argparse.Namespace) -> int:
    """evade sim: ``args.passed`` are sim_bridge's own arguments."""
    from sim_bridge.__main__ import main as sim_main

    return sim_main(args.passed)
