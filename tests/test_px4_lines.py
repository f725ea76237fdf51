"""The PX4 release-line table of the ground station (groundstation/px4_lines.py): which line a
reported version gets, that only v1.17 on asks for the TECS reset before a takeoff, and
preflight's firmware row built on it."""

from __future__ import annotations

import pytest

from groundstation.preflight import Status, firmware_check
from groundstation.px4_lines import LINES, TESTED, known, px4_line
from harness.autopilots.locate import KNOWN_VERSIONS


@pytest.mark.parametrize(
    ("version", "line"),
    [
        ((1, 16, 0), "v1.16"),
        ((1, 16, 1), "v1.16"),
        ((1, 17, 0), "v1.17"),
        ((1, 18, 0), "v1.17"),  # newer: the newest line (the upstream TECS fixes are open)
        ((2, 0, 0), "v1.17"),
        ((1, 14, 0), "v1.16"),  # older: the oldest line
        (None, "v1.17"),  # no AUTOPILOT_VERSION: the newest, harmless on the others
    ],
)
def test_a_version_gets_its_line(version, line):
    assert px4_line(version).name == line


def test_only_v1_17_resets_tecs_and_for_longer_than_dt_max():
    assert px4_line((1, 16, 0)).tecs_reset_s == 0.0
    # TECS::DT_MAX = 1 s (src/lib/tecs/TECS.hpp): a pause longer than that re-initializes it
    assert px4_line((1, 17, 0)).tecs_reset_s > 1.0


def test_the_table_covers_the_builds_evade_ships_oldest_first():
    assert tuple(f"v{v}" for v in KNOWN_VERSIONS) == TESTED
    assert [line.since for line in LINES] == sorted(line.since for line in LINES)
    assert known((1, 17, 0)) and known((1, 16, 1)) and not known((1, 18, 0))
    assert all("src/" in line.why for line in LINES)  # each names its PX4 source


@pytest.mark.parametrize(
    ("version", "status", "says"),
    [
        ((1, 16, 0), Status.PASS, "v1.16.0 release"),
        ((1, 17, 0), Status.PASS, "TECS reset (2 s in MANUAL)"),
        ((1, 18, 0), Status.WARN, "untested line, flown as v1.17"),
        ((1, 15, 2), Status.WARN, "untested line, flown as v1.16"),
        ((1, 13, 3), Status.WARN, "older than v1.14.0"),
        (None, Status.FAIL, "no AUTOPILOT_VERSION"),
    ],
)
def test_preflight_firmware_row_knows_the_tested_lines(version, status, says):
    got, seen, expected = firmware_check(version, "release")
    assert got is status and says in seen, seen
    assert "v1.16 or v1.17" in expected
