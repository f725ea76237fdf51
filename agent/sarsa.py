"""Sarsa with linear function approximation over binary CMAC features (Sutton & Barto, ch. 10/12).

    Q(s, a)  = Σ_{i ∈ active(s)} w[i, a]
    δ        = r + γ Q(s', a') − Q(s, a)          (Q(s', ·) = 0 when s' is terminal)
    w[i, a] += α' δ   for every active i          (α' = α / n_active if ``alpha_per_active``)

With eligibility traces (λ > 0) the update uses replacing traces over (a, i). Truncation (step
cap, lost link, abort) is *not* termination: the last update bootstraps on Q(s', a').

Action selection is ε-greedy with ties broken uniformly at random. All randomness comes from
the ``np.random.Generator`` the caller passes in. The kernels are numba-compiled and shared by
the fast in-process loop and :class:`SarsaLearner`.
"""

from __future__ import annotations

import json
import math
import zipfile
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TypedDict

import numpy as np
from numba import njit

from agent.mdp import VARIANT_FIELDS, Scenario
from agent.tiles import TileCoder


class _IhtArrays(TypedDict, total=False):
    """The joint tilings' index hash table, saved beside the weights (:meth:`SarsaLearner.save`)."""

    iht_keys: np.ndarray
    iht_values: np.ndarray
    iht_collisions: np.ndarray


@dataclass(frozen=True)
class SarsaConfig:
    """Learning parameters; the one place their defaults live (``harness.config`` reads them).

    The paper prints α = 0.1, γ = 0, ε = 0.01 (configs/paper.yaml); evade's defaults
    (configs/default.yaml) learn with a discount and an optimistic start.
    """

    alpha: float = 0.2  # step size (divided by the active tiles when alpha_per_active)
    gamma: float = 0.99  # discount (the paper prints 0: only the immediate reward is learned)
    epsilon: float = 0.01  # exploration probability [paper]
    lam: float = 0.0  # eligibility-trace decay λ (0: one-step Sarsa)
    alpha_per_active: bool = True  # divide α by the number of active tiles
    q_init: float = 400.0  # initial Q(s, a) for every s, a (spread evenly over the active tiles)

    def __post_init__(self) -> None:
        checks = {
            "alpha": 0.0 < self.alpha <= 1.0,
            "gamma": 0.0 <= self.gamma <= 1.0,
            "epsilon": 0.0 <= self.epsilon <= 1.0,
            "lam": 0.0 <= self.lam <= 1.0,
        }
        for name, ok in checks.items():
            if not ok:
                raise ValueError(f"sarsa.{name} = {getattr(self, name)} is out of range")


@njit(cache=True)
def q_values_into(w: np.ndarray, idx: np.ndarray, n_idx: int, out: np.ndarray) -> None:
    """out[a] = Σ_i w[idx[i], a] for every action a (features × actions layout: one cache
    line a feature)."""
    n_act = w.shape[1]
    if n_act == 6:  # the paper's six actions: sums in registers (out may alias w for LLVM)
        q0 = q1 = q2 = q3 = q4 = q5 = 0.0
        for i in range(n_idx):
            row = idx[i]
            q0 += w[row, 0]
            q1 += w[row, 1]
            q2 += w[row, 2]
            q3 += w[row, 3]
            q4 += w[row, 4]
            q5 += w[row, 5]
        out[0], out[1], out[2], out[3], out[4], out[5] = q0, q1, q2, q3, q4, q5
        return
    for a in range(n_act):
        out[a] = 0.0
    for i in range(n_idx):
        row = idx[i]
        for a in range(n_act):
            out[a] += w[row, a]


@njit(cache=True)
def argmax_random_tie(q: np.ndarray, rng: np.random.Generator) -> int:
    """Index of the largest entry of ``q``, ties broken uniformly with one draw from ``rng``."""
    best = q.max()
    n_best = 0
    for a in range(q.shape[0]):
        if q[a] == best:
            n_best += 1
    pick = int(rng.random() * n_best)
    for a in range(q.shape[0]):
        if q[a] == best:
            if pick == 0:
                return a
            pick -= 1
    return q.shape[0] - 1


@njit(cache=True)
def epsilon_greedy(q: np.ndarray, epsilon: float, rng: np.random.Generator) -> int:
    """ε-greedy over ``q``: one draw decides explore/exploit, then one draw picks the action."""
    if rng.random() < epsilon:
        return int(rng.random() * q.shape[0])
    return argmax_random_tie(q, rng)


