"""A learned policy as one self-describing file that runs with numpy alone.

This module imports only numpy and the standard library, so it can be copied by itself to a
companion computer next to the policy file::

    from policy_file import load_policy
    policy = load_policy("policy.npz")          # checks format, version, shapes, SHA-256
    a = policy.decide(state)                    # 8 state variables (agent.mdp's table) → 0..5
    a = policy.decide(policy.observe(fx, fy, fv, fpsi, ex, ey, ev, epsi))

File (``.npz``, a zip of two arrays, read with ``allow_pickle=False``):

* ``weights`` — float64, features × actions: Q(s, a) = Σ_{i ∈ active(s)} weights[i, a];
* ``meta`` — one JSON string: ``format`` (``evade-policy``), ``version`` (:data:`VERSION`),
  ``tiles`` (the tile coder's layout: lows, highs, widths, wrap, n_tilings, and the derived
  ntiles / bases / n_features / n_active), ``scenario`` (the MDP's parameters), the state and
  action names, the weights' shape, the Sarsa settings it was learned with, free ``provenance``
  and ``sha256``: the SHA-256 of the canonical meta JSON without that key followed by the
  weights' little-endian bytes.

Features are the 1-D CMAC tilings of :mod:`agent.tiles` (identical indices). Joint tilings
map through an index hash table built while learning, which a weights file does not hold, so
they cannot be exported. The decision is greedy over Q; ties go to the lowest action index
(the in-process :class:`agent.policies.LearnedPolicy` breaks them at random).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

FORMAT = "evade-policy"
VERSION = 1
STATE_NAMES = ("v_f", "psi_f", "d_fg", "om_g", "v_e", "psi_e", "d_fe", "om_e")
ACTION_NAMES = ("to_goal", "faster", "slower", "right", "left", "attack")


class PolicyFileError(ValueError):
    """Not a valid policy file; the message says what is wrong."""


def tile_layout(lows, highs, widths, wrap, n_tilings: int) -> dict[str, Any]:
    """The 1-D tile coder layout, computed as :class:`agent.tiles.TileCoder` does."""
    spans = [h - lo for lo, h in zip(lows, highs, strict=True)]
    ntiles = [
        round(s / w) if wr else math.floor(s / w + (n_tilings - 1) / n_tilings) + 1
        for s, w, wr in zip(spans, widths, wrap, strict=True)
    ]
    sizes = [n * n_tilings for n in ntiles]
    bases = [sum(sizes[:k]) for k in range(len(sizes))]
    return {
        "lows": [float(v) for v in lows],
        "highs": [float(v) for v in highs],
        "widths": [float(v) for v in widths],
        "wrap": [bool(v) for v in wrap],
        "n_tilings": int(n_tilings),
        "ntiles": ntiles,
        "bases": bases,
        "n_features": sum(sizes),
        "n_active": len(lows) * n_tilings,
    }


def _digest(meta: dict[str, Any], weights: np.ndarray) -> str:
    body = {k: v for k, v in meta.items() if k != "sha256"}
    h = hashlib.sha256(json.dumps(body, sort_keys=True, separators=(",", ":")).encode())
    h.update(np.ascontiguousarray(weights, dtype="<f8").tobytes())
    return h.hexdigest()


def write_policy(
    path: str | Path,
    weights: np.ndarray,
    tiles: dict[str, Any],
    scenario: dict[str, Any],
    *,
    sarsa: dict[str, Any] | None = None,
    provenance: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write one policy file; ``tiles`` as :func:`tile_layout` gives it. Returns the meta."""
    if tiles.get("joint"):
        raise PolicyFileError(
            "joint tilings cannot be exported: their index hash table is not in the weights"
        )
    layout = tile_layout(
        tiles["lows"], tiles["highs"], tiles["widths"], tiles["wrap"], tiles["n_tilings"]
    )
    w = np.ascontiguousarray(weights, dtype=np.float64)
    if w.shape != (layout["n_features"], len(ACTION_NAMES)):
        raise PolicyFileError(
            f"weights shape {w.shape} does not fit the tile coder "
            f"({layout['n_features']} features × {len(ACTION_NAMES)} actions)"
        )
    meta = {
        "format": FORMAT,
        "version": VERSION,
        "tiles": layout,
        "scenario": dict(scenario),
        "state_names": list(STATE_NAMES),
        "action_names": list(ACTION_NAMES),
        "weights_shape": list(w.shape),
        "sarsa": sarsa or {},
        "provenance": provenance or {},
    }
    meta["sha256"] = _digest(meta, w)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("wb") as fh:  # np.savez on a handle: the name is kept exactly as given
        np.savez(fh, weights=w, meta=np.array(json.dumps(meta, sort_keys=True)))
    return meta


