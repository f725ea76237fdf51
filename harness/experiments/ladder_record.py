"""The ladder's record (``evade ladder``, :mod:`harness.experiments.ladder`): its rungs, the
plan, the declared test written before any episode is flown, and the one JSON file that holds
every rung's endings per entry, written atomically (a temporary file, fsync, rename) and merged
per rung under a lock when two ladders fly different rungs of one record."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from harness.experiments.ladder_stats import paired, rung_counts
from harness.experiments.ladder_versions import PX4_RUNGS, version_pairs

IN_PROCESS = ("kinematic", "jsbsim")
WIRE = ("wire", *PX4_RUNGS)
"""The rungs flown over MAVLink: the emulated wire, then each real-PX4 family (``px4``, its
versioned rungs ``px4-v1.16``, ``px4-v1.17``; ``sih``, …: :mod:`ladder_versions`)."""
RUNGS = (*IN_PROCESS, *WIRE)
"""The ladder's rungs, from simulation to real PX4."""
REFERENCE = "jsbsim"
"""The rung the paired differences are taken to."""
FORMAT = "evade-ladder/1"

Say = Callable[[str], None]


class LadderError(Exception):
    """A ladder that cannot be run or resumed as asked: one line for the user."""


class LadderTerminated(KeyboardInterrupt):
    """SIGTERM during a wire rung: the flight was cancelled as Ctrl-C cancels it (the command
    line exits 143)."""


@dataclass(frozen=True)
class LadderPlan:
    """What one ladder flies: ``policy`` (a ``--policy`` text), on ``entries`` entries of
    ``seed``'s evaluation streams, on ``rungs``; the wire rung at K = ``k``, the PX4 rungs at
    K = ``px4_k`` (autopilot s per wall s); ``margin`` δ of the TOST (goal fraction, declared
    before the run); ``config`` the base config's path (None: configs/emulated.yaml);
    ``weights`` for ``learned``; ``px4_dir`` the PX4 SITL build (None: harness.autopilots.locate's
    rules); ``link_timeout`` wall s of silence before a wire rung's link counts as lost (None:
    the config's; a loaded machine can starve the ground station for seconds). Neither of the
    last two changes how an episode flies, so a resume may change them (each rung's ``facts``
    say what each attempt had)."""

    policy: str
    entries: int
    rungs: tuple[str, ...]
    seed: int
    margin: float
    k: float = 25.0
    px4_k: float = 5.0
    config: str | None = None
    weights: str | None = None
    px4_dir: str | None = None
    alpha: float = 0.05
    link_timeout: float | None = None

    def identity(self) -> dict[str, Any]:
        """What a resumed ladder must share with the record: everything that makes its
        episodes comparable (not the entries or rungs, which may grow)."""
        return {
            "policy": self.policy,
            "seed": self.seed,
            "k": self.k,
            "px4_k": self.px4_k,
            "config": self.config,
            "weights_sha256": _sha256(self.weights),
        }


@dataclass
class RungOutcome:
    """What flying one rung added: its fly runs, speed and a note (why it stopped, if so)."""

    runs: list[str] = field(default_factory=list)
    status: str = "done"
    note: str | None = None
    facts: dict[str, Any] = field(default_factory=dict)
    aborts: dict[str, str] = field(default_factory=dict)
    """Entry → why its episode was aborted (the ground station's last phase detail)."""


