"""The ``evade`` subcommands: one module per command, each exposing ``register(sub)``.

:data:`COMMANDS` is the one registry: :func:`harness.cli.main.build_parser` calls ``register`` of
every module listed, in this order (the order of ``evade --help``). A new command is a module
here with ``register(sub)`` (see :mod:`harness.cli.commands.common`) and a line in the table.
"""

from __future__ import annotations

import importlib
from types import ModuleType

COMMANDS: tuple[str, ...] = (
    # in-process learning and tests
    "train",
    "evaluate",
    "compare",
    # through the wire
    "fly",
    "runs",
    "sim",
    # field preparation
    "preflight",
    "fence",
    "mission",
    "export",
    "policy_check",
    "doctor",
    # the paper's protocol and its studies
    "reproduce",
    "report",
    "sweep",
    "fidelity",
    "ladder",
    "ablate",
    "scenarios",
    # other RL libraries on the Gymnasium env
    "sb3",
)
"""Module names under ``harness.cli.commands`` (``policy_check`` registers ``policy-check``)."""


def modules() -> list[ModuleType]:
    """The command modules of :data:`COMMANDS`, imported, in order."""
    return [importlib.import_module(f"harness.cli.commands.{name}") for name in COMMANDS]
