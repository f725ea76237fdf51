"""The matched entry's route in (groundstation/entry_route.py), flown by the kinematic model
under the guidance law: from anywhere near either loiter circle, with any heading, each UAV
goes through its entry gate, close to its drawn entry point, without circling."""

import math

import numpy as np
import pytest

from agent.mdp import Scenario, bearing
from common.types import DesiredAttitude
from groundstation.entry_route import EntryRoute
from groundstation.guidance import guide_function
from sim_bridge.kinematic import KinematicParams, KinematicVehicle

S = Scenario()
LAW = guide_function()
DT = 0.05  # s


class DistanceOnly(EntryRoute):
    """The rule before 2026-12-18: the approach point counts only within 25 m."""

    def passed_point(self, st) -> bool:
        return math.hypot(st.x - self.point[0], st.y - self.point[1]) < self.CAPTURE_M


def _inside(x: float, y: float) -> bool:
    return 0.0 <= x <= S.width and 0.0 <= y <= S.length


def _fly(route: EntryRoute, x: float, y: float, heading: float, speed: float,
         params: KinematicParams, seed: int = 0, limit_s: float = 200.0):  # fmt: skip
    """(time s, distance m from the entry point) when the UAV is inside through its gate, or
    None after ``limit_s`` s."""
    v = KinematicVehicle(params)
    v.reset(x=x, y=y, height=S.height, speed=speed, heading=heading,
            rng=np.random.default_rng(seed))  # fmt: skip
    for _ in range(int(limit_s / DT)):
        st = v.state()
        inside = _inside(st.x, st.y)
        if inside and route.on_final:
            return st.time, math.hypot(st.x - route.entry[0], st.y - route.entry[1])
        tx, ty = route.target(st, inside)
        v.step(LAW(DesiredAttitude(speed, bearing(st.x, st.y, tx, ty), S.height), st), DT)
    return None


def test_a_start_that_pure_pursuit_circles_for_ever_goes_in():
    # found by the 600-start search of the module doc: f leaves its loiter 31 m from the
    # approach point, heading North, and circles it at 30-38 m under the distance rule alone
    start = (222.0, -49.0, 0.0, 15.0, KinematicParams())
    assert _fly(DistanceOnly((227.0, 0.0), (S.goal_f_x, S.goal_f_y)), *start) is None
    t, d = _fly(EntryRoute((227.0, 0.0), (S.goal_f_x, S.goal_f_y)), *start)
    assert t < 30.0 and d < 60.0


@pytest.mark.parametrize("who", ["f", "e"])
def test_every_start_near_the_loiter_circle_goes_in_near_its_entry(who):
    rng = np.random.default_rng(1)
    if who == "f":
        cx, cy, edge, goal = S.loiter_f_x, S.loiter_f_y, 0.0, (S.goal_f_x, S.goal_f_y)
        params = KinematicParams()
    else:  # the enemy, with its heading and speed noise
        cx, cy, edge, goal = S.loiter_e_x, S.loiter_e_y, S.length, (S.goal_e_x, S.goal_e_y)
        params = KinematicParams(heading_noise=1.0, speed_noise=0.2)
    times, offsets = [], []
    for k in range(200):
        entry_x = S.width / 2 + S.entry_lateral_f * rng.uniform(-1.0, 1.0)
        a, r = math.radians(rng.uniform(0.0, 360.0)), rng.uniform(0.0, 1.3 * S.loiter_radius)
        out = _fly(EntryRoute((entry_x, edge), goal), cx + r * math.cos(a), cy + r * math.sin(a),
                   rng.uniform(0.0, 360.0), rng.uniform(13.0, 17.0), params, seed=k)  # fmt: skip
        assert out is not None, (who, k)
        times.append(out[0])
        offsets.append(out[1])
    assert max(times) < 40.0 and max(offsets) < 100.0  # the station's entry tolerance: 250 m
