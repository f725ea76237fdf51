"""End to end through the wire: two emulated PX4s, the ground station, MAVSDK, the run store.

Checks every phase transition of the episode process, the flight mode each vehicle reports
in each phase, and the store's rows, for fixed-rule episodes and for Sarsa learning.
"""

import asyncio

import pytest

from groundstation.episode_types import Phase
from groundstation.link_types import LinkError, LinkSettings
from groundstation.vehicle_link import VehicleLink
from harness.flight.fly import fly
from harness.flight.provision import emulated_vehicles
from harness.runs.store import RunStore
from tests.emulated_config import emulated_evade_config
from tests.load_aborts import is_load_abort, without_go_arounds

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

pytest.importorskip("mavsdk.asyncio")

PHASES = [Phase.MISSION_LOITER, Phase.OFFBOARD, Phase.DECIDE, Phase.END, Phase.RETURN]
MODES = {
    "mission_loiter": "MISSION",
    "offboard": "OFFBOARD",
    "decide": "OFFBOARD",
    "return": "MISSION",
}


@pytest.fixture(scope="module")
def cfg():
    c = emulated_evade_config(speed_factor=10.0, connect_timeout=20.0)
    with emulated_vehicles(c):
        yield c


def _stale(ep) -> bool:
    """Aborted because the ground station fell behind its own telemetry near an ending's
    boundary (groundstation/freshness.py): what a machine whose cores are busy gets, stored as
    ABORT with its reason and never counted."""
    return is_load_abort(ep.stats.ending.name, ep.transitions[-1].detail)


def _check(result, store, phase, policy):
    assert result.status == "done"
    flown = [ep for ep in result.episodes if not _stale(ep)]
    assert flown, [ep.transitions[-1].detail for ep in result.episodes]  # one at least
    for ep in flown:
        assert ep.stats.ending.name in ("GOAL", "COLLISION", "ATTACK", "OUT", "TIMEOUT"), (
            ep.transitions
        )
        assert [t.phase for t in without_go_arounds(ep.transitions)] == PHASES
        times = [t.time for t in ep.transitions]
        assert times == sorted(times)  # autopilot time, monotonic
        assert ep.stats.steps >= 1 and ep.stats.sim_time > 0
        for vehicle, ph, mode in ep.modes:
            assert mode == MODES[ph], (vehicle, ph, mode)
    rows = store.episodes(result.run_id)
    assert len(rows) == len(result.episodes)
    assert {r["via"] for r in rows} == {"mavlink"} and {r["phase"] for r in rows} == {phase}
    assert {r["policy"] for r in rows} == {policy}
    assert [r["ending"] for r in rows] == [ep.stats.ending.name.lower() for ep in result.episodes]
    assert store.run(result.run_id).via == "mavlink"


def test_fixed_rule_and_learning_through_mavsdk(cfg, tmp_path):
    with RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(
            asyncio.wait_for(fly(cfg, policy="fixed-rule", episodes=3, store=store), 300)
        )
        _check(res, store, "test", "fixed-rule")
        assert res.realtime_factor > 0.0  # its size depends on the load: `make bench`'s number
        res = asyncio.run(
            asyncio.wait_for(fly(cfg, policy="learned", episodes=2, store=store, train=True), 300)
        )
        _check(res, store, "train", "sarsa")
        assert res.weights and (tmp_path / res.run_id / "weights.npz").exists()
        flown = [ep for ep in res.episodes if not _stale(ep)]
        assert all(ep.stats.mean_q == ep.stats.mean_q for ep in flown)  # Q recorded


def test_a_missed_entry_goes_around_through_mavsdk_and_the_last_miss_is_not_counted(cfg, tmp_path):
    """Every approach misses a 1 m tolerance: the first flies both UAVs back to their loiter
    circles in AUTO.MISSION and the second approach leaves them in OFFBOARD again; the second
    miss is the episode's ABORT, and the next episode starts from the circles as usual."""
    from harness.config import with_overrides

    tight = with_overrides(cfg, {"link.entry_tolerance": 1.0, "link.entry_attempts": 2})
    with RunStore(tmp_path / "s.sqlite") as store:
        res = asyncio.run(
            asyncio.wait_for(fly(tight, policy="fixed-rule", episodes=1, store=store), 300)
        )
        rows = store.episodes(res.run_id)
    (ep,) = res.episodes
    assert ep.stats.ending.name == "ABORT" and [r["ending"] for r in rows] == ["abort"]
    phases = [t.phase for t in ep.transitions]
    assert phases == [Phase.MISSION_LOITER, Phase.OFFBOARD, Phase.RETURN, Phase.MISSION_LOITER,
                      Phase.OFFBOARD, Phase.ABORT], ep.transitions  # fmt: skip
    assert "go-around, approach 2 of 2" in ep.transitions[2].detail
    assert "from the drawn entry (tolerance 1 m)" in ep.transitions[-1].detail
    # each approach's snapshot: both in OFFBOARD (the go-around's MISSION came in between)
    assert [m for _, ph, m in ep.modes if ph == "offboard"] == ["OFFBOARD"] * 4
    assert without_go_arounds(ep.transitions)[1].phase is Phase.OFFBOARD


def test_a_vehicle_that_does_not_appear_names_its_url():
    from common.geodesy import GeoOrigin

    link = VehicleLink(
        LinkSettings("f", "udpin://127.0.0.1:25599", 1, connect_timeout=1.5), GeoOrigin()
    )

    async def go():
        try:
            await link.connect()
        finally:
            await link.close()

    with pytest.raises(LinkError, match=r"udpin://127\.0\.0\.1:25599.*no autopilot"):
        asyncio.run(asyncio.wait_for(go(), 30))
