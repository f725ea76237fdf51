"""A matched entry's way in: loiter circle → approach point → entry point on the edge → goal.

Frame: X North, Y East, metres; headings degrees clockwise from North; speeds m/s.

The approach point lies ``approach`` m before the entry point on the line from the goal, so
the UAV crosses the edge heading for its goal, as every in-process episode starts. Pure
pursuit of a point by a vehicle whose turn radius (15 m/s at the guidance law's 25 deg/s:
34 m) exceeds the capture radius can settle into a circle around the point and never reach
it: the loiter circles reach the region's edge, so a UAV often leaves its loiter close to
the approach point with the wrong heading. The route therefore also counts the approach point
as passed once the UAV is beyond it along the approach line, near that line and heading along
it (measured with the kinematic model from 600 random starts near the loiter circle:
16 circled for 200 s with the distance rule alone, none with the passing rule;
``tests/test_entry_route.py``).
"""

from __future__ import annotations

import math

from agent.mdp import bearing
from common.types import VehicleState


class EntryRoute:
    """Where a UAV on its way to a matched entry should head, and when it will get there."""

    CAPTURE_M = 25.0
    """Within this distance (m) of the approach point it is passed."""
    PASS_BAND_M = 60.0
    """Beyond the approach point along the approach line and within this lateral distance (m)
    of the line, heading within 90 deg of it, the point is passed too (no circling)."""

    def __init__(
        self, entry: tuple[float, float], goal: tuple[float, float], approach: float = 80.0
    ) -> None:
        self.entry, self.goal = entry, goal
        d = math.hypot(goal[0] - entry[0], goal[1] - entry[1]) or 1.0
        self._u = ((goal[0] - entry[0]) / d, (goal[1] - entry[1]) / d)
        self._course = bearing(entry[0], entry[1], goal[0], goal[1])
        self.point = (entry[0] - approach * self._u[0], entry[1] - approach * self._u[1])
        self.approach = approach
        self.on_final = False

    def passed_point(self, st: VehicleState) -> bool:
        """Whether ``st`` has reached or passed the approach point (see the module doc)."""
        dx, dy = st.x - self.point[0], st.y - self.point[1]
        if math.hypot(dx, dy) < self.CAPTURE_M:
            return True
        along = dx * self._u[0] + dy * self._u[1]
        lateral = abs(dx * self._u[1] - dy * self._u[0])
        off_course = abs((st.heading - self._course + 180.0) % 360.0 - 180.0)
        return along >= 0.0 and lateral < self.PASS_BAND_M and off_course < 90.0

    def target(self, st: VehicleState, inside: bool) -> tuple[float, float]:
        """Where to head now (crossing the edge before the approach point does not count)."""
        if inside and self.on_final:
            return self.goal
        if not self.on_final and self.passed_point(st):
            self.on_final = True
        return self.entry if self.on_final else self.point

    def eta(self, st: VehicleState, speed: float, turn_rate: float = 15.0) -> float:
        """Seconds to the entry point at ``speed`` m/s, turning first at ``turn_rate`` deg/s."""
        if self.on_final:
            return math.hypot(self.entry[0] - st.x, self.entry[1] - st.y) / max(speed, 1.0)
        p = self.point
        turn = abs((bearing(st.x, st.y, *p) - st.heading + 180.0) % 360.0 - 180.0)
        dist = math.hypot(p[0] - st.x, p[1] - st.y) + self.approach
        return dist / max(speed, 1.0) + turn / turn_rate
