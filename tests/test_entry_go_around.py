"""A matched entry that misses its draw is flown again: the go-around (groundstation/station.py
``GroundStation._approach``).

The departures are faked (each approach puts e where the test says); what is checked is the
station's own loop: a miss past ``entry_tolerance`` flies both UAVs back to their loiter
circles and tries the same draw again, an approach within it starts the episode, and the
last allowed miss is an :class:`EntryError` as before, its go-arounds in the transitions.
"""

from __future__ import annotations

import asyncio
from types import SimpleNamespace

import pytest

from agent.mdp import Ending
from common.types import VehicleState
from groundstation.episode_types import EntryError, Phase, StationSettings, WireEpisode
from groundstation.station import GroundStation
from groundstation.trust import StateCheck

ENTRY = (200.0, 30.0, 90.0, 215.0, 600.0, 270.0, 20.0)  # sample_entry's fx, fy, …, e_speed


class _Stream:
    error: BaseException | None = None

    def __init__(self) -> None:
        self.stops = 0

    async def stop(self) -> None:
        self.stops += 1


def _station(e_ys: list[float], attempts: int) -> tuple[GroundStation, list[str]]:
    """A station whose k-th approach leaves e at (215, e_ys[k]) m (drawn: (215, 600))."""
    gs = GroundStation.__new__(GroundStation)
    gs.settings = StationSettings(entry_tolerance=30.0, entry_attempts=attempts)
    gs.transitions, gs.log, gs._episode, gs._reboots = [], None, None, {}
    gs.observer, gs.agent, gs._routes = None, None, {}
    gs.stream_f, gs.stream_e = _Stream(), _Stream()  # type: ignore[assignment]
    calls: list[str] = []
    where = {"f": (200.0, 30.0), "e": (215.0, e_ys[0])}

    def link(name: str) -> SimpleNamespace:
        async def command(what: str) -> None:
            calls.append(f"{what} {name}")

        return SimpleNamespace(
            settings=SimpleNamespace(name=name), tel=SimpleNamespace(time=1.0, mode="OFFBOARD"),
            state=lambda: VehicleState(*where[name], 100.0, 15.0, 0.0, 1.0), reboots=0,
            check=StateCheck(), silent_for=lambda: 0.0, where=lambda: f"vehicle {name}",
            raise_failure=lambda: None, stop_offboard=lambda: command("stop_offboard"),
            start_mission=lambda: command("start_mission"),
        )  # fmt: skip

    gs.f, gs.e = link("f"), link("e")  # type: ignore[assignment]
    approaches = iter(e_ys)

    async def departures(entry: tuple[float, ...]) -> float:
        assert entry == ENTRY  # the same draw every approach
        where["e"] = (215.0, next(approaches))
        gs._drawn = {id(gs.f): (entry[0], entry[1]), id(gs.e): (entry[3], entry[4])}
        calls.append("depart")
        return entry[6]

    async def until(pred, what: str, **_: object) -> None:
        calls.append(f"until {what}")

    async def return_to_loiter(why: str = "") -> None:
        calls.append("return")
        gs._enter(Phase.RETURN, why)

    gs._matched_departures = departures  # type: ignore[method-assign]
    gs._until = until  # type: ignore[method-assign]
    gs.return_to_loiter = return_to_loiter  # type: ignore[method-assign]
    return gs, calls


def test_a_missed_entry_is_flown_again_and_the_next_approach_starts_the_episode() -> None:
    gs, calls = _station([660.0, 610.0], attempts=3)  # 60 m off, then 10 m
    ep = WireEpisode(stats=None)  # type: ignore[arg-type]
    assert asyncio.run(gs._approach(ep, ENTRY)) == 20.0
    assert calls.count("depart") == 2 and calls.count("return") == 1
    # between the two approaches: streams stopped, OFFBOARD left, missions resumed, loiter
    assert calls[calls.index("depart", 1) - 1] == "until mission loiter"
    assert {"stop_offboard f", "stop_offboard e", "start_mission f"} <= set(calls)
    assert gs.stream_f.stops == gs.stream_e.stops == 1
    (back,) = [t for t in gs.transitions if t.phase is Phase.RETURN]
    miss = "e entered 60 m from the drawn entry (tolerance 30 m)"
    assert back.detail == f"{miss}: go-around, approach 2 of 3"


def test_the_last_allowed_miss_aborts_as_before() -> None:
    gs, calls = _station([660.0, 700.0], attempts=2)
    ep = WireEpisode(stats=None)  # type: ignore[arg-type]
    with pytest.raises(EntryError, match=r"^e entered 100 m from the drawn entry"):
        asyncio.run(gs._approach(ep, ENTRY))
    assert calls.count("depart") == 2 and calls.count("return") == 1


def test_one_attempt_is_the_old_behaviour_and_within_tolerance_needs_none() -> None:
    gs, calls = _station([660.0], attempts=1)
    with pytest.raises(EntryError):
        asyncio.run(gs._approach(WireEpisode(stats=None), ENTRY))  # type: ignore[arg-type]
    assert calls.count("depart") == 1 and "return" not in calls
    gs, calls = _station([620.0], attempts=3)
    assert asyncio.run(gs._approach(WireEpisode(stats=None), ENTRY)) == 20.0  # type: ignore[arg-type]
    assert calls.count("depart") == 1 and "return" not in calls


def test_an_aborted_go_around_episode_is_not_counted() -> None:
    """Through run_episode: the misses end ABORT with the reason, the go-around logged."""
    gs, _ = _station([660.0, 700.0], attempts=2)

    async def fly(agent: object, ep: WireEpisode) -> None:
        ep.entry = ENTRY
        await gs._approach(ep, ENTRY)

    gs._fly = fly  # type: ignore[method-assign]
    ep = asyncio.run(gs.run_episode(None))  # type: ignore[arg-type]
    assert ep.stats.ending is Ending.ABORT
    last = [t.phase for t in ep.transitions][-3:]
    assert last == [Phase.RETURN, Phase.MISSION_LOITER, Phase.ABORT]
    assert "e entered 100 m" in ep.transitions[-1].detail
