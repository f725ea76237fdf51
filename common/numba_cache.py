"""Numba's on-disk cache, keyed by the source of every package, so it is never stale.

Numba (``@njit(cache=True)``) re-validates a cached function only against its *own* file: a
kernel that inlines a function from another module keeps running the old compiled code after
that module changes (seen here: a mutated ending rule in ``agent/mdp.py`` did not reach the
cached ``harness.fastloop.run_batch``). Importing this module before numba points
``NUMBA_CACHE_DIR`` at ``~/.cache/evade/numba/<digest>``, the digest taken over the path, size
and mtime of every ``.py`` file of evade's packages, so any edit starts a fresh cache. A user's
own ``NUMBA_CACHE_DIR`` wins; the two newest digests are kept, older ones removed.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
from pathlib import Path

PACKAGES = ("common", "agent", "sim_bridge", "groundstation", "harness")
KEEP = 2


def source_digest(root: Path) -> str:
    """16 hex digits over (relative path, size, mtime ns) of the packages' ``.py`` files."""
    h = hashlib.sha256()
    for pkg in PACKAGES:
        for path in sorted((root / pkg).rglob("*.py")):
            st = path.stat()
            h.update(f"{path.relative_to(root)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()[:16]


def configure() -> None:
    """Set NUMBA_CACHE_DIR (once, before numba is imported; no-op otherwise)."""
    if "NUMBA_CACHE_DIR" in os.environ or "numba" in sys.modules:
        return
    root = Path(__file__).resolve().parent.parent
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "evade" / "numba"
    try:
        target = base / source_digest(root)
        target.mkdir(parents=True, exist_ok=True)
        os.utime(target)
        old = sorted((p for p in base.iterdir() if p.is_dir()), key=lambda p: p.stat().st_mtime)
        for stale in old[:-KEEP]:
            shutil.rmtree(stale, ignore_errors=True)
    except OSError:  # read-only home and the like: numba's own default then
        return
    os.environ["NUMBA_CACHE_DIR"] = str(target)


configure()
