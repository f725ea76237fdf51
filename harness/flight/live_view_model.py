"""The live view's model: the ground station's picture as the view process holds it.

Fed, in order, with the updates the ground station's hook (:mod:`harness.flight.live_view`)
encodes as JSON objects (one per message on the view's socket; the keys are short because
each sample is one):

* ``{"k": "p", "phase": name, "detail": str, "time": autopilot s | None, "n": dropped}`` — a
  phase transition (:class:`groundstation.episode_types.Transition`);
* ``{"k": "s", "f": [t, x, y, height, speed, heading] | None, "e": [...] | None, "mf": mode,
  "me": mode, "d": [steps, action] | None, "n": dropped}`` — one of f's telemetry samples: both
  UAVs in the scenario frame (X North, Y East, metres; autopilot s; m/s; degrees from North),
  their flight modes, f's decision count and action;
* ``{"k": "sync", "id": n}`` — a marker: :attr:`ViewModel.sync` says the updates before it are in.

``n`` is the number of samples the hook has dropped so far (shown on the page). Pure: no
sockets, no threads, no clocks.
"""

from __future__ import annotations

from collections import Counter, deque
from typing import Any

from agent.mdp import ACTION_NAMES, Scenario
from groundstation.episode_types import Phase

TRACK_CAP = 20_000
"""Track points kept per vehicle and episode (10 Hz of autopilot time: > 30 min)."""
LOG_LINES = 12
"""Phase transitions shown on the page."""
NOT_COUNTED = "not counted"
"""The tally's name for aborted / link-lost episodes (ABORT transitions)."""
_NOW_KEYS = ("time", "x", "y", "height", "speed", "heading")


def static_of(scenario: Scenario, attack_radii: list[tuple[float, float]]) -> dict[str, Any]:
    """What the page draws once per episode: the scenario, eq. 4's circles, the action names."""
    return {**scenario._asdict(), "attack_radii": attack_radii, "actions": list(ACTION_NAMES)}


class ViewModel:
    """The picture the page shows, built from the hook's updates (see the module doc).

    Args:
        static: :func:`static_of` the scenario (sent with every ``reset`` message).
    """

    def __init__(self, static: dict[str, Any]) -> None:
        self.static = static
        self.seq = 0  # +1 whenever the picture changed (the event stream's cursor)
        self.dropped = 0  # samples the ground station's hook dropped (its count, as sent)
        self.sync = 0  # the newest sync marker applied
        self.closing = False
        self.bad = 0  # updates that could not be applied (malformed)
        self._episode = 0  # MISSION_LOITER transitions seen (0: before the first episode)
        self._phase: dict[str, Any] = {"name": "waiting", "detail": "", "time": None}
        self._tracks: dict[str, list[list[float]]] = {"f": [], "e": []}
        self._decisions: list[list[float]] = []  # [t, x, y, action] at f, this episode
        self._last_decision: tuple[int, int] | None = None
        self._action: dict[str, Any] | None = None
        self._now: dict[str, dict[str, Any] | None] = {"f": None, "e": None}
        self._tally: Counter[str] = Counter()
        self._log: deque[dict[str, Any]] = deque(maxlen=LOG_LINES)

    def apply(self, item: dict[str, Any]) -> None:
        """One update (a decoded JSON object); a malformed one is counted in :attr:`bad`."""
        try:
            kind = item["k"]
            if kind == "sync":
                self.sync = max(self.sync, int(item["id"]))
                return
            self.dropped = max(self.dropped, int(item.get("n", 0)))
            if kind == "p":
                self._on_phase(str(item["phase"]), str(item["detail"]), item["time"])
            elif kind == "s":
                self._on_sample(item["f"], item["e"], item["mf"], item["me"], item["d"])
            else:
                raise ValueError(kind)
            self.seq += 1
        except (KeyError, TypeError, ValueError, IndexError):
            self.bad += 1

    def close(self) -> None:
        """The run ended: the next message says so (``closed``)."""
        self.closing = True
        self.seq += 1

    def _on_phase(self, phase: str, detail: str, t: float | None) -> None:
        self._phase = {"name": phase, "detail": detail, "time": t}
        self._log.append({"time": t, "phase": phase, "detail": detail})
        if phase == Phase.MISSION_LOITER.value:  # a new episode
            self._episode += 1
            self._tracks = {"f": [], "e": []}
            self._decisions, self._last_decision, self._action = [], None, None
        elif phase == Phase.END.value:
            self._tally[detail] += 1
        elif phase == Phase.ABORT.value:
            self._tally[NOT_COUNTED] += 1

    def _on_sample(
        self, f: list[float] | None, e: list[float] | None, mode_f: str, mode_e: str,
        decision: list[int] | None,
    ) -> None:  # fmt: skip
        for name, st, mode in (("f", f, mode_f), ("e", e, mode_e)):
            if st is None:
                continue
            now: dict[str, Any] = {k: float(v) for k, v in zip(_NOW_KEYS, st, strict=True)}
            now["mode"] = str(mode)
            self._now[name] = now
            track = self._tracks[name]
            if len(track) < TRACK_CAP:
                track.append([now["time"], now["x"], now["y"]])
        if (
            self._phase["name"] == Phase.DECIDE.value
            and decision is not None
            and f is not None
            and tuple(decision) != self._last_decision
        ):
            steps, action = int(decision[0]), int(decision[1])
            self._last_decision = (steps, action)
            name = ACTION_NAMES[action] if 0 <= action < len(ACTION_NAMES) else "none"
            self._action = {"name": name, "index": action, "decision": steps + 1, "time": f[0]}
            self._decisions.append([f[0], f[1], f[2], action])

    def cursor(self, cur: dict[str, int]) -> tuple[int, ...]:
        """The key of the message :meth:`message` would give at ``cur`` (equal keys: equal
        messages, so one encoding serves every client at the same point)."""
        if cur.get("episode") != self._episode:
            return (-1,)
        return (cur["f"], cur["e"], cur["d"])

    def message(self, cur: dict[str, int]) -> dict[str, Any]:
        """The state, with the points new since cursor ``cur`` (updated in place)."""
        reset = cur.get("episode") != self._episode
        nf, ne, nd = (0, 0, 0) if reset else (cur["f"], cur["e"], cur["d"])
        tf, te = self._tracks["f"], self._tracks["e"]
        msg = {
            "seq": self.seq,
            "episode": self._episode,
            "reset": reset,
            "phase": self._phase,
            "action": self._action,
            "now": self._now,
            "tally": dict(self._tally),
            "ended": sum(self._tally.values()),
            "log": list(self._log),
            "dropped": self.dropped,
            "closed": self.closing,
            "track": {"f": tf[nf:], "e": te[ne:]},
            "decisions": self._decisions[nd:],
        }
        if reset:
            msg["scenario"] = self.static
        cur.update(
            seq=self.seq, episode=self._episode, f=len(tf), e=len(te), d=len(self._decisions)
        )
        return msg

    def snapshot(self) -> dict[str, Any]:
        """The whole state now (as ``/state.json`` serves it), with the newest sync marker."""
        return {**self.message({}), "sync": self.sync}
