"""``python -m harness.cli``: the ``evade`` command."""

from harness.cli.main import console

raise SystemExit(console())
