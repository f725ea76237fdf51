"""common/interrupts.py: a SIGTERM or Ctrl-C that lands while compiled code takes its
arguments (numba's Generator unboxing runs Python) is raised once the call has returned."""

from __future__ import annotations

import signal

import numpy as np
import pytest

from common import interrupts
from harness.cli.commands.common import Terminated, on_sigterm, sigterm_as_interrupt


def test_an_interrupt_while_held_is_raised_at_the_release() -> None:
    interrupts.hold()
    interrupts.raise_or_defer(Terminated)  # inside: kept, not raised
    interrupts.raise_or_defer(KeyboardInterrupt)  # only the first one is kept
    assert interrupts.held()
    with pytest.raises(Terminated):
        interrupts.release()
    assert not interrupts.held()
    interrupts.hold()
    interrupts.release()
    with pytest.raises(KeyboardInterrupt):
        interrupts.raise_or_defer(KeyboardInterrupt)  # not held: at once


def test_the_sigterm_and_sigint_handlers_wait_for_the_release() -> None:
    # as an interactive run has it: a job started in the background of a non-interactive shell
    # inherits SIGINT ignored, and sigterm_as_interrupt leaves an ignored SIGINT ignored
    inherited = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        with sigterm_as_interrupt():
            assert signal.getsignal(signal.SIGINT) is interrupts.on_sigint
            interrupts.hold()
            on_sigterm(signal.SIGTERM, None)
            with pytest.raises(Terminated):
                interrupts.release()
            interrupts.hold()
            interrupts.on_sigint(signal.SIGINT, None)
            with pytest.raises(KeyboardInterrupt):
                interrupts.release()
        assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_an_ignored_sigint_stays_ignored() -> None:
    """A run started with SIGINT ignored (nohup, a background job) is not made interruptible."""
    inherited = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        with sigterm_as_interrupt():
            assert signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGINT, inherited)


def test_the_compiled_batch_and_the_noisy_model_step_hold_interrupts(monkeypatch) -> None:
    """The two calls that pass a Generator to compiled code from Python hold interrupts; an
    interrupt delivered inside either comes out after it."""
    from harness.config import load_config
    from harness.inprocess import batch
    from harness.inprocess.world import spawn_streams
    from sim_bridge.kinematic import KinematicParams, KinematicVehicle

    seen = []

    def fake_run_batch(*args) -> None:
        seen.append(interrupts.held())
        on_sigterm(signal.SIGTERM, None)  # as if SIGTERM landed in the unboxing

    monkeypatch.setattr(batch, "run_batch", fake_run_batch)
    with sigterm_as_interrupt(), pytest.raises(Terminated):
        batch._fast_batch(load_config(None), 2, "fixed-rule", spawn_streams(0), None, False)
    assert seen == [True]

    v = KinematicVehicle(KinematicParams(heading_noise=1.0, speed_noise=0.3))
    v.reset(x=0.0, y=0.0, height=100.0, speed=15.0, heading=0.0, rng=np.random.default_rng(1))
    compiled = v._entry_point(v.params)

    def step(*args) -> None:
        seen.append(interrupts.held())
        interrupts.raise_or_defer(KeyboardInterrupt)
        compiled(*args)

    v._compiled = step
    from common.types import AttitudeSetpoint

    with pytest.raises(KeyboardInterrupt):
        v.step(AttitudeSetpoint(0.0, 0.0, 0.0, 0.5), 0.1)
    assert seen == [True, True] and v.x[-1] > 0.0  # the step itself ran to its end
