"""Choosing a PX4 (issue 25): every build found with its version, ``--px4-version 1.16|1.17`` /
``EVADE_PX4_VERSION`` picking among them, each tarball unpacked once into its own cache folder,
``evade doctor``'s listing, and an unknown version as one line with exit 2.

Needs both tarballs in ``../shared/px4/`` (skipped without them, a failure under ``CI=true``).
No PX4 is started and no socket opened: only unpacking and reading builds.
"""

from __future__ import annotations

import os
import shutil
import tarfile
from pathlib import Path

import pytest

import harness.autopilots.locate as locate
from harness.autopilots.locate import (
    Px4NotFoundError,
    Px4VersionError,
    find_builds,
    find_px4,
    require_px4,
    shared_tarballs,
)
from harness.cli.main import main
from tests.px4_helpers import env_places, px4_build_or_skip, ran_against

pytestmark = [pytest.mark.px4]  # tiers: tests/conftest.py (no socket, no process)

ROOT = Path(__file__).resolve().parents[1]
BOTH = {"v1.16.0", "v1.17.0"}


@pytest.fixture
def cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A fresh evade cache; no PX4 env of the developer's leaks in; both tarballs there."""
    for name in ("EVADE_PX4_DIR", "EVADE_PX4_TARBALL", "EVADE_PX4_VERSION"):
        monkeypatch.delenv(name, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    have = {locate._version_in(t.name) for t in shared_tarballs()}
    if not have >= BOTH:
        why = f"need both PX4 tarballs in {locate.SHARED_DIR} (have {sorted(map(str, have))})"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and {why}", pytrace=False)
        pytest.skip(why)
    return tmp_path / "xdg" / "evade" / "px4"


def _no_more_unpacking(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*a: object, **k: object) -> None:
        raise AssertionError("unpacked a second time")

    monkeypatch.setattr(tarfile, "open", refuse)


def test_every_build_found_with_its_version_each_unpacked_once(cache, monkeypatch):
    builds, problems = find_builds(places=env_places())
    assert problems == []
    assert {b.version_hint for b in builds} == BOTH
    assert sorted(p.name.split("-")[0] for p in cache.iterdir()) == sorted(BOTH)  # by version
    for b in builds:
        assert b.root.parent.parent == cache and b.root.parent.name.startswith(b.version_hint)
        assert locate._tag_of(b.px4_bin) == b.version_hint  # the binary agrees with the name
        assert len(locate.params_metadata(b)) > 900
    stamps = {b.root: b.px4_bin.stat().st_mtime_ns for b in builds}
    _no_more_unpacking(monkeypatch)
    again, _ = find_builds(places=env_places())
    assert again == builds and {b.root: b.px4_bin.stat().st_mtime_ns for b in again} == stamps
    assert len(list(cache.iterdir())) == 2  # no temp folder left behind


@pytest.mark.parametrize(
    ("asked", "want"), [("1.16", "v1.16.0"), ("1.17", "v1.17.0"), ("v1.17.0", "v1.17.0")]
)
def test_px4_version_picks_and_unpacks_only_that_build_once(cache, monkeypatch, asked, want):
    b = require_px4(version=asked, places=env_places())
    assert (
        b.version_hint == want and b.source == f"tarball {locate.SHARED_DIR}/px4_sitl_{want}.tar.gz"
    )
    assert [p.name.split("-")[0] for p in cache.iterdir()] == [want]  # the other one untouched
    _no_more_unpacking(monkeypatch)
    assert (
        require_px4(version=asked, places=env_places())
        == b
        == find_px4(version=asked, places=env_places())
    )


def test_default_stays_v116_and_env_version_picks(cache, monkeypatch):
    assert locate.DEFAULT_VERSION == "1.16"
    assert require_px4(places=env_places()).version_hint == "v1.16.0"
    monkeypatch.setenv("EVADE_PX4_VERSION", "1.17")
    assert require_px4(places=env_places()).version_hint == "v1.17.0"
    assert (
        require_px4(version="1.16", places=env_places()).version_hint == "v1.16.0"
    )  # the argument wins


def test_px4_dir_and_env_dir_with_a_version(cache, tmp_path, monkeypatch):
    v17 = require_px4(version="1.17", places=env_places())
    # a source-tree-like folder: no version in its name, so the binary's tag tells it
    src = tmp_path / "build" / "px4_sitl_default"
    (src / "bin").mkdir(parents=True)
    (src / "bin" / "px4").symlink_to(v17.px4_bin)
    (src / "etc").symlink_to(v17.etc_dir)
    b = require_px4(src, version="1.17", places=env_places())
    assert b.source == "--px4-dir" and b.version_hint == "v1.17.0"
    with pytest.raises(Px4NotFoundError) as exc:
        require_px4(src, version="1.16", places=env_places())
    msg = str(exc.value)
    assert "\n" not in msg and str(src) in msg and "v1.17.0, not 1.16" in msg
    monkeypatch.setenv("EVADE_PX4_DIR", str(src))
    assert (
        require_px4(places=env_places()).root == src.resolve()
    )  # no version asked: EVADE_PX4_DIR, as before
    b16 = require_px4(version="1.16", places=env_places())  # asked: picked among the builds found
    assert b16.version_hint == "v1.16.0" and b16.source.startswith("tarball ")
    monkeypatch.setenv("EVADE_PX4_DIR", str(tmp_path / "nothing"))
    with pytest.raises(Px4NotFoundError, match=r"EVADE_PX4_DIR .*nothing: does not exist"):
        require_px4(
            version="1.16", places=env_places()
        )  # a given place without PX4: an error, no fall-through


@pytest.mark.parametrize("bad", ["1.15", "2", "latest", "1.18"])
def test_an_unknown_version_is_one_line(cache, bad):
    with pytest.raises(Px4VersionError) as exc:
        require_px4(version=bad, places=env_places())
    msg = str(exc.value)
    assert "\n" not in msg and repr(bad) in msg and "1.16, 1.17" in msg
    assert not cache.exists()  # refused before anything was unpacked


def test_a_missing_patch_release_names_where_it_looked(cache):
    with pytest.raises(Px4NotFoundError) as exc:
        require_px4(version="1.17.9", places=env_places())
    assert "\n" not in str(exc.value) and "px4_sitl_v1.17.9" in str(exc.value)


def test_doctor_lists_every_build_with_its_version(cache, capsys):
    rc = main(["doctor", "--no-emulator", "--px4-version", "1.17"])
    lines = capsys.readouterr().out.splitlines()
    assert rc in (0, 1)  # 1 if a port is taken by another run on this machine
    assert "px4 sitl builds found: 2" in lines
    listed = [ln for ln in lines if ln.startswith("px4 sitl build v")]
    assert len(listed) == 2
    assert listed[0].startswith("px4 sitl build v1.16.0: ") and not listed[0].endswith("(picked)")
    assert listed[1].startswith("px4 sitl build v1.17.0: ") and listed[1].endswith("(picked)")
    assert "px4 sitl version (from name): v1.17.0" in lines


@pytest.mark.parametrize(
    "argv",
    [
        ["doctor", "--no-emulator", "--px4-version", "1.15"],
        ["fly", "--config", "configs/px4_sitl.yaml", "--start-px4", "--px4-version", "1.15"],
    ],
)
def test_cli_unknown_version_is_one_line_and_exit_2(cache, capsys, tmp_path, monkeypatch, argv):
    monkeypatch.chdir(ROOT)
    rc = main([*argv, *(["--store", str(tmp_path / "s.sqlite")] if argv[0] == "fly" else [])])
    captured = capsys.readouterr()
    assert rc == 2
    assert captured.err.strip().count("\n") == 0, captured.err
    assert "unknown PX4 version '1.15': evade knows 1.16, 1.17" in captured.err
    assert not cache.exists()


def test_px4_build_or_skip_honours_evade_px4_version(cache, monkeypatch, request):
    monkeypatch.setenv("EVADE_PX4_VERSION", "1.17")
    b = px4_build_or_skip(request)
    assert b.version_hint == "v1.17.0"
    assert ("px4_version", "v1.17.0") in request.node.user_properties
    assert ran_against(b).startswith("PX4 SITL v1.17.0 (tarball ")
    monkeypatch.setenv("EVADE_PX4_VERSION", "1.5")
    with pytest.raises(pytest.fail.Exception, match="EVADE_PX4_VERSION: unknown PX4 version"):
        px4_build_or_skip()


def test_no_shared_tarball_of_the_line_names_it(cache, tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    shutil.copy(locate.DEFAULT_TARBALL, shared / locate.TARBALL_NAME)
    monkeypatch.setattr(locate, "SHARED_DIR", shared)
    assert require_px4(places=env_places()).version_hint == "v1.16.0"
    with pytest.raises(Px4NotFoundError, match=r"no PX4 SITL 1\.17 build found: .*px4_sitl_v1\.17"):
        require_px4(version="1.17", places=env_places())
