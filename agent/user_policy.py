"""The public policy interface: a decision module a user writes, behind one guard.

A *user policy* is either

* an object with ``act(obs) -> int`` and, optionally, ``reset(seed)``; or
* a plain function ``f(obs) -> int``.

``obs`` is a fresh ``numpy.ndarray`` of shape (8,), float64: the 8 state variables of
:mod:`agent.mdp` in its order and units — v_f (m/s), psi_f (deg), d_fg (m), om_g (deg), v_e
(m/s), psi_e (deg), d_fe (m), om_e (deg); angles in [0, 360), and om_g, psi_e, om_e relative to
f's heading when the scenario's ``relative_bearings`` is true (the default config), from North
otherwise. The answer is one of the 6 actions (an integer 0..5: TO_GOAL, FASTER, SLOWER, RIGHT,
LEFT, ATTACK). ``reset(seed)`` is called before every episode with an integer that depends only
on the run's seed and the episode's number (a ``reset()`` without the argument is called bare).

:class:`GuardedPolicy` puts any such policy behind the :class:`agent.policies.Policy` interface
every path plugs into :class:`agent.episode.EpisodeAgent`: it hands each decision a copy of the
state, checks the answer, measures the wall time of every decision (:class:`DecisionTiming`) and
turns anything that goes wrong — the policy raised, answered something that is not an action,
or took longer than the decision budget (wall s) — into one :class:`PolicyFaultError` whose message
is a single line. The paths end the episode there as ``Ending.ABORT`` (stored, never counted);
on the wire the ground station first tells both vehicles to hold.

``threaded=True`` (the wire) runs the policy on a worker thread of its own and stops waiting at
the budget, so a policy that never returns cannot keep the ground station from holding the
vehicles; later decisions fault at once while that call is still running. In-process
(``threaded=False``) the call runs inline and a decision over the budget faults when it
returns.

Also here: :func:`normalize_observation`, the scaling of the Gymnasium env
(``harness.rl.gym_env``) that a policy trained there (a stable-baselines3 model) expects.
"""

from __future__ import annotations

import inspect
import math
import operator
import os
import queue
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np

from agent.mdp import N_ACTIONS, N_STATE

ACT_SIGNATURE = "act(obs) -> int"


@runtime_checkable
class UserPolicy(Protocol):
    """What a user's policy object offers; ``reset(seed)`` is optional (not part of the check)."""

    def act(self, obs: np.ndarray) -> int:
        """The action 0..5 for the 8 state variables ``obs`` (agent.mdp's order and units)."""
        ...


class PolicyFaultError(Exception):
    """A user policy failed one decision; the message is one line.

    ``kind``: ``"raised"`` (the policy raised), ``"invalid"`` (the answer is not an action),
    ``"slow"`` (over the decision budget), ``"stuck"`` (a call that ran over the budget has not
    returned yet).
    """

    def __init__(self, message: str, kind: str) -> None:
        super().__init__(message)
        self.kind = kind


def one_line(text: str, limit: int = 200) -> str:
    """``text`` on one line (whitespace runs collapsed), cut to ``limit`` characters."""
    flat = " ".join(str(text).split())
    return flat if len(flat) <= limit else flat[: limit - 1] + "…"


def describe_exception(exc: BaseException) -> str:
    """``Type: message (file.py:line)`` of ``exc``, the line being its innermost frame."""
    where = ""
    frames = traceback.extract_tb(exc.__traceback__)
    if frames:
        last = frames[-1]
        where = f" ({os.path.basename(last.filename)}:{last.lineno})"
    msg = one_line(str(exc))
    return f"{type(exc).__name__}{': ' + msg if msg else ''}{where}"


def check_action(answer: Any) -> int:
    """``answer`` as an action index 0..5, else :class:`PolicyFaultError` (``invalid``).

    Accepted: a Python or numpy integer (a 0-d integer array too); not a bool, a float or
    anything else.
    """
    if isinstance(answer, bool | np.bool_):
        raise PolicyFaultError(f"returned {answer!r}, a bool, not an action 0..5", "invalid")
    try:
        a = operator.index(answer)
    except TypeError:
        shown = one_line(repr(answer), 60)
        raise PolicyFaultError(
            f"returned {shown} ({type(answer).__name__}), not an action: an int 0..5", "invalid"
        ) from None
    if not 0 <= a < N_ACTIONS:
        raise PolicyFaultError(f"returned {a}, not an action: an int 0..{N_ACTIONS - 1}", "invalid")
    return a


