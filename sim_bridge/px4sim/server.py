"""N JSBSim vehicles as PX4's simulator: one thread per instance, TCP 4560+i or a serial port.

:func:`serve` binds every port (or opens the serial device) up front, runs each
:class:`~sim_bridge.px4sim.instance.Px4SimInstance` in its own supervised thread
(:mod:`.supervise`: an instance that fails is logged and restarts, the others go on) until told
to stop, and re-raises the first thread error. What one instance does per step is
:mod:`.instance`; its settings are :mod:`.config`.
"""

from __future__ import annotations

import logging
import threading

from sim_bridge.px4sim.config import Px4SimConfig
from sim_bridge.px4sim.hil_link import TcpListener, open_serial
from sim_bridge.px4sim.instance import InstanceStats, Px4SimInstance
from sim_bridge.px4sim.world_clock import SharedWorldClock, WorldClock

__all__ = [
    "InstanceStats",
    "Px4SimConfig",
    "Px4SimInstance",
    "close_instances",
    "open_instances",
    "serve",
]

log = logging.getLogger("sim_bridge.px4sim")


def open_instances(config: Px4SimConfig) -> list[Px4SimInstance]:
    """Bind every TCP port (or open the serial device) up front, so errors come at once.

    Raises:
        PortInUseError, SerialDeviceError: with the fix in the message.
    """
    if config.serial is not None:
        return [Px4SimInstance(config, 0, serial_link=open_serial(config.serial, config.baud))]
    listeners: list[TcpListener] = []
    try:
        for i in range(config.instances):
            listeners.append(TcpListener(config.host, config.base_port + i))
    except OSError:
        for lst in listeners:
            lst.close()
        raise
    lead = max(1, round(config.world_lead_s * config.rate_hz))
    world: WorldClock | SharedWorldClock
    if config.world_file is not None:  # one process per instance: the world in a shared file
        world = SharedWorldClock(
            config.world_file, config.world_size, lead, timeout_s=config.lockstep_timeout_s
        )
    else:
        slots = config.first_index + config.instances
        world = WorldClock(slots, lead_steps=lead, timeout_s=config.lockstep_timeout_s)
    first = config.first_index
    return [
        Px4SimInstance(config, first + k, listener=lst, world=world)
        for k, lst in enumerate(listeners)
    ]


def close_instances(instances: list[Px4SimInstance]) -> None:
    for inst in instances:
        if inst.listener is not None:
            inst.listener.close()
        if inst.serial_link is not None:
            inst.serial_link.close()


def serve(
    config: Px4SimConfig, stop: threading.Event, ready: threading.Event | None = None
) -> list[Px4SimInstance]:
    """Run every instance in its own thread until ``stop``; re-raise the first thread error.

    ``ready`` is set once every port listens. Returns the instances (for their stats).
    """
    instances = open_instances(config)
    errors: list[BaseException] = []

    def body(inst: Px4SimInstance) -> None:
        # an error in one instance is logged and that instance restarts; the others go on
        from sim_bridge.px4sim.supervise import run_supervised

        run_supervised(f"instance {inst.index}", inst.run, stop, errors)

    threads = [
        threading.Thread(target=body, args=(inst,), name=f"px4sim-{inst.index}", daemon=True)
        for inst in instances
    ]
    for th in threads:
        th.start()
    where = config.serial or ", ".join(
        f"{config.host}:{inst.listener.port}" for inst in instances if inst.listener
    )
    log.info(
        "px4sim ready: %d instance(s) on %s, K = %g, %g Hz",
        len(instances),
        where,
        config.speed_factor,
        config.rate_hz,
    )
    if ready is not None:
        ready.set()
    try:
        while not stop.wait(0.2):
            pass
    finally:
        stop.set()
        for th in threads:
            th.join(timeout=5.0)
        close_instances(instances)
        world = instances[0].world if instances else None
        if isinstance(world, SharedWorldClock):
            log.info(
                "world clock (shared): %d steps waited for the slowest instance, %d stalls, "
                "largest lead %.3f s of simulation time",
                world.waits,
                world.stalls,
                world.max_spread / config.rate_hz,
            )
            world.close()
        elif world is not None and len(instances) > 1:
            log.info(
                "world clock: %d steps waited for the slowest instance, %d stalls, largest lead"
                " %.3f s of simulation time",
                world.waits,
                world.stalls,
                world.max_spread / config.rate_hz,
            )
    if errors:
        raise errors[0]
    return instances
