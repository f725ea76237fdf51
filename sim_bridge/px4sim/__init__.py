"""JSBSim as PX4's simulator over the HIL MAVLink interface (true SITL / HITL).

``evade sim --px4 [--instances N] [--speed-factor K]`` (or ``python -m sim_bridge --px4``):
instance i listens on TCP 4560+i for PX4 SITL, or drives a flight controller in HITL with
``--serial /dev/ttyACM0 --baud 921600``. docs/px4_sitl.md says how to start PX4 against it.

Modules: :mod:`.config` (the settings), :mod:`.instance` (one vehicle serving one PX4: its
step loop), :mod:`.server` (N instances in supervised threads, :mod:`.supervise`),
:mod:`.sensors` (HIL_SENSOR, HIL_STATE_QUATERNION), :mod:`.gps` (HIL_GPS), :mod:`.actuators`
(HIL_ACTUATOR_CONTROLS → surfaces), :mod:`.launcher` (the catapult), :mod:`.lockstep` (pacing
and the lockstep rule), :mod:`.hil_link` (TCP server / serial).
"""

from sim_bridge.px4sim.actuators import ActuatorMap
from sim_bridge.px4sim.config import Px4SimConfig
from sim_bridge.px4sim.hil_link import PortInUseError, SerialDeviceError, SimLinkError
from sim_bridge.px4sim.instance import Px4SimInstance
from sim_bridge.px4sim.server import serve

__all__ = [
    "ActuatorMap",
    "PortInUseError",
    "Px4SimConfig",
    "Px4SimInstance",
    "SerialDeviceError",
    "SimLinkError",
    "serve",
]
