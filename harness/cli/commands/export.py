"""``evade export WEIGHTS --out FILE``: a learned policy as one file for a companion computer
(``agent/policy_file.py``), with its provenance; ``--config`` checks the weights against a
config first."""

from __future__ import annotations

import argparse
import hashlib
from datetime import UTC, datetime
from pathlib import Path

from rich.console import Console

from harness.cli.commands.common import CliError, Subparsers, add_command
from harness.config import load_config

out = Console()


def register(sub: Subparsers) -> None:
    """Add ``export``."""
    p = add_command(
        sub, "export", run, help="a learned policy as one file for a companion computer"
    )
    p.add_argument("weights", help="weights file (.npz) from evade train / fly --train")
    p.add_argument("--out", required=True, help="policy file to write (.npz)")
    p.add_argument("--config", help="check the weights against this config first")


def run(args: argparse.Namespace) -> int:
    """evade export WEIGHTS --out FILE."""
    from agent.policy_file import PolicyFileError, write_policy
    from agent.sarsa import read_weights

    src = Path(args.weights)
    meta, w = read_weights(src)
    if args.config:
        from harness.inprocess.components import make_learner, weights_meta

        cfg = load_config(args.config)
        learner = make_learner(cfg)
        learner.load(src, weights_meta(cfg))  # ConfigMismatchError names the difference
    if "tiles" not in meta or "scenario" not in meta:
        raise CliError(f"{src}: the weights file does not describe its tile coder and MDP")
    prov = {
        "source": src.name,
        "source_sha256": hashlib.sha256(src.read_bytes()).hexdigest(),
        "exported_utc": datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
    }
    try:
        info = write_policy(
            args.out, w, meta["tiles"], meta["scenario"], sarsa=meta.get("sarsa"), provenance=prov
        )
    except PolicyFileError as exc:
        raise CliError(f"{src}: {exc}") from None
    except OSError as exc:
        raise CliError(f"{args.out}: cannot write ({exc.strerror})") from None
    out.print(f"wrote {args.out}: sha256 {info['sha256']}", markup=False, highlight=False)
    return 0