@njit(cache=True)
def sarsa_update(w, z, idx, n_idx, action, delta, alpha_eff, gamma_lam, use_traces):
    """Apply one TD error ``delta`` for (s, a) whose active features are ``idx[:n_idx]``.

    Without traces only w[idx, action] moves. With traces, ``z`` (same shape as ``w``) holds
    replacing traces; it is decayed by γλ after the update.
    """
    if not use_traces:
        step = alpha_eff * delta
        for i in range(n_idx):
            w[idx[i], action] += step
        return
    for i in range(n_idx):
        z[idx[i], action] = 1.0
    w += alpha_eff * delta * z
    z *= gamma_lam


class ConfigMismatchError(ValueError):
    """A weights file was written under a different configuration."""


@dataclass
class SarsaLearner:
    """Weights, traces and the update rule; the compiled loops call the same kernels."""

    config: SarsaConfig
    n_actions: int
    n_features: int
    n_active: int

    def __post_init__(self) -> None:
        # features × actions; Q(s, a) = q_init everywhere at the start (optimism explores)
        self.w = np.full((self.n_features, self.n_actions), self.config.q_init / self.n_active)
        self.z = np.zeros_like(self.w) if self.config.lam > 0 else np.zeros((1, 1))
        self._q = np.empty(self.n_actions)

    @property
    def alpha_eff(self) -> float:
        """The step size applied to each active weight."""
        c = self.config
        return c.alpha / self.n_active if c.alpha_per_active else c.alpha

    def q_values(self, idx: np.ndarray) -> np.ndarray:
        """Q(s, ·) for the active indices ``idx`` of s (a fresh array)."""
        q_values_into(self.w, idx, idx.shape[0], self._q)
        return self._q.copy()

    def act(self, idx: np.ndarray, rng: np.random.Generator, *, greedy: bool = False) -> int:
        """ε-greedy action (greedy with random ties when ``greedy``)."""
        q_values_into(self.w, idx, idx.shape[0], self._q)
        if greedy:
            return int(argmax_random_tie(self._q, rng))
        return int(epsilon_greedy(self._q, self.config.epsilon, rng))

    def start_episode(self) -> None:
        """Clear eligibility traces."""
        self.z[:] = 0.0

    def update(
        self,
        idx: np.ndarray,
        action: int,
        reward: float,
        next_idx: np.ndarray | None,
        next_action: int,
        *,
        terminated: bool,
    ) -> float:
        """One Sarsa update; returns the TD error δ. ``next_idx`` may be None if terminated."""
        q_values_into(self.w, idx, idx.shape[0], self._q)
        q_sa = self._q[action]
        target = reward
        if not terminated and next_idx is not None:
            q_values_into(self.w, next_idx, next_idx.shape[0], self._q)
            target += self.config.gamma * self._q[next_action]
        delta = target - q_sa
        c = self.config
        sarsa_update(
            self.w,
            self.z,
            idx,
            idx.shape[0],
            action,
            delta,
            self.alpha_eff,
            c.gamma * c.lam,
            c.lam > 0,
        )
        return float(delta)

    # -- persistence -------------------------------------------------------------------------

    def save(self, path: str | Path, meta: dict[str, Any], coder: TileCoder | None = None) -> Path:
        """Write weights, the full config (``meta``: tile coder, MDP, …) and, with joint
        tilings, the coder's index hash table to one ``.npz``."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        full = {"sarsa": asdict(self.config), **meta}
        extra: _IhtArrays = {}
        if coder is not None and len(coder.iht):
            keys, values = coder.iht_arrays()
            extra = {
                "iht_keys": keys,
                "iht_values": values,
                "iht_collisions": np.array(coder.collisions),
            }
        np.savez(path, w=self.w, meta=np.array(json.dumps(full, sort_keys=True)), **extra)
        return path

    def load(self, path: str | Path, meta: dict[str, Any], coder: TileCoder | None = None) -> None:
        """Load weights written by :meth:`save`; raise ConfigMismatchError if configs differ.

        The Sarsa step parameters (α, ε, λ) may differ — only what changes the meaning of the
        weights is compared: the tile coder, the MDP, the action count and γ. With joint
        tilings the saved index hash table is restored into ``coder``.
        """
        stored, w_shape = weights_header(path)  # nothing past the meta is decompressed yet
        expected = json.loads(json.dumps({"sarsa": {"gamma": self.config.gamma}, **meta}))
        got = {
            "sarsa": {"gamma": stored.get("sarsa", {}).get("gamma")},
            **{k: stored.get(k) for k in meta},
        }
        diffs = _diff(expected, got) + variant_diffs(expected.get("scenario"), got.get("scenario"))
        if diffs or w_shape != self.w.shape:
            shape = (
                [] if w_shape == self.w.shape else [f"weights shape {w_shape} != {self.w.shape}"]
            )
            raise ConfigMismatchError(
                f"{path}: weights were learned under another configuration: "
                + "; ".join(shape + diffs)
            )
        iht_max = coder.config.hash_size if coder is not None else None
        _, w = read_weights(path, shape=self.w.shape, iht_max=iht_max)
        self.w[:] = w
        if coder is not None:
            with np.load(Path(path), allow_pickle=False) as data:
                if "iht_keys" in data:
                    keys, values = data["iht_keys"], data["iht_values"]
                    size = coder.config.hash_size
                    fits = len(values) == 0 or (values.min() >= 0 and values.max() < size)
                    if keys.shape != values.shape or not fits:
                        raise ConfigMismatchError(
                            f"{path}: index hash table does not fit {size} slots"
                        )
                    coder.restore_iht(keys, values, int(data["iht_collisions"]))
                elif coder.config.joint:
                    raise ConfigMismatchError(f"{path}: joint tilings but no index hash table")


MAX_META_BYTES = 1 << 20
"""Largest config (``meta``) a weights file may hold, bytes (decompressed)."""
MAX_WEIGHTS_BYTES = 1 << 30
"""Largest weights array read when no shape is expected (``evade export`` without a config)."""
MAX_IHT_ENTRIES = 1 << 24
"""Largest index hash table read when no tile coder bounds it."""


def _not_weights(path: str | Path, exc: BaseException) -> ConfigMismatchError:
    """The one-line error for a file that is not an evade weights file at all."""
    reason = str(exc) or type(exc).__name__
    if isinstance(exc, EOFError):
        reason = "empty file"
    elif isinstance(exc, zipfile.BadZipFile):
        reason = f"truncated or not an npz file: {exc}"
    return ConfigMismatchError(f"{path}: not an evade weights file ({reason})")


def npz_headers(path: str | Path) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
    """Shape and dtype of each array of an ``.npz``, from the zip directory and each member's
    npy header alone: nothing past a header is decompressed (a decompression bomb costs
    nothing here). ValueError if a member's uncompressed size in the zip header is not what
    its npy header's shape and dtype make (header + shape × itemsize), or it holds objects."""
    out: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
    with zipfile.ZipFile(Path(path)) as zf:
        for info in zf.infolist():
            if not info.filename.endswith(".npy"):
                continue
            name = info.filename[: -len(".npy")]
            with zf.open(info) as f:
                version = np.lib.format.read_magic(f)
                if version == (1, 0):
                    shape, _, dtype = np.lib.format.read_array_header_1_0(f)
                elif version == (2, 0):
                    shape, _, dtype = np.lib.format.read_array_header_2_0(f)
                else:
                    raise ValueError(f"{name}: npy format {version} not supported")
                offset = f.tell()
            if dtype.hasobject:
                raise ValueError(f"{name}: an array of Python objects")
            nbytes = math.prod(shape) * dtype.itemsize
            if info.file_size != offset + nbytes:
                raise ValueError(
                    f"{name}: {info.file_size} bytes in the zip header, {offset + nbytes} for "
                    f"its shape {shape} of {dtype}"
                )
            out[name] = (tuple(shape), dtype)
    return out


