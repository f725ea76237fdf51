"""The run store: one SQLite database for runs and episodes; artefacts in ``runs/<run-id>/``.

Tables
    ``runs``     one row a run: id, kind (train/evaluate/compare/fly), created (UTC ISO), seed,
                 config (JSON), git revision, package versions (JSON), via (inprocess/mavlink),
                 status (running/done/failed/interrupted), summary (JSON), autopilot (JSON),
                 owner (JSON: pid, host, boot id and start time of the process running it),
                 checkpoint (JSON: episodes and file name of a training run's last checkpoint).
    ``episodes`` one row an episode: run id, phase (train/test), policy, seed, episode index,
                 ending, steps, return, mean Q, sim time (s), via.

Writes are transactional and the database runs in WAL mode: every chunk of episodes is one
transaction, so a killed run leaves every committed episode readable and never a half chunk. A
training chunk's transaction also names the checkpoint written for it (:mod:`harness.
checkpoint`), so the stored prefix and the checkpoint always agree.

A run whose owning process is gone (killed, crashed) is reported ``interrupted``, not
``running``: :meth:`RunStore.runs` checks the recorded pid on this host and boot (with the
process's start time, so a reused pid is not mistaken for the owner) and marks such rows.

A store that cannot be used raises :class:`StoreError` with one line naming the path and the
reason (a directory, a path under a file, not a database, a damaged file, locked by another
process): the CLI prints it and exits 2. A store locked by another process is waited for
:data:`BUSY_TIMEOUT_S` wall seconds (SQLite's busy timeout), then refused.
"""

from __future__ import annotations

import json
import os
import re
import sqlite3
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import ConfigError
from harness.runs.provenance import git_revision, owner_alive, process_owner, versions

DEFAULT_STORE = Path("runs") / "evade.sqlite"
BUSY_TIMEOUT_S = 10.0
"""Wall seconds a locked store is waited for before :class:`StoreError` (the environment
variable ``EVADE_STORE_BUSY_TIMEOUT`` overrides it)."""


RUN_ID_PATTERN = re.compile(r"[a-z]{1,32}__(?:None|-?[0-9]{1,20})__[0-9]{8}T[0-9]{6}__[0-9a-f]{6}")
"""A run id as :meth:`RunStore.start_run` makes it (``{kind}__{seed}__{time}__{rand}``): the only
names a run folder ``runs/<run-id>/`` may have (no separator, no ``..``, nothing absolute)."""


def check_run_id(run_id: object) -> str:
    """``run_id`` if it is a run id the store makes (:data:`RUN_ID_PATTERN`), else StoreError.

    Used wherever a run id (read from the store or given on the command line) becomes a path,
    so a crafted store cannot make ``report`` or ``train`` write outside the store's folder.
    """
    if not isinstance(run_id, str) or RUN_ID_PATTERN.fullmatch(run_id) is None:
        shown = repr(run_id)[:80]
        raise StoreError(
            f"{shown}: not an evade run id (kind__seed__YYYYMMDDTHHMMSS__hex6); refusing to use "
            "it as a folder name"
        )
    return run_id


class StoreError(ConfigError, RuntimeError):
    """The store cannot be used; the message is one line naming the path and why.

    A :class:`~harness.config.ConfigError` (the ``--store`` value is the user's input, so the CLI
    reports it as one line and exit 2) and a RuntimeError (what RunStore raised before).
    """


SCHEMA = """
CREATE TABLE IF NOT EXISTS runs (
    run_id    TEXT PRIMARY KEY,
    kind      TEXT NOT NULL,
    created   TEXT NOT NULL,
    seed      INTEGER,
    config    TEXT NOT NULL,
    git_rev   TEXT,
    versions  TEXT NOT NULL,
    via       TEXT NOT NULL DEFAULT 'inprocess',
    status    TEXT NOT NULL DEFAULT 'running',
    summary   TEXT,
    autopilot TEXT,
    owner     TEXT,
    checkpoint TEXT
);
CREATE TABLE IF NOT EXISTS episodes (
    run_id    TEXT NOT NULL REFERENCES runs(run_id),
    phase     TEXT NOT NULL,
    policy    TEXT NOT NULL,
    seed      INTEGER NOT NULL,
    episode   INTEGER NOT NULL,
    ending    TEXT NOT NULL,
    steps     INTEGER NOT NULL,
    ret       REAL NOT NULL,
    mean_q    REAL,
    sim_time  REAL NOT NULL,
    via       TEXT NOT NULL DEFAULT 'inprocess',
    PRIMARY KEY (run_id, phase, policy, seed, episode)
);
"""
















