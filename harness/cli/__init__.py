"""The ``evade`` command line: the entry point (:func:`main`, in :mod:`.main`) and one module per
command (:mod:`.commands`). The top layer of the harness: nothing below imports it (pyproject.toml,
the layers contract)."""

from harness.cli.main import console, main

__all__ = ["console", "main"]
