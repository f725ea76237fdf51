"""evade.groundstation."""

import common.numba_cache  # noqa: F401  (before numba: a cache keyed by the source)
