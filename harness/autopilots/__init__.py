"""Real PX4 SITL for evade: find a build (:mod:`.locate`), run instances (:mod:`.sitl`), and the
parameters evade sets on PX4 for its aircraft (:mod:`.params`)."""

from harness.autopilots.locate import (
    Px4Build,
    Px4NotFoundError,
    find_px4,
    params_metadata,
    require_px4,
)

__all__ = ["Px4Build", "Px4NotFoundError", "find_px4", "params_metadata", "require_px4"]
