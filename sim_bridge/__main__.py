"""``python -m sim_bridge``: run N emulated PX4 fixed-wing vehicles until Ctrl-C or SIGTERM.

Instance i has sysid i+1; as PX4 SITL it sends its offboard-API link to 127.0.0.1:14540+i
(bound on 14580+i) and its GCS link to 14550 (bound on 18570+i). A port in use is reported by
name and the exit code is 2.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import signal
import sys

from sim_bridge.px4emu.geo import GeoOrigin
from sim_bridge.px4emu.runner import EmulatorConfig, PortInUseError, serve


def parse_args(argv: list[str] | None = None) -> EmulatorConfig:
    """The command line as an :class:`EmulatorConfig`."""
    p = argparse.ArgumentParser(prog="python -m sim_bridge", description=__doc__.split("\n")[0])
    p.add_argument("--vehicles", type=int, default=2)
    p.add_argument("--dynamics", choices=["kinematic", "jsbsim"], default="kinematic")
    p.add_argument(
        "--speed-factor",
        type=float,
        default=None,
        help="simulation s per wall s (default: PX4_SIM_SPEED_FACTOR or 1)",
    )
    p.add_argument("--origin", default=None, help="LAT,LON[,ALT] of the local frame origin")
    p.add_argument("--bind", default="127.0.0.1", help="local address to bind")
    p.add_argument("--remote", default="127.0.0.1", help="address to send to")
    p.add_argument("--api-port", type=int, default=14540)
    p.add_argument("--api-bind-port", type=int, default=14580)
    p.add_argument("--gcs-port", type=int, default=14550)
    p.add_argument("--gcs-bind-port", type=int, default=18570)
    p.add_argument("--airborne", action="store_true", help="start armed, loitering")
    p.add_argument("--start-height", type=float, default=100.0)
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    a = p.parse_args(argv)
    if a.vehicles < 1:
        p.error("--vehicles must be >= 1")
    if a.speed_factor is not None and not a.speed_factor > 0:
        p.error("--speed-factor must be > 0")
    origin = GeoOrigin()
    if a.origin:
        try:
            parts = [float(v) for v in a.origin.split(",")]
            origin = GeoOrigin(*parts) if len(parts) in (2, 3) else None
        except ValueError:
            origin = None
        if origin is None:
            p.error("--origin must be LAT,LON or LAT,LON,ALT")
    params = {}
    for item in a.param:
        name, _, value = item.partition("=")
        try:
            params[name.strip().upper()] = float(value)
        except ValueError:
            p.error(f"bad --param {item!r}")
    return EmulatorConfig(
        vehicles=a.vehicles, dynamics=a.dynamics, speed_factor=a.speed_factor, origin=origin,
        bind_host=a.bind, remote_host=a.remote, api_port=a.api_port,
        api_bind_port=a.api_bind_port, gcs_port=a.gcs_port, gcs_bind_port=a.gcs_bind_port,
        airborne=a.airborne, start_height=a.start_height, params=params,
    )  # fmt: skip


async def _main(config: EmulatorConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    for sig in (signal.SIGINT, signal.SIGTERM):
        with contextlib.suppress(NotImplementedError):
            loop.add_signal_handler(sig, stop.set)
    await serve(config, stop)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    config = parse_args(argv)
    try:
        asyncio.run(_main(config))
    except PortInUseError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
