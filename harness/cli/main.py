"""The ``evade`` command line: the parser built from the one command registry
(:data:`harness.cli.commands.COMMANDS`), and how a command's outcome becomes an exit status.

    evade train    --config C [--seed S] [--episodes N] [--dynamics kinematic|jsbsim]
    evade fly      --config configs/emulated.yaml --start-sim --episodes 20
    evade reproduce --profile quick
    evade COMMAND --help

Every command that keeps results takes ``--store PATH`` (default ``runs/evade.sqlite``). Bad
input (a damaged store too) gives one clear line on stderr and exit status 2; Ctrl-C marks the
run interrupted and exits 130, SIGTERM (``train``, ``fly``) does the same and exits 143.
"""

from __future__ import annotations

import argparse
import sqlite3
import sys
from contextlib import nullcontext

from agent.sarsa import ConfigMismatchError
from common import gc_pauses
from common.processes import enable_crash_traces, install_cleanup
from harness.cli import commands
from harness.cli.commands.common import CliError, Terminated, sigterm_as_interrupt
from harness.cli.environment import read_environment
from harness.config import ConfigError
from harness.experiments.backends import RayNotInstalledError
from harness.report.terminal import PlainProgress, err, make_progress, out
from harness.report.terminal import configure as configure_terminal

__all__ = ["CliError", "PlainProgress", "build_parser", "err", "main", "make_progress", "out"]

EXAMPLES = """examples:
  .venv/bin/evade reproduce --profile quick        # the whole protocol, report in runs/<run-id>/
  .venv/bin/evade train --config configs/default.yaml --seed 0
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --episodes 20
  .venv/bin/evade runs                             # what the store holds
  .venv/bin/evade COMMAND --help                   # a command's options and examples"""


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    def v(dist: str) -> str:
        try:
            return version(dist)
        except PackageNotFoundError:
            return "not installed"

    return (
        f"evade {v('evade')} (Python {sys.version.split()[0]}, MAVSDK {v('mavsdk')}, "
        f"pymavlink {v('pymavlink')}, gymnasium {v('gymnasium')})"
    )


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of every subcommand, from :data:`harness.cli.commands.COMMANDS`."""
    parser = argparse.ArgumentParser(
        prog="evade",
        description=__doc__.split("\n")[0],
        epilog=EXAMPLES,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", required=True)
    for module in commands.modules():
        module.register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``evade`` console script."""
    enable_crash_traces()
    argv = sys.argv[1:] if argv is None else argv
    parser = build_parser()
    args, extra = parser.parse_known_args(argv)
    if getattr(args, "passthrough", False):  # `evade sim …`: every argument is the command's
        args.passed = argv[argv.index(args.command) + 1 :]
    elif extra:
        parser.error(f"unrecognized arguments: {' '.join(extra)}")
    install_cleanup()  # children still running at exit or on SIGTERM/SIGHUP are stopped
    env = read_environment()  # every EVADE_* the commands use, read once here
    configure_terminal(env.progress_every)
    args.store_busy_timeout = env.store_busy_timeout
    args.px4_places = env.px4
    sigterm = sigterm_as_interrupt() if getattr(args, "sigterm", False) else nullcontext()
    try:
        with sigterm:
            return args.func(args)
    except (ConfigError, ConfigMismatchError, CliError, RayNotInstalledError) as exc:
        err.print(f"evade {args.command}: error: {exc}", markup=False, highlight=False)
        return 2
    except sqlite3.DatabaseError as exc:  # a damaged store read past RunStore's own checks
        where = getattr(args, "store", None) or "the store"
        err.print(
            f"evade {args.command}: error: {where}: the store is damaged or unreadable ({exc})",
            markup=False,
            highlight=False,
        )
        return 2
    except Terminated:
        err.print(
            "terminated (SIGTERM); the run is marked interrupted, finished episodes are in "
            "the store",
            markup=False,
        )
        return 143
    except KeyboardInterrupt:
        err.print("interrupted; finished episodes are in the store", markup=False)
        return 130


def console() -> int:
    """The ``evade`` console script and ``python -m harness.cli``: :func:`main` in a process of
    its own, which may freeze its heap against full-collection pauses (common/gc_pauses.py;
    a test that calls :func:`main` in its own process does not)."""
    gc_pauses.enable()
    return main()


if __name__ == "__main__":
    sys.exit(console())
