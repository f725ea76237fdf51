"""The endings inside a deferred gap, found on the vehicles' tracks (issue 29 item 2; issue 13).

While a picture is too old near an ending's boundary (groundstation/freshness.py), its samples
are not judged; the decision phase goes on. When a fresh picture comes, the old rule judged
that picture alone: a collision (or the goal, or the region's edge) entered *and left* inside
the gap went unseen — at 50 m/s of closing speed the collision radius's chord takes under
2 s, so a gap of one autopilot second could hide a grazing pass. Here every position sample in
the gap is judged instead, in autopilot time order, each vehicle's position at that instant
interpolated between its own samples: the first ending in the gap is the episode's, exactly
as the in-process world checks after every control step (``agent.mdp.check_ending``).

Times are f's clock, autopilot s; an enemy's samples are mapped onto it with the clocks'
offset (:func:`clock_offset`). Positions: X North, Y East, metres, from each vehicle's
``Telemetry.track`` (groundstation/link_types.py).
"""

from __future__ import annotations

import itertools
import statistics
from collections.abc import Iterable, Sequence

from agent.mdp import Ending, Scenario, check_ending, check_ending2

MAX_HOLE_S = 2.0
"""The longest autopilot time (s) between two samples of a track that is judged by
interpolation: a fixed-wing at 25 m/s banked 45° (a 64 m turn radius) flies within
(25 × 2)² / (8 × 64) ≈ 5 m of the chord in 2 s, half the truth judge's 10 m margin
(harness/flight/truth.py). A longer hole near a boundary: the ending cannot be told."""

Track = Sequence[tuple[float, float, float]]
"""(autopilot s, x m, y m) samples of one vehicle, oldest first."""


def clock_offset(f_log: Iterable[tuple[float, float]], e_log: Iterable[tuple[float, float]]
                 ) -> float | None:  # fmt: skip
    """f's clock minus e's, autopilot s: the median, over the recent ATTITUDE arrivals of
    either vehicle (``(time.monotonic() s, newest autopilot s)``, :data:`Telemetry.clock_log`),
    of the two newest readings' difference at that arrival. One arrival's difference is off by
    the phase of the two 10 Hz streams and each link's delay of the moment (±0.2 s at K = 100
    on a busy host); the median of a few dozen is off by a small part of that. None until
    both have arrived."""
    events = sorted([(w, 0, t) for w, t in f_log] + [(w, 1, t) for w, t in e_log])
    newest: list[float | None] = [None, None]
    diffs = []
    for _, k, t in events:
        newest[k] = t
        if newest[0] is not None and newest[1] is not None:
            diffs.append(newest[0] - newest[1])
    return statistics.median(diffs) if diffs else None


def position_at(track: Track, t: float) -> tuple[float, float] | None:
    """(x, y) m at autopilot time ``t``, linear between the samples around it; None outside
    the track."""
    if not track or t < track[0][0] or t > track[-1][0]:
        return None
    lo, hi = 0, len(track) - 1  # the last sample at or before t
    while lo < hi:
        mid = (lo + hi + 1) // 2
        if track[mid][0] <= t:
            lo = mid
        else:
            hi = mid - 1
    t0, x0, y0 = track[lo]
    if lo + 1 >= len(track) or t == t0:
        return x0, y0
    t1, x1, y1 = track[lo + 1]
    a = (t - t0) / (t1 - t0) if t1 > t0 else 0.0
    return x0 + a * (x1 - x0), y0 + a * (y1 - y0)


def largest_hole(track: Track, t0: float, t1: float) -> float:
    """The longest autopilot time (s) within (t0, t1] with no sample of ``track`` (the edges
    included: no sample at all is the whole span)."""
    ts = [t for t, _, _ in track if t0 < t <= t1]
    edges = [t0, *ts, t1]
    return max(b - a for a, b in itertools.pairwise(edges))


def first_ending(f: Track, enemies: Sequence[Track], offsets: Sequence[float], t0: float,
                 t1: float, s: Scenario) -> tuple[Ending, float] | None:  # fmt: skip
    """The first ending at any sample time of f or an enemy in (t0, t1] of f's clock (each
    enemy's samples at ``t + offset``), with the precedence of ``agent.mdp.check_ending``
    (COLLISION > OUT > GOAL) at one instant; None if there is none. An instant that a track
    does not reach yet (its vehicle's newest sample is older) is left to the next picture."""
    times = {t for t, _, _ in f if t0 < t <= t1}
    for track, off in zip(enemies, offsets, strict=True):
        times.update(t + off for t, _, _ in track if t0 < t + off <= t1)
    n = len(enemies)
    for tau in sorted(times):
        fp = position_at(f, tau)
        eps = [position_at(track, tau - off) for track, off in zip(enemies, offsets, strict=True)]
        if fp is None or any(p is None for p in eps):
            continue
        (ex, ey), *rest = [p for p in eps if p is not None]
        if n == 1:
            ending = check_ending(fp[0], fp[1], ex, ey, s)
        else:
            e2x, e2y = rest[-1]
            ending = check_ending2(fp[0], fp[1], ex, ey, e2x, e2y, n, s)
        if ending:
            return Ending(int(ending)), tau
    return None