def episode_seed(run_seed: int, episode: int) -> int:
    """The seed ``reset`` gets before episode ``episode`` (0, 1, …) of a run seeded ``run_seed``:
    a 32-bit integer drawn from ``SeedSequence([run_seed, episode])``."""
    return int(np.random.SeedSequence([run_seed, episode]).generate_state(1, dtype=np.uint32)[0])


@dataclass
class DecisionTiming:
    """Wall time of every decision a policy made (s, ``time.perf_counter``)."""

    budget_s: float
    seconds: list[float] = field(default_factory=list)

    def add(self, dt: float) -> None:
        """Record one decision of ``dt`` wall s."""
        self.seconds.append(dt)

    def summary(self) -> dict[str, float | int]:
        """``decisions``, ``mean_ms``, ``p95_ms``, ``max_ms`` and ``budget_ms`` (NaN if none)."""
        x = np.asarray(self.seconds, dtype=np.float64) * 1e3
        nan = float("nan")
        return {
            "decisions": int(x.size),
            "mean_ms": float(x.mean()) if x.size else nan,
            "p95_ms": float(np.percentile(x, 95)) if x.size else nan,
            "max_ms": float(x.max()) if x.size else nan,
            "budget_ms": self.budget_s * 1e3,
        }


def timing_text(t: dict[str, Any]) -> str:
    """One line of a :meth:`DecisionTiming.summary`: decisions, mean / p95 / max, the budget."""
    if not t.get("decisions"):
        return f"no decisions (budget {t['budget_ms']:.4g} ms)"
    return (
        f"{t['decisions']:,} decisions, wall time per decision mean {t['mean_ms']:.3f} ms, "
        f"p95 {t['p95_ms']:.3f} ms, max {t['max_ms']:.3f} ms (budget {t['budget_ms']:.4g} ms)"
    )


class _Worker:
    """One daemon thread that runs a policy's calls, so a caller can stop waiting for one.

    A daemon: a call that never returns does not keep the process from exiting.
    """

    def __init__(self, name: str) -> None:
        self._jobs: queue.SimpleQueue[tuple[Callable[[], Any], _Call]] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name=f"policy {name}", daemon=True)
        self._thread.start()
        self.busy: _Call | None = None

    def _run(self) -> None:
        while True:
            fn, call = self._jobs.get()
            t0 = time.perf_counter()
            try:
                call.value = fn()
            except BaseException as exc:  # handed to the caller, which reports it
                call.error = exc
            call.seconds = time.perf_counter() - t0
            call.done.set()

    def call(self, fn: Callable[[], Any], timeout: float) -> _Call:
        """Run ``fn`` on the thread; the call, finished or (after ``timeout`` s) not."""
        job = _Call()
        self.busy = job
        self._jobs.put((fn, job))
        if job.done.wait(timeout):
            self.busy = None
        return job


@dataclass
class _Call:
    """One call on a :class:`_Worker`: its value or error and its wall time (s)."""

    value: Any = None
    error: BaseException | None = None
    seconds: float = math.nan
    done: threading.Event = field(default_factory=threading.Event)
    started: float = field(default_factory=time.monotonic)


def accepts(fn: Callable[..., Any], *args: Any) -> bool | None:
    """Whether ``fn(*args)`` binds (None when the signature cannot be read)."""
    try:
        sig = inspect.signature(fn)
    except (TypeError, ValueError):
        return None
    try:
        sig.bind(*args)
    except TypeError:
        return False
    return True


