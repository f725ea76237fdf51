"""Conformance suite: the same cases against the emulated PX4 (default) or PX4 SITL.

``pytest tests/conformance`` starts the emulator as a subprocess on loopback ports of its own.
``pytest tests/conformance --autopilot udpin://0.0.0.0:14540`` runs against a PX4 SITL
fixed-wing that is already running (``make px4_sitl gz_rc_cessna``); emulator-only cases skip.
The ``EVADE_AUTOPILOT`` environment variable does the same as the option.
"""

from __future__ import annotations

import contextlib
import os
import socket
from collections.abc import Iterator
from dataclasses import dataclass

import pytest

from sim_bridge.px4emu.runner import EmulatorConfig, EmulatorProcess, with_ports


def pytest_addoption(parser: pytest.Parser) -> None:
    """``--autopilot URL``: run against a real PX4 instead of the emulator."""
    with contextlib.suppress(ValueError):  # already registered by tests/conftest.py
        parser.addoption(
            "--autopilot", default=None,
            help="MAVSDK URL of a running PX4 SITL (e.g. udpin://0.0.0.0:14540); "
            "default: start the emulator",
        )  # fmt: skip


def _ports_free(base: int) -> bool:
    for port in (base, base + 10, base + 40, base + 60):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    return True


def free_port_block() -> int:
    """A base port whose block (base, +10, +40, +60) is free on loopback."""
    start = 30000 + (os.getpid() % 200) * 100
    for k in range(100):
        base = 30000 + (start - 30000 + 100 * k) % 30000
        if _ports_free(base):
            return base
    raise RuntimeError("no free UDP port block")


@dataclass
class Target:
    """Where the autopilot under test listens.

    ``mavsdk_url`` for MAVSDK, ``host``/``port`` for a pymavlink ``udpin`` socket, and the
    emulator process (None against PX4 SITL).
    """

    mavsdk_url: str
    host: str
    port: int
    process: EmulatorProcess | None

    @property
    def is_emulator(self) -> bool:
        """True when the target is the emulator."""
        return self.process is not None


def _option(config: pytest.Config) -> str | None:
    try:
        value = config.getoption("--autopilot")
    except ValueError:
        value = None
    return value or os.environ.get("EVADE_AUTOPILOT")


def start_emulator(**overrides: object) -> tuple[EmulatorProcess, int]:
    """An emulator subprocess on a free port block (1 vehicle unless overridden)."""
    base = free_port_block()
    cfg = with_ports(EmulatorConfig(**{"vehicles": 1, "speed_factor": 1.0, **overrides}), base)
    proc = EmulatorProcess(cfg)
    proc.start()
    return proc, base


@pytest.fixture(scope="session")
def autopilot(request: pytest.FixtureRequest) -> Iterator[Target]:
    """The autopilot under test (the emulator at K = 1 by default)."""
    url = _option(request.config)
    if url:
        hostport = url.split("://", 1)[-1]
        host, _, port = hostport.rpartition(":")
        yield Target(url, host or "0.0.0.0", int(port), None)
        return
    proc, base = start_emulator()
    try:
        yield Target(f"udpin://127.0.0.1:{base}", "127.0.0.1", base, proc)
    finally:
        proc.stop()


@pytest.fixture
def emulator_only(autopilot: Target) -> None:
    """Skip against PX4 SITL."""
    if not autopilot.is_emulator:
        pytest.skip("emulator-only case")
