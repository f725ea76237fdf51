"""evade.common — the vocabulary every package shares, and nothing else.

* :mod:`common.types` — vehicle state, desired attitude and attitude setpoint (X North, Y East,
  metres, degrees, m/s).
* :mod:`common.geodesy` — the local tangent frame and its WGS-84 mapping; MAVLink's degE7.
* :mod:`common.px4_modes` — PX4's custom_mode encoding (``px4_custom_mode.h``).
* :mod:`common.ports` — PX4 SITL's port conventions and the free-port search the tests use.

This package is the leaf of the import graph: it imports nothing of ``agent``, ``sim_bridge``,
``groundstation`` or ``harness`` (enforced by import-linter in ``make lint``, see pyproject).
"""
