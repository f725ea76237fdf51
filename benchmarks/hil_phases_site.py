"""Per-phase thread CPU of the HIL simulator's step, from inside its process (issue 29 item 3).

Not imported by evade: :mod:`benchmarks.bench_hil_step` ``--phases`` copies this file as
``sitecustomize.py`` into a folder it puts first on the simulator child's ``PYTHONPATH``; Python
imports it at start-up. It wraps the step's phases (``Px4SimInstance._emit``, ``_wait``,
``_step`` and the calls inside them named below) with ``time.thread_time`` (the calling thread's
CPU, s) and, at exit, writes {phase: [CPU s, calls]} to ``$EVADE_HIL_PHASES``. A wrapped call
costs about a µs more, so the shares are what to read, not the sum.
"""

from __future__ import annotations

import atexit
import json
import os
import time
from collections import Counter, defaultdict
from typing import Any

_CPU: defaultdict[str, float] = defaultdict(float)
_CALLS: Counter[str] = Counter()

PHASES = (
    ("sim_bridge.px4sim.instance", "Px4SimInstance", "_emit", "emit"),
    ("sim_bridge.px4sim.step_frames", "StepFrames", "step", "emit: sensors and frames"),
    ("sim_bridge.px4sim.hil_link", "StreamLink", "send", "emit: send"),
    ("sim_bridge.px4sim.instance", "Px4SimInstance", "_wait", "wait"),
    ("sim_bridge.px4sim.hil_link", "StreamLink", "recv", "wait: recv"),
    ("sim_bridge.px4sim.instance", "Px4SimInstance", "_receive", "wait: parse"),
    ("sim_bridge.px4sim.instance", "Px4SimInstance", "_step", "step"),
    ("sim_bridge.dynamics", "JSBSimVehicle", "run_actuators", "step: run_actuators"),
    ("sim_bridge.dynamics", "JSBSimVehicle", "_check", "step: run_actuators: state read"),
    ("sim_bridge.px4sim.world_clock", "WorldClock", "wait_turn", "world clock: wait_turn"),
    ("sim_bridge.px4sim.world_clock", "WorldClock", "stepped", "world clock: stepped"),
)


def _timed(fn: Any, label: str) -> Any:
    clock = time.thread_time

    def timed(*args: Any, **kwargs: Any) -> Any:
        t0 = clock()
        try:
            return fn(*args, **kwargs)
        finally:
            _CPU[label] += clock() - t0
            _CALLS[label] += 1

    return timed


def _wrap(cls: type, name: str, label: str) -> None:
    setattr(cls, name, _timed(getattr(cls, name), label))


def _wrap_fdm_run(cls: type, label: str) -> None:
    """JSBSim's own ``run()`` (``JSBSimVehicle._run``, bound to each new FGFDMExec in
    ``reset``)."""
    reset = cls.reset

    def timed_reset(self: Any, *args: Any, **kwargs: Any) -> Any:
        out = reset(self, *args, **kwargs)
        self._run = _timed(self._run, label)
        return out

    cls.reset = timed_reset


def _dump() -> None:
    out = {label: [round(_CPU[label], 4), _CALLS[label]] for label in _CPU}
    with open(os.environ["EVADE_HIL_PHASES"], "w") as f:
        json.dump(out, f)


if os.environ.get("EVADE_HIL_PHASES"):
    import importlib

    for module, cls_name, method, label in PHASES:
        _wrap(getattr(importlib.import_module(module), cls_name), method, label)
    _wrap_fdm_run(importlib.import_module("sim_bridge.dynamics").JSBSimVehicle,
                  "step: run_actuators: JSBSim run()")  # fmt: skip
    atexit.register(_dump)