def _checked_headers(
    path: str | Path, shape: tuple[int, ...] | None, iht_max: int | None
) -> tuple[int, ...]:
    """The weights shape of ``path`` after checking every array it will be read from against
    its bounds (``shape``: the expected weights shape; ``iht_max``: most IHT entries), all from
    the headers (:func:`npz_headers`); ConfigMismatchError naming what is wrong."""
    try:
        heads = npz_headers(path)
    except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise _not_weights(path, exc) from None
    for name in ("meta", "w"):
        if name not in heads:
            raise ConfigMismatchError(f"{path}: not an evade weights file (no {name!r} in it)")
    m_shape, m_dtype = heads["meta"]
    if m_shape != () or m_dtype.kind != "U" or m_dtype.itemsize > MAX_META_BYTES:
        raise ConfigMismatchError(
            f"{path}: not an evade weights file (its config is {m_shape} of {m_dtype}, at most "
            f"{MAX_META_BYTES} bytes of text expected)"
        )
    w_shape, w_dtype = heads["w"]
    if w_dtype.kind not in "biuf":
        raise ConfigMismatchError(f"{path}: weights of {w_dtype}; refusing to use them")
    if shape is not None and w_shape != tuple(shape):
        raise ConfigMismatchError(
            f"{path}: weights shape {w_shape} != {tuple(shape)} (from the file's headers)"
        )
    if math.prod(w_shape) * w_dtype.itemsize > MAX_WEIGHTS_BYTES:
        raise ConfigMismatchError(
            f"{path}: weights of shape {w_shape} ({w_dtype}) exceed {MAX_WEIGHTS_BYTES} bytes"
        )
    limit = MAX_IHT_ENTRIES if iht_max is None else iht_max
    for name in ("iht_keys", "iht_values"):
        if name in heads:
            i_shape, i_dtype = heads[name]
            if len(i_shape) != 1 or i_dtype.kind not in "iu" or i_shape[0] > limit:
                raise ConfigMismatchError(
                    f"{path}: {name} is {i_shape} of {i_dtype}; at most {limit} integers expected"
                )
    if "iht_collisions" in heads and heads["iht_collisions"][0] != ():
        raise ConfigMismatchError(f"{path}: iht_collisions is not one number")
    return w_shape


