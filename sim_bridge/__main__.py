"""``python -m sim_bridge``: run N emulated PX4 fixed-wing vehicles until Ctrl-C or SIGTERM.

Instance i has sysid i+1; as PX4 SITL it sends its offboard-API link to 127.0.0.1:14540+i
(bound on 14580+i) and its GCS link to 14550 (bound on 18570+i). A port in use is reported by
name and the exit code is 2.

``--px4`` instead runs JSBSim as *real* PX4's simulator (:mod:`sim_bridge.px4sim`): instance i
listens on TCP 4560+i for PX4 SITL (``--instances N``), or ``--serial DEV --baud B`` drives a
flight controller in HITL; docs/px4_sitl.md. A port in use or a missing serial device exits 2.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import os
import signal
import sys

from common import gc_pauses
from common.loop_signals import on_signals
from common.processes import enable_crash_traces
from sim_bridge import environment
from sim_bridge.px4emu.emulator import EmulatorConfig, PortInUseError, serve
from sim_bridge.px4emu.geo import GeoOrigin


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m sim_bridge", description=__doc__.split("\n")[0])
    p.add_argument("--vehicles", type=int, default=2)
    p.add_argument(
        "--instance",
        type=int,
        default=0,
        metavar="I",
        help="PX4 SITL instance number of the first vehicle (px4 -i I): ports 14540 + I …, "
        "sysid I + 1 (default 0)",
    )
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
    p.add_argument(
        "--gcs-streams",
        choices=["px4", "wall", "off"],
        default="px4",
        help="GCS link's default streams: PX4's rates in simulation time (px4), in wall time "
        "(wall: a human's QGroundControl at K > 1), or none (off)",
    )
    p.add_argument(
        "--px4-version",
        default=None,
        metavar="V",
        help="the PX4 release to emulate: 1.17 (default) or 1.16 "
        "(sim_bridge/px4emu/px4_release.py lists what differs)",
    )
    p.add_argument("--airborne", action="store_true", help="start armed, loitering")
    p.add_argument("--start-height", type=float, default=100.0)
    p.add_argument(
        "--home",
        action="append",
        default=[],
        metavar="X,Y",
        help="home of vehicle i (m North, m East of the origin), once per vehicle "
        "(default: 30 m apart eastwards)",
    )
    p.add_argument("--param", action="append", default=[], metavar="NAME=VALUE")
    p.add_argument(
        "--config",
        metavar="FILE",
        help="the whole configuration from one JSON file "
        "(written by the harness: vehicle models, noise, weather, seed); alone",
    )
    p.add_argument(
        "--log-dir",
        default=None,
        metavar="DIR",
        help="keep a ULog per arming, vehicle i in DIR/<i>/<date>/<time>.ulg, downloadable "
        "over MAVLink (LOG_REQUEST_LIST/DATA); default: no logs",
    )
    key = p.add_mutually_exclusive_group()
    key.add_argument(
        "--signing-key-file",
        default=None,
        metavar="PATH",
        help="MAVLink 2 signing key (32 bytes or 64 hex digits) the vehicles "
        "start with (sets MAV_SIGN_CFG 2 unless --param sets it)",
    )
    key.add_argument(
        "--signing-key-env",
        default=None,
        metavar="NAME",
        help="the same from an environment variable (64 hex digits)",
    )
    _px4_arguments(p)
    return p


def _px4_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("PX4 simulator mode (--px4: JSBSim as PX4 SITL/HITL's simulator)")
    g.add_argument("--px4", action="store_true", help="be PX4's simulator over HIL MAVLink")
    g.add_argument("--instances", type=int, default=1, help="PX4 instances, TCP 4560+i")
    g.add_argument("--sim-port", type=int, default=4560, help="TCP port of instance 0")
    g.add_argument(
        "--first-index",
        type=int,
        default=0,
        metavar="I",
        help="this process's first instance is PX4 instance I (its home, seed, weather)",
    )
    g.add_argument(
        "--world-file",
        default=None,
        metavar="FILE",
        help="the world clock shared with the simulator processes of the other instances",
    )
    g.add_argument(
        "--world-size",
        type=int,
        default=0,
        metavar="N",
        help="instances of the world in all processes (with --world-file)",
    )
    g.add_argument(
        "--pin-cores",
        action="store_true",
        help="instance k's thread on the k-th core, as its PX4 (common/cpu_pinning.py)",
    )
    g.add_argument("--serial", default=None, metavar="DEV", help="HITL on a serial device")
    g.add_argument("--baud", type=int, default=921600)
    g.add_argument("--rate", type=float, default=250.0, help="physics / HIL_SENSOR Hz")
    g.add_argument(
        "--lockstep-timeout",
        type=float,
        default=1.0,
        metavar="S",
        help="wall s to wait for PX4's next HIL_ACTUATOR_CONTROLS",
    )
    g.add_argument("--start-speed", type=float, default=15.0, help="m/s airspeed at start")
    g.add_argument("--start-heading", type=float, default=0.0, help="deg at start")
    g.add_argument("--wind", default="0,0", metavar="N,E", help="steady wind, m/s to N / E")
    g.add_argument("--turbulence", choices=["none", "dryden", "tustin"], default="none")
    g.add_argument("--severity", type=int, default=0, help="MIL-F-8785C index 0..7")
    g.add_argument("--windspeed-20ft", type=float, default=7.6, help="m/s, scales turbulence")
    g.add_argument(
        "--instance-weather",
        action="append",
        default=[],
        metavar="I:N,E,TURB,SEV",
        help="weather of instance I (overrides --wind/--turbulence/--severity), "
        "e.g. 1:0,0,dryden,3; once per instance",
    )
    g.add_argument(
        "--actuator-map",
        default="",
        metavar="SPEC",
        help="default: aileron=-0.5*5+0.5*6;elevator=7;rudder=2;throttle=4",
    )
    g.add_argument("--mag-field", default=None, metavar="N,E,D", help="gauss, NED")
    g.add_argument("--no-noise", action="store_true", help="exact sensor values")
    g.add_argument(
        "--prearm",
        choices=["launcher", "hold", "free"],
        default="launcher",
        help="before PX4 flies it: at rest on a catapult launcher (fired when PX4, "
        "armed, runs the motor up), or already flying: held level, or on PX4's "
        "disarmed outputs",
    )
    g.add_argument("--launch-speed", type=float, default=16.0, help="catapult release m/s")
    g.add_argument("--launch-height", type=float, default=2.0, help="rail height above ground, m")
    g.add_argument("--seed", type=int, default=0)


def _origin(p: argparse.ArgumentParser, raw: str | None) -> GeoOrigin:
    origin = GeoOrigin()
    if raw:
        try:
            parts = [float(v) for v in raw.split(",")]
            origin = GeoOrigin(*parts) if len(parts) in (2, 3) else None
        except ValueError:
            origin = None
        if origin is None:
            p.error("--origin must be LAT,LON or LAT,LON,ALT")
    return origin


def _floats(p: argparse.ArgumentParser, flag: str, raw: str, n: int) -> list[float]:
    try:
        values = [float(v) for v in raw.split(",")]
    except ValueError:
        values = []
    if len(values) != n:
        p.error(f"{flag} must be {n} comma-separated numbers, got {raw!r}")
    return values


_WIRING = ("--instances", "--sim-port", "--speed-factor", "--serial", "--baud", "--bind",
           "--pin-cores", "--first-index", "--world-file", "--world-size")  # fmt: skip
"""What may be given beside ``--px4 --config FILE``: how the process is wired, not what it flies."""


def _px4_config_file(p: argparse.ArgumentParser, argv: list[str]):
    """``--px4 --config FILE [wiring flags]``: every setting from one JSON file (the harness
    writes it from the run's validated config: origin, seed, each instance's weather ...); the
    wiring flags of :data:`_WIRING` given beside it override the file's."""
    from dataclasses import replace

    from sim_bridge.plain import from_plain
    from sim_bridge.px4sim import Px4SimConfig

    rest = [a for a in argv if a != "--px4"]
    i = next(k for k, a in enumerate(rest) if a.split("=")[0] == "--config")
    path = rest[i].partition("=")[2] or (rest[i + 1] if i + 1 < len(rest) else "")
    others = rest[:i] + rest[i + (1 if "=" in rest[i] else 2) :]
    wiring: dict[str, str] = {}
    k = 0
    while k < len(others):
        flag, _, value = others[k].partition("=")
        if flag == "--pin-cores":  # a switch: no value
            wiring[flag], k = "1", k + 1
            continue
        if flag not in _WIRING:
            p.error(
                f"--px4 --config FILE: {flag} belongs in the file (only {', '.join(_WIRING)} "
                "may be given beside it)"
            )
        if not value:
            if k + 1 >= len(others):
                p.error(f"{flag} needs a value")
            value, k = others[k + 1], k + 1
        wiring[flag] = value
        k += 1
    try:
        with open(path, encoding="utf-8") as fh:
            cfg = from_plain(Px4SimConfig, json.load(fh), "simulator")
        conv = {
            "--instances": ("instances", int),
            "--sim-port": ("base_port", int),
            "--speed-factor": ("speed_factor", float),
            "--serial": ("serial", str),
            "--baud": ("baud", int),
            "--bind": ("host", str),
            "--pin-cores": ("pin_cores", bool),
            "--first-index": ("first_index", int),
            "--world-file": ("world_file", str),
            "--world-size": ("world_size", int),
        }
        return replace(cfg, **{conv[f][0]: conv[f][1](v) for f, v in wiring.items()})
    except (OSError, UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
        p.error(f"--config {path}: {exc}")


def parse_px4_args(argv: list[str] | None = None):
    """The ``--px4`` command line as a :class:`~sim_bridge.px4sim.config.Px4SimConfig`."""
    argv = sys.argv[1:] if argv is None else list(argv)
    if any(a.split("=")[0] == "--config" for a in argv):
        return _px4_config_file(_parser(), argv)
    from sim_bridge.dynamics import Weather
    from sim_bridge.px4sim import ActuatorMap, Px4SimConfig
    from sim_bridge.px4sim.gps import GpsNoise
    from sim_bridge.px4sim.sensors import MagneticField, SensorNoise

    p = _parser()
    a = p.parse_args(argv)
    k = a.speed_factor
    if k is None:
        k = 1.0 if a.serial else environment.speed_factor()
    if not k >= 0:
        p.error("--speed-factor must be >= 0 with --px4 (0: free-running)")
    if a.instances < 1:
        p.error("--instances must be >= 1")
    wind_n, wind_e = _floats(p, "--wind", a.wind, 2)
    if not 0 <= a.severity <= 7:
        p.error("--severity must be 0..7")
    try:
        amap = ActuatorMap.parse(a.actuator_map) if a.actuator_map else ActuatorMap()
    except ValueError as exc:
        p.error(f"--actuator-map: {exc}")
    mag = MagneticField(*_floats(p, "--mag-field", a.mag_field, 3)) if a.mag_field else None
    from sim_bridge.px4sim.launcher import Launcher

    per_instance = {}
    for raw in a.instance_weather:
        idx, _, spec = raw.partition(":")
        parts = spec.split(",")
        try:
            i, wn, we, sev = int(idx), float(parts[0]), float(parts[1]), int(parts[3])
            turb = parts[2]
        except (ValueError, IndexError):
            p.error(f"--instance-weather must be I:N,E,TURB,SEV, got {raw!r}")
        if turb not in ("none", "dryden", "tustin") or not 0 <= sev <= 7:
            p.error(f"--instance-weather {raw!r}: TURB none|dryden|tustin, SEV 0..7")
        if not (
            a.first_index <= i < a.first_index + a.instances
            and math.isfinite(wn)
            and math.isfinite(we)
        ):
            last = a.first_index + a.instances - 1
            p.error(f"--instance-weather {raw!r}: instance {a.first_index}..{last}, finite wind")
        per_instance[i] = Weather(
            wind_north_mps=wn,
            wind_east_mps=we,
            turbulence=turb,
            severity=sev,
            windspeed_20ft_mps=a.windspeed_20ft,
        )
    try:
        launcher = Launcher(speed_mps=a.launch_speed, height_m=a.launch_height)
        return Px4SimConfig(
            instances=a.instances,
            first_index=a.first_index,
            world_file=a.world_file,
            world_size=a.world_size,
            host=a.bind,
            base_port=a.sim_port,
            serial=a.serial,
            baud=a.baud,
            speed_factor=k,
            rate_hz=a.rate,
            lockstep_timeout_s=a.lockstep_timeout,
            pin_cores=a.pin_cores,
            origin=_origin(p, a.origin),
            start_height=a.start_height,
            start_speed=a.start_speed,
            start_heading=a.start_heading,
            weather=Weather(
                wind_north_mps=wind_n,
                wind_east_mps=wind_e,
                turbulence=a.turbulence,
                severity=a.severity,
                windspeed_20ft_mps=a.windspeed_20ft,
            ),
            instance_weather=per_instance,
            actuator_map=amap,
            mag_field=mag or MagneticField(),
            sensor_noise=SensorNoise.none() if a.no_noise else SensorNoise(),
            gps_noise=GpsNoise.none() if a.no_noise else GpsNoise(),
            prearm=a.prearm,
            launcher=launcher,
            seed=a.seed,
        )
    except ValueError as exc:
        p.error(str(exc))


def parse_args(argv: list[str] | None = None) -> EmulatorConfig:
    """The command line as an :class:`EmulatorConfig`."""
    p = _parser()
    a = p.parse_args(argv)
    if a.vehicles < 1:
        p.error("--vehicles must be >= 1")
    if a.instance < 0:
        p.error("--instance must be >= 0")
    if a.speed_factor is not None and not a.speed_factor > 0:
        p.error("--speed-factor must be > 0")
    origin = _origin(p, a.origin)
    from sim_bridge.px4emu.params import EMULATOR_ONLY, ParamStore, px4_params
    from sim_bridge.px4emu.px4_release import release

    def fail(message: str) -> None:
        """One line on stderr and exit 2 (no usage block)."""
        print(f"{p.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(2)

    if a.px4_version is not None:
        try:
            release(a.px4_version)
        except ValueError as exc:
            fail(f"--px4-version: {exc}")
    params = {}
    # every --param is checked as the vehicles will: name (the release's PX4 set), finite, range
    known = ParamStore(px4_params(a.px4_version))
    for item in a.param:
        name, _, value = item.partition("=")
        name = name.strip().upper()
        try:
            params[name] = float(value)
        except ValueError:
            fail(f"bad --param {item!r} (NAME=VALUE)")
        spec = known.spec(name)
        if spec is None:
            fail(
                f"--param {name}: not a parameter of the emulated {release(a.px4_version).name} "
                f"(its {len(known)} PX4 parameters, and {', '.join(sorted(EMULATOR_ONLY))})"
            )
        if not known.set(name, params[name]):
            fail(f"--param {item}: must be a finite number in {spec.min:g}..{spec.max:g}")
    key = None
    if a.signing_key_file is not None or a.signing_key_env is not None:
        from common.signing import SigningKeyError, load_key

        try:
            key = load_key(file=a.signing_key_file, env=a.signing_key_env)
        except SigningKeyError as exc:
            fail(str(exc))
        params.setdefault("MAV_SIGN_CFG", 2.0)
    homes = [tuple(_floats(p, "--home", raw, 2)) for raw in a.home] or None
    if homes is not None and len(homes) != a.vehicles:
        p.error(f"--home given {len(homes)} times for {a.vehicles} vehicles (once per vehicle)")
    return EmulatorConfig(
        vehicles=a.vehicles,
        first_instance=a.instance,
        dynamics=a.dynamics,
        speed_factor=a.speed_factor if a.speed_factor is not None else environment.speed_factor(),
        origin=origin,
        bind_host=a.bind,
        remote_host=a.remote,
        api_port=a.api_port,
        api_bind_port=a.api_bind_port,
        gcs_port=a.gcs_port,
        gcs_bind_port=a.gcs_bind_port,
        airborne=a.airborne,
        start_height=a.start_height,
        params=params,
        homes=homes,
        log_dir=a.log_dir,
        signing_key=key,
        gcs_streams=a.gcs_streams,
        **({"px4_version": a.px4_version} if a.px4_version else {}),
    )


async def _main(config: EmulatorConfig) -> None:
    stop = asyncio.Event()
    loop = asyncio.get_running_loop()
    on_signals(loop, {signal.SIGINT: stop.set, signal.SIGTERM: stop.set})
    watchdog = loop.create_task(_stop_when_orphaned(stop))
    try:
        await serve(config, stop)
    finally:
        watchdog.cancel()


async def _stop_when_orphaned(stop: asyncio.Event) -> None:
    """Stop when the process that started us (``EVADE_PARENT_PID``) is gone, so a killed test
    or ground station never leaves emulated vehicles holding their ports."""

    parent = int(os.environ.get("EVADE_PARENT_PID", "0") or 0)
    while parent:
        await asyncio.sleep(0.5)
        if os.getppid() != parent:
            stop.set()
            return


def _main_px4(argv: list[str] | None) -> int:
    import logging
    import threading

    from sim_bridge.px4sim import SimLinkError, serve

    config = parse_px4_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    stop = threading.Event()
    # Not stop.set() in the handler itself: a signal that lands while the main thread is inside
    # Event.set/wait re-enters the Event's (non-reentrant) lock and deadlocks; a thread waits
    # for the lock instead.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda *_: threading.Thread(target=stop.set, daemon=True).start())
    try:
        serve(config, stop)
    except SimLinkError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except Exception as exc:  # an instance failed during the run (logged with its traceback)
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"error: an instance failed during the run ({first}); see the log", file=sys.stderr)
        return 1
    return 0


def _config_file(argv: list[str]) -> EmulatorConfig:
    """``--config FILE``: the whole configuration from one JSON file (EmulatorConfig.to_json),
    as the harness hands it to its child; no other flag may be given with it (exit 2)."""
    rest = argv[1:] if argv[0] == "--config" else [argv[0].partition("=")[2], *argv[1:]]
    if len(rest) != 1 or not rest[0]:
        print("error: --config FILE replaces every other flag (give it alone)", file=sys.stderr)
        raise SystemExit(2)
    try:
        with open(rest[0], encoding="utf-8") as fh:
            config = EmulatorConfig.from_json(fh.read())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        print(f"error: --config {rest[0]}: {exc}", file=sys.stderr)
        raise SystemExit(2) from None

    from sim_bridge.px4emu.emulator import SIGNING_KEY_ENV

    if os.environ.get(SIGNING_KEY_ENV) is None:
        return config
    from dataclasses import replace

    from common.signing import SigningKeyError, load_key

    try:  # the parent's signing key: in the environment, never in the file
        return replace(config, signing_key=load_key(env=SIGNING_KEY_ENV))
    except SigningKeyError as exc:
        print(f"error: {exc}", file=sys.stderr)
        raise SystemExit(2) from None


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code."""
    enable_crash_traces()
    gc_pauses.enable()  # its own process: the heap is frozen once the vehicles run
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["--"]:  # `evade sim -- --px4 ...` forwards the separator too
        argv = argv[1:]
    if "--px4" in argv:
        return _main_px4(argv)
    config = _config_file(argv) if any(a.split("=")[0] == "--config" for a in argv) else None
    if config is None:
        config = parse_args(argv)
    config = environment.with_state_log(config)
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
