"""What every ``evade`` command shares: its error type, SIGTERM as Ctrl-C, argument types, the
common options and the config they select.

A command module (one per command, listed in :data:`harness.cli.commands.COMMANDS`) exposes
``register(sub)``; it adds its parser with :func:`add_command` and sets ``func`` (the handler,
``args -> exit status``) and, for commands that stop cleanly on SIGTERM, ``sigterm=True``.
"""

from __future__ import annotations

import argparse
import signal
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

from common import interrupts
from harness.autopilots.locate import NOWHERE, Px4Places
from harness.config import EvadeConfig, load_config, with_overrides
from harness.runs.store import DEFAULT_STORE, RunStore

Subparsers = Any  # argparse._SubParsersAction: private in the standard library
Handler = Callable[[argparse.Namespace], int]


class CliError(Exception):
    """A user-facing error: printed as one line, exit status 2."""


class Terminated(KeyboardInterrupt):
    """SIGTERM, handled as Ctrl-C is (every ``except KeyboardInterrupt`` cleans up), exit 143."""


_SIGTERM_SEEN = threading.Event()


def on_sigterm(signum: int, frame: Any) -> None:
    """The first SIGTERM raises :class:`Terminated`; later ones are ignored while it cleans up."""
    if _SIGTERM_SEEN.is_set():
        return
    _SIGTERM_SEEN.set()
    interrupts.raise_or_defer(Terminated)  # not inside a compiled call's unboxing


@contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM raises :class:`Terminated` and SIGINT ``KeyboardInterrupt`` in the main thread
    while inside (restored after), both held while compiled code takes its arguments
    (:mod:`common.interrupts`)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _SIGTERM_SEEN.clear()
    previous = signal.signal(signal.SIGTERM, on_sigterm)
    # Ctrl-C as Python's own handler, held while compiled code takes its arguments (not where
    # SIGINT is ignored, and not over a handler someone else set)
    own_sigint = signal.getsignal(signal.SIGINT) is signal.default_int_handler
    if own_sigint:
        signal.signal(signal.SIGINT, interrupts.on_sigint)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
        if own_sigint:
            signal.signal(signal.SIGINT, signal.default_int_handler)


def add_command(
    sub: Subparsers,
    name: str,
    handler: Handler,
    *,
    help: str,
    examples: str | None = None,
    **kwargs: Any,
) -> argparse.ArgumentParser:
    """Add the subcommand ``name`` run by ``handler``; ``examples`` ends its ``--help``."""
    p: argparse.ArgumentParser = sub.add_parser(
        name,
        help=help,
        epilog=examples,
        formatter_class=argparse.RawDescriptionHelpFormatter,
        **kwargs,
    )
    p.set_defaults(func=handler)
    return p


def _at_least(text: str, least: int) -> int:
    """``text`` as a whole number ≥ ``least``, else an :class:`argparse.ArgumentTypeError`."""
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if v < least:
        raise argparse.ArgumentTypeError(f"must be ≥ {least}, got {v}")
    return v


def positive(text: str) -> int:
    """An argparse type: a whole number ≥ 1."""
    return _at_least(text, 1)


def count(text: str) -> int:
    """An argparse type: a whole number ≥ 0 (seeds, counts that may be zero)."""
    return _at_least(text, 0)


def port(text: str) -> int:
    """An argparse type: a UDP port base 1024–65000 (the block above it must fit, 62 ports)."""
    v = count(text)
    if not 1024 <= v <= 65_000:
        raise argparse.ArgumentTypeError(f"must be 1024..65000, got {v}")
    return v


def add_store(p: argparse.ArgumentParser) -> None:
    """``--store PATH`` (default ``runs/evade.sqlite``)."""
    p.add_argument("--store", default=str(DEFAULT_STORE), help="SQLite run store")


def add_run_options(p: argparse.ArgumentParser) -> None:
    """``--config --seed --episodes --dynamics --store`` of the in-process commands."""
    p.add_argument("--config", help="YAML config (default: the embedded defaults)")
    p.add_argument("--seed", type=count, help="seed (default: the config's)")
    p.add_argument("--episodes", type=positive, help="episodes (default: the config's)")
    p.add_argument("--dynamics", choices=("kinematic", "jsbsim"), help="vehicle model")
    add_store(p)


def config_from_args(args: argparse.Namespace) -> EvadeConfig:
    """The config of ``--config`` with ``--dynamics`` and ``--seed`` applied."""
    cfg = load_config(args.config)
    over: dict[str, Any] = {}
    if getattr(args, "dynamics", None):
        over["dynamics.model"] = args.dynamics
    if getattr(args, "seed", None) is not None:
        over["seed"] = args.seed
    return with_overrides(cfg, over) if over else cfg


def load_learner(cfg: EvadeConfig, weights: str) -> Any:
    """The learner (:class:`agent.learner.Learner`) of ``cfg`` with the weights of ``weights``
    (checked against the config: a mismatch raises :class:`agent.sarsa.ConfigMismatchError`,
    exit 2)."""
    from harness.inprocess.components import make_learner, weights_meta

    learner = make_learner(cfg)
    learner.load(weights, weights_meta(cfg))
    return learner


POLICY_HELP = (
    "a built-in (random, fixed-rule, to-goal, learned) or a user policy: PATH.py:NAME, "
    "package.module:NAME, POLICY.npz (evade export), sb3:MODEL.zip (docs/policies.md)"
)
"""What ``--policy`` takes, for every command's help."""


def user_policy_arg(text: str, cfg: EvadeConfig, **kwargs: Any) -> Any:
    """The user policy ``--policy text`` names, loaded (:func:`harness.inprocess.user_policy.
    load_user_policy` with ``kwargs``); anything wrong with it is a :class:`CliError` (exit 2)."""
    from harness.inprocess.user_policy import PolicySpecError, load_user_policy

    try:
        return load_user_policy(text, cfg, **kwargs)
    except PolicySpecError as exc:
        msg = str(exc)
        msg = msg[len(text) + 2 :] if msg.startswith(f"{text}: ") else msg
        raise CliError(f"--policy {text}: {msg}") from None


def fault_line(command: str, episode: int, message: str, after: str = "") -> str:
    """The one line a user policy's fault gets: ``evade CMD: episode K: MESSAGE; aborted, not
    counted`` (``after`` appended)."""
    return f"evade {command}: episode {episode}: {message}; aborted, not counted{after}"


def px4_places(args: argparse.Namespace) -> Px4Places:
    """The ``EVADE_PX4_*`` settings the CLI read once (:mod:`harness.cli.environment`); none when
    a command was called without going through :func:`harness.cli.main.main`."""
    places = getattr(args, "px4_places", None)
    return places if isinstance(places, Px4Places) else NOWHERE


def open_store(args: argparse.Namespace) -> RunStore:
    """The run store of ``--store``, waiting for another writer's lock as long as
    ``EVADE_STORE_BUSY_TIMEOUT`` says (read once by the CLI: :mod:`harness.cli.environment`)."""
    return RunStore(args.store, busy_timeout=getattr(args, "store_busy_timeout", None))