@dataclass(frozen=True)
class RunInfo:
    """A row of ``runs``."""

    run_id: str
    kind: str
    created: str
    seed: int | None
    config: dict[str, Any]
    git_rev: str | None
    via: str
    status: str
    summary: dict[str, Any] | None
    autopilot: dict[str, Any] | None = None
    """Which autopilot flew a wire run: {"kind": "emulated" | "px4_sitl", "version": …}."""
    owner: dict[str, Any] | None = None
    """The process that runs (or ran) it: {"pid", "host", "boot_id", "start"}."""
    checkpoint: dict[str, Any] | None = None
    """A training run's last committed checkpoint: {"episodes": N, "file": name}."""


class RunStore:
    """The SQLite run store. Use as a context manager or call :meth:`close`."""

    def __init__(
        self, path: str | Path = DEFAULT_STORE, *, busy_timeout: float | None = None
    ) -> None:
        self.path = Path(path)
        if busy_timeout is None:  # the command line passes EVADE_STORE_BUSY_TIMEOUT's value
            busy_timeout = BUSY_TIMEOUT_S
        if not 0.0 <= busy_timeout <= 3600.0:  # also NaN
            busy_timeout = BUSY_TIMEOUT_S
        self.busy_timeout = busy_timeout
        if self.path.is_dir():
            raise StoreError(f"{self.path}: the store path is a directory, not a database file")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise StoreError(
                f"{self.path}: cannot create the store's directory {self.path.parent} "
                f"({exc.strerror or exc}; is a part of the path a file?)"
            ) from None
        try:
            self.db = sqlite3.connect(self.path, timeout=busy_timeout)
        except sqlite3.Error as exc:
            raise StoreError(f"{self.path}: cannot open the store ({exc})") from None
        try:
            self.db.execute("PRAGMA journal_mode=WAL")
            self.db.executescript(SCHEMA)
            self._migrate()
            self._probe()
        except sqlite3.Error as exc:
            self.db.close()
            raise self._error(exc) from None

    def _probe(self) -> None:
        """Read the first and last row of both tables: a store with garbage in its pages fails
        here, at open, with one line (:meth:`_error`), not in the middle of a run. Cheap (the
        b-trees' outer paths only); damage deeper inside is reported where it is met."""
        for table in ("runs", "episodes"):
            for order in ("ASC", "DESC"):
                self.db.execute(f"SELECT * FROM {table} ORDER BY rowid {order} LIMIT 1").fetchall()

    def _error(self, exc: sqlite3.Error) -> StoreError:
        """One clear line for a SQLite error of this store."""
        text = str(exc)
        if "locked" in text or "busy" in text:
            return StoreError(
                f"{self.path}: the store is locked by another process (waited "
                f"{self.busy_timeout:g} s); wait for it to finish or use another --store"
            )
        if isinstance(exc, sqlite3.DatabaseError) and "not a database" in text:
            return StoreError(f"{self.path}: not a usable evade store ({text})")
        if isinstance(exc, sqlite3.DatabaseError) and not isinstance(exc, sqlite3.OperationalError):
            return StoreError(
                f"{self.path}: the store is damaged ({text}); restore it from a copy or use "
                "another --store"
            )
        return StoreError(f"{self.path}: store error ({text})")

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Commit nothing more and close the connection."""
        self.db.close()

    @contextmanager
    def _tx(self) -> Iterator[sqlite3.Connection]:
        try:
            with self.db:  # commits on success, rolls back on error
                yield self.db
        except sqlite3.IntegrityError:
            raise  # a constraint (the same episodes twice): the caller's error, not the store's
        except sqlite3.DatabaseError as exc:  # locked, busy, or a damaged file
            raise self._error(exc) from None

    def _query(self, sql: str, args: list[Any] | tuple[Any, ...] = ()) -> sqlite3.Cursor:
        """``db.execute`` with a locked or broken store as :class:`StoreError`."""
        try:
            return self.db.execute(sql, args)
        except sqlite3.DatabaseError as exc:
            raise self._error(exc) from None

    def fetchall(self, sql: str, args: list[Any] | tuple[Any, ...] = ()) -> list[Any]:
        """Every row of a query; a locked or damaged store (the error may come while rows are
        read, not only at ``execute``) as :class:`StoreError`."""
        try:
            return self.db.execute(sql, args).fetchall()
        except sqlite3.DatabaseError as exc:
            raise self._error(exc) from None

    def _migrate(self) -> None:
        """Columns added after a store was created (older stores keep working)."""
        cols = {row[1] for row in self.db.execute("PRAGMA table_info(runs)")}
        for col in ("autopilot", "owner", "checkpoint"):
            if col not in cols:
                self.db.execute(f"ALTER TABLE runs ADD COLUMN {col} TEXT")
                self.db.commit()

    def set_autopilot(self, run_id: str, autopilot: dict[str, Any]) -> None:
        """Record which autopilot flew ``run_id`` (kind, PX4 version, build)."""
        with self._tx() as db:
            db.execute(
                "UPDATE runs SET autopilot = ? WHERE run_id = ?",
                (json.dumps(autopilot, sort_keys=True), run_id),
            )

    def run_dir(self, run_id: str) -> Path:
        """``runs/<run-id>/`` beside the database (not created); StoreError for a ``run_id``
        that is not one the store makes (:func:`check_run_id`)."""
        return self.path.parent / check_run_id(run_id)

    def artefact_dir(self, run_id: str) -> Path:
        """``runs/<run-id>/`` beside the database, created on demand (:meth:`run_dir`)."""
        d = self.run_dir(run_id)
        d.mkdir(parents=True, exist_ok=True)
        return d

    def start_run(
        self,
        kind: str,
        config: dict[str, Any],
        seed: int | None,
        via: str = "inprocess",
        run_id: str | None = None,
    ) -> str:
        """Insert a run row; returns its id (``{kind}__{seed}__{time}__{rand}``)."""
        now = datetime.now(UTC)
        run_id = check_run_id(
            run_id or f"{kind}__{seed}__{now:%Y%m%dT%H%M%S}__{uuid.uuid4().hex[:6]}"
        )
        with self._tx() as db:
            db.execute(
                "INSERT INTO runs (run_id, kind, created, seed, config, git_rev, versions, via,"
                " owner) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                (
                    run_id,
                    kind,
                    now.isoformat(),
                    seed,
                    json.dumps(config, sort_keys=True),
                    git_revision(),
                    json.dumps(versions()),
                    via,
                    json.dumps(process_owner()),
                ),
            )
        return run_id

    def claim_run(self, run_id: str) -> bool:
        """Mark ``run_id`` running again, owned by this process (``evade train --resume``).

        Atomic: False (nothing changed) when another live process owns it — the row is
        ``running`` and :func:`owner_alive` does not say its owner is gone.
        """
        with self._tx() as db:
            row = db.execute("SELECT status, owner FROM runs WHERE run_id = ?", (run_id,))
            found = row.fetchone()
            if found is None:
                return False
            status, owner = found
            if status == "running" and owner_alive(_json_or_none(owner)) is not False:
                return False
            cur = db.execute(
                "UPDATE runs SET status = 'running', summary = NULL, owner = ? WHERE run_id = ?"
                " AND status IS ? AND owner IS ?",
                (json.dumps(process_owner()), run_id, status, owner),
            )
            return cur.rowcount == 1

    def truncate_episodes(self, run_id: str, phase: str, first: int) -> int:
        """Delete the run's ``phase`` episodes from index ``first`` on; returns how many."""
        with self._tx() as db:
            cur = db.execute(
                "DELETE FROM episodes WHERE run_id = ? AND phase = ? AND episode >= ?",
                (run_id, phase, first),
            )
            return int(cur.rowcount)

    def set_checkpoint(self, run_id: str, checkpoint: dict[str, Any] | None) -> None:
        """Record (or clear) the run's last checkpoint outside a chunk's transaction."""
        with self._tx() as db:
            db.execute(
                "UPDATE runs SET checkpoint = ? WHERE run_id = ?",
                (json.dumps(checkpoint) if checkpoint is not None else None, run_id),
            )

    def finish_run(self, run_id: str, status: str, summary: dict[str, Any] | None = None) -> None:
        """Mark a run done/failed/interrupted and attach its summary."""
        with self._tx() as db:
            db.execute(
                "UPDATE runs SET status = ?, summary = ? WHERE run_id = ?",
                (status, json.dumps(summary) if summary is not None else None, run_id),
            )

    def add_episodes(
        self,
        run_id: str,
        *,
        phase: str,
        policy: str,
        seed: int,
        first: int,
        ending: np.ndarray,
        steps: np.ndarray,
        ret: np.ndarray,
        mean_q: np.ndarray,
        sim_time: np.ndarray,
        via: str = "inprocess",
        checkpoint: dict[str, Any] | None = None,
    ) -> None:
        """Append consecutive episodes ``first, first+1, …`` in one transaction.

        ``checkpoint`` ({"episodes": N, "file": name}, written before this call) is recorded as
        the run's checkpoint in the same transaction: both commit, or neither.
        """
        rows = [
            (
                run_id,
                phase,
                policy,
                seed,
                first + i,
                ENDING_NAMES[int(ending[i])],
                int(steps[i]),
                float(ret[i]),
                None if np.isnan(mean_q[i]) else float(mean_q[i]),
                float(sim_time[i]),
                via,
            )
            for i in range(len(ending))
        ]
        with self._tx() as db:
            db.executemany("INSERT INTO episodes VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)", rows)
            if checkpoint is not None:
                db.execute(
                    "UPDATE runs SET checkpoint = ? WHERE run_id = ?",
                    (json.dumps(checkpoint), run_id),
                )

    def runs(self) -> list[RunInfo]:
        """Every run, newest first.

        A ``running`` run whose owning process is gone (:func:`owner_alive` False) is reported
        ``interrupted`` and so marked in the store (best effort: a store another process holds
        locked is left as it is, the report is the same).
        """
        rows = self.fetchall(
            "SELECT run_id, kind, created, seed, config, git_rev, via, status, summary, autopilot,"
            " owner, checkpoint FROM runs ORDER BY created DESC"
        )
        out = []
        orphans = []
        for r in rows:
            try:
                owner = _json_or_none(r[10])
                info = RunInfo(
                    r[0],
                    r[1],
                    r[2],
                    r[3],
                    json.loads(r[4]),
                    r[5],
                    r[6],
                    r[7],
                    _json_or_none(r[8]),
                    _json_or_none(r[9]),
                    owner,
                    _json_or_none(r[11]),
                )
            except (TypeError, ValueError) as exc:  # a JSON column that is not JSON
                raise StoreError(
                    f"{self.path}: the store is damaged (run {str(r[0])[:80]!r}: {exc})"
                ) from None
            if info.status == "running" and owner_alive(owner) is False:
                info = replace(info, status="interrupted")
                orphans.append(r[0])
            out.append(info)
        if orphans:
            try:
                with self.db:
                    self.db.executemany(
                        "UPDATE runs SET status = 'interrupted' WHERE run_id = ? AND status = "
                        "'running'",
                        [(rid,) for rid in orphans],
                    )
            except sqlite3.Error:
                pass  # read-only or locked: reported all the same
        return out

    def run(self, run_id: str) -> RunInfo:
        """One run by id; KeyError names it if absent."""
        for info in self.runs():
            if info.run_id == run_id:
                return info
        raise KeyError(f"no run {run_id!r} in {self.path}")

    def episodes(
        self, run_id: str, *, phase: str | None = None, policy: str | None = None
    ) -> list[dict[str, Any]]:
        """Episode rows of a run in order, optionally filtered."""
        q = "SELECT * FROM episodes WHERE run_id = ?"
        args: list[Any] = [run_id]
        if phase:
            q += " AND phase = ?"
            args.append(phase)
        if policy:
            q += " AND policy = ?"
            args.append(policy)
        cur = self._query(q + " ORDER BY phase, policy, seed, episode", args)
        names = [d[0] for d in cur.description]
        try:
            rows = cur.fetchall()
        except sqlite3.DatabaseError as exc:
            raise self._error(exc) from None
        return [dict(zip(names, row, strict=True)) for row in rows]


def _json_or_none(text: str | None) -> Any:
    """A JSON column's value (None for NULL or empty)."""
    return json.loads(text) if text else None
