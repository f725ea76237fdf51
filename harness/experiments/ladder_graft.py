"""``evade ladder --graft OTHER.json:RUNG=AS``: one rung of another ladder record into this one.

Two ladders of the same plan (policy, seed, K, config, weights' SHA-256) and the same declared
test fly the same entries (entry i of every rung is the same drawn start), so a rung flown in
one record pairs with the rungs of the other entry by entry. A PX4 v1.17 run flown into a record
of its own as ``px4`` (``--px4-dir`` on the v1.17 build) becomes the ``px4-v1.17`` rung beside
the v1.16 ``px4`` rung of the main record, and is paired with it
(:func:`harness.experiments.ladder_versions.version_pairs`) without flying it again.

What is copied: the rung (endings, status, runs, notes, facts, aborts) and the autopilots of its
runs; the record says so in the rung's notes and in ``grafted`` (when, the command, the source's
path and SHA-256, the rung and its new name). A later ``--resume`` flies the rung's missing
entries into this record.
"""

from __future__ import annotations

import copy
import datetime as dt
import hashlib
import json
from pathlib import Path
from typing import Any

from harness.experiments.ladder_record import FORMAT, RUNGS, LadderError, save
from harness.experiments.ladder_versions import (
    claimed_runs,
    family,
    flown_versions,
    is_px4,
    line_of,
    rung_line,
    runs_in_store,
)
from harness.runs.store import RunStore


def parse_graft(text: str) -> tuple[Path, str, str]:
    """``OTHER.json:RUNG[=AS]`` as (path, rung, new name); raises :class:`LadderError`."""
    path, sep, spec = text.rpartition(":")
    rung, _, new = spec.partition("=")
    new = new or rung
    if not sep or not path or rung not in RUNGS or new not in RUNGS:
        raise LadderError(
            f"--graft {text}: expected OTHER.json:RUNG[=AS], each rung of {', '.join(RUNGS)}"
        )
    if family(rung) != family(new):
        raise LadderError(f"--graft {text}: {rung} and {new} are different rungs, not one renamed")
    return Path(path), rung, new


def _read(path: Path) -> dict[str, Any]:
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if record.get("format") != FORMAT:
            raise ValueError(f"not an {FORMAT} record")
        for key in ("plan", "declared", "rungs"):
            if not isinstance(record[key], dict):
                raise ValueError(f"{key} is not an object")
    except FileNotFoundError:
        raise LadderError(f"no ladder record at {path}") from None
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise LadderError(f"{path}: not a ladder record ({exc})") from None
    return record


IDENTITY = ("policy", "seed", "k", "px4_k", "config", "weights_sha256")
"""What two records must share for their entries to be the same (LadderPlan.identity)."""


def graft(
    target: Path,
    source: Path,
    rung: str,
    new: str,
    *,
    command: str,
    store: RunStore | None = None,
    replace: bool = False,
) -> dict[str, Any]:
    """Copy rung ``rung`` of the record at ``source`` into the record at ``target`` as ``new``
    (module docstring) and return the target record, saved.

    ``store``: the run store of the source's runs, to read the autopilot (PX4 version) of runs
    the source record does not name one for (a ladder from before the versions were kept).
    ``replace``: a rung ``new`` flown already in the target is replaced (a rung flown again on
    fixed code, in a record of its own); the old rung is kept whole in the target's
    ``replaced`` list (when, the command, the rung), so the record still says what was flown.

    Raises:
        LadderError: a record unreadable; plans or declared tests that differ; ``rung`` not in
            the source or nothing flown on it; ``new`` already flown in the target (unless
            ``replace``); a versioned
            ``new`` whose source runs flew another PX4 line, or no recorded version at all.
    """
    into, src = _read(target), _read(source)
    for key in IDENTITY:
        if into["plan"].get(key) != src["plan"].get(key):
            raise LadderError(
                f"--graft: {source} was flown with {key} = {src['plan'].get(key)!r}, {target} "
                f"with {into['plan'].get(key)!r}: not the same entries"
            )
    for key in ("margin", "alpha"):
        if into["declared"][key] != src["declared"][key]:
            raise LadderError(
                f"--graft: {source} declared {key} {src['declared'][key]:g}, {target} "
                f"{into['declared'][key]:g}"
            )
    if rung not in src["rungs"] or all(e is None for e in src["rungs"][rung]["endings"]):
        raise LadderError(f"--graft: {source} has no flown entry on rung {rung}")
    old = into["rungs"].get(new)
    flown_already = old is not None and any(e is not None for e in old["endings"])
    if flown_already and not replace:
        raise LadderError(
            f"--graft: {target} has flown entries on rung {new} already (--replace replaces it)"
        )
    aps = src.setdefault("autopilots", {})
    moved = copy.deepcopy(src["rungs"][rung])
    moved.setdefault("runs", [])
    if store is not None:
        for run in moved["runs"]:
            if run not in aps:
                try:
                    ap = store.run(run).autopilot
                except KeyError:
                    continue
                if ap:
                    aps[run] = {"rung": rung, **ap}
        if is_px4(rung) and not moved["runs"]:  # interrupted before its runs were written
            found = runs_in_store(moved["endings"], family(rung), store, claimed_runs(src))
            moved["runs"] = list(found)
            aps.update({run: {"rung": rung, **ap} for run, ap in found.items()})
    src["rungs"][rung] = moved
    versions = flown_versions(src, rung) if is_px4(rung) else []
    line = rung_line(new)
    if line is not None:
        lines = {line_of(v) for v in versions}
        if not versions:
            raise LadderError(
                f"--graft: {source} does not record the PX4 version rung {rung} flew (give "
                f"--store, the run store of its runs), so it cannot be rung {new}"
            )
        if lines != {line}:
            raise LadderError(
                f"--graft: rung {rung} of {source} flew PX4 {', '.join(versions)}, not v{line}"
            )
    moved = copy.deepcopy(moved)
    n = max(into["plan"]["entries"], len(moved["endings"]))
    moved["endings"] += [None] * (n - len(moved["endings"]))
    sha = hashlib.sha256(source.read_bytes()).hexdigest()
    at = dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")
    moved["notes"] = [
        *moved.get("notes", []),
        f"grafted: rung {rung} of {source} (sha256 {sha[:12]}) at {at}"
        + (f", PX4 {', '.join(versions)}" if versions else ""),
    ]
    if flown_already:
        into.setdefault("replaced", []).append(
            {"at": at, "command": command, "rung": new, "by": str(source), "old": old}
        )
        moved["notes"].append(f"replaced at {at}: the rung flown before is in `replaced`")
    into["rungs"][new] = moved
    into["plan"]["entries"] = n
    into.setdefault("autopilots", {}).update(
        {run: {**aps[run], "rung": new} for run in moved.get("runs", []) if run in aps}
    )
    into.setdefault("grafted", []).append(
        {"at": at, "command": command, "from": str(source), "sha256": sha, "rung": rung,
         "as": new, "versions": versions}
    )  # fmt: skip
    save(target, into, own=(new,))
    return into