def _sha256(path: str | None) -> str | None:
    if not path:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _load_1min() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def save(path: Path, record: dict[str, Any], own: tuple[str, ...] | None = None) -> None:
    """Write ``record`` (with its numbers recomputed) to ``path`` atomically: a reader or a kill
    sees the old file or the new one, never half of one.

    ``own``: the rungs this process flies. Then the file is read again under a lock
    (``fcntl.flock`` on ``.NAME.lock`` beside it) and only those rungs are replaced; the others
    come from the file (into ``record`` too) — two ladders on disjoint rungs of one record, e.g.
    the wire and a PX4 rung at once, do not undo each other's episodes; the record's
    ``autopilots``, ``resumed`` and ``grafted`` are the union of the file's and ``record``'s."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with (path.parent / f".{path.name}.lock").open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if own is not None and path.exists():
            disk = json.loads(path.read_text(encoding="utf-8"))
            for name, rung in disk["rungs"].items():
                if name not in own:
                    record["rungs"][name] = rung
            record["plan"]["entries"] = max(record["plan"]["entries"], disk["plan"]["entries"])
            record["autopilots"] = {**disk.get("autopilots", {}), **record.get("autopilots", {})}
            for key in ("resumed", "grafted"):  # lists of what was done to the record
                mine = [x for x in record.get(key, []) if x not in disk.get(key, [])]
                if disk.get(key) or mine:
                    record[key] = [*disk.get(key, []), *mine]
            record["rungs"] = {r: record["rungs"][r] for r in RUNGS if r in record["rungs"]}
            record["plan"]["rungs"] = list(record["rungs"])
        record["results"] = results(record)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with tmp.open("w", encoding="utf-8") as fh:
            json.dump(record, fh, indent=1, allow_nan=False)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)


def results(record: dict[str, Any]) -> dict[str, Any]:
    """Every rung's counts and, beside the reference, its paired comparison with it; a real-PX4
    rung also against each rung of its family that flew another PX4 version
    (``vs_versions``: other rung → the same numbers, on the entries both flew)."""
    rungs = record["rungs"]
    margin, alpha = record["declared"]["margin"], record["declared"]["alpha"]
    ref = rungs.get(REFERENCE, {}).get("endings")
    out: dict[str, Any] = {}
    for name, r in rungs.items():
        row: dict[str, Any] = {"counts": rung_counts(r["endings"])}
        if ref is not None and name != REFERENCE:
            row["vs_reference"] = paired(r["endings"], ref, margin, alpha)
        out[name] = row
    for name, other in version_pairs(record):
        vs = paired(rungs[name]["endings"], rungs[other]["endings"], margin, alpha)
        out[name].setdefault("vs_versions", {})[other] = vs
    return out


def declare(plan: LadderPlan, command: str) -> dict[str, Any]:
    """A new record: the declared test and the plan, no episode flown yet."""
    return {
        "format": FORMAT,
        "declared": {
            "margin": plan.margin,
            "alpha": plan.alpha,
            "reference": REFERENCE,
            "test": "TOST of the paired goal-fraction difference rung − reference: equivalent "
            "when Newcombe's paired 90 % interval lies inside ±margin; aborted episodes "
            "excluded and counted as failures",
            "declared_at": _now(),
        },
        "plan": {**asdict(plan), "rungs": list(plan.rungs), **plan.identity()},
        "command": command,
        "rungs": {name: _empty_rung(plan.entries) for name in plan.rungs},
    }


def _empty_rung(n: int) -> dict[str, Any]:
    return {"endings": [None] * n, "status": "pending", "runs": [], "notes": [], "facts": []}


def open_record(
    path: Path,
    plan: LadderPlan,
    *,
    resume: bool,
    command: str,
    say: Say,
    check: Callable[[dict[str, Any]], None] | None = None,
) -> dict:
    """The record at ``path``: a new one (written at once, before any episode), or with
    ``resume`` the existing one, checked against ``plan`` and grown to its entries and rungs:
    a rung the record lacks is added (``plan.rungs`` then lists it; the declared margin stays),
    and the resume is appended to the record's ``resumed`` (when, the command, the rungs it
    flies, the rungs it added, its ``--entries``). ``check`` sees a resumed record first and
    may refuse it (raise :class:`LadderError`).

    Raises:
        LadderError: ``path`` exists without ``resume``; an unreadable record; a resumed plan
            that differs in what makes the episodes comparable, or in the declared margin.
    """
    if not path.exists():
        record = declare(plan, command)
        save(path, record)
        say(
            f"ladder: declared before any episode: δ = {plan.margin:g}, α = {plan.alpha:g}, "
            f"reference {REFERENCE}; record {path}"
        )
        return record
    if not resume:
        raise LadderError(f"{path} exists: --resume to go on with it, or another --json")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if record.get("format") != FORMAT:
            raise ValueError(f"not an {FORMAT} record")
        declared, was = record["declared"], record["plan"]
    except (ValueError, KeyError, TypeError) as exc:
        raise LadderError(f"{path}: cannot resume: {exc}") from None
    if declared["margin"] != plan.margin:
        raise LadderError(
            f"{path}: the margin was declared δ = {declared['margin']:g} before the run; "
            f"resume with --margin {declared['margin']:g} (or none)"
        )
    for key, value in plan.identity().items():
        if was.get(key) != value:
            raise LadderError(
                f"{path}: the ladder was started with {key} = {was.get(key)!r}, not {value!r}"
            )
    if check is not None:
        check(record)  # before the record is changed: a refused resume leaves no trace
    added = [name for name in plan.rungs if name not in record["rungs"]]
    for name in plan.rungs:
        rung = record["rungs"].setdefault(name, _empty_rung(plan.entries))
        rung["endings"] += [None] * (plan.entries - len(rung["endings"]))
    record["plan"]["entries"] = max(was["entries"], plan.entries)
    record.setdefault("resumed", []).append(
        {"at": _now(), "command": command, "rungs": list(plan.rungs), "added": added,
         "entries": plan.entries}
    )  # fmt: skip
    if added:
        say(
            f"ladder: adding rung {', '.join(added)} to {path} (declared δ = "
            f"{declared['margin']:g} kept)"
        )
    save(path, record, own=plan.rungs)
    return record
