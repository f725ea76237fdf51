"""stable-baselines3 PPO and DQN on ``evade/EnemyAvoidance-v0``, tested beside Sarsa.

Needs the optional extra ``sb3`` (``pip install -e '.[sb3]'``: stable-baselines3 and torch; on
this project's machines ``pip install torch==2.13.0`` first, the CPU build). ``evade sb3``
(:mod:`harness.cli.commands.sb3`) is the command line; this module is the work.

Protocol, seed by seed (seed *s*):

* **Training**: the model is built with ``seed=s`` and learns on envs reset with seeds
  ``1000 s + i`` (env *i* of ``n_envs``): training streams, never the evaluation entries.
* **Test**: the deterministic policy (``model.predict(obs, deterministic=True)``) plays the
  first ``episodes`` entries of seed *s*'s evaluation streams (:func:`harness.rl.env_eval.
  run_on_entries`) — the entries on which ``evade compare`` / ``reproduce`` test random,
  fixed-rule, to-goal and Sarsa's learned policy of seed *s*, so every comparison is paired.
* **Sarsa** of seed *s* is trained and tested here too (``harness.experiments.compare.train`` and
  ``evaluate``, the embedded defaults: 14,362 episodes), so the table regenerates from one
  command; its endings equal ``evade compare``'s for that seed.

Presets (``PRESETS``): ``defaults`` is stable-baselines3's own hyper-parameters on the normalised
observations and the raw reward (eq. 5); ``tuned`` is what this project found to work (the
reward scaled by ``reward_scale``, more envs, an entropy bonus; see docs/rl_libraries.md).

Torch is told to use one thread (the machines have 2 cores shared among many jobs); results
are reproducible for a seed on one machine (torch on the CPU with one thread, seeded), not
across torch builds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from agent.mdp import ENDING_NAMES
from harness.config import EvadeConfig
from harness.rl.env_eval import run_on_entries

ALGOS = ("ppo", "dqn")
CHAR = {"none": "n", "collision": "c", "goal": "g", "attack": "a", "out": "o", "timeout": "t",
        "link_lost": "l", "abort": "x"}  # fmt: skip  # one letter an ending, as harness.report

PRESETS: dict[str, dict[str, dict[str, Any]]] = {
    "defaults": {
        "ppo": {"n_envs": 1, "reward_scale": 1.0, "kwargs": {}},
        "dqn": {"n_envs": 1, "reward_scale": 1.0, "kwargs": {}},
    },
    "tuned": {
        "ppo": {
            "n_envs": 8,
            "reward_scale": 0.01,
            "kwargs": {
                "n_steps": 128,
                "batch_size": 256,
                "n_epochs": 10,
                "gamma": 0.99,
                "gae_lambda": 0.95,
                "ent_coef": 0.01,
                "learning_rate": 3e-4,
            },
        },
        "dqn": {
            "n_envs": 1,
            "reward_scale": 0.01,
            "kwargs": {
                "learning_rate": 5e-4,
                "buffer_size": 100_000,
                "learning_starts": 2_000,
                "batch_size": 128,
                "gamma": 0.99,
                "train_freq": 4,
                "gradient_steps": 1,
                "target_update_interval": 2_000,
                "exploration_fraction": 0.2,
                "exploration_final_eps": 0.02,
                "policy_kwargs": {"net_arch": [128, 128]},
            },
        },
    },
}


class MissingExtraError(RuntimeError):
    """stable-baselines3 / torch are not installed (the optional extra ``sb3``)."""


def _import_sb3() -> Any:
    try:
        import stable_baselines3
        import torch
    except ImportError as exc:  # the extra is optional
        raise MissingExtraError(
            f"{exc.name} is not installed: pip install torch==2.13.0 && pip install -e '.[sb3]'"
        ) from None
    torch.set_num_threads(1)
    return stable_baselines3


@dataclass
class SB3Result:
    """One (algorithm, seed): its test endings (codes of ENDING_NAMES) and steps per entry."""

    algo: str
    preset: str
    seed: int
    timesteps: int
    ending: np.ndarray
    steps: np.ndarray
    train_wall: float
    eval_wall: float
    hyper: dict[str, Any] = field(default_factory=dict)

    @property
    def goal(self) -> float:
        """Fraction of test episodes that reached the goal."""
        return float(np.mean(self.ending == ENDING_NAMES.index("goal")))

    def to_json(self) -> dict[str, Any]:
        """Plain data (endings as one letter each, as docs/results/quick.json stores them)."""
        return {
            "algo": self.algo,
            "preset": self.preset,
            "seed": self.seed,
            "timesteps": self.timesteps,
            "endings": "".join(CHAR[ENDING_NAMES[int(c)]] for c in self.ending),
            "steps": [int(s) for s in self.steps],
            "train_wall_s": round(self.train_wall, 1),
            "eval_wall_s": round(self.eval_wall, 1),
            "goal": self.goal,
            "hyper": self.hyper,
        }


def make_vec_env(cfg: EvadeConfig | None, seed: int, n_envs: int, reward_scale: float) -> Any:
    """``n_envs`` envs (SB3's DummyVecEnv) on training streams ``1000 seed + i``, reward × scale."""
    import gymnasium as gym
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv

    from harness.rl.gym_env import EvadeEnv

    def factory(i: int) -> Callable[[], Any]:
        def make() -> Any:
            env: Any = Monitor(EvadeEnv(cfg))
            if reward_scale != 1.0:
                env = gym.wrappers.TransformReward(env, lambda r: reward_scale * r)
            return env

        return make

    venv = DummyVecEnv([factory(i) for i in range(n_envs)])
    return venv


def _hyper(preset: str, algo: str) -> dict[str, Any]:
    """The hyper-parameters of ``algo`` in ``preset`` as a result records them."""
    p = PRESETS[preset][algo]
    return {"n_envs": p["n_envs"], "reward_scale": p["reward_scale"], **p["kwargs"]}


def train_model(
    algo: str,
    preset: str,
    seed: int,
    timesteps: int,
    cfg: EvadeConfig | None = None,
    progress: Callable[[int], None] | None = None,
    checkpoints: dict[int, Callable[[Any], None]] | None = None,
) -> tuple[Any, float]:
    """Train ``algo`` with ``preset`` for ``timesteps`` env steps; (model, wall seconds).

    ``progress(n)`` gets the env steps done since its last call; ``checkpoints`` maps a step
    count to a function called with the model when training passes it (learning curves)."""
    sb3 = _import_sb3()
    from stable_baselines3.common.callbacks import BaseCallback

    p = PRESETS[preset][algo]
    venv = make_vec_env(cfg, seed, p["n_envs"], p["reward_scale"])
    cls = {"ppo": sb3.PPO, "dqn": sb3.DQN}[algo]
    model = cls("MlpPolicy", venv, seed=seed, verbose=0, device="cpu", **p["kwargs"])
    venv.seed(1000 * seed)  # the model's seeding set seed + i: back to 1000 s + i (no overlap)
    pending = sorted((checkpoints or {}).items())

    class Tick(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.last = 0

        def _on_step(self) -> bool:
            if progress is not None and self.num_timesteps - self.last >= 1000:
                progress(self.num_timesteps - self.last)
                self.last = self.num_timesteps
            while pending and self.num_timesteps >= pending[0][0]:
                pending.pop(0)[1](self.model)
            return True

    t0 = time.perf_counter()
    cb = Tick()
    model.learn(total_timesteps=timesteps, callback=cb)
    wall = time.perf_counter() - t0
    if progress is not None and model.num_timesteps > cb.last:
        progress(model.num_timesteps - cb.last)
    return model, wall


def play_model(
    model: Any,
    seed: int,
    episodes: int,
    cfg: EvadeConfig | None = None,
    progress: Callable[[int], None] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The deterministic policy of ``model`` on seed ``seed``'s evaluation entries."""

    def act(obs: np.ndarray) -> int:
        a, _ = model.predict(obs, deterministic=True)
        return int(a)

    return run_on_entries(act, seed, episodes, cfg=cfg, progress=progress)


TUNING_SEED = 100  # learning curves are measured on this seed's evaluation entries, never on
# the entries of the seeds that are reported (0, 1, 2, ...)


def run_seed(
    algo: str,
    preset: str,
    seed: int,
    timesteps: int,
    episodes: int,
    out_dir: Any,
    *,
    curve_every: int = 25_000,
    curve_entries: int = 200,
    cfg: EvadeConfig | None = None,
    progress: Callable[[str, int], None] | None = None,
) -> dict[str, Any]:
    """Train, record a learning curve, test; write ``<algo>-<preset>-seed<s>.json`` and the
    model (``.zip``, and one per curve point) into ``out_dir``; returns the JSON's content.

    The curve: every ``curve_every`` steps the deterministic policy plays ``curve_entries``
    evaluation entries of :data:`TUNING_SEED` (goal fraction, steps, wall time so far)."""
    import json
    from pathlib import Path

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    stem = f"{algo}-{preset}-seed{seed}"
    curve: list[dict[str, Any]] = []
    t0 = time.perf_counter()

    def point(model: Any) -> None:
        e, st = play_model(model, TUNING_SEED, curve_entries, cfg)
        n = int(model.num_timesteps)
        curve.append(
            {
                "timesteps": n,
                "goal": float(np.mean(e == ENDING_NAMES.index("goal"))),
                "mean_steps": float(st.mean()),
                "wall_s": round(time.perf_counter() - t0, 1),
            }
        )
        model.save(out / f"{stem}-at{n}.zip")
        (out / f"{stem}-curve.json").write_text(json.dumps(curve, indent=1))

    label = f"{algo} seed {seed}"
    model, train_wall = train_model(
        algo,
        preset,
        seed,
        timesteps,
        cfg,
        progress=(lambda n: progress(f"{label} train", n)) if progress else None,
        checkpoints={k: point for k in range(curve_every, timesteps, curve_every)},
    )
    model.save(out / f"{stem}.zip")
    t1 = time.perf_counter()
    ending, steps = play_model(
        model,
        seed,
        episodes,
        cfg,
        progress=(lambda n: progress(f"{label} test", n)) if progress else None,
    )
    hyper = _hyper(preset, algo)
    res = SB3Result(
        algo,
        preset,
        seed,
        int(model.num_timesteps),
        ending,
        steps,
        train_wall,
        time.perf_counter() - t1,
        hyper,
    ).to_json()
    point(model)
    res["curve"] = curve
    res["curve_seed"], res["curve_entries"] = TUNING_SEED, curve_entries
    (out / f"{stem}.json").write_text(json.dumps(res))
    return res


def play_saved(
    path: Any,
    algo: str,
    preset: str,
    seed: int,
    episodes: int,
    out_dir: Any,
    cfg: EvadeConfig | None = None,
    progress: Callable[[str, int], None] | None = None,
) -> dict[str, Any]:
    """A model saved by :func:`run_seed` (a curve point's ``…-at<N>.zip`` or the last one)
    tested on seed ``seed``'s evaluation entries; writes and returns the JSON :func:`run_seed`
    would have (``train_wall_s`` from the curve file when it is there, else NaN)."""
    import json
    from pathlib import Path

    sb3 = _import_sb3()
    model = {"ppo": sb3.PPO, "dqn": sb3.DQN}[algo].load(str(path), device="cpu")
    t0 = time.perf_counter()
    ending, steps = play_model(
        model,
        seed,
        episodes,
        cfg,
        progress=(lambda n: progress(f"{algo} seed {seed} test", n)) if progress else None,
    )
    hyper = _hyper(preset, algo)
    n = int(model.num_timesteps)
    out = Path(out_dir)
    stem = f"{algo}-{preset}-seed{seed}"
    curve_file = Path(path).with_name(f"{stem}-curve.json")
    curve = json.loads(curve_file.read_text()) if curve_file.exists() else []
    curve = [c for c in curve if c["timesteps"] <= n]
    wall = next((c["wall_s"] for c in curve if c["timesteps"] == n), float("nan"))
    res = SB3Result(
        algo, preset, seed, n, ending, steps, wall, time.perf_counter() - t0, hyper
    ).to_json()
    res["curve"], res["curve_seed"] = curve, TUNING_SEED
    res["model"] = Path(path).name
    out.mkdir(parents=True, exist_ok=True)
    (out / f"{stem}.json").write_text(json.dumps(res))
    return res


# -- the tables beside Sarsa's -------------------------------------------------------------------
