"""Conformance suite: the same cases against the emulated PX4 (default) or PX4 SITL.

``pytest tests/conformance`` starts the emulator as a subprocess on loopback ports of its own.
``pytest tests/conformance --autopilot udpin://0.0.0.0:14540`` runs against a PX4 SITL
fixed-wing that is already running (``make px4_sitl gz_rc_cessna``); emulator-only cases skip.
The ``EVADE_AUTOPILOT`` environment variable does the same as the option.
"""

from __future__ import annotations

import contextlib
import json
import os
import socket
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from common.ports import BLOCK_API, BLOCK_API_BIND
from sim_bridge.px4emu.emulator import EmulatorConfig, EmulatorProcess, with_ports
from tests.conformance.behaviours import Autopilot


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


def api_partner(base: int) -> tuple[socket.socket, tuple[str, int]]:
    """A non-blocking UDP socket where the emulator of :func:`with_ports` (``base``) sends its API
    link (127.0.0.1:base), and where that link listens (127.0.0.1:base + 40), to send to. The
    caller closes the socket."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", base + BLOCK_API))
    sock.setblocking(False)
    return sock, ("127.0.0.1", base + BLOCK_API_BIND)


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


# --------------------------------------------------------------------------- differential
DIFF_SPEED_FACTOR = float(os.environ.get("EVADE_CONFORMANCE_K", "5"))
"""K of every autopilot in the differential suite (PX4 SIH lockstep; ~65 s of cases at K = 5)."""
PX4_LINES = ("1.16", "1.17")
"""The PX4 releases the suite runs against (harness.autopilots.locate.KNOWN_VERSIONS)."""
EMULATED = {"emulator": "1.16", "emulator-1.17": "1.17"}
"""The emulator's autopilots → the PX4 release each emulates (``python -m sim_bridge
--px4-version``, sim_bridge/px4emu/px4_release.py); "emulator" is v1.16, asked for by name (the
default is v1.17)."""
AUTOPILOTS = (*EMULATED, *(f"px4-{v}" for v in PX4_LINES))
"""The differential suite's autopilots in turn: the emulator as each release, then one real PX4
per line."""


def px4_line_of(name: str) -> str | None:
    """``"1.17"`` for the autopilot ``"px4-1.17"``; None for the emulator."""
    return name.removeprefix("px4-") if name.startswith("px4-") else None


def line_held_to(name: str) -> str:
    """The PX4 line whose recorded observations the autopilot ``name`` is checked against."""
    return px4_line_of(name) or EMULATED[name]


class DiffResults:
    """Observations of the differential cases, written to JSON after every record.

    Path: env ``EVADE_CONFORMANCE_JSON``, else ``conformance.json`` in pytest's base temp dir.
    Layout: ``{"autopilots": {name: info}, "observations": {name: {key: observation}}}``.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        self.data: dict = {"autopilots": {}, "observations": {}, "k": DIFF_SPEED_FACTOR}

    def autopilot(self, name: str, info: dict) -> None:
        """Record what is known about an autopilot (version, build)."""
        self.data["autopilots"][name] = info
        self._write()

    def record(self, name: str, key: str, observation: object) -> None:
        """Record one observation."""
        self.data["observations"].setdefault(name, {})[key] = observation
        self._write()

    def _write(self) -> None:
        self.path.parent.mkdir(parents=True, exist_ok=True)
        tmp = self.path.with_suffix(".tmp")
        tmp.write_text(json.dumps(self.data, indent=1, sort_keys=True, default=str))
        tmp.replace(self.path)


@pytest.fixture(scope="session")
def diff_results(tmp_path_factory: pytest.TempPathFactory) -> DiffResults:
    """The session's results collector."""
    env = os.environ.get("EVADE_CONFORMANCE_JSON")
    path = Path(env) if env else tmp_path_factory.getbasetemp() / "conformance.json"
    return DiffResults(path)


@contextlib.contextmanager
def _env(name: str, value: str) -> Iterator[None]:
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old


def _start_diff_emulator(name: str) -> tuple[Autopilot, EmulatorProcess]:
    from sim_bridge.px4emu.px4_release import release

    rel = release(EMULATED[name])
    # the emulator reads PX4_SIM_SPEED_FACTOR as PX4's rcS does (link-loss timeouts × K)
    with _env("PX4_SIM_SPEED_FACTOR", f"{DIFF_SPEED_FACTOR:g}"):
        proc, base = start_emulator(speed_factor=DIFF_SPEED_FACTOR, px4_version=rel.line)
    info = {
        "what": f"sim_bridge.px4emu (kinematic) emulating {rel.name}",
        "flight_sw_version": hex(rel.flight_sw_version),
    }
    return Autopilot(name, 1, base, base + 60, DIFF_SPEED_FACTOR, info), proc


@pytest.fixture(scope="module", params=AUTOPILOTS)  # PX4 gone before other modules
def diff_ap(
    request: pytest.FixtureRequest, diff_results: DiffResults,
    tmp_path_factory: pytest.TempPathFactory,
) -> Iterator[Autopilot]:  # fmt: skip
    """Each autopilot in turn: the emulator, then a real PX4 SITL of each line of
    :data:`PX4_LINES` (v1.16, v1.17; SIH airplane, instance ``EVADE_PX4_INSTANCE_BASE``), all at
    K = :data:`DIFF_SPEED_FACTOR`, booted on the runway."""
    t0 = time.monotonic()
    line = px4_line_of(request.param)
    if line is None:
        ap, proc = _start_diff_emulator(request.param)
        stop = proc.stop
    else:
        from harness.autopilots.sitl import Px4Sitl, Px4SitlConfig
        from tests.px4_helpers import INSTANCE_BASE, px4_build_or_skip

        build = px4_build_or_skip(version=line)
        sitl = Px4Sitl(Px4SitlConfig(
            build=build, run_dir=tmp_path_factory.mktemp("px4"), instances=[INSTANCE_BASE],
            simulator="sih", speed_factor=DIFF_SPEED_FACTOR,
        ))  # fmt: skip
        sitl.start()
        inst = sitl.instances[0]
        info = {"what": f"PX4 SITL {build.root} ({build.source}), SIH airplane 10041",
                "version": inst.version, "git_hash": inst.git_hash}  # fmt: skip
        ap = Autopilot(request.param, inst.sysid, 14540 + inst.index, 18570 + inst.index,
                       DIFF_SPEED_FACTOR, info)  # fmt: skip
        ap.state["build_root"] = str(build.root)
        stop = sitl.stop
    ap.info["boot_s"] = round(time.monotonic() - t0, 1)
    ap.state["t_start"] = time.monotonic()
    diff_results.autopilot(ap.name, ap.info)
    try:
        yield ap
    finally:
        ap.info["cases_s"] = round(time.monotonic() - ap.state["t_start"], 1)
        diff_results.autopilot(ap.name, ap.info)
        ap.close()
        stop()


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    """Every conformance case talks to an autopilot process over loopback UDP (tiers:
    tests/conftest.py); the differential cases against PX4 (``[px4-1.16-…]``, ``[px4-1.17-…]``)
    also need its build."""
    here = Path(__file__).parent
    for item in items:
        if here in Path(item.fspath).parents:
            item.add_marker(pytest.mark.network)
            item.add_marker(pytest.mark.process)
            # one xdist worker runs them all: one emulator and one PX4 per session, not two
            item.add_marker(pytest.mark.xdist_group("conformance"))
            if "[px4-" in item.nodeid:
                item.add_marker(pytest.mark.px4)
