"""Shared pytest options, the test tiers and per-worker resources.

Tiers (markers, registered in pyproject.toml; docs/testing.md):

* ``process`` — starts a child process (an emulator, PX4 SITL, ``evade`` as a command, a
  worker pool); ``network`` — opens an IP socket (loopback only); ``px4`` — needs a PX4 SITL
  build (``../shared/px4``); ``slow`` — takes more than ~30 s on its own.
* ``make test`` runs them all (CI). ``make test-fast`` runs ``-m "not process and not network"``
  with ``EVADE_TEST_FAST=1``, under which a test that opens an IP socket or starts a process
  anyway fails with a line that names the marker it lacks: the tier cannot silently rot.

Under pytest-xdist each worker ``gwN`` gets its own PX4 instance numbers
(``EVADE_PX4_INSTANCE_BASE`` = B + 2N, B = the variable's value when set, else 0; two
instances a worker, PX4 allows 0..9: with B = 4, two workers take 4..7 and leave 0..3 to a
measurement running beside the tests) and
picks its UDP port blocks at random (``common.ports.free_port_base``), so workers never share
a port. ``--autopilot URL`` runs tests/conformance against a real PX4 SITL.
"""

from __future__ import annotations

import multiprocessing.process
import os
import socket
import subprocess

import pytest

_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if _WORKER.startswith("gw"):
    # before any test module imports tests.px4_helpers (which reads it once)
    _base = int(os.environ.get("EVADE_PX4_INSTANCE_BASE") or 0)
    os.environ["EVADE_PX4_INSTANCE_BASE"] = str(_base + 2 * int(_WORKER[2:]))

if _WORKER:
    # an xdist worker inherits the controller's terminal width (COLUMNS); evade's own output
    # is then what a CI log gets without one (harness/report/terminal.py: 200 columns)
    os.environ.pop("COLUMNS", None)

FAST = os.environ.get("EVADE_TEST_FAST", "") == "1"
IP_FAMILIES = (socket.AF_INET, socket.AF_INET6)


def pytest_configure(config: pytest.Config) -> None:
    """The test run is an entry point: PX4s and emulators still registered at exit are stopped."""
    from common.processes import install_cleanup

    install_cleanup()


def pytest_addoption(parser):
    parser.addoption(
        "--autopilot",
        default=None,
        help="MAVSDK URL of a running PX4 SITL, e.g. udpin://0.0.0.0:14540 (default: the emulator)",
    )


class TierViolationError(RuntimeError):
    """A test of the fast tier opened an IP socket or started a process."""


@pytest.fixture(autouse=FAST)
def _fast_tier_guard(monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> None:
    """Under ``EVADE_TEST_FAST=1``: IP sockets and child processes raise :class:`TierViolationError`
    (Unix socket pairs, which asyncio's event loop uses, stay allowed)."""
    where = request.node.nodeid
    real_init = socket.socket.__init__

    def guarded_socket(self, family=-1, type=-1, proto=-1, fileno=None):
        if fileno is None and (family in IP_FAMILIES or family == -1):  # -1: AF_INET
            raise TierViolationError(f"{where} opens an IP socket: mark it `network`")
        real_init(self, family, type, proto, fileno)

    def guarded_popen(*args, **kwargs):
        raise TierViolationError(f"{where} starts a process: mark it `process`")

    monkeypatch.setattr(socket.socket, "__init__", guarded_socket)
    monkeypatch.setattr(subprocess, "Popen", guarded_popen)
    monkeypatch.setattr(os, "fork", guarded_popen)
    monkeypatch.setattr(os, "posix_spawn", guarded_popen)
    monkeypatch.setattr(multiprocessing.process.BaseProcess, "start", guarded_popen)
