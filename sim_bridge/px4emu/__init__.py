"""An emulated PX4 fixed-wing autopilot speaking MAVLink 2 over UDP.

When no Pixhawk or PX4 SITL is attached, each vehicle of ``sim_bridge`` runs as an emulated PX4
flying a :class:`sim_bridge.vehicle.Vehicle` model (kinematic surrogate or JSBSim). The
emulator copies PX4's observable MAVLink behaviour (heartbeat and custom modes, commands and
acks, mission and parameter protocols, offboard rules, telemetry rates), so a ground station
written against MAVSDK works unchanged against PX4 SITL.

Start N vehicles from Python::

    from sim_bridge.px4emu import EmulatorConfig, run_vehicles

    async with run_vehicles(EmulatorConfig(vehicles=2)) as swarm:
        ...  # MAVSDK: udpin://0.0.0.0:14540 and :14541

or from the shell: ``python -m sim_bridge --vehicles 2``.

Modules: :mod:`.link` (the one place frames are parsed), :mod:`.receiver` (routing of what
arrives), :mod:`.modes`, :mod:`.commands`, :mod:`.mission`, :mod:`.params`, :mod:`.offboard`,
:mod:`.telemetry`, :mod:`.clock`, :mod:`.geo`, :mod:`.config` (one vehicle's settings and flight
model), :mod:`.flight` (what each mode flies, through :mod:`sim_bridge.navigation`),
:mod:`.flight_log` + :mod:`.ulog_writer` (a ULog per arming), :mod:`.log_handler` (the MAVLink
log protocol: LOG_REQUEST_LIST/DATA),
:mod:`.vehicle_node` (one vehicle), :mod:`.runner` (N vehicles).
"""

from sim_bridge.px4emu.emulator import (
    EmulatorConfig,
    EmulatorProcess,
    PortInUseError,
    Swarm,
    run_vehicles,
    serve,
)

__all__ = [
    "EmulatorConfig",
    "EmulatorProcess",
    "PortInUseError",
    "Swarm",
    "run_vehicles",
    "serve",
]
