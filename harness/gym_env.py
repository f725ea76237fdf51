"""A Gymnasium ``Env`` over the in-process scenario, for other RL libraries.

Observation: the 8 state variables of :mod:`agent.mdp` (Box, float64, its units and bounds).
Action: Discrete(6), the MDP's actions. One ``step`` is one decision period. ``terminated``
for collision / goal / attack / out of region; ``truncated`` at the config's step cap. The
reward is eq. 5. ``info`` carries the ending's name. The enemy, the guidance law and the vehicle
model are the config's, exactly as in ``evade train``.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agent.interfaces import DesiredAttitude
from agent.mdp import (
    ATTACK,
    ENDING_NAMES,
    N_ACTIONS,
    Ending,
    attack_probability,
    next_desired,
    observe,
    state_bounds,
    step_reward,
)
from harness.components import guidance_params, make_vehicles
from harness.config import EvadeConfig, load_config
from harness.world import World, spawn_streams


class EvadeEnv(gym.Env):
    """The enemy-avoidance scenario as a Gymnasium environment."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, config: EvadeConfig | None = None) -> None:
        self.cfg = config or load_config(None)
        self.scenario = self.cfg.scenario_tuple()
        low, high = state_bounds(self.scenario)
        # speeds may leave [10, 20] slightly under noise; bounds stay generous
        low[0] = low[4] = 0.0
        high[0] = high[4] = 2.0 * self.scenario.speed_max
        self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        self._world: World | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """New entry; ``seed`` re-seeds all four streams (entry, f, e, attacks)."""
        super().reset(seed=seed)
        if seed is not None or self._world is None:
            streams = spawn_streams(
                int(self.np_random.integers(2**63)) if seed is None else seed, 0
            )
            gf, ge = guidance_params(self.cfg)
            f, e = make_vehicles(self.cfg)
            ep = self.cfg.episode
            self._world = World(
                self.scenario,
                f,
                e,
                streams,
                guidance_f=gf,
                guidance_e=ge,
                decision_period=ep.decision_period,
                control_period=ep.control_period,
            )
        _fs, _es, self._des_f, self._des_e = self._world.reset()
        self._steps = 0
        return self._obs(), {"ending": "none"}

    def _obs(self) -> np.ndarray:
        return observe(self._world.f.state(), self._world.e.state(), self.scenario)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision period with ``action``."""
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(f"action must be in 0..{N_ACTIONS - 1}, got {action!r}")
        w = self._world
        obs = self._obs()
        self._des_f = next_desired(a, self._des_f, w.f.state(), self.scenario)
        ending = Ending.NONE
        if a == ATTACK:
            p = attack_probability(obs[6], self.scenario.attack_scale)
            if w.streams.policy.random() < p:
                ending = Ending.ATTACK
        if ending == Ending.NONE:
            ending = w.fly(self._des_f, DesiredAttitude(*self._des_e))
        self._steps += 1
        reward = float(step_reward(a, int(ending), self.scenario))
        truncated = ending == Ending.NONE and self._steps >= self.cfg.episode.max_steps
        return (
            self._obs(),
            reward,
            ending.terminated,
            truncated,
            {"ending": "timeout" if truncated else ENDING_NAMES[int(ending)]},
        )
