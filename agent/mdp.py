"""The enemy-avoidance MDP of Cheng et al. (Appl. Sci. 2019, 9, 669), one definition for every path.

Description
    A decision-making fixed-wing UAV *f* crosses a rectangular region from its West (left) edge
    toward its goal G_f while an enemy UAV *e* enters from the East (right) edge and flies a
    constant desired speed and heading toward its own goal G_e. Both goals lie on the region's
    middle line, so without avoidance the two meet nearly head on. Every decision period, f's
    agent changes its *desired attitude* (speed, heading, height); a guidance law and an autopilot
    fly it. Heights are held constant; all distances are 2-D.

Frame
    Local tangent plane: X North, Y East, metres. The region is ``0 <= X <= width`` (450 m) and
    ``0 <= Y <= length`` (600 m); its middle line is ``X = width / 2``. Angles are degrees
    clockwise from North in [0, 360); speeds m/s.

Observation (the 8 state variables, :func:`observe`)

    ====  ======  =============================================  =======  ============  ====
    Num   Name    Meaning                                        Min      Max           Unit
    ====  ======  =============================================  =======  ============  ====
    0     v_f     speed of f                                     10       20            m/s
    1     psi_f   heading of f                                   0        360 (wraps)   deg
    2     d_fg    distance f → G_f                               0        sqrt(l²+w²)   m
    3     om_g    angle from North to the line f → G_f           0        360 (wraps)   deg
    4     v_e     speed of e                                     10       20            m/s
    5     psi_e   heading of e                                   0        360 (wraps)   deg
    6     d_fe    distance f → e                                 0        sqrt(l²+w²)   m
    7     om_e    angle from North to the line f → e             0        360 (wraps)   deg
    ====  ======  =============================================  =======  ============  ====

    With ``Scenario.relative_bearings`` the angles 3, 5 and 7 are taken relative to f's own
    heading (an ablation of the paper's "from North").

Actions (:func:`apply_action`; each changes the desired attitude, height is never changed)
    0 ``TO_GOAL``: desired heading = bearing to G_f, desired speed kept.
    1 ``FASTER``: desired speed + ΔV (1 m/s), clipped to [10, 20] m/s; heading kept.
    2 ``SLOWER``: desired speed − ΔV, clipped; heading kept.
    3 ``RIGHT``: desired heading + Δφ (5°); speed kept.
    4 ``LEFT``: desired heading − Δφ; speed kept.
    5 ``ATTACK``: heading as action 0, and an attack on e that succeeds with probability
      P = min(1, exp(1 − d_fe / 30)) (eq. 4, capped at 1), drawn at the decision.

Reward (eq. 5, :func:`step_reward`)
    r = r1 + r2, r1 = −1 per decision step; r2 = −20 for an attack, +2 for a successful attack,
    −100 on collision, −100 on leaving the region, +500 on reaching the goal.

Episode end (:class:`Ending`, :func:`check_ending`)
    *Terminated* (an MDP ending, Q = 0 after it): COLLISION (d_fe < r_c = 40 m), GOAL
    (d_fg < r_g = 100 m), ATTACK (a successful attack), OUT (f leaves the region).
    *Truncated* (Sarsa bootstraps): TIMEOUT (step cap), LINK_LOST, ABORT.
    Precedence inside one step: an attack is resolved at the decision, before the vehicles move,
    so a successful attack ends the step at once. While flying, endings are checked at every
    control sub-step in the order COLLISION > OUT > GOAL: a collision is the worst outcome and
    is never hidden by a simultaneous exit or goal; leaving the region while the goal radius is
    touched counts as out, because the goal circle extends beyond the region.

Starting state (:func:`sample_entry`)
    The episode starts when both UAVs are inside the region (the paper's loiter phase makes entry
    time and place vary). f starts at the West edge, e at the East edge, each offset North/South
    from the middle line by U(−lateral, +lateral); the entry-time difference becomes a lead of
    U(−lead, +lead) metres of one UAV into the region. f's heading points at G_f, e's heading at
    G_e (its constant desired heading); e's constant desired speed is U(enemy_speed_min, max).

Variants (issue 28, docs/scenarios.md)
    ``enemy_mode`` pursuit: e turns its desired attitude toward f at every decision
    (:func:`pursue`); ``enemy_attack``: e attacks f with eq. 4's law within
    ``enemy_attack_range``, a hit ending the step as COLLISION; ``n_enemies`` 2: a second enemy
    from the North or South edge (:func:`sample_entry_e2`), variables 4–7 then describe the
    nearest enemy (:func:`nearest_enemy`) and a collision with either ends the episode
    (:func:`check_ending2`). The defaults are the paper's scenario.

Arguments
    All of the above are fields of :class:`Scenario` (defaults are the paper's values where it
    prints them; the others are documented choices, configurable from ``configs/*.yaml``).

All functions are numba-compiled so that the fast in-process loop, the Python loop, the
Gymnasium wrapper and the ground station call the very same code.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np
from numba import njit

from common.types import DesiredAttitude, VehicleState

N_STATE = 8
N_ACTIONS = 6

TO_GOAL, FASTER, SLOWER, RIGHT, LEFT, ATTACK = range(N_ACTIONS)
ACTION_NAMES = ("to_goal", "faster", "slower", "right", "left", "attack")


class Ending(IntEnum):
    """Why an episode (or a step) ended. 0 means it goes on."""

    NONE = 0
    COLLISION = 1
    GOAL = 2
    ATTACK = 3
    OUT = 4
    TIMEOUT = 5
    LINK_LOST = 6
    ABORT = 7

    @property
    def terminated(self) -> bool:
        """True for the MDP's own endings (Q = 0 after them): :func:`is_terminated`."""
        return bool(is_terminated(int(self)))

    @property
    def truncated(self) -> bool:
        """True for outside causes (step cap, lost link, abort): Sarsa bootstraps."""
        return self != Ending.NONE and not self.terminated

    @property
    def counted(self) -> bool:
        """True when the episode counts in results: :func:`is_counted`."""
        return bool(is_counted(int(self)))


