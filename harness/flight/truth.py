"""Was an episode counted rightly? The ground station's episodes against the emulator's truth.

The emulator writes where its vehicles really were (:mod:`sim_bridge.px4emu.state_log`, every
physics step: wall clock, autopilot time, position). The ground station only has its picture
through the link, which faults may delay, thin out, duplicate or reorder. This module judges
each episode the ground station *counted* (an MDP ending: goal, collision, attack, out,
timeout) against the truth; an episode it aborted (ABORT / LINK_LOST, with the reason in its
last transition) is not counted and so cannot be wrongly counted.

**Wrongly counted** — a counted episode for which at least one of these holds:

1. *Off the drawn entry*: at the start of its decision phase (f's autopilot time
   ``WireEpisode.start_time``; e's true state at the same wall instant) a UAV's **true**
   position was more than ``entry_tolerance`` m from the start position the MDP drew for it.
2. *Wrong ending*: the first MDP ending (:func:`agent.mdp.check_ending`: collision > out >
   goal) of the **true** states of f and e over the decision phase is not the counted one.
   The true states are taken at every f physics step from the decision phase's start to its
   counted end + ``grace`` s of autopilot time (a ground station that saw a true ending up to
   ``grace`` s late still counted the right ending). For an ATTACK or a TIMEOUT — endings decided
   at a decision instant, not seen in the states — the truth must show no ending before the
   counted end − ``grace``.
   ``grace`` is 2 telemetry periods (0.2 s at 10 Hz): the ground station checks endings on
   its telemetry samples, so a perfect link sees a true ending up to one period late.
   Boundaries are given a ``margin`` (10 m): the truth is judged with the counted ending's own
   boundary widened by it and every other boundary narrowed by it (a counted collision: the
   collision radius + 10 m, the goal radius − 10 m, the region 10 m larger; a counted attack
   or timeout: every other ending's boundary narrowed). Without it, a UAV grazing a boundary
   by a few metres between two 10 Hz samples (4 m of closing at 40 m/s) would make episodes
   of a perfect link "wrong"; with it, a wrong count is one that no sampling of the true states
   explains.

Mapping clocks: each vehicle's log pairs its autopilot time with the wall clock
(``time.monotonic()``, system-wide, the one the ground station's transitions carry). f's
autopilot time → wall through f's log, wall → e's position through e's log (linear
interpolation between physics steps).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from agent.mdp import Ending, Scenario, check_ending
from groundstation.episode_types import WireEpisode
from sim_bridge.px4emu.state_log import RECORD, log_path

DTYPE = np.dtype(
    [("wall", "<f8"), ("t", "<f8"), ("x", "<f8"), ("y", "<f8"), ("h", "<f8"), ("mode", "<u4")]
)
assert DTYPE.itemsize == RECORD.size
COUNTED = ("GOAL", "COLLISION", "ATTACK", "OUT", "TIMEOUT")


def read_state_log(directory: str | Path, sysid: int) -> np.ndarray:
    """The records of vehicle ``sysid`` (:data:`DTYPE`), in the order written."""
    raw = log_path(directory, sysid).read_bytes()
    n = len(raw) // DTYPE.itemsize
    return np.frombuffer(raw[: n * DTYPE.itemsize], dtype=DTYPE)


class Track:
    """One vehicle's true states; autopilot time and wall clock both ways (one boot each)."""

    def __init__(self, rec: np.ndarray) -> None:
        self.rec = rec
        # a restarted emulator appends a new boot: its clock starts again; split there
        cuts = np.flatnonzero(np.diff(rec["t"]) < 0) + 1
        self.boots = np.split(rec, cuts) if len(rec) else []

    def _boot_at_wall(self, wall: float) -> np.ndarray:
        for b in self.boots:
            if len(b) and b["wall"][0] - 1.0 <= wall <= b["wall"][-1] + 1.0:
                return b
        raise LookupError(f"no true state near wall {wall:.3f} s")

    def wall_of(self, t: float, near_wall: float) -> float:
        """Wall time at which this vehicle's autopilot time was ``t`` (boot near ``near_wall``)."""
        b = self._boot_at_wall(near_wall)
        return float(np.interp(t, b["t"], b["wall"]))

    def at_wall(self, wall: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """True (x, y) at wall time(s)."""
        w = float(np.min(wall)) if np.ndim(wall) else float(wall)
        b = self._boot_at_wall(w)
        return np.interp(wall, b["wall"], b["x"]), np.interp(wall, b["wall"], b["y"])

    def span(self, t0: float, t1: float, near_wall: float) -> np.ndarray:
        """Records with autopilot time in [t0, t1] of the boot near ``near_wall``."""
        b = self._boot_at_wall(near_wall)
        return b[(b["t"] >= t0) & (b["t"] <= t1)]


@dataclass(frozen=True)
class Verdict:
    """One episode judged against the truth."""

    index: int
    counted: bool
    ending: str  # as counted (or ABORT / LINK_LOST)
    true_ending: str | None  # first ending in the true states (None: not judged)
    true_ending_time: float | None  # f's autopilot time of it, s
    entry_offsets: dict[str, float]  # true distance of each UAV from its drawn start, m
    wrong: str | None  # why it is wrongly counted (None: rightly counted, or not counted)
    reason: str = ""  # not counted: the ground station's reason


def judge(
    episodes: list[WireEpisode],
    f: Track,
    e: Track,
    scenario: Scenario,
    *,
    entry_tolerance: float,
    grace: float = 0.2,
    margin: float = 10.0,
) -> list[Verdict]:
    """A :class:`Verdict` for each episode (see the module doc for the rules)."""
    out = []
    for i, ep in enumerate(episodes):
        name = ep.stats.ending.name
        if name not in COUNTED:
            reason = ep.transitions[-1].detail if ep.transitions else ""
            out.append(Verdict(i, False, name, None, None, {}, None, reason))
            continue
        out.append(_judge_counted(i, ep, f, e, scenario, entry_tolerance, grace, margin))
    return out


def favouring(s: Scenario, ending: str, margin: float) -> Scenario:
    """``s`` with ``ending``'s boundary widened by ``margin`` m and the others narrowed."""
    sign = {k: (1.0 if k == ending else -1.0) for k in ("COLLISION", "OUT", "GOAL")}
    grow = margin * sign["OUT"]  # OUT favoured: the region shrinks (f is out sooner)
    return s._replace(
        collision_radius=max(0.0, s.collision_radius + margin * sign["COLLISION"]),
        goal_radius=max(0.0, s.goal_radius + margin * sign["GOAL"]),
        width=s.width - 2 * grow,
        length=s.length - 2 * grow,
        goal_f_x=s.goal_f_x - grow,
        goal_f_y=s.goal_f_y - grow,
    )


def _judge_counted(
    i: int,
    ep: WireEpisode,
    f: Track,
    e: Track,
    s: Scenario,
    tol: float,
    grace: float,
    margin: float,
) -> Verdict:
    name = ep.stats.ending.name
    decide = next(tr for tr in ep.transitions if tr.phase.value == "decide")
    t0 = ep.start_time
    t1 = t0 + ep.stats.sim_time
    w0 = f.wall_of(t0, decide.wall)
    fx0, fy0 = f.at_wall(w0)
    ex0, ey0 = e.at_wall(w0)
    offsets = {}
    for who, (x, y) in (("f", (fx0, fy0)), ("e", (ex0, ey0))):
        if who in ep.drawn:
            dx, dy = ep.drawn[who]
            offsets[who] = float(math.hypot(float(x) - dx, float(y) - dy))
    wrong = None
    far = {k: d for k, d in offsets.items() if d > tol}
    if far:
        wrong = (
            "started off the drawn entry: "
            + ", ".join(f"{k} {d:.0f} m" for k, d in far.items())
            + f" (tolerance {tol:g} m)"
        )
    rec = f.span(t0, t1 + grace, decide.wall)
    true_name, true_t = "NONE", None
    judged = favouring(s, name, margin)
    shift = -(judged.width - s.width) / 2  # the narrowed/widened region's origin moves
    if len(rec):
        ex, ey = e.at_wall(rec["wall"])
        for j in range(len(rec)):
            k = Ending(
                check_ending(
                    rec["x"][j] - shift, rec["y"][j] - shift, ex[j] - shift, ey[j] - shift, judged
                )
            )
            if k != Ending.NONE:
                true_name, true_t = k.name, float(rec["t"][j])
                break
    if wrong is None:
        if name in ("ATTACK", "TIMEOUT"):
            if true_t is not None and true_t < t1 - grace:
                wrong = (
                    f"counted {name.lower()} at {t1:.2f} s, but the true states ended in "
                    f"{true_name.lower()} at {true_t:.2f} s"
                )
        elif true_name != name:
            wrong = f"counted {name.lower()} at {t1:.2f} s, true ending " + (
                f"{true_name.lower()} at {true_t:.2f} s"
                if true_t is not None
                else f"none by {t1 + grace:.2f} s"
            )
    return Verdict(i, True, name, true_name, true_t, offsets, wrong)


def tracks(directory: str | Path, sysids: tuple[int, int] = (1, 2)) -> tuple[Track, Track]:
    """f's and e's :class:`Track` from an ``EVADE_EMU_STATE_LOG`` directory."""
    return Track(read_state_log(directory, sysids[0])), Track(read_state_log(directory, sysids[1]))
