"""Finding PX4 SITL builds and picking one: a directory, ``EVADE_PX4_DIR``, the release tarballs.

Builds found (:func:`find_builds`, what ``evade doctor`` lists), each with its version:

1. ``px4_dir`` — the ``--px4-dir DIR`` argument;
2. env ``EVADE_PX4_DIR``;
3. the tarball env ``EVADE_PX4_TARBALL`` names;
4. every ``px4_sitl_v*.tar.gz`` in ``<project root>/../shared/px4/`` (v1.16.0 and v1.17.0).

A tarball is unpacked once into ``$XDG_CACHE_HOME/evade/px4/<version>-<sha256[:12]>/``
(``~/.cache`` by default; its own folder per version and content), atomically (temp dir in the
same folder + ``rename``), so two processes unpacking at once both end up with one complete copy.
A build's version is the one in its tarball's or folder's name (``v1.17.0``), else the release
tag compiled into ``bin/px4`` (a source tree's ``build/px4_sitl_default``).

Picking one (:func:`require_px4`): the version asked for is ``version`` (``--px4-version
1.16|1.17``), else env ``EVADE_PX4_VERSION``, else none. ``--px4-dir`` given: that build, which
must be the version asked for if one is. Otherwise the first build of rules 2–4 of the version
asked for; with no version asked, ``EVADE_PX4_DIR``, then ``EVADE_PX4_TARBALL``, then the shared
tarball of :data:`DEFAULT_VERSION` (v1.16, as before v1.17 was shipped beside it). A given place
that holds no PX4 is an error naming it, never a silent fall-through to the next rule; an unknown
version is one line (:class:`Px4VersionError`). Only the build picked is unpacked.

The three ``EVADE_PX4_*`` variables are not read here: the entry point (the ``evade`` command
line, :mod:`harness.cli.environment`; the test helpers; ``make bench``) reads them once into a
:class:`Px4Places` and passes it down (``places=``). Without one, only ``--px4-dir`` and the
shared tarballs count.

A directory is a PX4 build if it has ``bin/px4`` and ``etc/`` (PX4-Autopilot's
``build/px4_sitl_default``, or an unpacked tarball root), or if its one sub-folder has them
(the tarball's top folder ``px4_sitl_v1.16.0/``).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import lzma
import os
import re
import shutil
import tarfile
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, replace
from functools import lru_cache
from pathlib import Path
from typing import Any

PROJECT_ROOT = Path(__file__).resolve().parents[2]
SHARED_DIR = PROJECT_ROOT.parent / "shared" / "px4"
#: PX4 release lines evade knows, oldest first; ``--px4-version`` takes one of these.
KNOWN_VERSIONS = ("1.16", "1.17")
#: the line picked when no version is asked for (unchanged since v1.17 was added beside it).
DEFAULT_VERSION = "1.16"
TARBALL_NAME = "px4_sitl_v1.16.0.tar.gz"
DEFAULT_TARBALL = SHARED_DIR / TARBALL_NAME
_VERSION_RE = re.compile(r"v\d+\.\d+\.\d+(?:-[A-Za-z0-9.]+?)?(?=\.tar|$|_|/)")
# ``ver all``'s strings in the binary: "<tag>\0Linux\0" (the binary also holds test tags)
_BIN_TAG_RE = re.compile(rb"\x00(v\d{1,3}\.\d{1,3}\.\d{1,3}[A-Za-z0-9.-]{0,40})\x00Linux\x00")
_ASKED_RE = re.compile(r"v?(\d+)\.(\d+)(?:\.(\d+))?")


class Px4NotFoundError(RuntimeError):
    """No usable PX4 build; the message is one line saying where it looked and why not."""


class Px4VersionError(Px4NotFoundError):
    """A PX4 version evade does not know (``--px4-version 1.15``); the message is one line."""


@dataclass(frozen=True)
class Px4Build:
    """A PX4 SITL build on disk.

    root: folder holding ``bin/`` and ``etc/``; px4_bin: the ``px4`` executable; etc_dir: PX4's
    ``etc`` (ROMFS: ``init.d-posix``, airframes, ``extras/parameters.json.xz``); source: the rule
    that found it (``--px4-dir``, ``EVADE_PX4_DIR``, ``tarball <path>``); version_hint: the
    version in the tarball's or folder's name (``v1.16.0``), else the tag compiled into
    ``bin/px4``, or None — the running PX4's own version comes from AUTOPILOT_VERSION
    (:class:`harness.autopilots.sitl.Px4Sitl`).
    """

    root: Path
    px4_bin: Path
    etc_dir: Path
    source: str
    version_hint: str | None = None

    @property
    def params_json(self) -> Path:
        """PX4's parameter metadata (``etc/extras/parameters.json.xz``), present or not."""
        return self.etc_dir / "extras" / "parameters.json.xz"

    @property
    def line(self) -> str | None:
        """The release line of :attr:`version_hint` (``"1.17"``), or None."""
        m = _ASKED_RE.match(self.version_hint or "")
        return f"{m.group(1)}.{m.group(2)}" if m else None


