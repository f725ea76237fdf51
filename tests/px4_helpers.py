"""Shared helpers for tests against a real PX4 SITL build (harness.autopilots).

``px4_build_or_skip()`` skips a test with a one-line reason when no PX4 is found — except under
``CI=true``, where a missing PX4 fails the test. It picks the version env ``EVADE_PX4_VERSION``
names (``1.16`` | ``1.17``; unset: EVADE_PX4_DIR's, else v1.16: :mod:`harness.autopilots.locate`);
given the test's ``request`` it records that version as the test's ``px4_version`` user
property (JUnit XML, ``--report-log``); :func:`ran_against` names it for assert messages and
logs. ``INSTANCE_BASE`` (env ``EVADE_PX4_INSTANCE_BASE``, default 0) is the first PX4 instance
number tests may use; tests use ``INSTANCE_BASE`` and ``INSTANCE_BASE + 1`` only, so a
developer whose instances 0..1 are taken runs them with ``EVADE_PX4_INSTANCE_BASE=2``.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

import pytest

from harness.autopilots.locate import (
    KNOWN_VERSIONS,
    Px4Build,
    Px4NotFoundError,
    Px4Places,
    Px4VersionError,
    require_px4,
)

INSTANCE_BASE = int(os.environ.get("EVADE_PX4_INSTANCE_BASE", "0"))
PX4_VERSIONS = KNOWN_VERSIONS
"""The PX4 release lines a test parametrized by version runs against (v1.16, v1.17)."""


def env_places() -> Px4Places:
    """The ``EVADE_PX4_*`` of this process's environment now, as the ``evade`` command line reads
    them (:class:`harness.autopilots.locate.Px4Places`; tests set them with monkeypatch)."""
    return Px4Places.from_environ(os.environ)


def px4_build_or_skip(
    request: pytest.FixtureRequest | None = None, version: str | None = None
) -> Px4Build:
    """The PX4 build :func:`harness.autopilots.locate.require_px4` picks for ``version``
    (``"1.16"`` | ``"1.17"``: a test parametrized by :data:`PX4_VERSIONS`), else env
    ``EVADE_PX4_VERSION``; skip (fail in CI) if none, fail for an unknown version. With
    ``request``, the test's ``px4_version`` user property is set to the build's version."""
    version = version or os.environ.get("EVADE_PX4_VERSION") or None
    try:
        build = require_px4(version=version, places=env_places())
    except Px4VersionError as exc:
        pytest.fail(f"EVADE_PX4_VERSION: {exc}", pytrace=False)
    except Px4NotFoundError as exc:
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(f"CI=true and {exc}", pytrace=False)
        pytest.skip(str(exc))
    if request is not None:
        request.node.user_properties.append(("px4_version", build.version_hint or "unknown"))
    return build


def ran_against(build: Px4Build) -> str:
    """``PX4 SITL v1.17.0 (tarball …/px4_sitl_v1.17.0.tar.gz)``: what a test ran against."""
    return f"PX4 SITL {build.version_hint or 'of unknown version'} ({build.source})"


def expected_version(build: Px4Build) -> str:
    """The version AUTOPILOT_VERSION should report for ``build`` (``v1.16.0``): its name's."""
    if not build.version_hint:
        pytest.skip(f"{build.root}: no version in its name or binary to compare with")
    return build.version_hint


def instance_or_skip(offset: int = 0) -> int:
    """PX4 instance ``INSTANCE_BASE + offset``; skip (fail in CI) if its UDP ports are taken."""
    i = INSTANCE_BASE + offset
    busy = []
    for port in (14540 + i, 14580 + i, 18570 + i):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                busy.append(port)
    if busy:
        why = f"PX4 instance {i}: udp {busy} in use (another PX4? set EVADE_PX4_INSTANCE_BASE)"
        if os.environ.get("CI", "").lower() == "true":
            pytest.fail(why, pytrace=False)
        pytest.skip(why)
    return i


def pid_alive(pid: int) -> bool:
    """Whether ``pid`` is a live process (not gone, not a zombie) — /proc, no psutil."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no /proc: kill(0) said it exists
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def pids_with_arg(arg: str) -> list[int]:
    """PIDs whose command line contains ``arg`` (e.g. a run dir), from /proc/*/cmdline."""
    out = []
    for d in Path("/proc").glob("[0-9]*"):
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if any(arg.encode() in c for c in cmd) and int(d.name) != os.getpid():
            out.append(int(d.name))
    return [p for p in out if pid_alive(p)]


def wait_gone(pids: list[int], timeout: float) -> list[int]:
    """Poll until none of ``pids`` is alive or ``timeout`` s pass; the ones still alive."""
    deadline = time.monotonic() + timeout
    alive = [p for p in pids if pid_alive(p)]
    while alive and time.monotonic() < deadline:
        time.sleep(0.05)
        alive = [p for p in alive if pid_alive(p)]
    return alive