def weights_header(path: str | Path) -> tuple[dict[str, Any], tuple[int, ...]]:
    """(config dict, weights shape) of a weights file, from its bounded config and its npy
    headers only: the weights are not decompressed (:func:`npz_headers`)."""
    w_shape = _checked_headers(path, None, None)
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise _not_weights(path, exc) from None
    if not isinstance(meta, dict):
        raise ConfigMismatchError(f"{path}: not an evade weights file (no config in it)")
    return meta, w_shape


def read_weights(
    path: str | Path, shape: tuple[int, ...] | None = None, iht_max: int | None = None
) -> tuple[dict[str, Any], np.ndarray]:
    """(config dict, weights array) of a weights file; a clear one-line error if it is not one
    (missing, empty, truncated, not an npz, no meta), if a weight is NaN or infinite, or if an
    array's size in the zip and npy headers is not the expected one — checked *before*
    anything is decompressed (``shape``: the weights shape the config makes; None: at most
    :data:`MAX_WEIGHTS_BYTES`; ``iht_max``: most index hash table entries), so a
    decompression bomb is refused at the cost of reading its headers."""
    _checked_headers(path, shape, iht_max)
    try:
        with np.load(Path(path), allow_pickle=False) as data:
            meta, w = json.loads(str(data["meta"])), np.array(data["w"])
    except (OSError, KeyError, ValueError, EOFError, zipfile.BadZipFile) as exc:
        raise _not_weights(path, exc) from None
    if not isinstance(meta, dict):
        raise ConfigMismatchError(f"{path}: not an evade weights file (no config in it)")
    if not np.issubdtype(w.dtype, np.number) or not np.isfinite(w).all():
        bad = int(np.size(w) - np.isfinite(w).sum()) if np.issubdtype(w.dtype, np.number) else -1
        what = f"{bad} non-finite weights (NaN or inf)" if bad >= 0 else f"weights of {w.dtype}"
        raise ConfigMismatchError(f"{path}: {what}; refusing to use them")
    return meta, w


def variant_diffs(want: Any, have: Any) -> list[str]:
    """The scenario variants (:data:`agent.mdp.VARIANT_FIELDS`) a file's MDP has and the
    config's lacks: :meth:`agent.mdp.Scenario.mdp` names a variant field only where it differs
    from the paper's, so a field only the file has is a variant the config does not fly."""
    if not isinstance(want, dict) or not isinstance(have, dict):
        return []
    return [
        f"scenario.{k}: file has {have[k]!r}, config has {Scenario._field_defaults[k]!r}"
        for k in VARIANT_FIELDS
        if k in have and k not in want
    ]


def _diff(a: Any, b: Any, prefix: str = "") -> list[str]:
    """What differs between the config's fingerprint ``a`` and the file's ``b``: every key of
    ``a`` must match; keys only the file has (older, wider fingerprints) do not matter."""
    if isinstance(a, dict) and isinstance(b, dict):
        out: list[str] = []
        for k in sorted(a):
            out += _diff(a.get(k), b.get(k), f"{prefix}{k}.")
        return out
    return [] if a == b else [f"{prefix.rstrip('.')}: file has {b!r}, config has {a!r}"]
