"""groundstation/takeoff_wait.py ``launched``: the takeoff wait ends in Hold only after the takeoff
was seen under way — the mode left Hold, or the vehicle climbed — never on the Hold that was
there before the command (v1.17's TECS reset ends in it; the stale Hold cut a PX4 v1.17
catapult launch short in CI). No socket, no process."""

from __future__ import annotations

from types import SimpleNamespace

from groundstation.takeoff_wait import TAKEOFF_CLIMB_M, launched


def _link(mode: str = "HOLD", in_air: bool = False, alt: float = 488.0) -> SimpleNamespace:
    return SimpleNamespace(tel=SimpleNamespace(mode=mode, in_air=in_air, alt=alt))


def test_the_hold_before_the_takeoff_does_not_end_the_wait() -> None:
    link = _link("HOLD")
    done = launched(link)  # the command was just acknowledged; the HEARTBEAT still says Hold
    link.tel.in_air = True  # a catapult launch reports in air at once
    assert not done()
    link.tel.mode = "TAKEOFF"  # the next HEARTBEAT
    link.tel.alt += 5.0
    assert not done()
    link.tel.mode = "HOLD"  # the climb-out done: PX4 loiters at the takeoff altitude
    assert done()


def test_a_climb_shows_the_takeoff_when_its_mode_was_never_seen() -> None:
    link = _link("HOLD")
    done = launched(link)
    link.tel.in_air = True
    link.tel.alt += TAKEOFF_CLIMB_M - 0.5
    assert not done()
    link.tel.alt += 1.0  # sparse HEARTBEATs at a high speed factor: TAKEOFF never seen
    assert done()


def test_in_hold_but_not_in_the_air_is_notlaunched() -> None:
    link = _link("MANUAL")
    done = launched(link)
    link.tel.mode = "HOLD"
    assert not done()  # left Hold (Manual) but on the ground
    link.tel.in_air = True
    assert done()