# Integer twins of Ending for the compiled code.
E_NONE, E_COLLISION, E_GOAL, E_ATTACK, E_OUT, E_TIMEOUT, E_LINK_LOST, E_ABORT = range(8)
ENDING_NAMES = ("none", "collision", "goal", "attack", "out", "timeout", "link_lost", "abort")


@njit(cache=True)
def is_terminated(ending: int) -> bool:
    """The one definition of an MDP ending (COLLISION, GOAL, ATTACK, OUT): Q = 0 after it.

    TIMEOUT, LINK_LOST and ABORT are truncations (outside causes): Sarsa bootstraps from them.
    """
    return E_COLLISION <= ending <= E_OUT


@njit(cache=True)
def is_counted(ending: int) -> bool:
    """The one "counted episode" rule: an MDP ending or the step cap (TIMEOUT) counts.

    LINK_LOST and ABORT (the wire could not fly the episode) are stored but never counted in
    results; NONE (unfinished) is not an ending.
    """
    return ending != E_NONE and ending != E_LINK_LOST and ending != E_ABORT


class Scenario(NamedTuple):
    """Geometry, rewards and randomisation of the scenario. Metres, degrees, m/s.

    Goals default to the middle line: G_f 150 m from the East edge, G_e 50 m from the West edge.
    Loiter points lie 100 m outside each side edge on the middle line.
    """

    length: float = 600.0  # region extent along Y (East), m
    width: float = 450.0  # region extent along X (North), m
    goal_f_x: float = 225.0
    goal_f_y: float = 450.0
    goal_e_x: float = 225.0
    goal_e_y: float = 50.0
    goal_radius: float = 100.0  # r_g
    collision_radius: float = 40.0  # r_c
    attack_scale: float = 30.0  # the 30 m of eq. 4
    speed_min: float = 10.0
    speed_max: float = 20.0
    delta_speed: float = 1.0  # ΔV, m/s
    delta_heading: float = 5.0  # Δφ, deg
    height: float = 100.0  # common desired height, m
    f_speed: float = 15.0  # f's initial (desired) speed, m/s
    reward_step: float = -1.0
    reward_attack: float = -20.0
    reward_attack_success: float = 2.0
    reward_collision: float = -100.0
    reward_out: float = -100.0
    reward_goal: float = 500.0
    relative_bearings: bool = True  # ω_g, ψ_e, ω_e from f's heading (paper: from North)
    entry_lateral_f: float = 80.0  # U(±) North offset of f's entry, m
    entry_lateral_e: float = 80.0  # U(±) North offset of e's entry, m
    entry_lead: float = 200.0  # U(±) lead of one UAV into the region at the start, m
    enemy_speed_min: float = 13.0
    enemy_speed_max: float = 17.0
    loiter_f_x: float = 225.0
    loiter_f_y: float = -100.0
    loiter_e_x: float = 225.0
    loiter_e_y: float = 700.0
    loiter_radius: float = 100.0
    goal_loiter_radius: float = 50.0
    # -- scenario variants (issue 28, docs/scenarios.md); the defaults are the paper's scenario
    enemy_mode: int = 0  # ENEMY_STRAIGHT (the paper's simple-fly) or ENEMY_PURSUIT
    n_enemies: int = 1  # 1 (the paper) or 2 (a second enemy from the North or South edge)
    enemy_delta_heading: float = 10.0  # pursuit: most e turns its desired heading a decision, deg
    enemy_delta_speed: float = 1.0  # pursuit: most e changes its desired speed a decision, m/s
    enemy_pursuit_speed: float = 16.0  # pursuit: the desired speed e steps toward, m/s
    enemy_attack: bool = False  # e attacks f with eq. 4's law when within enemy_attack_range
    enemy_attack_range: float = 80.0  # m
    entry_e2_y: float = 300.0  # second enemy: middle of its entry along its edge (Y), m
    entry_lateral_e2: float = 80.0  # second enemy: U(±) East offset of its entry, m
    goal_e2_inset: float = 50.0  # second enemy: its goal lies this far inside the opposite edge, m

    @property
    def diagonal(self) -> float:
        """sqrt(l² + w²), the largest distance inside the region, m."""
        return math.hypot(self.length, self.width)

    def mdp(self) -> dict[str, float | bool]:
        """The fields that define Q: the weights' fingerprint.

        Every field of :data:`MDP_FIELDS`, and those of :data:`VARIANT_FIELDS` that differ from
        the paper's scenario (so the paper's fingerprint, and every weights file learned for it,
        stays what it was; weights learned for a variant carry its fields and are refused
        elsewhere)."""
        out = {k: getattr(self, k) for k in MDP_FIELDS}
        for k in VARIANT_FIELDS:
            if getattr(self, k) != Scenario._field_defaults[k]:
                out[k] = getattr(self, k)
        return out


