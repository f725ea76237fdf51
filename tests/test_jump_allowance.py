"""The jump (plausibility) check's allowance (issue 23, item 4; docs/link_router.md).

The allowance of a position step is what the aircraft can fly in the gap of autopilot time
between the two samples: 3 × the fastest airspeed × (gap + the stamp's slack) + 50 m. It depends
on the vehicle's own clock and the limits only, never on the speed factor K: the same telemetry
gives the same verdicts at K = 1 and K = 25, through the frames' own times (a bare check) and
through MAVSDK's streams (the picture's ATTITUDE stamp) alike. Pure unit tests (fast tier).
"""

from __future__ import annotations

from collections.abc import Callable
from types import SimpleNamespace

import pytest

from common.geodesy import GeoOrigin
from groundstation.telemetry_picture import TelemetryPicture
from groundstation.trust import JUMP_MARGIN_M, STAMP_SLACK_S, StateCheck

ORIGIN = GeoOrigin()
# (autopilot s, x North m, y East m): 10 Hz at 20 m/s, a 10 s gap (200 m flown: possible), then
# one step of 150 m in 0.1 s (impossible at 60 m/s + 50 m), then normal flight again.
TRACK = (
    [(100.0 + 0.1 * i, 2.0 * i, 0.0) for i in range(50)]
    + [(114.9 + 0.1 * i, 298.0 + 2.0 * i, 0.0) for i in range(5)]
    + [(115.4, 456.0, 0.0)]
    + [(115.5 + 0.1 * i, 458.0 + 2.0 * i, 0.0) for i in range(5)]
)


def _verdicts_from_frames(k: float) -> list[str | None]:
    check = StateCheck(max_airspeed=20.0, speed_factor=k)
    out = []
    for t, x, y in TRACK:
        check.clock(t)
        check.position(t, x, y, 100.0)
        out.append(check.take_violation())
    return out


def _verdicts_from_streams(k: float) -> list[str | None]:
    pic = TelemetryPicture(ORIGIN, where=lambda: "vehicle f")
    pic.check.configure(max_airspeed=20.0, speed_factor=k)
    out = []
    for t, x, y in TRACK:
        lat, lon, alt = ORIGIN.to_global(x, y, 100.0)
        pic.on_attitude(SimpleNamespace(timestamp_us=round(t * 1e6), yaw_deg=0.0))
        pic.on_position(
            SimpleNamespace(latitude_deg=lat, longitude_deg=lon, absolute_altitude_m=alt)
        )
        out.append(pic.check.take_violation())
    return out


@pytest.mark.parametrize("verdicts", [_verdicts_from_frames, _verdicts_from_streams])
def test_the_same_telemetry_gives_the_same_verdict_at_k_1_and_k_25(
    verdicts: Callable[[float], list[str | None]],
) -> None:
    at1, at25 = verdicts(1.0), verdicts(25.0)
    assert at1 == at25  # the same steps flagged, with the same numbers in the same words
    flagged = [i for i, v in enumerate(at1) if v is not None]
    assert flagged == [55], at1  # the 10 s gap is possible, the 150 m in 0.1 s is not
    reason = at1[55]
    assert reason is not None and "position jumped 150 m in" in reason


def test_the_allowance_is_the_fastest_ground_speed_times_the_gap_plus_the_margin() -> None:
    for k in (1.0, 25.0):
        check = StateCheck(max_airspeed=20.0, speed_factor=k)
        check.position(10.0, 0.0, 0.0, 100.0)
        allowed = 3.0 * 20.0 * 2.0 + JUMP_MARGIN_M  # 2 s of autopilot time at 60 m/s: 170 m
        check.position(12.0, allowed, 0.0, 100.0)  # exactly what can be flown: possible
        assert check.take_violation() is None
        check.position(14.0, 2 * allowed + 1.0, 0.0, 100.0)
        assert check.take_violation() == (
            "position jumped 171 m in 2.00 s of autopilot time (at most 170 m possible)"
        )
        x = 2 * allowed + 1.0  # with the stamp's slack (MAVSDK's stream): 1 s more of flight
        check.position(15.0, x + 3.0 * 20.0 * (1.0 + STAMP_SLACK_S) + JUMP_MARGIN_M, 0.0, 100.0,
                       slack=STAMP_SLACK_S)  # fmt: skip
        assert check.take_violation() is None


def test_a_position_without_a_fresh_attitude_stamp_is_not_judged_on_it() -> None:
    """Both streams lost for 6 s, the position back first: its stamp (the last ATTITUDE, 6 s old)
    would give a gap of 0 s and flag 120 m as a jump; it is compared at the next fresh stamp."""
    pic = TelemetryPicture(ORIGIN, where=lambda: "vehicle f")
    pic.check.configure(max_airspeed=20.0, speed_factor=25.0)

    def position(x: float) -> None:
        lat, lon, alt = ORIGIN.to_global(x, 0.0, 100.0)
        pic.on_position(
            SimpleNamespace(latitude_deg=lat, longitude_deg=lon, absolute_altitude_m=alt)
        )

    pic.on_attitude(SimpleNamespace(timestamp_us=100_000_000, yaw_deg=0.0))
    position(0.0)
    position(120.0)  # 6 s later at 20 m/s, no ATTITUDE in between: not judged
    assert pic.check.take_violation() is None
    pic.on_attitude(SimpleNamespace(timestamp_us=106_100_000, yaw_deg=0.0))
    position(122.0)  # judged against x = 0 over 6.1 s (+ the slack): possible
    assert pic.check.take_violation() is None
    pic.on_attitude(SimpleNamespace(timestamp_us=106_200_000, yaw_deg=0.0))
    position(1122.0)  # 1 km in 0.1 s: impossible
    assert "position jumped 1000 m" in (pic.check.take_violation() or "")
