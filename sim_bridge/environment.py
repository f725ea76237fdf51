"""What the emulator's and the HIL simulator's command line (``python -m sim_bridge``) reads from
the environment, in one place: nothing below the command line reads it (settings are passed down).

* ``PX4_SIM_SPEED_FACTOR`` — K when no ``--speed-factor`` is given, as PX4 SITL reads it
  (``ROMFS/px4fmu_common/init.d-posix/rcS``);
* ``EVADE_EMU_STATE_LOG`` — the ground-truth log folder (:mod:`sim_bridge.px4emu.state_log`).

The signing key (``EVADE_EMULATOR_SIGNING_KEY``) and the parent's pid (``EVADE_PARENT_PID``) are
read in ``sim_bridge/__main__.py`` itself, where they are used.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace

from sim_bridge.px4emu.emulator import EmulatorConfig
from sim_bridge.px4emu.state_log import ENV as STATE_LOG_ENV


def speed_factor(default: float = 1.0) -> float:
    """``PX4_SIM_SPEED_FACTOR`` if set and a positive number, else ``default``."""
    raw = os.environ.get("PX4_SIM_SPEED_FACTOR")
    if raw is None:
        return default
    try:
        value = float(raw)
    except ValueError:
        return default
    return value if math.isfinite(value) and value > 0 else default


def with_state_log(config: EmulatorConfig) -> EmulatorConfig:
    """``config`` with the ground-truth log folder of ``EVADE_EMU_STATE_LOG``, when set."""
    folder = os.environ.get(STATE_LOG_ENV)
    return replace(config, state_log_dir=folder) if folder else config
