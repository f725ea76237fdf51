"""The ladder's PX4-version rungs (``evade ladder --rungs px4-v1.17``; docs/ladder.md).

Two families of real-PX4 rungs, ``px4`` (PX4 SITL flying evade's JSBSim aircraft as its HIL
simulator) and ``sih`` (PX4's own SIH airplane), each as:

* the **unversioned** rung (``px4``, ``sih``): the build ``evade fly --start-px4`` picks
  (:func:`harness.autopilots.locate.require_px4` with ``--px4-dir`` and the ``EVADE_PX4_*`` the
  command line read: v1.16 unless ``EVADE_PX4_VERSION`` says otherwise);
* one **versioned** rung per release line evade knows (``px4-v1.16``, ``px4-v1.17``,
  ``sih-v1.16``, ``sih-v1.17``): the build of that line (``fly --start-px4 --px4-version
  1.17``), whatever ``--px4-dir`` or ``EVADE_PX4_VERSION`` say (``EVADE_PX4_DIR`` and
  ``EVADE_PX4_TARBALL`` count when they hold that line, as for ``fly``).

Every wire run's autopilot (kind, the version the running PX4 reported in AUTOPILOT_VERSION, the
build) is in the record's ``autopilots`` (run id → dict), so the version each rung actually
flew is in the record, not assumed. :func:`version_pairs` pairs each PX4 rung with the rungs of
its family that flew another version, on the entries both flew.
"""

from __future__ import annotations

import re
from collections.abc import Collection
from typing import TYPE_CHECKING, Any

from harness.autopilots.locate import KNOWN_VERSIONS, NOWHERE, Px4Build, Px4Places, require_px4

if TYPE_CHECKING:
    from harness.runs.store import RunStore

FAMILIES = ("px4", "sih")
"""The real-PX4 rung families: JSBSim HIL and PX4's SIH airplane."""
VERSIONED = tuple(f"{fam}-v{line}" for fam in FAMILIES for line in KNOWN_VERSIONS)
"""The versioned rungs, ``px4-v1.16`` … ``sih-v1.17``."""
PX4_RUNGS = tuple(r for fam in FAMILIES for r in (fam, *(f"{fam}-v{v}" for v in KNOWN_VERSIONS)))
"""Every real-PX4 rung, family by family: ``px4``, ``px4-v1.16``, ``px4-v1.17``, ``sih``, …"""
_LINE_RE = re.compile(r"v?(\d+)\.(\d+)")


def family(rung: str) -> str:
    """``px4`` or ``sih`` for a real-PX4 rung (``px4-v1.17`` → ``px4``), else ``rung`` itself."""
    return rung.split("-v", 1)[0] if rung in VERSIONED else rung


def rung_line(rung: str) -> str | None:
    """The release line a versioned rung flies (``px4-v1.17`` → ``"1.17"``), else None."""
    return rung.split("-v", 1)[1] if rung in VERSIONED else None


def is_px4(rung: str) -> bool:
    """True for a rung that flies real PX4 SITL (either family, versioned or not)."""
    return family(rung) in FAMILIES


def line_of(version: str | None) -> str | None:
    """The release line of a version string (``v1.16.0`` → ``"1.16"``), or None."""
    m = _LINE_RE.match(version or "")
    return f"{m.group(1)}.{m.group(2)}" if m else None


def pick_build(rung: str, px4_dir: str | None, places: Px4Places = NOWHERE) -> Px4Build:
    """The PX4 SITL build rung ``rung`` flies: a versioned rung's line (``--px4-dir`` ignored),
    the unversioned rungs' as ``fly --start-px4`` picks it (``px4_dir``, then ``places``).

    Raises:
        harness.autopilots.locate.Px4NotFoundError: no such build (one line: where it looked).
    """
    line = rung_line(rung)
    if line is not None:
        return require_px4(None, version=line, places=places)
    return require_px4(px4_dir, places=places)


