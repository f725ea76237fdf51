"""The local frame ⇄ WGS-84 mapping of the emulator: the one definition in :mod:`common.geodesy`.

Local frame: X North, Y East, metres, height positive up above the origin (the agent's frame).
MAVLink's local NED is (x, y, −height). The emulator, the JSBSim model and the ground station
all convert with the same tangent-plane mapping, so positions agree to the millimetre.
"""

from common.geodesy import GeoOrigin

__all__ = ["GeoOrigin"]
