"""evade.sim_bridge — the vehicle side.

Vehicle models (the fast kinematic surrogate in :mod:`sim_bridge.kinematic`, the JSBSim
fixed-wing in :mod:`sim_bridge.dynamics`), the PX4-like fixed-wing control stack, the emulated
PX4 that speaks MAVLink, and JSBSim as PX4's own simulator over HIL_* messages. Every model
implements :class:`sim_bridge.vehicle.Vehicle` and takes :class:`common.types.AttitudeSetpoint`.
"""

import common.numba_cache  # noqa: F401  (before numba: a cache keyed by the source)
