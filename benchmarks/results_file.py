"""A benchmark's results as the docs read them: one JSON object with the command that made it,
the UTC date and the rows (``docs/results/*.json``)."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any


def write_results(path: Path, command: str, rows: list[dict[str, Any]]) -> None:
    """Write ``{"command", "date", "rows"}`` to ``path`` (strict JSON: no NaN) and say so on
    stderr."""
    data = {"command": command, "date": time.strftime("%Y-%m-%d", time.gmtime()), "rows": rows}
    path.write_text(json.dumps(data, indent=1, allow_nan=False) + "\n")
    print(f"wrote {path}", file=sys.stderr)
