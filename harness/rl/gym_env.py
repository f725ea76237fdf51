"""A Gymnasium ``Env`` over the in-process scenario, for other RL libraries.

Registered ids (:mod:`harness.rl.registration`, registered when this module or
``harness.rl.registration`` is imported, or when ``harness`` is imported after gymnasium)::

    import gymnasium as gym
    import harness.rl.gym_env  # noqa: F401  (or gym.make("harness.rl.gym_env:evade/…-v0"))
    env = gym.make("evade/EnemyAvoidance-v0", render_mode="rgb_array")
    env = gym.make("evade/EnemyAvoidanceJSBSim-v0")          # both UAVs flown by JSBSim
    envs = gym.make_vec("evade/EnemyAvoidance-v0", num_envs=4)

Keyword arguments: ``config`` (an :class:`EvadeConfig` or a YAML path; default the embedded
defaults), ``dynamics`` ("kinematic" | "jsbsim", overrides the config's), ``normalize``
(default True), ``render_mode`` (None | "rgb_array").

Observation: the 8 state variables of :mod:`agent.mdp`, in its order — f's speed, f's heading,
distance to f's goal, bearing of the goal, e's speed, e's heading, distance to e, bearing of e
(bearings and e's heading relative to f's heading unless the config says absolute). With a
scenario variant of two enemies (docs/scenarios.md) e is the nearest enemy; a pursuing or
attacking enemy decides before each period's flight, exactly as in ``evade train``.

* ``normalize=True`` (default): Box(−1, 1, (8,), float32), each variable scaled linearly —
  speeds ``2 (v − v_min) / (v_max − v_min) − 1`` (v_min, v_max = scenario speed limits, 10 and
  20 m/s), distances ``2 d / D − 1`` (D = the region's diagonal, 750 m), angles as signed
  degrees / 180 (wrapped to [−180, 180): 0 = dead ahead for relative bearings, ±1 = behind);
  clipped to [−1, 1] (speeds leave their limits slightly under turbulence).
* ``normalize=False``: the raw variables, Box(float64) in metres, m/s and degrees [0, 360) —
  what the tile coder of ``evade train`` sees.

Action: Discrete(6), the MDP's actions. One ``step`` is one decision period. ``terminated``
for collision / goal / attack / out of region; ``truncated`` at the config's step cap. The
reward is eq. 5 (unscaled). ``info`` carries the ending's name. The enemy, the guidance law and
the vehicle model are the config's, exactly as in ``evade train``.

``render()`` with ``render_mode="rgb_array"``: an (H, W, 3) uint8 image of the region (North
up, East right), both goal circles, f and e with their headings, e's collision and attack
circles, and the tracks flown this episode (matplotlib's Agg canvas, no display needed).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from agent.decision import begin_decision, end_decision
from agent.mdp import E_NONE, ENDING_NAMES, N_ACTIONS, observe, state_bounds
from agent.user_policy import normalize_observation
from common.types import DesiredAttitude
from harness.config import EvadeConfig, load_config, with_overrides
from harness.inprocess.components import extra_enemies, guidance_params, make_vehicles
from harness.inprocess.world import EVALUATE, TRAIN, World, compiled_fly, spawn_streams

PURPOSES = {"train": TRAIN, "evaluate": EVALUATE}  # reset(options={"purpose": ...})


_compiled_fly = compiled_fly  # the env's flight of one period (a test swaps it for World.fly)


class EvadeEnv(gym.Env):
    """The enemy-avoidance scenario as a Gymnasium environment."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 1}

    def __init__(
        self,
        config: EvadeConfig | str | Path | None = None,
        *,
        dynamics: str | None = None,
        normalize: bool = True,
        render_mode: str | None = None,
    ) -> None:
        cfg = config if isinstance(config, EvadeConfig) else load_config(config)
        if dynamics is not None:
            cfg = with_overrides(cfg, {"dynamics.model": dynamics})
        if render_mode not in (None, *self.metadata["render_modes"]):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.cfg, self.normalize, self.render_mode = cfg, normalize, render_mode
        self.metadata = {**self.metadata, "render_fps": 1.0 / cfg.episode.decision_period}
        self.scenario = self.cfg.scenario_tuple()
        if normalize:
            self.observation_space = gym.spaces.Box(-1.0, 1.0, (8,), dtype=np.float32)
        else:
            low, high = state_bounds(self.scenario)
            # speeds may leave [10, 20] slightly under noise; bounds stay generous
            low[0] = low[4] = 0.0
            high[0] = high[4] = 2.0 * self.scenario.speed_max
            self.observation_space = gym.spaces.Box(low, high, dtype=np.float64)
        self.action_space = gym.spaces.Discrete(N_ACTIONS)
        self._world: World | None = None
        self._track: list[tuple[float, float, float, float]] = []  # f x, y; e x, y (m)
        self._fig: Any = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """New entry; ``seed`` re-seeds all four streams (entry, f, e, attacks).

        ``seed`` gives the streams ``spawn_streams(seed, TRAIN)`` — those ``evade train`` learns
        on; with ``options={"purpose": "evaluate"}`` they are ``spawn_streams(seed, EVALUATE)``,
        so the resets that follow (without a seed) meet exactly the entries on which ``evade
        evaluate`` / ``compare`` test every policy of that seed (:mod:`harness.rl.env_eval`).
        """
        super().reset(seed=seed)
        purpose = (options or {}).get("purpose", "train")
        if purpose not in PURPOSES:
            raise ValueError(
                f"options['purpose'] must be one of {sorted(PURPOSES)}, got {purpose!r}"
            )
        if seed is not None or self._world is None:
            streams = spawn_streams(
                int(self.np_random.integers(2**63)) if seed is None else seed, PURPOSES[purpose]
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
                extra_enemies=extra_enemies(self.cfg),
            )
        _fs, _es, self._des_f, self._des_e = self._world.reset()
        self._fly = _compiled_fly(self._world) or self._world.fly
        self._steps = 0
        self._track = []
        self._note()
        return self._scaled(self._obs()), {"ending": "none"}

    def _obs(self) -> np.ndarray:
        return observe(self._world.f.state(), self._world.nearest(), self.scenario)

    def _scaled(self, raw: np.ndarray) -> np.ndarray:
        """The observation as returned: ``raw`` itself or normalised (module docstring)."""
        return normalize_observation(raw, self.scenario) if self.normalize else raw

    def _note(self) -> None:
        f, e = self._world.f.state(), self._world.e.state()
        self._track.append((f.x, f.y, e.x, e.y))

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One decision period with ``action``."""
        if self._world is None:
            raise RuntimeError("call reset() before step()")
        a = int(action)
        if not self.action_space.contains(a):
            raise ValueError(f"action must be in 0..{N_ACTIONS - 1}, got {action!r}")
        w = self._world
        obs = self._obs()
        f = w.f.state()
        d = self._des_f
        # the decision step of agent.decision: begin (desired attitude, attack draw), fly, end
        speed, heading, end = begin_decision(
            a, obs, d.speed, d.heading, f.x, f.y, self.scenario, w.streams.policy
        )
        self._des_f = DesiredAttitude(float(speed), float(heading), d.height)
        if end == E_NONE:  # the enemies' decisions (the paper's enemy: none), then the flight
            end = int(w.enemies_decide())
        if end == E_NONE:
            end = int(self._fly(self._des_f, None))
        self._steps += 1
        self._note()
        reward, end, terminated = end_decision(
            a, end, self._steps, self.cfg.episode.max_steps, self.scenario
        )
        truncated = end != E_NONE and not terminated
        return (
            self._scaled(self._obs()),
            float(reward),
            bool(terminated),
            bool(truncated),
            {"ending": ENDING_NAMES[int(end)]},
        )

    def render(self) -> np.ndarray | None:
        """The current picture as an (H, W, 3) uint8 array (``rgb_array``), else None."""
        if self.render_mode != "rgb_array":
            return None
        if self._world is None:
            raise RuntimeError("call reset() before render()")
        if self._fig is None:  # no pyplot: an Agg canvas of our own, no display, no global state
            from matplotlib.backends.backend_agg import FigureCanvasAgg
            from matplotlib.figure import Figure

            self._fig = Figure(figsize=(4.8, 3.6), dpi=100)
            FigureCanvasAgg(self._fig)
        fig = self._fig
        fig.clear()
        _draw(
            fig.add_subplot(),
            self.scenario,
            self._track,
            self._world.f.state(),
            self._world.e.state(),
            self._steps,
        )
        fig.canvas.draw()
        return np.asarray(fig.canvas.buffer_rgba())[..., :3].copy()

    def close(self) -> None:
        """Drop the figure."""
        self._fig = None
        super().close()


def _draw(
    ax: Any, s: Any, track: list[tuple[float, float, float, float]], f: Any, e: Any, steps: int
) -> None:
    """The region (East right, North up), goals, both UAVs, e's circles and the tracks."""
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(Rectangle((0, 0), s.length, s.width, fill=False, lw=1.2, ec="0.3"))
    ax.add_patch(
        Circle(
            (s.goal_f_y, s.goal_f_x),
            s.goal_radius,
            fc="tab:green",
            alpha=0.15,
            ec="tab:green",
            label="f's goal",
        )
    )
    ax.add_patch(
        Circle(
            (s.goal_e_y, s.goal_e_x),
            s.goal_radius,
            fc="none",
            ls="--",
            ec="tab:red",
            alpha=0.6,
            label="e's goal",
        )
    )
    ax.add_patch(Circle((e.y, e.x), s.collision_radius, fc="tab:red", alpha=0.15, ec="none"))
    ax.add_patch(Circle((e.y, e.x), s.attack_scale, fc="none", ec="tab:red", ls=":", lw=0.8))
    t = np.asarray(track) if track else np.empty((0, 4))
    ax.plot(t[:, 1], t[:, 0], color="tab:blue", lw=1.0)
    ax.plot(t[:, 3], t[:, 2], color="tab:red", lw=1.0)
    for st, colour, name in ((f, "tab:blue", "f"), (e, "tab:red", "e")):
        h = np.radians(st.heading)
        ax.plot(st.y, st.x, "o", color=colour, ms=5, label=name)
        ax.arrow(
            st.y,
            st.x,
            40 * np.sin(h),
            40 * np.cos(h),
            color=colour,
            width=2,
            head_width=14,
            length_includes_head=True,
        )
    m = 0.08 * s.length
    ax.set_xlim(-m, s.length + m)
    ax.set_ylim(-m, s.width + m)
    ax.set_aspect("equal")
    ax.set_xlabel("East, m", fontsize=7)
    ax.set_ylabel("North, m", fontsize=7)
    ax.tick_params(labelsize=6)
    ax.set_title(f"step {steps}", fontsize=8)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, frameon=False)
    ax.figure.tight_layout()


from harness.rl import registration  # noqa: E402, F401  (registers the evade/… ids)
