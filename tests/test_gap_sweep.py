"""A deferred gap's endings, found on the tracks (groundstation/gap_sweep.py), and the ground
station's judging of them (groundstation/enemies.py ``judge_fresh``)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from agent.mdp import Ending, Scenario, check_ending
from common.types import VehicleState
from groundstation.enemies import Enemies
from groundstation.freshness import Freshness, StalePictureError
from groundstation.gap_sweep import first_ending, largest_hole, position_at
from groundstation.link_types import Telemetry


def _pass(t: float) -> tuple[tuple[float, float], tuple[float, float]]:
    """f flies East, e West, 30 m apart North–South: closest (30 m, inside the 40 m
    collision radius) at t = 15 s, 25 m/s each; (x, y) m of each."""
    return (100.0, 25.0 * t - 175.0), (130.0, 575.0 - 25.0 * t)


def _tracks(t0: float, t1: float, e_clock: float = 0.0) -> tuple[list, list]:
    f, e = [], []
    k = 0
    while t0 + 0.1 * k <= t1 + 1e-9:
        t = t0 + 0.1 * k
        (fx, fy), (ex, ey) = _pass(t)
        f.append((t, fx, fy))
        e.append((t - e_clock, ex, ey))
        k += 1
    return f, e


def test_position_at_interpolates_and_is_none_outside() -> None:
    track = [(1.0, 0.0, 0.0), (2.0, 10.0, -20.0)]
    assert position_at(track, 1.5) == (5.0, -10.0)
    assert position_at(track, 2.0) == (10.0, -20.0)
    assert position_at(track, 0.9) is None and position_at(track, 2.1) is None
    assert position_at([], 1.0) is None


def test_a_pass_through_inside_the_gap_is_found() -> None:
    """Judged at the gap's two ends alone the pass is missed (both 50 m or more apart);
    every sample inside it finds the collision, at the right time, through e's clock."""
    s = Scenario()
    t0, t1 = 13.9, 16.1  # a 2.2 s gap around the closest approach
    for end in (t0, t1):
        (fx, fy), (ex, ey) = _pass(end)
        assert check_ending(fx, fy, ex, ey, s) == Ending.NONE
    f, e = _tracks(10.0, 17.0, e_clock=-40.0)  # e's clock 40 s ahead of f's
    found = first_ending(f, [e], [-40.0], t0, t1, s)
    assert found is not None
    ending, tau = found
    assert ending == Ending.COLLISION
    (fx, fy), (ex, ey) = _pass(tau)
    assert ((fx - ex) ** 2 + (fy - ey) ** 2) ** 0.5 < s.collision_radius
    assert 14.0 <= tau <= 15.0  # the first sample inside the radius
    # e's samples are mapped through the offset: taken on e's own clock, none is in the gap
    assert first_ending(f, [e], [0.0], t0, t1, s) is None
    # nothing in a gap before the pass
    assert first_ending(f, [e], [-40.0], 11.0, 12.0, s) is None


def test_a_second_enemy_s_pass_inside_the_gap_is_found() -> None:
    """Two enemies: e far away, e2 passing through f inside the gap; the collision with e2
    is found (check_ending2), e2's samples through its own clock."""
    s = Scenario()
    f, e2 = _tracks(10.0, 17.0, e_clock=3.0)  # e2 on a clock 3 s behind f's
    e = [(t, 400.0, 500.0) for t, _, _ in f]  # e loitering far off, on f's clock
    found = first_ending(f, [e, e2], [0.0, 3.0], 13.9, 16.1, s)
    assert found is not None and found[0] == Ending.COLLISION
    assert 14.0 <= found[1] <= 15.0
    assert first_ending(f, [e, e2], [0.0, 3.0], 10.0, 12.0, s) is None


