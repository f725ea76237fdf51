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

Numba's cache is not safe for processes that compile one function at once (numba issues
#4807 and #10128, both open): a save reads the index, picks the first free data file number
and writes the index, then the data, so two processes saving two signatures of one function
both take ``….1.nbc``; the index then names one signature and the data file holds the other's
machine code, which the next process loads and runs (a segmentation fault, or wrong results).
The test suite's workers and their children compile the same kernels at once on a cold cache.
So every cache file's save and load hold an ``flock`` on ``<index>.lock`` (exclusive to save,
shared to load): the index and its data are read and written as one. Installed when
``numba.core.caching`` is imported (not before: a process that never compiles, the link
router, never imports numba).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib.abc
import importlib.machinery
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from types import ModuleType
from typing import Any

try:
    import fcntl
except ImportError:  # not POSIX: numba's cache as it is
    fcntl = None  # type: ignore[assignment]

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


@contextmanager
def cache_file_lock(index_path: str, exclusive: bool) -> Iterator[None]:
    """Hold an ``flock`` on ``index_path + ".lock"`` (exclusive or shared) while inside; no lock
    where the file cannot be opened (a read-only cache), the file system has no ``flock`` or
    ``fcntl`` is missing."""
    fd = -1
    if fcntl is not None:
        try:
            fd = os.open(index_path + ".lock", os.O_RDWR | os.O_CREAT, 0o644)
        except OSError:
            fd = -1
    try:
        if fd >= 0:
            # a file system without flock (ENOLCK on some NFS): unlocked, as numba's own
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_EX if exclusive else fcntl.LOCK_SH)
        yield
    finally:
        if fd >= 0:
            os.close(fd)  # releases the lock


def lock_cache_files(caching: ModuleType) -> bool:
    """Make ``caching.IndexDataCacheFile``'s save, flush and load hold :func:`cache_file_lock`
    (see the module's docstring). False, and nothing changed, where numba's class is not the
    one this was written against (numba 0.60–0.69). Idempotent."""
    cls = getattr(caching, "IndexDataCacheFile", None)
    if cls is None or not all(callable(getattr(cls, m, None)) for m in ("save", "load", "flush")):
        return False
    if getattr(cls, "_evade_locked", False):
        return True

    def locked(method: Callable[..., Any], exclusive: bool) -> Callable[..., Any]:
        def call(self: Any, *args: Any) -> Any:
            with cache_file_lock(self._index_path, exclusive):
                return method(self, *args)

        call.__doc__ = method.__doc__
        return call

    cls.save = locked(cls.save, True)
    cls.flush = locked(cls.flush, True)
    cls.load = locked(cls.load, False)
    cls._evade_locked = True
    return True


class _LockOnImport(importlib.abc.MetaPathFinder):
    """Finds ``numba.core.caching`` as the path finder does and locks its cache files once the
    module has run (:func:`lock_cache_files`); every other import passes by."""

    NAME = "numba.core.caching"

    def find_spec(
        self, name: str, path: Sequence[str] | None, target: ModuleType | None = None
    ) -> importlib.machinery.ModuleSpec | None:
        if name != self.NAME:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        loader = spec.loader if spec is not None else None
        run = getattr(loader, "exec_module", None)
        if spec is None or run is None:
            return spec

        def exec_module(module: ModuleType) -> None:
            run(module)
            lock_cache_files(module)

        loader.exec_module = exec_module  # type: ignore[method-assign,union-attr]  # this spec's own loader
        return spec


def install_cache_locks() -> None:
    """Lock numba's cache files now if numba's cache module is loaded, else when it is."""
    caching = sys.modules.get(_LockOnImport.NAME)
    if caching is not None:
        lock_cache_files(caching)
    elif not any(isinstance(f, _LockOnImport) for f in sys.meta_path):
        sys.meta_path.insert(0, _LockOnImport())


configure()
install_cache_locks()
