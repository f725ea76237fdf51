"""Gymnasium ids of evade's environment (:class:`harness.rl.gym_env.EvadeEnv`).

Importing this module (or :mod:`harness.rl.gym_env`) registers them; so does importing
:mod:`harness` when gymnasium is already imported (the command line does not import gymnasium
and pays nothing). Gymnasium ≥ 1.0 no longer loads ``gymnasium.envs`` entry points, so
``gym.make("harness.rl.gym_env:evade/EnemyAvoidance-v0")`` is the way without an import.

* ``evade/EnemyAvoidance-v0``: the embedded defaults (kinematic model, configs/default.yaml).
* ``evade/EnemyAvoidanceJSBSim-v0``: the same with both UAVs flown by JSBSim.

The env truncates at the config's step cap itself, so no TimeLimit wrapper is added.
"""

from __future__ import annotations

IDS = {
    "evade/EnemyAvoidance-v0": {},
    "evade/EnemyAvoidanceJSBSim-v0": {"dynamics": "jsbsim"},
}


def register_envs() -> None:
    """Register every id of :data:`IDS` (idempotent)."""
    import gymnasium

    for env_id, kwargs in IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(
                env_id,
                entry_point="harness.rl.gym_env:EvadeEnv",
                kwargs=kwargs,
                disable_env_checker=False,
            )


register_envs()