def parse_version(text: str) -> str:
    """``--px4-version`` text (``1.17``, ``v1.17``, ``1.17.0``, ``v1.17.0``) as ``"1.17"`` or
    ``"1.17.0"``; raises :class:`Px4VersionError` (one line) for a version evade does not know."""
    m = _ASKED_RE.fullmatch(text.strip())
    line = f"{m.group(1)}.{m.group(2)}" if m else None
    if m is None or line not in KNOWN_VERSIONS:
        raise Px4VersionError(
            f"unknown PX4 version {text!r}: evade knows {', '.join(KNOWN_VERSIONS)}"
        )
    return f"{line}.{m.group(3)}" if m.group(3) is not None else line


def _matches(build: Px4Build, asked: str) -> bool:
    if asked.count(".") == 2:
        return (build.version_hint or "").lstrip("v") == asked
    return build.line == asked


def _version_in(name: str) -> str | None:
    m = _VERSION_RE.search(name)
    return m.group(0) if m else None


@lru_cache(maxsize=16)
def _binary_tag(path: Path, mtime_ns: int) -> str | None:
    """The release tag compiled into a ``px4`` binary (``v1.17.0``), or None."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    m = _BIN_TAG_RE.search(data)
    return m.group(1).decode() if m else None


def _tag_of(px4_bin: Path) -> str | None:
    try:
        return _binary_tag(px4_bin, px4_bin.stat().st_mtime_ns)
    except OSError:
        return None


def _build_at(d: Path) -> tuple[Path | None, str]:
    """The build root at or directly under ``d``, or None with the reason."""
    if not d.exists():
        return None, "does not exist"
    if not d.is_dir():
        return None, "is not a directory"

    def ok(r: Path) -> bool:
        b = r / "bin" / "px4"
        return b.is_file() and os.access(b, os.X_OK) and (r / "etc").is_dir()

    if ok(d):
        return d, ""
    subs = [s for s in d.iterdir() if s.is_dir() and not s.name.startswith(".")]
    if len(subs) == 1 and ok(subs[0]):
        return subs[0], ""
    if (d / "bin" / "px4").exists() and not (d / "etc").is_dir():
        return None, "has bin/px4 but no etc/"
    return None, "has no bin/px4 + etc/ (nor one sub-folder with them)"


def _dir_build(d: Path, source: str) -> tuple[Px4Build | None, str]:
    root, why = _build_at(d)
    if root is None:
        return None, f"{source} {d}: {why}"
    root = root.resolve()
    px4_bin = root / "bin" / "px4"
    hint = _version_in(root.name) or _version_in(d.name) or _tag_of(px4_bin)
    return Px4Build(root, px4_bin, root / "etc", source, hint), ""


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def cache_root() -> Path:
    """evade's PX4 cache folder: ``$XDG_CACHE_HOME/evade/px4`` (default ``~/.cache``)."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "evade" / "px4"


def _check_members(tar: tarfile.TarFile, tarball: Path) -> list[tarfile.TarInfo]:
    """Every member, refusing absolute paths, ``..``, links out of the tree and device files."""
    members = tar.getmembers()
    for m in members:
        parts = Path(m.name).parts
        if m.name.startswith("/") or Path(m.name).is_absolute() or ".." in parts:
            raise Px4NotFoundError(f"tarball {tarball}: unsafe member path {m.name!r} (refused)")
        if m.issym() or m.islnk():
            target = m.linkname
            base = Path(m.name).parent if m.issym() else Path()
            inside = os.path.normpath(base / target)
            if target.startswith("/") or inside == ".." or inside.startswith("../"):
                raise Px4NotFoundError(
                    f"tarball {tarball}: link {m.name!r} -> {target!r} leaves the tree (refused)"
                )
        elif not (m.isfile() or m.isdir()):
            raise Px4NotFoundError(f"tarball {tarball}: special file {m.name!r} (refused)")
    return members


