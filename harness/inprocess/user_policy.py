"""One loader for ``--policy``: a built-in name or a user's policy (docs/policies.md).

Forms of ``--policy SPEC`` (:func:`parse_spec`):

* ``random``, ``fixed-rule``, ``to-goal``, ``learned`` — the built-in policies
  (:data:`agent.policies.POLICY_NAMES`), built by :func:`harness.inprocess.components.make_policy`;
* ``PATH.py:NAME`` — ``NAME`` from the Python file ``PATH.py`` (relative to the current folder);
* ``package.module:NAME`` — ``NAME`` from an importable module (the current folder is on the path);
* ``POLICY.npz`` — a policy file written by ``evade export`` (:mod:`agent.policy_file`), checked
  against the config's MDP;
* ``sb3:MODEL.zip`` or ``sb3:ALGO:MODEL.zip`` — a stable-baselines3 model (the optional extra
  ``sb3``; ALGO ``ppo``, ``dqn`` or ``a2c``, else read from the file's name as ``evade sb3 run``
  writes it, else from the policy class saved in the zip), its observations scaled as the
  Gymnasium env scaled them when the model's observation space is the env's normalised one.

``NAME`` may be an object with ``act(obs)`` (and optionally ``reset(seed)``), a class (made with
no arguments), or a function ``f(obs)``. Every user policy comes back as an
:class:`agent.user_policy.GuardedPolicy`, checked once (``reset``, then ``act`` on a typical
starting state; this also warms it up: a first call that compiles or loads something is not
timed). Anything wrong with
the spec or the object is a :class:`PolicySpecError` with a one-line message (exit status 2 on
the command line).
"""

from __future__ import annotations

import hashlib
import importlib
import importlib.util
import inspect
import json
import os
import re
import sys
import zipfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.learner import Learner
from agent.mdp import N_ACTIONS, N_STATE, VARIANT_FIELDS, Scenario, observe
from agent.policies import POLICY_NAMES, Policy
from agent.user_policy import (
    ACT_SIGNATURE,
    GuardedPolicy,
    PolicyFaultError,
    accepts,
    describe_exception,
    normalize_observation,
)
from common.types import VehicleState
from harness.config import EvadeConfig

SB3_ALGOS = ("ppo", "dqn", "a2c")
SPEC_FORMS = (
    "a built-in (random, fixed-rule, to-goal, learned), PATH.py:NAME, package.module:NAME, "
    "POLICY.npz (evade export) or sb3:MODEL.zip"
)


class PolicySpecError(ValueError):
    """``--policy`` names nothing usable; the message (one line) says what and why."""


class PolicyStoppedError(RuntimeError):
    """A run stopped because a user policy failed more than ``link.max_aborts`` episodes in a
    row (each ended ABORT, not counted); the message (one line) names the last fault."""


def stop_message(in_a_row: int, last: str) -> str:
    """The one line of a :class:`PolicyStoppedError` (``last``: the last fault's message)."""
    return f"stopped after {in_a_row} episodes in a row aborted; last: {last}"


@dataclass(frozen=True)
class PolicySpec:
    """A parsed ``--policy``: ``kind`` is ``builtin``, ``file``, ``module``, ``export`` or
    ``sb3``; ``where`` the name, path or module; ``attr`` NAME (file and module); ``algo`` the
    SB3 algorithm when given."""

    text: str
    kind: str
    where: str
    attr: str = ""
    algo: str = ""


_ATTR = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*(\.[A-Za-z_][A-Za-z0-9_]*)*$")
_MODULE = _ATTR


def is_builtin(text: str) -> bool:
    """True for the names of the built-in policies."""
    return text in POLICY_NAMES


def parse_spec(text: str) -> PolicySpec:
    """The form of ``text`` (module docstring); :class:`PolicySpecError` when it fits none."""
    if is_builtin(text):
        return PolicySpec(text, "builtin", text)
    if text.startswith("sb3:"):
        rest = text[4:]
        algo, _, path = rest.partition(":")
        if path and algo.lower() in SB3_ALGOS:
            return PolicySpec(text, "sb3", path, algo=algo.lower())
        if not rest:
            raise PolicySpecError(f"{text!r}: name the model, sb3:MODEL.zip")
        return PolicySpec(text, "sb3", rest)
    if text.endswith(".npz"):
        return PolicySpec(text, "export", text)
    where, colon, attr = text.rpartition(":")
    if not colon:
        if text.endswith(".py"):
            raise PolicySpecError(
                f"{text!r}: name the policy in the file, {text}:NAME (a function or an object "
                "with act(obs))"
            )
        raise PolicySpecError(f"unknown policy {text!r}: use {SPEC_FORMS}")
    if not attr or not _ATTR.match(attr):
        raise PolicySpecError(f"{text!r}: {attr!r} is not a Python name (PATH.py:NAME)")
    if where.endswith(".py") or "/" in where or os.sep in where:
        return PolicySpec(text, "file", where, attr)
    if not _MODULE.match(where):
        raise PolicySpecError(
            f"{text!r}: {where!r} is neither a .py file nor a module name (package.module:NAME)"
        )
    return PolicySpec(text, "module", where, attr)