@dataclass(frozen=True)
class PortablePolicy:
    """A loaded policy: tile coder, weights and the MDP scenario it was learned for."""

    meta: dict[str, Any]
    weights: np.ndarray
    # the tile layout as arrays, set by __post_init__ (not arguments, not compared, not shown)
    _lows: np.ndarray = field(init=False, repr=False, compare=False)
    _widths: np.ndarray = field(init=False, repr=False, compare=False)
    _umax: np.ndarray = field(init=False, repr=False, compare=False)
    _wrap: np.ndarray = field(init=False, repr=False, compare=False)
    _ntiles: np.ndarray = field(init=False, repr=False, compare=False)
    _bases: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        t = self.meta["tiles"]
        object.__setattr__(self, "_lows", np.asarray(t["lows"], dtype=np.float64))
        object.__setattr__(self, "_widths", np.asarray(t["widths"], dtype=np.float64))
        spans = np.asarray(t["highs"], dtype=np.float64) - self._lows
        object.__setattr__(self, "_umax", spans / self._widths)
        object.__setattr__(self, "_wrap", np.asarray(t["wrap"], dtype=bool))
        object.__setattr__(self, "_ntiles", np.asarray(t["ntiles"], dtype=np.int64))
        object.__setattr__(self, "_bases", np.asarray(t["bases"], dtype=np.int64))

    @property
    def sha256(self) -> str:
        """The file's checksum (compare bench and field copies)."""
        return str(self.meta["sha256"])

    def features(self, state: Any) -> np.ndarray:
        """Active feature indices of one 8-variable state (as :meth:`TileCoder.encode`)."""
        n = int(self.meta["tiles"]["n_tilings"])
        x = np.asarray(state, dtype=np.float64)
        u = (x - self._lows) / self._widths
        u = np.where(self._wrap, u, np.minimum(np.maximum(u, 0.0), self._umax))
        q = np.floor(u * n).astype(np.int64)
        t0 = q // n
        switch = n - (q - t0 * n)
        t0 = np.where(self._wrap, t0 % self._ntiles, t0)
        t1 = np.where(self._wrap & (t0 + 1 == self._ntiles), 0, t0 + 1)
        j = np.arange(n)
        tile = np.where(j[None, :] < switch[:, None], t0[:, None], t1[:, None])
        return (self._bases[:, None] + tile + j[None, :] * self._ntiles[:, None]).ravel()

    def q_values(self, state: Any) -> np.ndarray:
        """Q(state, ·) for the 6 actions."""
        return self.weights[self.features(state)].sum(axis=0)

    def decide(self, state: Any) -> int:
        """The greedy action (lowest index on ties)."""
        return int(np.argmax(self.q_values(state)))

    def observe(self, fx, fy, fv, fpsi, ex, ey, ev, epsi) -> np.ndarray:
        """The 8 state variables from f's and e's local x, y (m), speed (m/s), heading (deg),
        as :func:`agent.mdp.observe` computes them for this policy's scenario."""
        s = self.meta["scenario"]

        def wrap(a):
            r = a % 360.0
            return 0.0 if r >= 360.0 else r

        def bearing(x0, y0, x1, y1):
            return wrap(math.degrees(math.atan2(y1 - y0, x1 - x0)))

        om_g = bearing(fx, fy, s["goal_f_x"], s["goal_f_y"])
        om_e = bearing(fx, fy, ex, ey)
        psi_e = epsi
        if s.get("relative_bearings"):
            om_g, om_e, psi_e = wrap(om_g - fpsi), wrap(om_e - fpsi), wrap(epsi - fpsi)
        return np.array([
            fv, wrap(fpsi), math.hypot(s["goal_f_x"] - fx, s["goal_f_y"] - fy), om_g,
            ev, wrap(psi_e), math.hypot(ex - fx, ey - fy), om_e,
        ])  # fmt: skip


def load_policy(path: str | Path) -> PortablePolicy:
    """Read and validate a policy file (format, version, shapes, checksum)."""
    try:
        raw = Path(path).read_bytes()
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            w = np.array(data["weights"])
    except FileNotFoundError:
        raise PolicyFileError(f"{path}: no such file") from None
    except EOFError:
        raise PolicyFileError(f"{path}: not a readable policy file (empty file)") from None
    except (OSError, KeyError, ValueError, zipfile.BadZipFile) as exc:
        raise PolicyFileError(f"{path}: not a readable policy file ({exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        raise PolicyFileError(f"{path}: not an {FORMAT} file")
    if meta.get("version") != VERSION:
        raise PolicyFileError(
            f"{path}: format version {meta.get('version')}, this reader {VERSION}"
        )
    try:
        t = meta["tiles"]
        layout = tile_layout(t["lows"], t["highs"], t["widths"], t["wrap"], t["n_tilings"])
        shape = (layout["n_features"], len(meta["action_names"]))
    except (KeyError, TypeError, ValueError, ZeroDivisionError) as exc:
        raise PolicyFileError(f"{path}: bad tile coder description ({exc})") from None
    if any(layout[k] != t.get(k) for k in ("ntiles", "bases", "n_features", "n_active")):
        raise PolicyFileError(f"{path}: tile coder layout does not match its own parameters")
    if w.dtype != np.float64 or w.shape != shape or list(shape) != meta.get("weights_shape"):
        raise PolicyFileError(f"{path}: weights {w.dtype} {w.shape}, expected float64 {shape}")
    if not np.isfinite(w).all():
        bad = int(w.size - np.isfinite(w).sum())
        raise PolicyFileError(f"{path}: {bad} non-finite weights (NaN or inf); refusing the policy")
    if len(t["lows"]) != len(STATE_NAMES) or meta["action_names"] != list(ACTION_NAMES):
        raise PolicyFileError(f"{path}: not the 8-variable, 6-action evade MDP")
    if _digest(meta, w) != meta.get("sha256"):
        raise PolicyFileError(f"{path}: SHA-256 checksum mismatch (file corrupted or edited)")
    return PortablePolicy(meta, w)


def reference_states(scenario: dict[str, Any], n: int = 6) -> np.ndarray:
    """Fixed 8-variable states (no randomness) spread over the state space, for comparing
    the decisions of two copies of a policy."""
    d = math.hypot(scenario["length"], scenario["width"])
    lo, hi = scenario["speed_min"], scenario["speed_max"]
    out = []
    for k in range(n):
        a = (k + 0.5) / n
        out.append(
            [
                lo + a * (hi - lo),
                90.0 + 37.0 * k,
                d * (1.0 - a),
                80.0 + 23.0 * k,
                hi - a * (hi - lo),
                270.0 - 29.0 * k,
                40.0 + a * (d - 40.0),
                (95.0 + 61.0 * k) % 360.0,
            ]
        )
    return np.asarray(out, dtype=np.float64)
