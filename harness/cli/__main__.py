"""``python -m harness.cli``: the ``evade`` command."""

from harness.cli.main import main

raise SystemExit(main())
