"""benchmarks/bench_emulator_step.py: bad arguments are one line; the wake-up mode measures what
it says (a positive CPU per wake-up for the wake-ups asked)."""

from __future__ import annotations

import asyncio

import pytest

from benchmarks import bench_emulator_step as bench


@pytest.mark.parametrize(
    "argv", [["--wakeups", "0"], ["--paced", "0"], ["--steps", "0"], ["--seconds", "-1"]]
)
def test_bad_arguments_are_one_line(argv: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    assert bench.main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("error:") and "\n" not in err


@pytest.mark.network  # binds four loopback UDP sockets
def test_wakeups_are_counted() -> None:
    row = asyncio.run(bench.measure_wakeups(50, delay_s=1e-4))
    assert row["wakeups"] == 50
    assert row["cpu_us_per_wakeup"] > 0
    assert row["wall_us_per_wakeup"] >= 100  # each sleep lasts at least its 0.1 ms