def unpack_tarball(tarball: Path, cache: Path | None = None) -> Path:
    """Unpack ``tarball`` once into ``cache/<version>-<sha256[:12]>`` and return that folder.

    A second call (or another process) finds the folder and reuses it. Unpacking goes to a
    temporary folder beside it, renamed into place when complete; a process that loses the race
    drops its copy. Raises Px4NotFoundError for an unreadable or unsafe tarball.
    """
    cache = cache or cache_root()
    try:
        digest = _sha256(tarball)[:12]
    except OSError as exc:
        raise Px4NotFoundError(f"tarball {tarball}: {exc.strerror or exc}") from exc
    version = _version_in(tarball.name)
    final = cache / (f"{version}-{digest}" if version else digest)
    if final.is_dir():
        return final
    cache.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{digest}-", dir=cache))
    try:
        try:
            with tarfile.open(tarball, "r:*") as tar:
                members = _check_members(tar, tarball)
                tar.extractall(tmp, members=members, filter="data")
        except (tarfile.TarError, OSError, EOFError) as exc:
            raise Px4NotFoundError(f"tarball {tarball}: cannot unpack ({exc})") from exc
        try:
            tmp.rename(final)
        except OSError:
            if not final.is_dir():  # not a lost race: a real error
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def shared_tarballs(shared: Path | None = None) -> list[Path]:
    """The ``px4_sitl_v*.tar.gz`` in ``../shared/px4/``, oldest version first."""
    d = shared or SHARED_DIR
    found = [p for p in d.glob("px4_sitl_v*.tar.gz") if p.is_file() and _version_in(p.name)]

    def key(p: Path) -> tuple[int, ...]:
        return tuple(int(x) for x in re.findall(r"\d+", _version_in(p.name) or "")[:3])

    return sorted(found, key=key)


def _tarball_build(tarball: Path, label: str, cache: Path | None) -> Px4Build:
    """The build in ``tarball``, unpacked once into the cache; raises Px4NotFoundError."""
    unpacked = unpack_tarball(tarball, cache)
    b, why = _dir_build(unpacked, f"{label} {tarball}, unpacked in")
    if b is None:
        raise Px4NotFoundError(why)
    hint = _version_in(tarball.name) or b.version_hint
    return replace(b, source=f"{label} {tarball}", version_hint=hint)


@dataclass(frozen=True)
class Px4Places:
    """Where the user's environment points evade for PX4, read once by the entry point.

    dir: ``EVADE_PX4_DIR`` (a build folder); tarball: ``EVADE_PX4_TARBALL``; version:
    ``EVADE_PX4_VERSION`` (a release line). None: unset.
    """

    dir: str | None = None
    tarball: str | None = None
    version: str | None = None

    @classmethod
    def from_environ(cls, environ: Mapping[str, str]) -> Px4Places:
        """The three ``EVADE_PX4_*`` of ``environ`` (empty values count as unset)."""
        return cls(
            environ.get("EVADE_PX4_DIR") or None,
            environ.get("EVADE_PX4_TARBALL") or None,
            environ.get("EVADE_PX4_VERSION") or None,
        )


NOWHERE = Px4Places()
"""No ``EVADE_PX4_*`` set: ``--px4-dir`` and the shared tarballs only."""


def asked_version(version: str | None = None, places: Px4Places = NOWHERE) -> str | None:
    """The version asked for: ``version`` (``--px4-version``), else ``EVADE_PX4_VERSION``
    (``places.version``), else None; parsed by :func:`parse_version` (raises
    :class:`Px4VersionError`)."""
    text = version if version not in (None, "") else places.version
    return parse_version(text) if text else None


def _what(b: Px4Build) -> str:
    return f"PX4 {b.version_hint}" if b.version_hint else "PX4 of unknown version"


def _pick(
    px4_dir: str | Path | None, asked: str | None, cache: Path | None, places: Px4Places
) -> tuple[Px4Build | None, list[str]]:
    if px4_dir is not None and str(px4_dir) != "":
        b, why = _dir_build(Path(px4_dir).expanduser(), "--px4-dir")
        if b is not None and asked and not _matches(b, asked):
            return None, [f"--px4-dir {px4_dir} holds {_what(b)}, not {asked}"]
        return b, [why]
    tried: list[str] = []
    env_dir = places.dir
    if env_dir:
        b, why = _dir_build(Path(env_dir).expanduser(), "EVADE_PX4_DIR")
        if b is None:
            return None, [why]  # a given place without a PX4: an error, not a fall-through
        if not asked or _matches(b, asked):
            return b, []
        tried.append(f"EVADE_PX4_DIR {env_dir} holds {_what(b)}")
    else:
        tried.append("no --px4-dir, EVADE_PX4_DIR unset")
    env_tar = places.tarball
    if env_tar:
        tarball = Path(env_tar).expanduser()
        if not tarball.is_file():
            return None, [*tried, f"EVADE_PX4_TARBALL {tarball}: not found"]
        name_v = _version_in(tarball.name)
        named = Px4Build(tarball, tarball, tarball, "", name_v)
        if not asked or name_v is None or _matches(named, asked):
            try:
                b = _tarball_build(tarball, "EVADE_PX4_TARBALL", cache)
            except Px4NotFoundError as exc:
                return None, [*tried, str(exc)]
            if not asked or _matches(b, asked):
                return b, tried
            name_v = b.version_hint
        tried.append(f"EVADE_PX4_TARBALL {tarball} holds PX4 {name_v or 'of unknown version'}")
    want = asked or DEFAULT_VERSION
    for tarball in reversed(shared_tarballs()):  # newest patch release of the line first
        named = Px4Build(tarball, tarball, tarball, "", _version_in(tarball.name))
        if _matches(named, want):
            try:
                return _tarball_build(tarball, "tarball", cache), tried
            except Px4NotFoundError as exc:
                return None, [*tried, str(exc)]
    if want == DEFAULT_VERSION and not asked:
        tried.append(f"tarball {DEFAULT_TARBALL}: not found")
    else:
        tried.append(f"tarball {SHARED_DIR}/px4_sitl_v{want}*.tar.gz: not found")
    return None, tried


