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

Modules. One vehicle: :mod:`.vehicle_node` (its parts wired together, its tasks and physics
step), :mod:`.vehicle_config` (its settings and flight model). Its parts: :mod:`.airframe` (the
flight model and ground truth), :mod:`.flight` (what each mode flies, through
:mod:`sim_bridge.navigation`), :mod:`.commander` (arming, modes, launch, home) with
:mod:`.heartbeat`, :mod:`.failsafe` (offboard loss, geofence breach) with :mod:`.geofence`,
:mod:`.mission` (the mission protocol) and :mod:`.mission_control` (its validity and progress),
:mod:`.offboard` (setpoint rules and stream), :mod:`.params`, :mod:`.streams` (telemetry per
link) over :mod:`.telemetry` (the messages and rates), :mod:`.receiver` (routing of what
arrives) and :mod:`.commands` (COMMAND_LONG/INT), :mod:`.outbox` (sending on every link),
:mod:`.recorder` + :mod:`.flight_log` + :mod:`.ulog_writer` (a ULog per arming),
:mod:`.log_handler` (the MAVLink log protocol: LOG_REQUEST_LIST/DATA). Links and time:
:mod:`.udp_link` (the one place frames are parsed), :mod:`.signing`, :mod:`.clock`, :mod:`.geo`,
:mod:`.state_log` (ground truth for the harness). N vehicles: :mod:`.emulator`.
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