def decision_budget(cfg: EvadeConfig) -> float:
    """Wall s one decision may take: the decision period over the speed factor K
    (``episode.decision_period / link.speed_factor``): past it the next decision is due."""
    return cfg.episode.decision_period / cfg.link.speed_factor


def probe_state(s: Scenario) -> np.ndarray:
    """A typical starting state (f on the West edge, e on the East edge of the middle line,
    both flying at their goals): the state the loader checks a policy on."""
    mid = 0.5 * s.width
    f = VehicleState(mid, 1.0, s.height, s.f_speed, 90.0, 0.0)
    e = VehicleState(mid, s.length - 1.0, s.height, s.enemy_speed_max, 270.0, 0.0)
    return observe(f, e, s)


def load_user_policy(
    text: str,
    cfg: EvadeConfig,
    *,
    seed: int | None = None,
    threaded: bool = False,
    budget_s: float | None = None,
) -> GuardedPolicy:
    """The user policy ``text`` names (not a built-in), guarded and checked once.

    ``seed``: the run's seed for the episodes' ``reset(seed)`` (default the config's);
    ``threaded``: the wire's guard (:class:`agent.user_policy.GuardedPolicy`); ``budget_s``:
    wall s per decision (default :func:`decision_budget`).
    """
    spec = parse_spec(text)
    if spec.kind == "builtin":
        raise PolicySpecError(f"{text!r} is a built-in policy, not a user policy")
    s = cfg.scenario_tuple()
    if spec.kind == "file":
        act, reset = _as_policy(_from_file(spec), spec)
    elif spec.kind == "module":
        act, reset = _as_policy(_from_module(spec), spec)
    elif spec.kind == "export":
        act, reset = _from_export(spec, s), None
    else:
        act, reset = SB3Policy(load_sb3_model(spec), s, spec.text), None
    _probe(act, reset, spec, s)
    return GuardedPolicy(
        act,
        reset,
        name=text,
        budget_s=budget_s if budget_s is not None else decision_budget(cfg),
        seed=cfg.seed if seed is None else seed,
        threaded=threaded,
    )


def resolve_policy(
    text: str,
    cfg: EvadeConfig,
    learner: Learner | None = None,
    **user: Any,
) -> Policy:
    """The policy ``text`` names: a built-in by :func:`make_policy` (``learned`` needs the
    learner), else :func:`load_user_policy` with the keyword arguments ``user``."""
    if is_builtin(text):
        from harness.inprocess.components import make_policy

        return make_policy(text, cfg, learner)
    return load_user_policy(text, cfg, **user)


# -- the forms -------------------------------------------------------------------------------


def _exec_file(path: Path) -> Any:
    """Import the Python file ``path`` as a module of its own; its folder goes on sys.path."""
    digest = hashlib.sha256(str(path.resolve()).encode()).hexdigest()[:12]
    name = f"evade_user_policy_{re.sub(r'[^A-Za-z0-9_]', '_', path.stem)}_{digest}"
    if name in sys.modules:  # loaded once a process: a second --policy of the file shares it
        return sys.modules[name]
    folder = str(path.resolve().parent)
    if folder not in sys.path:
        sys.path.insert(0, folder)
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise PolicySpecError(f"{path}: cannot be imported as Python")
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    try:
        spec.loader.exec_module(module)
    except SyntaxError as exc:
        del sys.modules[name]
        where = f"{path}:{exc.lineno}" if exc.lineno else str(path)
        raise PolicySpecError(f"{where}: syntax error: {exc.msg}") from None
    except Exception as exc:
        del sys.modules[name]
        raise PolicySpecError(f"{path}: importing it raised {describe_exception(exc)}") from None
    return module


