"""evade.harness."""

import sys as _sys

import common.numba_cache  # noqa: F401  (before numba: a cache keyed by the source)

if "gymnasium" in _sys.modules:  # gymnasium users: gym.make("evade/EnemyAvoidance-v0") works
    from harness.rl import registration as _gym_register  # noqa: F401
