"""Bounded fuzzing in ``make test``: thousands of frames of each kind (random bytes, valid
frames of every message type with random/NaN/inf/extreme fields, truncated frames) against an
emulator subprocess (UDP, free loopback ports) and the HIL simulator (a TCP client playing
PX4). Each asserts: process alive, physics advancing, telemetry flowing, RSS growth bounded.
``make fuzz`` runs the same code for ≥ 1 M / ≥ 100 k frames (scripts/fuzz.py).
"""

from __future__ import annotations

import pytest

from scripts.fuzz import FrameSource, fuzz_emulator, fuzz_hil

pytestmark = [pytest.mark.network]  # tiers: tests/conftest.py

RSS_GROWTH_MAX_KB = 30 * 1024
"""RSS growth allowed over a bounded run, kB (measured: well under 2 MB)."""


def test_every_message_type_is_generated() -> None:
    src = FrameSource(0)
    frames = [src.frame("valid") for _ in range(400)]
    ids = {f[7] | f[8] << 8 | f[9] << 16 for f in frames if f[0] == 0xFD}
    assert len(ids) > 150


@pytest.mark.slow
def test_fuzz_emulator_bounded() -> None:
    s = fuzz_emulator(15_000, seed=11, check_every=5_000, log=lambda _: None)
    print(s.line())
    assert s.crashes == 0 and not s.failed_checks, s.failed_checks
    assert sum(s.frames.values()) >= 15_000 and s.checks >= 4
    assert s.rss_growth_kb < RSS_GROWTH_MAX_KB


@pytest.mark.slow
def test_fuzz_hil_simulator_bounded() -> None:
    # physics must advance after each burst by more than 0.2 s of simulation time within 5 s
    # (with a parser that fell behind garbage it advanced one step per lockstep timeout)
    s = fuzz_hil(9_000, seed=12, check_every=3_000, min_advance_us=200_000, log=lambda _: None)
    print(s.line())
    assert s.crashes == 0 and not s.failed_checks, s.failed_checks
    assert sum(s.frames.values()) >= 9_000 and s.checks >= 3
    assert s.rss_growth_kb < RSS_GROWTH_MAX_KB
