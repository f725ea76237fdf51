"""Numba's on-disk cache, keyed by the source of every package, so it is never stale.

Numba (``@njit(cache=True)``) re-validates a cached function only against its *own* file: a
kernel that inlines a function from another module keeps running the old compiled code after
that module changes (seen here: a mutated ending rule in ``agent/mdp.py`` did not reach the
cached ``harness.inprocess.fastloop.run_batch``). Importing this module before numba points
``NUMBA_CACHE_DIR`` at ``~/.cache/evade/numba/<digest>``, the digest taken over the path, size
and mtime of every ``.py`` file of evade's packages, so any edit starts a fresh cache. A user's
own ``NUMBA_CACHE_DIR`` wins. Each checkout has its own folder (several clones or worktrees on
one machine never share or prune each other's caches); within it, digests unused for
:data:`PRUNE_AFTER_S` are removed (never one a running process may still write to).
"""

from __future__ import annotations

import hashlib
import os
import shutil
import sys
import time
from pathlib import Path

PACKAGES = ("common", "agent", "sim_bridge", "groundstation", "harness")
PRUNE_AFTER_S = 7 * 24 * 3600.0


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
    cache = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    checkout = hashlib.sha256(str(root).encode()).hexdigest()[:12]
    base = cache / "evade" / "numba" / checkout
    try:
        target = base / source_digest(root)
        target.mkdir(parents=True, exist_ok=True)
        os.utime(target)
        now = time.time()
        for old in base.iterdir():
            if old != target and old.is_dir() and now - old.stat().st_mtime > PRUNE_AFTER_S:
                shutil.rmtree(old, ignore_errors=True)
    except OSError:  # read-only home and the like: numba's own default then
        return
    os.environ["NUMBA_CACHE_DIR"] = str(target)


configure()
