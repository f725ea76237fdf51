"""The local frame ⇄ WGS-84 mapping of the emulator: the one definition in :mod:`common.geodesy`.

Local frame: X North, Y East, metres, height positive up above the origin (the agent's frame).
MAVLink's local NED is (x, y, −height). The emulator, the JSBSim model and the ground station
all convert with the same mapping — PX4's own map projection (azimuthal equidistant around the
reference, PX4 v1.16 src/lib/geo/geo.cpp) — so their positions agree exactly, and with PX4's.
"""

from common.geodesy import GeoOrigin

__all__ = ["GeoOrigin"]