# Scenario's fields in three groups with one job each (the compiled code takes them as one
# tuple). Only the MDP defines what a learned Q means, so only it is in the weights' fingerprint
# (harness.inprocess.components.weights_meta): moving a loiter circle for a field, or widening the
# entry
# distribution, leaves exported weights loadable.
ENTRY_FIELDS = (
    "entry_lateral_f",
    "entry_lateral_e",
    "entry_lead",
    "enemy_speed_min",
    "enemy_speed_max",
    "entry_e2_y",
    "entry_lateral_e2",
    "goal_e2_inset",
)
"""Entry randomisation (:func:`sample_entry`): where and how fast the episode starts."""
FIELD_FIELDS = (
    "loiter_f_x",
    "loiter_f_y",
    "loiter_e_x",
    "loiter_e_y",
    "loiter_radius",
    "goal_loiter_radius",
)
"""Field geometry: where the UAVs wait between episodes over the wire (mission loiters)."""
VARIANT_FIELDS = (
    "enemy_mode",
    "n_enemies",
    "enemy_delta_heading",
    "enemy_delta_speed",
    "enemy_pursuit_speed",
    "enemy_attack",
    "enemy_attack_range",
)
"""The enemies' behaviour beyond the paper (docs/scenarios.md): part of the MDP, fingerprinted
only where they differ from the paper's values (:meth:`Scenario.mdp`)."""
MDP_FIELDS = tuple(
    k for k in Scenario._fields if k not in ENTRY_FIELDS + FIELD_FIELDS + VARIANT_FIELDS
)
"""Region, goals, radii, attack scale, speed range, action steps, height, rewards, bearings."""

ENEMY_STRAIGHT, ENEMY_PURSUIT = 0, 1
ENEMY_MODES = ("straight", "pursuit")
"""``Scenario.enemy_mode``'s values by name (the config's ``scenario.enemy_mode``)."""
MAX_ENEMIES = 2


@njit(cache=True)
def wrap360(a: float) -> float:
    """Angle in degrees wrapped to [0, 360)."""
    r = a % 360.0
    return 0.0 if r >= 360.0 else r


@njit(cache=True)
def wrap180(a: float) -> float:
    """Angle in degrees wrapped to [−180, 180)."""
    return (a + 180.0) % 360.0 - 180.0


@njit(cache=True)
def bearing(x0: float, y0: float, x1: float, y1: float) -> float:
    """Angle from North to the line (x0, y0) → (x1, y1), degrees in [0, 360)."""
    return wrap360(math.degrees(math.atan2(y1 - y0, x1 - x0)))