def _from_file(spec: PolicySpec) -> Any:
    path = Path(spec.where)
    if not path.is_file():
        raise PolicySpecError(f"{spec.where}: no such file")
    return _attr(_exec_file(path), spec, str(path))


def _from_module(spec: PolicySpec) -> Any:
    cwd = os.getcwd()
    if cwd not in sys.path and "" not in sys.path:
        sys.path.insert(0, cwd)  # as `python -m` would: modules of the current folder
    importlib.invalidate_caches()  # a module written since the last import is found
    try:
        module = importlib.import_module(spec.where)
    except ModuleNotFoundError as exc:
        raise PolicySpecError(
            f"{spec.text}: no module named {exc.name!r} (in the current folder or the installed "
            "packages)"
        ) from None
    except SyntaxError as exc:
        where = f"{exc.filename}:{exc.lineno}" if exc.lineno else spec.where
        raise PolicySpecError(f"{where}: syntax error: {exc.msg}") from None
    except Exception as exc:
        raise PolicySpecError(
            f"{spec.where}: importing it raised {describe_exception(exc)}"
        ) from None
    return _attr(module, spec, spec.where)


def _attr(module: Any, spec: PolicySpec, where: str) -> Any:
    obj = module
    for part in spec.attr.split("."):
        if not hasattr(obj, part):
            found = sorted(
                k
                for k, v in vars(module).items()
                if not k.startswith("_")
                and (callable(v) or hasattr(v, "act"))
                and getattr(v, "__module__", module.__name__) == module.__name__
            )
            hint = f"; it defines {', '.join(found)}" if found else ""
            raise PolicySpecError(f"{where} has no {spec.attr!r}{hint}")
        obj = getattr(obj, part)
    return obj


def _as_policy(obj: Any, spec: PolicySpec) -> tuple[Callable[[np.ndarray], Any], Any]:
    """(act, reset or None) of ``obj``: a class is made first, then an object with ``act`` or a
    function."""
    if inspect.isclass(obj):
        try:
            obj = obj()
        except Exception as exc:
            raise PolicySpecError(
                f"{spec.text}: {spec.attr}() raised {describe_exception(exc)} (a class is made "
                "with no arguments)"
            ) from None
    act = getattr(obj, "act", None)
    if act is not None and callable(act):
        reset = getattr(obj, "reset", None)
        if reset is not None and not callable(reset):
            raise PolicySpecError(f"{spec.text}: its reset is not callable")
        if reset is not None and accepts(reset, 0) is False and accepts(reset) is False:
            raise PolicySpecError(f"{spec.text}: reset must take one argument, seed, or none")
    elif callable(obj):
        act, reset = obj, None
    else:
        raise PolicySpecError(
            f"{spec.text}: {spec.attr} is neither a function nor an object with "
            f"{ACT_SIGNATURE} (it is {type(obj).__name__} {_short(obj)})"
        )
    if accepts(act, None) is False:
        raise PolicySpecError(
            f"{spec.text}: {ACT_SIGNATURE} must take one argument, the 8 state variables (its "
            f"signature is {inspect.signature(act)})"
        )
    return act, reset


def _short(obj: Any) -> str:
    text = repr(obj)
    return text if len(text) <= 40 else text[:39] + "…"


def _from_export(spec: PolicySpec, s: Scenario) -> Callable[[np.ndarray], int]:
    from agent.policy_file import PolicyFileError, load_policy

    try:
        pol = load_policy(spec.where)
    except PolicyFileError as exc:
        raise PolicySpecError(str(exc)) from None
    have, want = pol.meta.get("scenario", {}), s.mdp()
    diff = [k for k in want if k in have and have[k] != want[k]]
    # a variant only the export names (agent.mdp.Scenario.mdp): the config flies the paper's
    diff += [k for k in VARIANT_FIELDS if k in have and k not in want]
    want = {**Scenario._field_defaults, **want}
    if diff:
        k = diff[0]
        raise PolicySpecError(
            f"{spec.where}: learned for another MDP than the config's ({k} {have[k]!r}, the "
            f"config {want[k]!r}{f', and {len(diff) - 1} more' if len(diff) > 1 else ''})"
        )
    return pol.decide


PROBE_SEED = 2**32 - 1
"""The seed of the check's ``reset`` (no episode's: :func:`agent.user_policy.episode_seed`
draws 32-bit seeds from the run's seed, and only by chance this one)."""


