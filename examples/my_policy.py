"""A hand-written policy for evade, written from docs/policies.md alone.

Evaluate it in-process and fly it::

    .venv/bin/evade evaluate --policy examples/my_policy.py:act --episodes 500
    .venv/bin/evade fly --config configs/emulated.yaml --start-sim \
        --policy examples/my_policy.py:act --episodes 4

``obs`` holds the 8 state variables (docs/policies.md): v_f m/s, psi_f deg, d_fg m, om_g deg,
v_e m/s, psi_e deg, d_fe m, om_e deg; with the default config's relative bearings, om_e is the
bearing of the enemy from f's own heading (0 dead ahead, > 0 on the right).
"""

from __future__ import annotations

from collections.abc import Sequence

TO_GOAL, FASTER, SLOWER, RIGHT, LEFT, ATTACK = range(6)

NEAR_M = 60.0  # closer than this (m): attack, there is no time to turn away
DODGE_M = 250.0  # closer than this (m) and ahead: turn away
AHEAD_DEG = 30.0  # "ahead": within this many degrees of f's heading


def signed(angle_deg: float) -> float:
    """A wrapped angle in degrees as -180 ... 180."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def act(obs: Sequence[float]) -> int:
    """Dodge the enemy when it is ahead and close, attack when it is very close, else fly to
    the goal."""
    d_fe, om_e = obs[6], obs[7]  # m; deg from f's heading
    ahead = signed(om_e)  # 0: dead ahead, > 0: on the right
    if d_fe < NEAR_M:
        return ATTACK
    if d_fe < DODGE_M and abs(ahead) < AHEAD_DEG:
        return LEFT if ahead > 0 else RIGHT  # away from the side the enemy is on
    return TO_GOAL


class Cautious:
    """Fly to the goal; attack when the enemy is within 80 m, at most once every 10 decisions."""

    def reset(self, seed: int) -> None:
        """A new episode: no attack made yet (``seed`` is not needed: nothing is random)."""
        self.since_attack = 99

    def act(self, obs: Sequence[float]) -> int:
        """TO_GOAL, or ATTACK when e is close and the last attack is 10 decisions old."""
        self.since_attack += 1
        if obs[6] < 80.0 and self.since_attack > 10:
            self.since_attack = 0
            return ATTACK
        return TO_GOAL
