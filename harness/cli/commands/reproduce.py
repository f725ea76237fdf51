"""``evade reproduce``: the paper's protocol over seeds, a wire check and the report
(:func:`harness.experiments.reproduce.reproduce`).

    evade reproduce --profile quick|paper|period-0.2|heldout [--seeds N] [--seed FIRST]
                    [--dynamics kinematic|jsbsim] [--config C] [--store PATH] [--workers K]
                    [--speed-factor K] [--port-base P] [--backend pool|ray] [--ray-address ADDR]

Hidden budget options for tests and smoke runs: ``--episodes`` (learning episodes per seed),
``--eval-episodes`` (test episodes per policy and seed), ``--wire-episodes`` (0 skips the wire
check), ``--track-episodes`` (0 skips the trajectories).
"""

from __future__ import annotations

import argparse
import os
import shlex
import sys

from rich.console import Console

from harness.cli.commands.common import (
    CliError,
    Subparsers,
    add_command,
    add_store,
    count,
    port,
    positive,
)
from harness.cli.commands.report import print_summary
from harness.experiments.backends import add_backend_args

err = Console(stderr=True)

EXAMPLES = """examples:
  .venv/bin/evade reproduce --profile quick                   # = make run
  .venv/bin/evade reproduce --profile heldout --workers 2     # the headline, held-out seeds
  .venv/bin/evade reproduce --profile paper --workers 2       # JSBSim, the fidelity test; hours
  .venv/bin/evade reproduce --profile quick --port-base 30000 # the wire check's UDP ports"""


def register(sub: Subparsers) -> None:
    """Add ``reproduce``."""
    hide = argparse.SUPPRESS
    p = add_command(
        sub,
        "reproduce",
        run,
        examples=EXAMPLES,
        help="the paper's protocol over seeds, a wire check, a report",
    )
    p.add_argument(
        "--profile",
        choices=("quick", "paper", "period-0.2", "heldout"),
        default="quick",
        help="quick: kinematic, minutes; paper: JSBSim, hours, the fidelity test; period-0.2: "
        "quick at the 0.2 s decision period; heldout: the headline on the held-out test seeds "
        "of configs/protocol.yaml (default quick)",
    )
    p.add_argument("--config", help="YAML config (default: the embedded defaults)")
    p.add_argument("--seeds", type=positive, help="number of seeds (default: the profile's, 5)")
    p.add_argument(
        "--seed", type=count, help="first seed (default: the profile's, else the config's)"
    )
    p.add_argument(
        "--dynamics", choices=("kinematic", "jsbsim"), help="vehicle model (default: the profile's)"
    )
    add_store(p)
    p.add_argument(
        "--workers",
        type=positive,
        default=os.cpu_count() or 1,
        help="processes for the seeds (default: cores)",
    )
    add_backend_args(p)
    p.add_argument("--speed-factor", type=float, help="K of the wire check (default 25)")
    p.add_argument(
        "--port-base",
        type=port,
        metavar="P",
        help="UDP port block of the wire check's emulated PX4s (f on P, e on P + 1, GCS P + 10; "
        "common/ports.py); default: a free block",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--episodes", type=positive, help=hide)
    p.add_argument("--eval-episodes", type=positive, help=hide)
    p.add_argument("--wire-episodes", type=count, help=hide)
    p.add_argument("--track-episodes", type=count, help=hide)


def run(args: argparse.Namespace) -> int:
    """evade reproduce."""
    from harness.config import load_config, wire_scenario_problem
    from harness.experiments.reproduce import PROFILES, profile_with, reproduce

    if args.speed_factor is not None and not args.speed_factor > 0:
        raise CliError("--speed-factor must be > 0")
    cfg = load_config(args.config)
    profile = profile_with(
        PROFILES[args.profile],
        first_seed=args.seed,
        dynamics=args.dynamics,
        seeds=args.seeds,
        train_episodes=args.episodes,
        eval_episodes=args.eval_episodes,
        wire_episodes=args.wire_episodes,
        track_episodes=args.track_episodes,
        speed_factor=args.speed_factor,
    )
    why = wire_scenario_problem(cfg)
    if why is not None and (profile.wire_episodes is None or profile.wire_episodes > 0):
        raise CliError(f"{why}; the wire check cannot fly it: add --wire-episodes 0")
    command = "evade " + " ".join(shlex.quote(a) for a in sys.argv[1:]) if sys.argv[1:] else ""
    from harness.experiments.backends import RayNotInstalledError, backend_from_args
    from sim_bridge.px4emu.emulator import EmulatorStartError

    try:
        with backend_from_args(args, workers=min(args.workers, profile.seeds)) as backend:
            result = reproduce(
                cfg,
                profile,
                store_path=args.store,
                workers=args.workers,
                backend=backend,
                command=command or "evade reproduce",
                console=err,
                quiet=args.quiet,
                port_base=args.port_base,
            )
    except RayNotInstalledError:
        raise
    except EmulatorStartError as exc:  # the wire check's vehicles; other RuntimeErrors are bugs
        raise CliError(str(exc)) from None
    print_summary(result.run_id, args.store, result.report)
    wire = result.summary.get("wire") or {}
    return 0 if wire.get("status", "done") == "done" else 1