def flown_versions(record: dict[str, Any], rung: str) -> list[str]:
    """The PX4 versions rung ``rung`` flew (AUTOPILOT_VERSION of its runs, or of the record's
    ``autopilots`` that name the rung, e.g. ``v1.16.0``), sorted; empty when none was recorded
    (a record from before the versions were kept)."""
    r = record["rungs"][rung]
    known = record.get("autopilots", {})
    seen = {known[run].get("version") for run in r.get("runs", []) if run in known}
    seen |= {a.get("version") for a in known.values() if a.get("rung") == rung}
    seen |= {f["autopilot"].get("version") for f in r.get("facts", []) if "autopilot" in f}
    return sorted(v for v in seen if v)


def rung_version(record: dict[str, Any], rung: str) -> str | None:
    """The release line rung ``rung`` stands for: a versioned rung's own; an unversioned one's
    as flown (:func:`flown_versions`) when that is one line; None when not recorded or mixed."""
    line = rung_line(rung)
    if line is not None:
        return line
    lines = {line_of(v) for v in flown_versions(record, rung)}
    return lines.pop() if len(lines) == 1 else None


def _key(line: str | None) -> tuple[int, ...]:
    return tuple(int(x) for x in line.split(".")) if line else ()


def version_pairs(record: dict[str, Any]) -> list[tuple[str, str]]:
    """(rung, other) pairs of one family that flew different PX4 versions: at least one of the
    two a versioned rung, never two of the same line; ``rung`` the newer line (or the versioned
    one when the other's version is not recorded), so the difference reads newer − older."""
    names = [r for r in record["rungs"] if is_px4(r)]
    out: list[tuple[str, str]] = []
    for i, x in enumerate(names):
        for y in names[i + 1 :]:
            if family(x) != family(y) or (x not in VERSIONED and y not in VERSIONED):
                continue
            vx, vy = rung_version(record, x), rung_version(record, y)
            if vx is not None and vx == vy:
                continue
            if vx is None or vy is None:
                out.append((x, y) if x in VERSIONED else (y, x))
            else:
                out.append((x, y) if _key(vx) > _key(vy) else (y, x))
    return out


def version_label(record: dict[str, Any], rung: str) -> str:
    """``px4-v1.17 (v1.17.0)``: the rung and the version(s) it flew; a versioned rung without a
    recorded run its line (``px4-v1.17 (v1.17)``), an unversioned one ``version not recorded``."""
    flown = flown_versions(record, rung)
    line = rung_line(rung)
    if flown:
        return f"{rung} ({', '.join(flown)})"
    return f"{rung} (v{line})" if line else f"{rung} (version not recorded)"


def claimed_runs(record: dict[str, Any]) -> set[str]:
    """Every fly run the record gives to a rung (its ``runs``, its ``autopilots``)."""
    runs = {r for rung in record["rungs"].values() for r in rung.get("runs", [])}
    return runs | set(record.get("autopilots", {}))


def runs_in_store(
    endings: list[str | None], fam: str, store: RunStore, claimed: Collection[str] = ()
) -> dict[str, Any]:
    """The fly runs of ``store`` that flew a PX4 rung of family ``fam`` whose endings are
    ``endings`` (run id → autopilot), for a rung whose record names none (a ladder from before
    the runs were written as they flew, interrupted): PX4 SITL runs with that simulator, not in
    ``claimed`` (runs the record gives to other rungs), whose every stored episode k ended as
    ``endings[k]``, together covering every flown entry; none when they do not."""
    sim = "sih" if fam == "sih" else "jsbsim"
    found: dict[str, Any] = {}
    covered: set[int] = set()
    for info in store.runs():
        ap = info.autopilot or {}
        if info.kind != "fly" or ap.get("kind") != "px4_sitl" or ap.get("simulator") != sim:
            continue
        if info.run_id in claimed:
            continue
        eps = {int(e["episode"]): e["ending"] for e in store.episodes(info.run_id)}
        if eps and all(k < len(endings) and endings[k] == v for k, v in eps.items()):
            found[info.run_id] = ap
            covered |= set(eps)
    flown = {k for k, e in enumerate(endings) if e is not None}
    return found if flown <= covered else {}