def find_px4(
    px4_dir: str | Path | None = None,
    *,
    version: str | None = None,
    cache: Path | None = None,
    places: Px4Places = NOWHERE,
) -> Px4Build | None:
    """The PX4 build the rules of this module pick, or None (see :func:`require_px4`); an
    unknown version still raises :class:`Px4VersionError`."""
    return _pick(px4_dir, asked_version(version, places), cache, places)[0]


def require_px4(
    px4_dir: str | Path | None = None,
    *,
    version: str | None = None,
    cache: Path | None = None,
    places: Px4Places = NOWHERE,
) -> Px4Build:
    """The PX4 build the rules of this module pick; raises Px4NotFoundError with one line: where
    it looked, why not.

    px4_dir: the ``--px4-dir`` argument (None: not given); version: ``--px4-version`` (None:
    ``EVADE_PX4_VERSION``, else the default rules); cache: the unpack folder (default
    :func:`cache_root`); places: the ``EVADE_PX4_*`` the entry point read (:class:`Px4Places`).
    """
    asked = asked_version(version, places)
    build, tried = _pick(px4_dir, asked, cache, places)
    if build is None:
        what = f"PX4 SITL {asked} build" if asked else "PX4 SITL build"
        raise Px4NotFoundError(f"no {what} found: " + "; ".join(t for t in tried if t))
    return build


def find_builds(
    px4_dir: str | Path | None = None, *, cache: Path | None = None, places: Px4Places = NOWHERE
) -> tuple[list[Px4Build], list[str]]:
    """Every PX4 build found (``--px4-dir``, ``EVADE_PX4_DIR``, ``EVADE_PX4_TARBALL``, each
    shared tarball, unpacked once), each once, with the places that held none (one line each)."""
    builds: list[Px4Build] = []
    problems: list[str] = []
    folders: list[tuple[str, str | None]] = [
        ("--px4-dir", str(px4_dir) if px4_dir not in (None, "") else None),
        ("EVADE_PX4_DIR", places.dir),
    ]
    for label, d in folders:
        if d is not None:
            b, why = _dir_build(Path(d).expanduser(), label)
            builds.extend([b] if b else [])
            problems.extend([] if b else [why])
    env_tar = places.tarball
    tarballs = [("EVADE_PX4_TARBALL", Path(env_tar).expanduser())] if env_tar else []
    tarballs += [("tarball", t) for t in shared_tarballs()]
    for label, t in tarballs:
        try:
            if not t.is_file():
                raise Px4NotFoundError(f"{label} {t}: not found")
            builds.append(_tarball_build(t, label, cache))
        except Px4NotFoundError as exc:
            problems.append(str(exc))
    unique: dict[Path, Px4Build] = {}
    for b in builds:
        unique.setdefault(b.root, b)
    return list(unique.values()), problems


@lru_cache(maxsize=8)
def _metadata(path: Path, mtime_ns: int) -> dict[str, dict[str, Any]]:
    with lzma.open(path, "rt", encoding="utf-8") as f:
        doc = json.load(f)
    out: dict[str, dict[str, Any]] = {}
    for p in doc["parameters"]:
        entry = {k: v for k, v in p.items() if k != "name"}
        out[p["name"]] = entry
    return out


def params_metadata(build: Px4Build) -> dict[str, dict[str, Any]]:
    """PX4's own parameter metadata of ``build``: name → {type, default, min, max, units, ...}.

    Read from ``etc/extras/parameters.json.xz`` (lzma'd JSON ``{"version": 1, "parameters":
    [{"name", "type": "Int32" | "Float", "default", "group", "shortDesc", "min", "max", "units",
    "values", "rebootRequired", ...}]}``, written by PX4's ``Tools/px4params``). Defaults are the
    compiled ones; airframe files (``param set-default``) are not applied. Raises
    FileNotFoundError if the build has no metadata.
    """
    path = build.params_json
    with contextlib.suppress(OSError):
        return dict(_metadata(path, path.stat().st_mtime_ns))
    raise FileNotFoundError(f"no parameter metadata at {path}")