def _probe(act: Callable[[np.ndarray], Any], reset: Any, spec: PolicySpec, s: Scenario) -> None:
    """The check at load: ``reset(PROBE_SEED)`` (if it has one), then one ``act`` on
    :func:`probe_state`, which must answer an action."""
    from agent.user_policy import check_action

    what = "reset()"
    try:
        if reset is not None:
            reset(PROBE_SEED) if accepts(reset, 0) is not False else reset()
        what = "act()"
        check_action(act(probe_state(s)))
    except PolicyFaultError as exc:
        raise PolicySpecError(f"{spec.text}: on a starting state, act() {exc}") from None
    except Exception as exc:
        raise PolicySpecError(
            f"{spec.text}: on a starting state, {what} raised {describe_exception(exc)}"
        ) from None


# -- stable-baselines3 ------------------------------------------------------------------------

SB3_MISSING = (
    "is not installed: --policy sb3:… needs the optional extra sb3 "
    "(pip install torch==2.13.0 && pip install -e '.[sb3]')"
)


def sb3_algo(spec: PolicySpec) -> str:
    """The algorithm of an ``sb3:`` spec: given, else the file name's ``ppo-…`` / ``dqn-…``
    (as ``evade sb3 run`` names its models), else the module of the policy class in the zip."""
    if spec.algo:
        return spec.algo
    stem = Path(spec.where).name.lower()
    for algo in SB3_ALGOS:
        if stem.startswith(algo):
            return algo
    try:
        with zipfile.ZipFile(spec.where) as z:
            data = json.loads(z.read("data"))
        module = str(data.get("policy_class", {}).get("__module__", ""))
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise PolicySpecError(f"{spec.where}: not a stable-baselines3 model ({exc})") from None
    for algo in SB3_ALGOS:
        if f".{algo}." in module:
            return algo
    if module.endswith("common.policies"):  # ActorCriticPolicy: PPO's (and A2C's)
        return "ppo"
    raise PolicySpecError(f"{spec.where}: cannot tell its algorithm; name it, sb3:ppo:{spec.where}")


def load_sb3_model(spec: PolicySpec) -> Any:
    """The stable-baselines3 model of an ``sb3:`` spec, on the CPU."""
    if not Path(spec.where).is_file():
        raise PolicySpecError(f"{spec.where}: no such file")
    algo = sb3_algo(spec)
    try:
        import stable_baselines3
        import torch
    except ImportError as exc:
        raise PolicySpecError(f"{exc.name} {SB3_MISSING}") from None
    torch.set_num_threads(1)
    cls = getattr(stable_baselines3, algo.upper())
    try:
        return cls.load(spec.where, device="cpu")
    except Exception as exc:
        raise PolicySpecError(
            f"{spec.where}: cannot load as {algo.upper()}: {describe_exception(exc)}"
        ) from None


class SB3Policy:
    """``policy(obs) -> int``: an SB3 ``model``'s deterministic policy on the raw 8 state
    variables.

    When the model's observation space is Box(−1, 1, (8,)) — the env's default
    ``normalize=True`` — each state is scaled by :func:`agent.user_policy.normalize_observation`
    first (``scaled``), exactly as ``evade/EnemyAvoidance-v0`` gave it to the model while it
    learned; else the raw variables are passed. The spaces must fit the MDP (8 variables, 6
    actions), else :class:`PolicySpecError`.
    """

    def __init__(self, model: Any, s: Scenario, name: str = "sb3") -> None:
        obs_space, act_space = getattr(model, "observation_space", None), model.action_space
        shape = tuple(getattr(obs_space, "shape", ()) or ())
        if shape != (N_STATE,):
            raise PolicySpecError(
                f"{name}: observations of shape {shape}, the MDP has ({N_STATE},)"
            )
        if int(getattr(act_space, "n", -1)) != N_ACTIONS:
            raise PolicySpecError(
                f"{name}: the model's actions are {act_space}, the MDP's Discrete({N_ACTIONS})"
            )
        low = np.asarray(getattr(obs_space, "low", -np.inf), dtype=np.float64)
        high = np.asarray(getattr(obs_space, "high", np.inf), dtype=np.float64)
        self.model, self.scenario = model, s
        self.scaled = bool(np.all(low == -1.0) and np.all(high == 1.0))

    def __call__(self, obs: np.ndarray) -> int:
        """The model's deterministic action for the raw state ``obs``."""
        x = normalize_observation(obs, self.scenario) if self.scaled else np.asarray(obs)
        a, _ = self.model.predict(x, deterministic=True)
        return int(np.asarray(a).reshape(-1)[0])