def test_largest_hole() -> None:
    track = [(1.0, 0, 0), (1.1, 0, 0), (1.9, 0, 0), (2.0, 0, 0)]
    assert largest_hole(track, 1.0, 2.0) == pytest.approx(0.8)
    assert largest_hole(track, 2.0, 3.0) == pytest.approx(1.0)  # nothing in it


class _Link:
    def __init__(self, name: str) -> None:
        self.tel = Telemetry()
        self.settings = SimpleNamespace(name=name)

    def sample(self, wall: float, t: float, x: float, y: float) -> None:
        self.tel.time = self.tel.pos_time = t
        self.tel.clock_log.append((wall, t))
        self.tel.track.append((t, x, y))
        self.xy = (x, y)

    def state(self) -> VehicleState:
        return VehicleState(self.xy[0], self.xy[1], 100.0, 25.0, 0.0, self.tel.time or 0.0)


class _Station(Enemies):
    def __init__(self) -> None:
        self.s = Scenario()
        self.f, self.e = _Link("f"), _Link("e")
        self._more = []
        self.fresh = Freshness(self.s, max_age=0.25, wall=lambda: 0.0)


def _fly(st: _Station, t_from: float, t_to: float, e_stuck: tuple[float, float] | None) -> None:
    """Both UAVs' samples at 10 Hz from ``t_from`` to ``t_to`` (f's clock, e's 40 s ahead);
    e's samples between ``e_stuck`` = (a, b) come only at b (late, in one burst)."""
    late = []
    k = 0
    while t_from + 0.1 * k <= t_to + 1e-9:
        t = t_from + 0.1 * k
        (fx, fy), (ex, ey) = _pass(t)
        if e_stuck is not None and e_stuck[0] < t < e_stuck[1]:
            late.append((t, ex, ey))
        else:
            for lt, lx, ly in late:  # the burst: judged with f's picture of now
                st.e.sample(t, lt + 40.0, lx, ly)
                st.judge_fresh() and st.ending_now()
            late = []
            st.e.sample(t, t + 40.0, ex, ey)
        st.f.sample(t, t, fx, fy)
        if st.judge_fresh() and st.ending_now() != Ending.NONE:
            return
        k += 1


def test_the_ground_station_finds_the_collision_of_a_late_enemy() -> None:
    st = _Station()
    _fly(st, 10.0, 12.0, None)
    st.start_freshness()
    assert abs(st.fresh.offset - (-40.0)) < 0.11  # the median of the arrivals
    # e's samples stuck from 13.8 s to 16.2 s of f's clock: the pass inside the stall
    _fly(st, 12.1, 17.0, (13.8, 16.2))
    assert st.fresh.deferred > 0  # near the radius, e too old: waited for
    assert st._swept is not None and st._swept[0] == Ending.COLLISION
    assert st.ending_now() == Ending.COLLISION
    # the same without the sweep (the fresh picture alone) shows the two 60 m apart
    (fx, fy), (ex, ey) = _pass(16.2)
    assert check_ending(fx, fy, ex, ey, st.s) == Ending.NONE


def test_a_hole_in_a_track_near_a_boundary_cannot_be_told() -> None:
    st = _Station()
    _fly(st, 10.0, 12.0, None)
    st.start_freshness()
    _fly(st, 12.1, 13.5, None)
    for k in range(1, 36):  # e's clock goes on from 13.6 s, its positions never come (lost)
        t = 13.5 + 0.1 * k
        st.e.tel.time = t + 40.0
        st.e.tel.clock_log.append((t, t + 40.0))
        st.f.sample(t, t, *_pass(t)[0])
        st.judge_fresh()
    assert st.fresh.deferred > 0
    t = 17.1  # a position of e again: fresh, near the radius, after a hole since the last judged
    st.e.sample(t, t + 40.0, *_pass(t)[1])
    st.f.sample(t, t, *_pass(t)[0])
    with pytest.raises(StalePictureError, match=r"e's positions have a hole of [23]\.\d\d s"):
        st.judge_fresh()
