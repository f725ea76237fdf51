"""Numba's cache is keyed by the packages' source, so an edit never runs stale compiled code."""

import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from common.numba_cache import PACKAGES, source_digest


def test_an_edit_anywhere_changes_the_digest(tmp_path):
    for pkg in PACKAGES:
        (tmp_path / pkg).mkdir()
        (tmp_path / pkg / "m.py").write_text("x = 1\n")
    before = source_digest(tmp_path)
    assert source_digest(tmp_path) == before
    (tmp_path / "agent" / "m.py").write_text("x = 22\n")  # another size
    assert source_digest(tmp_path) != before


@pytest.mark.process
def test_the_cache_dir_is_set_before_numba_loads(tmp_path):
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["XDG_CACHE_HOME"] = str(tmp_path)
    code = "import os, agent.mdp, numba; print(os.environ['NUMBA_CACHE_DIR'])"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True,
                         timeout=120, check=True).stdout.strip()  # fmt: skip
    assert out.startswith(str(tmp_path / "evade" / "numba"))


def _blocked_on(path: Path) -> bool:
    """Whether some open file waits for an flock on ``path`` (Linux: a "->" line of /proc/locks
    naming its inode)."""
    try:
        inode = f":{path.stat().st_ino} "
    except FileNotFoundError:  # no lock taken at all
        return False
    lines = Path("/proc/locks").read_text().splitlines()
    return any("->" in line and inode in line + " " for line in lines)


def test_two_saves_of_one_function_at_once_keep_both_signatures(tmp_path):
    """numba #4807/#10128: a save that reads the index while another is between its index and
    its data would take the same data file. Save A pauses after reading the index until save B
    is either done (unlocked numba: B then takes A's file number and A overwrites it) or waiting
    for A's lock; both signatures must then load their own data."""
    import numba.core.caching as caching

    from common.numba_cache import lock_cache_files

    assert lock_cache_files(caching)
    stamp, base = ("stamp", 1), "f-1.py311"
    a_read, b_done = threading.Event(), threading.Event()
    a = caching.IndexDataCacheFile(str(tmp_path), base, stamp)
    b = caching.IndexDataCacheFile(str(tmp_path), base, stamp)
    read_index = a._load_index
    lock = tmp_path / f"{base}.nbi.lock"

    def a_reads_then_waits() -> dict:
        got = read_index()
        a_read.set()
        for _ in range(2000):  # 20 s at most: B done, or B waiting for A's lock
            if b_done.wait(0.01) or _blocked_on(lock):
                break
        return got

    a._load_index = a_reads_then_waits

    def save_b() -> None:
        assert a_read.wait(30)
        b.save("sig-b", "code-b")
        b_done.set()

    t = threading.Thread(target=save_b)
    t.start()
    a.save("sig-a", "code-a")
    t.join(30)
    assert not t.is_alive()
    fresh = caching.IndexDataCacheFile(str(tmp_path), base, stamp)
    assert (fresh.load("sig-a"), fresh.load("sig-b")) == ("code-a", "code-b")


def test_a_cache_where_no_lock_can_be_taken_still_saves_and_loads(tmp_path, monkeypatch):
    """A file system without flock (ENOLCK): the cache works unlocked, as numba's own."""
    import errno

    import numba.core.caching as caching

    import common.numba_cache as nc

    def no_flock(fd: int, op: int) -> None:
        raise OSError(errno.ENOLCK, "No locks available")

    monkeypatch.setattr(nc.fcntl, "flock", no_flock)
    f = caching.IndexDataCacheFile(str(tmp_path), "g-1.py311", ("stamp", 2))
    f.save("sig", "code")
    again = caching.IndexDataCacheFile(str(tmp_path), "g-1.py311", ("stamp", 2))
    assert again.load("sig") == "code"