class GuardedPolicy:
    """A user policy behind :class:`agent.policies.Policy` (see the module docstring).

    ``act``: the user's ``act`` (or function); ``reset``: its ``reset`` or None. ``name``: how
    results and messages call it (the ``--policy`` text). ``budget_s``: wall s a decision may
    take (the decision period over the speed factor K). ``seed``: the run's seed, for
    :func:`episode_seed`. ``threaded``: see the module docstring.
    """

    def __init__(
        self,
        act: Callable[[np.ndarray], Any],
        reset: Callable[..., Any] | None = None,
        *,
        name: str,
        budget_s: float,
        seed: int = 0,
        threaded: bool = False,
    ) -> None:
        if not budget_s > 0:
            raise ValueError(f"budget_s must be > 0, got {budget_s!r}")
        self.name, self.seed, self.threaded = name, seed, threaded
        self.user: Any = getattr(act, "__self__", act)  # the user's object (or function)
        self._act = act
        self._reset = reset
        self._reset_takes_seed = reset is not None and accepts(reset, 0) is not False
        self.timing = DecisionTiming(budget_s)
        self.episodes = 0  # resets so far: the next episode's number
        self.faults: list[str] = []  # every fault's message, in order
        self._worker: _Worker | None = None

    @property
    def budget_s(self) -> float:
        """Wall s a decision may take."""
        return self.timing.budget_s

    # -- agent.policies.Policy ------------------------------------------------------------------

    def reset(self) -> None:
        """Start an episode: the user's ``reset(seed)`` (:func:`episode_seed`), if it has one."""
        k = self.episodes
        self.episodes += 1
        if self._reset is None:
            return
        fn = self._reset
        if self._reset_takes_seed:
            seed = episode_seed(self.seed, k)
            self._call(lambda: fn(seed), "reset()")
        else:
            self._call(fn, "reset()")

    def act(self, obs: np.ndarray, rng: np.random.Generator) -> int:
        """The user's action for a copy of ``obs`` (``rng`` is not handed on), checked and
        timed; :class:`PolicyFaultError` when it fails."""
        x = np.array(obs, dtype=np.float64, copy=True)
        if x.shape != (N_STATE,):
            raise ValueError(f"obs must hold the {N_STATE} state variables, got {x.shape}")
        fn = self._act
        answer, dt = self._call(lambda: fn(x), "act()")
        self.timing.add(dt)
        return self._check(answer)

    def decide(self, obs: np.ndarray) -> int:
        """:meth:`act` without a Generator (the Gymnasium env's evaluation)."""
        return self.act(obs, _NO_RNG)

    # -- internals -------------------------------------------------------------------------

    def _check(self, answer: Any) -> int:
        try:
            return check_action(answer)
        except PolicyFaultError as exc:
            raise self._fault(f"act() {exc}", exc.kind) from None

    def _fault(self, what: str, kind: str) -> PolicyFaultError:
        msg = f"policy {self.name}: {what}"
        self.faults.append(msg)
        return PolicyFaultError(msg, kind)

    def _over(self, dt: float, what: str, *, returned: bool = True) -> PolicyFaultError:
        ms = f"{dt * 1e3:.4g} ms"
        took = f"took {ms}" if returned else f"had not returned after {ms}"
        return self._fault(
            f"{what} {took}, over the decision budget of {self.budget_s * 1e3:.4g} ms "
            "(decision period / K, wall time)",
            "slow",
        )

    def _call(self, fn: Callable[[], Any], what: str) -> tuple[Any, float]:
        """(value, wall s) of ``fn()`` under the budget, else :class:`PolicyFaultError`."""
        if not self.threaded:
            t0 = time.perf_counter()
            try:
                value = fn()
            except Exception as exc:
                raise self._fault(f"{what} raised {describe_exception(exc)}", "raised") from None
            dt = time.perf_counter() - t0
            if dt > self.budget_s:
                raise self._over(dt, what)
            return value, dt
        if self._worker is None:
            self._worker = _Worker(self.name)
        busy = self._worker.busy
        if busy is not None and not busy.done.is_set():
            ago = time.monotonic() - busy.started
            raise self._fault(
                f"a call that ran over the decision budget {ago:.1f} s ago has not returned; "
                "no new decision can be asked",
                "stuck",
            )
        call = self._worker.call(fn, self.budget_s)
        if not call.done.is_set():
            raise self._over(self.budget_s, what, returned=False)
        if call.error is not None:
            if not isinstance(call.error, Exception):  # KeyboardInterrupt, SystemExit: as is
                raise call.error
            raise self._fault(f"{what} raised {describe_exception(call.error)}", "raised")
        if call.seconds > self.budget_s:
            raise self._over(call.seconds, what)
        return call.value, call.seconds


_NO_RNG = np.random.default_rng(0)  # never drawn from: user policies get no Generator


# -- the Gymnasium env's observation scaling ----------------------------------------------------

ANGLES = (1, 3, 5, 7)
SPEEDS = (0, 4)
DISTANCES = (2, 6)


def normalize_observation(raw: np.ndarray, s: Any) -> np.ndarray:
    """The 8 raw state variables scaled to [−1, 1] as ``evade/EnemyAvoidance-v0`` returns them
    (float32): speeds ``2 (v − speed_min) / (speed_max − speed_min) − 1``, distances
    ``2 d / diagonal − 1`` (m), angles as signed degrees / 180; then clipped. ``s``: the
    :class:`agent.mdp.Scenario`."""
    out = np.empty(8, dtype=np.float64)
    span = s.speed_max - s.speed_min
    for i in SPEEDS:
        out[i] = 2.0 * (raw[i] - s.speed_min) / span - 1.0
    for i in DISTANCES:
        out[i] = 2.0 * raw[i] / s.diagonal - 1.0
    for i in ANGLES:
        out[i] = ((raw[i] + 180.0) % 360.0 - 180.0) / 180.0
    return np.clip(out, -1.0, 1.0).astype(np.float32)