@njit(cache=True)
def attack_probability(distance: float, scale: float) -> float:
    """Eq. 4: P = exp(1 − d / scale), capped at 1 (d in m, scale = 30 m)."""
    return min(1.0, math.exp(1.0 - distance / scale))


@njit(cache=True)
def observe_into(
    out: np.ndarray,
    fx: float,
    fy: float,
    fv: float,
    fpsi: float,
    ex: float,
    ey: float,
    ev: float,
    epsi: float,
    s: Scenario,
) -> None:
    """Fill ``out[0:8]`` with the 8 state variables (see the module table)."""
    om_g = bearing(fx, fy, s.goal_f_x, s.goal_f_y)
    om_e = bearing(fx, fy, ex, ey)
    psi_e = epsi
    if s.relative_bearings:
        om_g = wrap360(om_g - fpsi)
        om_e = wrap360(om_e - fpsi)
        psi_e = wrap360(epsi - fpsi)
    out[0] = fv
    out[1] = wrap360(fpsi)
    out[2] = math.hypot(s.goal_f_x - fx, s.goal_f_y - fy)
    out[3] = om_g
    out[4] = ev
    out[5] = wrap360(psi_e)
    out[6] = math.hypot(ex - fx, ey - fy)
    out[7] = om_e


@njit(cache=True)
def apply_action(
    action: int, speed: float, heading: float, fx: float, fy: float, s: Scenario
) -> tuple[float, float]:
    """New desired (speed m/s, heading deg) after ``action`` from the current desired ones."""
    if action == FASTER:
        return min(s.speed_max, speed + s.delta_speed), heading
    if action == SLOWER:
        return max(s.speed_min, speed - s.delta_speed), heading
    if action == RIGHT:
        return speed, wrap360(heading + s.delta_heading)
    if action == LEFT:
        return speed, wrap360(heading - s.delta_heading)
    # TO_GOAL and ATTACK: head for the goal.
    return speed, bearing(fx, fy, s.goal_f_x, s.goal_f_y)


@njit(cache=True)
def check_ending(fx: float, fy: float, ex: float, ey: float, s: Scenario) -> int:
    """Ending after motion, precedence COLLISION > OUT > GOAL; E_NONE if the episode goes on."""
    dx, dy = ex - fx, ey - fy  # squared distances: this runs at every control sub-step
    if dx * dx + dy * dy < s.collision_radius * s.collision_radius:
        return E_COLLISION
    if fx < 0.0 or fx > s.width or fy < 0.0 or fy > s.length:
        return E_OUT
    gx, gy = s.goal_f_x - fx, s.goal_f_y - fy
    if gx * gx + gy * gy < s.goal_radius * s.goal_radius:
        return E_GOAL
    return E_NONE


@njit(cache=True)
def step_reward(action: int, ending: int, s: Scenario) -> float:
    """Eq. 5 for one decision step that took ``action`` and ended in ``ending``."""
    r = s.reward_step
    if action == ATTACK:
        r += s.reward_attack
    if ending == E_COLLISION:
        r += s.reward_collision
    elif ending == E_OUT:
        r += s.reward_out
    elif ending == E_ATTACK:
        r += s.reward_attack_success
    elif ending == E_GOAL:
        r += s.reward_goal
    return r


@njit(cache=True)
def sample_entry(rng: np.random.Generator, s: Scenario) -> tuple[float, ...]:
    """Draw the starting state: (fx, fy, f_heading, ex, ey, e_heading, e_speed).

    Exactly four uniform draws from ``rng``, in a fixed order, so every path agrees.
    """
    mid = 0.5 * s.width
    fx = mid + s.entry_lateral_f * (2.0 * rng.random() - 1.0)
    ex = mid + s.entry_lateral_e * (2.0 * rng.random() - 1.0)
    lead = s.entry_lead * (2.0 * rng.random() - 1.0)
    e_speed = s.enemy_speed_min + (s.enemy_speed_max - s.enemy_speed_min) * rng.random()
    fy = max(lead, 0.0) + 1e-6
    ey = s.length - max(-lead, 0.0) - 1e-6
    f_heading = bearing(fx, fy, s.goal_f_x, s.goal_f_y)
    e_heading = bearing(ex, ey, s.goal_e_x, s.goal_e_y)
    return fx, fy, f_heading, ex, ey, e_heading, e_speed


