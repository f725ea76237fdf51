"""``evade policy-check FILE``: validate a policy file (``evade export``) and print its decisions
on the reference states, to compare with the companion computer's."""

from __future__ import annotations

import argparse

from rich.console import Console
from rich.table import Table

from harness.cli.commands.common import CliError, Subparsers, add_command

out = Console()


def register(sub: Subparsers) -> None:
    """Add ``policy-check``."""
    p = add_command(
        sub, "policy-check", run, help="validate a policy file, print reference decisions"
    )
    p.add_argument("file")


def run(args: argparse.Namespace) -> int:
    """evade policy-check FILE."""
    from agent.policy_file import ACTION_NAMES, PolicyFileError, load_policy, reference_states

    try:
        policy = load_policy(args.file)
    except PolicyFileError as exc:
        raise CliError(str(exc)) from None
    m = policy.meta
    t = m["tiles"]
    out.print(f"{args.file}: valid {m['format']} v{m['version']}", markup=False)
    out.print(f"sha256 {policy.sha256}", markup=False, highlight=False)
    out.print(
        f"tile coder: {t['n_tilings']} tilings × 8 variables, {t['n_features']} features; "
        f"weights {tuple(m['weights_shape'])}; exported {m['provenance'].get('exported_utc', '?')}",
        markup=False,
    )
    table = Table(title="decisions on the reference states")
    for col in ("#", *m["state_names"], "action", "Q best", "Q margin"):
        table.add_column(col, justify="right")
    for i, s in enumerate(reference_states(m["scenario"])):
        q = policy.q_values(s)
        a = int(q.argmax())
        margin = q[a] - max(q[k] for k in range(len(q)) if k != a)
        cells = [f"{v:.1f}" for v in s]
        table.add_row(str(i), *cells, ACTION_NAMES[a], f"{q[a]:.3f}", f"{margin:.3f}")
    out.print(table)
    return 0
