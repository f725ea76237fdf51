"""The episode state machine's vocabulary: its phases, its errors, its settings, one transition
of the log, one wire episode's record, and how an episode's start is drawn."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from agent.episode import EpisodeStats
from agent.mdp import Scenario, sample_entry, sample_entry_e2
from groundstation.freshness import DEFER_WALL_S
from groundstation.link_types import LinkError


class Phase(StrEnum):
    """Where the ground station is in the episode process."""

    SETUP = "setup"
    MISSION_LOITER = "mission_loiter"
    OFFBOARD = "offboard"
    DECIDE = "decide"
    END = "end"
    RETURN = "return"
    ABORT = "abort"


class LinkLostError(LinkError):
    """A vehicle stopped sending telemetry."""


class FailsafeError(LinkError):
    """The autopilot left OFFBOARD by itself (offboard loss, geofence, ...)."""


class PhaseTimeoutError(LinkError):
    """A phase did not complete in time (autopilot or wall-clock watchdog)."""


class EntryError(LinkError):
    """A UAV began the decision phase too far from its drawn entry (the episode is not counted)."""


@dataclass(frozen=True)
class StationSettings:
    """Timing of the episode process. Autopilot-time seconds unless marked wall.

    The one place these defaults live: ``harness.config``'s ``link`` section reads them.
    """

    decision_period: float = 1.0
    setpoint_rate: float = 5.0  # Hz of autopilot time (PX4 needs > 2 Hz in offboard)
    telemetry_rate: float = 10.0  # Hz of autopilot time
    offboard_warmup: float = 1.5  # s of setpoints before the OFFBOARD switch
    entry: str = "matched"  # "matched": the MDP's sample_entry; "loiter": a departure delay
    entry_delay_max: float = 10.0  # "loiter": |delay| between the two UAVs' departures, s
    loiter_tolerance: float = 0.3  # on the circle: |d − r| ≤ tolerance · r
    phase_timeout: float = 400.0  # s in one phase before the episode is aborted
    speed_factor: float = 1.0  # expected K, scales the wall-clock watchdogs
    link_timeout: float = 3.0  # wall s without telemetry = link lost
    entry_tolerance: float = 250.0  # m from the drawn start state at which DECIDE may begin
    entry_attempts: int = 3  # matched entries: approaches flown before a miss aborts
    max_picture_age: float = 0.25  # autopilot s; older near an ending's boundary: ABORT
    max_defer_wall: float = DEFER_WALL_S  # wall s past 4 × max_picture_age before that ABORT


@dataclass(frozen=True)
class Transition:
    """One logged phase change."""

    time: float  # f's autopilot time, s
    wall: float  # time.monotonic(), s
    phase: Phase
    detail: str = ""


@dataclass
class WireEpisode:
    """One episode flown through the wire."""

    stats: EpisodeStats
    start_time: float = math.nan  # autopilot time of the episode start, s
    transitions: list[Transition] = field(default_factory=list)
    modes: list[tuple[str, str, str]] = field(default_factory=list)  # (vehicle, phase, mode)
    drawn: dict[str, tuple[float, float]] = field(default_factory=dict)
    """Matched entries: each UAV's drawn start position (x, y) m, by link name."""
    decision_lateness: list[float] = field(default_factory=list)
    """Per decision after the first: f's autopilot time at the decision minus the time it was
    due, s. The telemetry period (1 / telemetry_rate) is the floor; more means the ground
    station fell behind the autopilot (at speed factor K, a wall delay d costs K d)."""
    entry: tuple[float, ...] | None = None
    """The draw this episode starts from (:func:`draw_entry`): as given to
    :meth:`GroundStation.run_episode`, else as drawn there (None if it never got that far)."""
    policy_fault: str | None = None
    """The one-line reason when a user policy failed a decision (it raised, answered no action
    or ran over its budget: :class:`agent.user_policy.PolicyFaultError`); the episode is then
    ABORT and both vehicles were told to hold."""


def draw_entry(rng: np.random.Generator, scenario: Scenario, entry: str) -> tuple[float, ...]:
    """One episode's random start, drawn from ``rng`` as :meth:`GroundStation.run_episode`
    would: ``matched``: :func:`agent.mdp.sample_entry`'s (fx, fy, f_heading, ex, ey,
    e_heading, e_speed), m / deg / m/s; ``loiter``: two uniforms on [0, 1) (departure delay,
    enemy speed). Drawing episode k's entry up front (k-th draw of one stream) gives episode k
    the same start whichever vehicle pair flies it (``evade fly --pairs``). With two enemies
    (``scenario.n_enemies`` 2, matched entries only) e2's :func:`agent.mdp.sample_entry_e2`
    (x, y, heading, speed) follows, drawn after f's and e's as in-process: 11 values."""
    if entry == "matched":
        out = tuple(float(v) for v in sample_entry(rng, scenario))
        if scenario.n_enemies > 1:
            out += tuple(float(v) for v in sample_entry_e2(rng, scenario))
        return out
    return (float(rng.random()), float(rng.random()))
