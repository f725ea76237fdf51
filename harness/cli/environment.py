"""Every ``EVADE_*`` environment variable evade reads, read once, here, at the command line's edge,
and passed down as settings (library code reads none of these).

========================== ============================================================== =========
variable                   what                                                           default
========================== ============================================================== =========
EVADE_PROGRESS_EVERY       wall s between plain progress lines off a terminal (CI logs)   10
EVADE_STORE_BUSY_TIMEOUT   wall s a store write waits for another writer's lock           10
EVADE_PX4_DIR              a PX4 SITL build folder (``--px4-dir`` wins)                    —
EVADE_PX4_TARBALL          a PX4 SITL tarball to unpack into the cache                     —
EVADE_PX4_VERSION          the PX4 release line of ``--start-px4`` (``--px4-version`` wins)  newest
========================== ============================================================== =========

The three ``EVADE_PX4_*`` become one :class:`harness.autopilots.locate.Px4Places`, handed to the
commands that look for a PX4 build (``fly --start-px4``, ``doctor``); the process-level
variables of the children
(``EVADE_PARENT_PID``, ``EVADE_EMULATOR_SIGNING_KEY``, ``EVADE_EMU_STATE_LOG``,
``PX4_SIM_SPEED_FACTOR``) are set by evade for its own children, not by users.
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass

from harness.autopilots.locate import NOWHERE, Px4Places
from harness.runs.store import BUSY_TIMEOUT_S


@dataclass(frozen=True)
class Environment:
    """The user-facing ``EVADE_*`` settings of one ``evade`` invocation."""

    progress_every: float = 10.0
    """Wall s between plain progress lines when stderr is not a terminal."""
    store_busy_timeout: float = BUSY_TIMEOUT_S
    """Wall s a store write waits for another writer's lock before it fails."""
    px4: Px4Places = NOWHERE
    """EVADE_PX4_DIR, EVADE_PX4_TARBALL, EVADE_PX4_VERSION (where to find PX4 SITL builds)."""


def _seconds(environ: Mapping[str, str], name: str, default: float, top: float) -> float:
    """``environ[name]`` as seconds in [0, top], else ``default`` (a bad value is ignored, as an
    unset one: these tune waits, never results)."""
    try:
        value = float(environ.get(name, default))
    except ValueError:
        return default
    return value if math.isfinite(value) and 0.0 <= value <= top else default


def read_environment(environ: Mapping[str, str] | None = None) -> Environment:
    """The settings from ``environ`` (default: this process's environment)."""
    env = os.environ if environ is None else environ
    return Environment(
        progress_every=_seconds(env, "EVADE_PROGRESS_EVERY", 10.0, 86_400.0),
        store_busy_timeout=_seconds(env, "EVADE_STORE_BUSY_TIMEOUT", BUSY_TIMEOUT_S, 3600.0),
        px4=Px4Places.from_environ(env),
    )