@njit(cache=True)
def check_ending2(
    fx: float, fy: float, ex: float, ey: float, e2x: float, e2y: float, n: int, s: Scenario
) -> int:
    """:func:`check_ending` with ``n`` enemies (1 or 2; the second at ``e2x``, ``e2y``): a
    collision with any enemy first, then OUT > GOAL. With ``n`` = 1 exactly check_ending."""
    if n > 1:
        dx, dy = e2x - fx, e2y - fy
        if dx * dx + dy * dy < s.collision_radius * s.collision_radius:
            return E_COLLISION
    return check_ending(fx, fy, ex, ey, s)


@njit(cache=True)
def nearest_enemy(
    fx: float, fy: float, ex: float, ey: float, e2x: float, e2y: float, n: int
) -> int:
    """Index (0 or 1) of the enemy nearest to f; a tie, or ``n`` = 1, gives 0."""
    if n < 2:
        return 0
    d1 = (ex - fx) * (ex - fx) + (ey - fy) * (ey - fy)
    d2 = (e2x - fx) * (e2x - fx) + (e2y - fy) * (e2y - fy)
    return 1 if d2 < d1 else 0


@njit(cache=True)
def sample_entry_e2(rng: np.random.Generator, s: Scenario) -> tuple[float, float, float, float]:
    """The second enemy's start, drawn after :func:`sample_entry`: (x, y, heading, speed).

    Exactly three uniform draws: the edge (North, X = width, or South, X = 0, each with
    probability 1/2), the East offset U(−entry_lateral_e2, +) of its entry around
    ``entry_e2_y``, its constant desired speed U(enemy_speed_min, max). Its goal G_e2 lies
    ``goal_e2_inset`` inside the opposite edge at the same Y, so it crosses f's middle line.
    """
    north = rng.random() < 0.5
    y = s.entry_e2_y + s.entry_lateral_e2 * (2.0 * rng.random() - 1.0)
    speed = s.enemy_speed_min + (s.enemy_speed_max - s.enemy_speed_min) * rng.random()
    x = s.width - 1e-6 if north else 1e-6
    gx = s.goal_e2_inset if north else s.width - s.goal_e2_inset
    return x, y, bearing(x, y, gx, y), speed


@njit(cache=True)
def pursue(
    speed: float, heading: float, ex: float, ey: float, fx: float, fy: float, s: Scenario
) -> tuple[float, float]:
    """A pursuing enemy's new desired (speed m/s, heading deg) at a decision: its desired
    heading turned toward the line e → f by at most ``enemy_delta_heading``, its desired speed
    stepped toward ``enemy_pursuit_speed`` by at most ``enemy_delta_speed``, within
    [speed_min, speed_max]. The guidance law's turn-rate limit then bounds the actual turn."""
    turn = wrap180(bearing(ex, ey, fx, fy) - heading)
    turn = max(-s.enemy_delta_heading, min(s.enemy_delta_heading, turn))
    dv = max(-s.enemy_delta_speed, min(s.enemy_delta_speed, s.enemy_pursuit_speed - speed))
    speed = max(s.speed_min, min(s.speed_max, speed + dv))
    return speed, wrap360(heading + turn)


def observe(f: VehicleState, e: VehicleState, scenario: Scenario) -> np.ndarray:
    """The 8 state variables for f and e (float64 array, order of the module table)."""
    out = np.empty(N_STATE)
    observe_into(out, f.x, f.y, f.speed, f.heading, e.x, e.y, e.speed, e.heading, scenario)
    return out


def next_desired(
    action: int, desired: DesiredAttitude, f: VehicleState, scenario: Scenario
) -> DesiredAttitude:
    """The desired attitude after ``action`` (height is never changed)."""
    speed, heading = apply_action(int(action), desired.speed, desired.heading, f.x, f.y, scenario)
    return DesiredAttitude(speed, heading, desired.height)


def ending_of(f: VehicleState, e: VehicleState, scenario: Scenario) -> Ending:
    """The ending reached by the pair of states (COLLISION > OUT > GOAL), or Ending.NONE."""
    return Ending(check_ending(f.x, f.y, e.x, e.y, scenario))


def state_bounds(scenario: Scenario) -> tuple[np.ndarray, np.ndarray]:
    """Lower and upper bounds of the 8 state variables (for spaces and tile coders)."""
    d = scenario.diagonal
    low = np.array([scenario.speed_min, 0.0, 0.0, 0.0, scenario.speed_min, 0.0, 0.0, 0.0])
    high = np.array([scenario.speed_max, 360.0, d, 360.0, scenario.speed_max, 360.0, d, 360.0])
    return low, high


ANGLE_VARIABLES = (1, 3, 5, 7)
