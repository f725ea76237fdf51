"""evade.agent — the learning side, pure.

The enemy-avoidance MDP (:mod:`agent.mdp`), the CMAC tile coder (:mod:`agent.tiles`), linear
Sarsa (:mod:`agent.sarsa`), the two as one :class:`agent.learner.Learner`, and the policies
(:mod:`agent.policies`). This package imports nothing from ``sim_bridge``, ``groundstation`` or
``harness``: producers of vehicle state adapt to the small types in :mod:`common.types`.
"""

import common.numba_cache  # noqa: F401  (before numba: a cache keyed by the source)
