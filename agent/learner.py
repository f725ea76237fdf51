"""One learner: the CMAC tile coder and the linear Sarsa weights over its features, as one object.

A :class:`Learner` owns its :class:`agent.tiles.TileCoder` (which state goes to which features;
with joint tilings, the index hash table grown while learning) and its
:class:`agent.sarsa.SarsaLearner` (weights ``w``, traces ``z`` and the update rule). Everything
that acts, learns, saves or loads takes the one object; the compiled loops read its arrays
(``w``, ``z``, ``coder.kernel_args()``) and call the same numba kernels.

The weights file is :meth:`agent.sarsa.SarsaLearner.save`'s: weights, the config (``meta``) and,
with joint tilings, the coder's index hash table, in one ``.npz``.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from agent.sarsa import SarsaConfig, SarsaLearner
from agent.tiles import TileCoder, TileCoderConfig


@dataclass
class Learner:
    """The tile coder and the Sarsa learner that indexes its features (``coder.n_features``
    rows of weights, ``coder.n_active`` active a state)."""

    coder: TileCoder
    sarsa: SarsaLearner

    @classmethod
    def fresh(cls, tiles: TileCoderConfig, sarsa: SarsaConfig, n_actions: int) -> Learner:
        """A new coder over ``tiles`` and weights with Q(s, a) = ``sarsa.q_init`` everywhere."""
        coder = TileCoder(tiles)
        return cls(coder, SarsaLearner(sarsa, n_actions, coder.n_features, coder.n_active))

    # -- the arrays and parameters the compiled loops read --------------------------------

    @property
    def w(self) -> np.ndarray:
        """The weights, features × actions."""
        return self.sarsa.w

    @property
    def z(self) -> np.ndarray:
        """The eligibility traces (shape of ``w`` with λ > 0, else 1 × 1)."""
        return self.sarsa.z

    @property
    def config(self) -> SarsaConfig:
        """The Sarsa parameters (α, γ, ε, λ, …)."""
        return self.sarsa.config

    @property
    def n_actions(self) -> int:
        """Number of actions (columns of ``w``)."""
        return self.sarsa.n_actions

    @property
    def alpha_eff(self) -> float:
        """The step size applied to each active weight."""
        return self.sarsa.alpha_eff

    def with_coder_copy(self) -> Learner:
        """The same weights (shared, not copied) over a copy of the coder: with joint tilings
        encoding grows the index hash table, so a test runs on a copy and leaves this one's."""
        return Learner(self.coder.copy(), self.sarsa)

    # -- acting and learning -------------------------------------------------------------

    def encode(self, obs: np.ndarray) -> np.ndarray:
        """The active feature indices of the observation ``obs`` (m, m/s, degrees)."""
        return self.coder.encode(obs)

    def q_values(self, obs: np.ndarray) -> np.ndarray:
        """Q(obs, ·), a fresh array."""
        return self.sarsa.q_values(self.coder.encode(obs))

    def act(self, obs: np.ndarray, rng: np.random.Generator, *, greedy: bool = False) -> int:
        """ε-greedy action at ``obs`` (greedy with random ties when ``greedy``)."""
        return self.sarsa.act(self.coder.encode(obs), rng, greedy=greedy)

    def start_episode(self) -> None:
        """Clear eligibility traces."""
        self.sarsa.start_episode()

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
        """One Sarsa update over the features ``idx`` of s (from :meth:`encode`: a step encodes
        each state once, for both the choice and the update); returns the TD error δ."""
        return self.sarsa.update(idx, action, reward, next_idx, next_action, terminated=terminated)

    # -- persistence -----------------------------------------------------------------------

    def save(self, path: str | Path, meta: dict[str, Any]) -> Path:
        """Write the weights file (weights, config ``meta``, index hash table if any)."""
        return self.sarsa.save(path, meta, self.coder)

    def load(self, path: str | Path, meta: dict[str, Any]) -> None:
        """Load a weights file written under ``meta``; ConfigMismatchError if it was not."""
        self.sarsa.load(path, meta, self.coder)
