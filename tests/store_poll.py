"""Watching a run store that another process (``evade train``, ``evade fly``) is writing."""

from __future__ import annotations

import sqlite3
import subprocess
import time
from pathlib import Path

EPISODES_SQL = "SELECT COUNT(*) FROM episodes"


def poll_store(store: Path, sql: str, want: int, seconds: float, proc: subprocess.Popen,
               interval: float = 0.02) -> int:  # fmt: skip
    """Poll ``sql`` (one number) in ``store`` every ``interval`` wall s until it is ≥ ``want``,
    ``proc`` has ended or ``seconds`` (wall) have passed; the last value read (0 while the store
    does not exist yet or is locked). Bounded by the deadline."""
    deadline = time.monotonic() + seconds
    got = 0
    while time.monotonic() < deadline and got < want and proc.poll() is None:
        if store.exists():
            try:
                with sqlite3.connect(store, timeout=5) as db:
                    got = int(db.execute(sql).fetchone()[0] or 0)
            except sqlite3.OperationalError:
                got = 0
        if got < want:
            time.sleep(interval)
    return got
