"""``evade fly``: episodes through MAVLink (emulated PX4, PX4 SITL, Pixhawk), see
:func:`harness.flight.fly.fly`; ``--start-sim`` / ``--start-px4`` start the vehicles and stop them
after.
"""

from __future__ import annotations

import argparse
import json
import signal
import threading
from pathlib import Path
from typing import Any

from rich.progress import BarColumn, MofNCompleteColumn, TextColumn, TimeRemainingColumn

from agent.user_policy import timing_text
from common.loop_signals import on_signals
from harness.autopilots.locate import Px4Places
from harness.cli.commands.common import (
    POLICY_HELP,
    CliError,
    Subparsers,
    Terminated,
    add_command,
    add_store,
    config_from_args,
    count,
    fault_line,
    load_learner,
    open_store,
    port,
    positive,
    px4_places,
    user_policy_arg,
)
from harness.cli.commands.common import on_sigterm as raise_terminated
from harness.cli.commands.vehicles import refuse_without_router
from harness.config import with_overrides
from harness.config.enemy_links import fly_scenario_problem
from harness.inprocess.user_policy import is_builtin
from harness.report.terminal import PlainProgress, err, make_progress, out

EXAMPLES = """examples:
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --policy fixed-rule --episodes 20
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --train --episodes 50
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --pairs 2 --episodes 40
  .venv/bin/evade fly --config configs/px4_sitl.yaml --start-px4 --episodes 5 --json | jq .counted
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --episodes 20 --view-port 8765
  .venv/bin/evade fly --config configs/emulated.yaml --start-sim --faults loss=0.05,up.jitter=10ms

With --tlog a run leaves runs/<run-id>/f.tlog and e.tlog (the MAVLink exchanged with each
vehicle, as QGroundControl writes tlogs: mavlogdump.py, MAVExplorer). Exit status 1 when more than
--tolerate episodes were aborted / not counted; without a terminal, progress is printed as
plain lines (every EVADE_PROGRESS_EVERY s, default 10, and every episode).

A user policy (--policy PATH.py:NAME, docs/policies.md) that raises, answers no action 0..5 or
takes longer than the decision period / K of wall time gets one line; its episode is aborted
(not counted) and both vehicles are told to hold; the run goes on, and stops after more than
link.max_aborts aborted episodes in a row. Its wall time per decision is in the summary."""


def register(sub: Subparsers) -> None:
    """Add ``fly``."""
    p = add_command(
        sub,
        "fly",
        run,
        examples=EXAMPLES,
        help="episodes through MAVLink (emulated PX4, PX4 SITL, Pixhawk)",
    )
    p.add_argument("--config", help="YAML config with a link section (configs/emulated.yaml)")
    p.add_argument("--seed", type=count, help="seed (default: the config's)")
    p.add_argument("--episodes", type=positive, default=10, help="episodes (default 10)")
    p.add_argument(
        "--policy",
        default="fixed-rule",
        metavar="POLICY",
        help=f"f's policy (default fixed-rule): {POLICY_HELP}",
    )
    p.add_argument("--weights", help="weights for --policy learned or to continue --train")
    p.add_argument("--train", action="store_true", help="Sarsa learning through the wire")
    p.add_argument("--start-sim", action="store_true", help="start two emulated PX4s")
    p.add_argument(
        "--port-base",
        type=port,
        metavar="P",
        help="--start-sim: the emulators' port block at P (f's offboard link on UDP P, e's on "
        "P + 1, GCS P + 10; common/ports.py); default: the config's link ports",
    )
    p.add_argument(
        "--start-px4",
        action="store_true",
        help="start two real PX4 SITL instances (v1.16 unless --px4-version) flying evade's "
        "JSBSim aircraft",
    )
    p.add_argument(
        "--px4-dir",
        default=None,
        metavar="DIR",
        help="PX4 SITL build for --start-px4 (default: EVADE_PX4_DIR, then "
        "../shared/px4/px4_sitl_v1.16.0.tar.gz unpacked into the cache)",
    )
    p.add_argument(
        "--px4-version",
        default=None,
        metavar="V",
        help="--start-px4: the PX4 release line, 1.16 or 1.17, picked among the builds found "
        "(default: EVADE_PX4_VERSION, else as --px4-dir says; harness/autopilots/locate.py); "
        "--start-sim: the release the emulator emulates (default: link.sim_px4_version, 1.17)",
    )
    p.add_argument(
        "--simulator",
        choices=("jsbsim", "sih"),
        default="jsbsim",
        help="--start-px4: evade's JSBSim aircraft (HIL) or PX4's SIH airplane",
    )
    p.add_argument("--speed-factor", type=float, help="override link.speed_factor (K)")
    p.add_argument("--dynamics", choices=("kinematic", "jsbsim"), help="for --start-sim")
    add_store(p)
    p.add_argument("--verbose", action="store_true", help="print every phase transition")
    p.add_argument("--json", action="store_true", help="print the run's summary as JSON on stdout")
    p.add_argument(
        "--tlog",
        action="store_true",
        help="record runs/<run-id>/f.tlog, e.tlog (in the link router)",
    )
    p.add_argument(
        "--no-router",
        action="store_true",
        help="MAVSDK's own UDP socket instead of the link router (takes any local sender; no "
        "tlog, signing or faults: for comparisons only; docs/link_router.md)",
    )
    p.add_argument(
        "--faults",
        metavar="SPEC",
        help="link faults the router applies, seeded (times wall s, rate per autopilot s): "
        "loss=0.2,delay=20ms,jitter=30ms,dup=5%%,reorder=5%%,cut=2s@30s[/60s],rate=57600bps,"
        "queue=2s,seed=N; per direction up.KEY / down.KEY (up: to the vehicle); on top of "
        "link.faults",
    )
    p.add_argument(
        "--tolerate",
        type=count,
        default=0,
        metavar="N",
        help="exit 0 with up to N episodes aborted / not counted (default 0: any gives exit 1)",
    )
    p.add_argument(
        "--view",
        action="store_true",
        help="serve a live view (map, phase, action, tally) on http://127.0.0.1:PORT/",
    )
    p.add_argument(
        "--view-port",
        type=count,
        metavar="N",
        help="TCP port of --view on 127.0.0.1 (implies --view; default: any free port)",
    )
    p.add_argument(
        "--pairs",
        type=positive,
        default=1,
        metavar="P",
        help="with --start-sim: P independent (f, e) pairs of emulated PX4s, each on its own "
        "port block, sharing the episodes (episode k always starts from entry k)",
    )
    p.add_argument(
        "--stations",
        choices=("loop", "process"),
        default="process",
        help="--pairs > 1: the pairs' ground stations in one event loop or one process per "
        "pair (default; docs/wire.md, speed)",
    )
    p.set_defaults(sigterm=True)


def run(args: argparse.Namespace) -> int:
    """evade fly."""
    import asyncio

    from rich.live import Live

    from groundstation.link_types import LinkError
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles, px4_sitl_vehicles
    from harness.flight.result import summary
    from sim_bridge.px4emu.emulator import EmulatorStartError

    cfg = config_from_args(args)
    why = fly_scenario_problem(cfg, pairs=args.pairs)
    if why is not None:
        raise CliError(why)
    if args.speed_factor is not None:
        if not args.speed_factor > 0:
            raise CliError("--speed-factor must be > 0")
        cfg = with_overrides(cfg, {"link.speed_factor": args.speed_factor})
    if getattr(args, "no_router", False) or not cfg.link.router:  # before the overrides
        refuse_without_router(cfg, tlog=bool(args.tlog), faults=args.faults is not None)
    if getattr(args, "tlog", False):
        cfg = with_overrides(cfg, {"link.tlog": True})
    if getattr(args, "no_router", False):
        cfg = with_overrides(cfg, {"link.router": False})
    if args.faults is not None:
        from harness.config.faults import FaultSpecError, merge_spec

        try:
            faults = merge_spec(cfg.link.faults, args.faults)
        except FaultSpecError as exc:
            raise CliError(str(exc)) from None
        cfg = with_overrides(cfg, {"link.faults": faults.model_dump()})
    if args.port_base is not None:
        if not args.start_sim:
            raise CliError("--port-base goes with --start-sim (PX4 SITL's ports are 14540 + i)")
        base = args.port_base
        cfg = with_overrides(
            cfg,
            {
                "link.f.url": f"udpin://127.0.0.1:{base}",
                "link.e.url": f"udpin://127.0.0.1:{base + 1}",
                # named enemy links move with the block too (e2 on P + 2, …)
                "link.enemies": [
                    {"url": f"udpin://127.0.0.1:{base + k}", "sysid": v.sysid}
                    for k, v in enumerate(cfg.link.enemies, start=2)
                ],
            },
        )
    user = None
    if not is_builtin(args.policy):
        if args.train:
            raise CliError("--train learns Sarsa through the wire: --policy picks a test policy")
        user = user_policy_arg(args.policy, cfg, threaded=True)  # checked before any flight
    learner = None
    if args.weights:
        learner = load_learner(cfg, args.weights)
    elif args.policy == "learned" and not args.train:
        raise CliError("--policy learned needs --weights W (from `evade train`)")
    bar = make_progress(
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TimeRemainingColumn(),
        TextColumn("{task.fields[info]}"),
        console=err,
    )
    task = bar.add_task("fly", total=args.episodes, info="connecting…")

    last: dict[str, Any] = {}

    def on_episode(res: Any) -> None:
        last["result"] = res
        ep = res.episodes[-1] if res.episodes else None
        if ep is not None and ep.policy_fault:
            k = res.indices[-1] if res.indices else len(res.episodes) - 1
            err.print(
                fault_line("fly", k, ep.policy_fault, "; both vehicles told to hold"),
                markup=False,
                highlight=False,
            )
        ends = " ".join(f"{k} {v}" for k, v in sorted(res.endings().items()))
        bar.update(
            task, completed=len(res.episodes), info=f"{ends} | {res.realtime_factor:.1f}× real time"
        )
        if isinstance(bar, PlainProgress):
            bar.line()  # headless: a line every episode, besides the periodic ones

    def log(tr: Any) -> None:
        if args.verbose:
            err.print(f"t={tr.time:9.2f} s  {tr.phase.value:<15} {tr.detail}", markup=False)

    terminated = threading.Event()
    interrupted = threading.Event()  # Ctrl-C (SIGINT) during the flight

    async def go() -> Any:
        # SIGTERM cancels the flight as Ctrl-C does (asyncio.run's SIGINT handler): fly() then
        # tells both vehicles to hold, marks the run interrupted and flushes the store
        loop = asyncio.get_running_loop()
        main_task = asyncio.current_task()

        def on_sigterm() -> None:
            if not terminated.is_set() and main_task is not None:
                terminated.set()
                main_task.cancel()

        def on_sigint() -> None:
            # asyncio.run's own handler cancels the flight once; under Python 3.11 that one
            # cancellation can be lost (a wait_for whose inner future completes as it is
            # cancelled returns the result): the flag ends the run before the next episode
            interrupted.set()
            if main_task is not None:
                main_task.cancel()

        in_main = threading.current_thread() is threading.main_thread()
        restore = (
            on_signals(loop, {signal.SIGTERM: on_sigterm, signal.SIGINT: on_sigint})
            if in_main
            else None
        )
        try:
            with open_store(args) as store:
                return await fly(
                    cfg,
                    policy=user or args.policy,
                    episodes=args.episodes,
                    store=store,
                    train=args.train,
                    learner=learner,
                    on_episode=on_episode,
                    log=log,
                    autopilots=autopilots if args.pairs <= 1 else None,
                    observer=view.observe if view else None,
                    stop=interrupted.is_set,
                    pairs=args.pairs,
                    stations=args.stations,
                )
        finally:
            if restore is not None:
                restore()
                signal.signal(signal.SIGTERM, raise_terminated)  # back to the CLI's handler

    if args.start_sim and args.start_px4:
        raise CliError("--start-sim and --start-px4 exclude each other")
    if args.px4_version is not None and not (args.start_px4 or args.start_sim):
        raise CliError(
            "--px4-version picks the PX4 SITL build of --start-px4 or the release --start-sim "
            "emulates"
        )
    if args.px4_version is not None and args.start_sim:
        from sim_bridge.px4emu.px4_release import release

        try:
            line = release(args.px4_version).line
        except ValueError as exc:
            raise CliError(f"--px4-version: {exc}") from None
        cfg = cfg.model_copy(update={"link": cfg.link.model_copy(update={"sim_px4_version": line})})
    if args.pairs > 1 and not args.start_sim:
        raise CliError(
            "--pairs P > 1 needs --start-sim (each pair's emulated PX4s get their own port block)"
        )
    if args.pairs > 1 and args.train and args.stations != "loop":
        raise CliError("--pairs P > 1 --train shares one learner: it needs --stations loop")
    autopilots = None
    if args.start_sim:
        autopilots = lambda run_dir: emulated_vehicles(  # noqa: E731
            cfg, run_dir=run_dir, sign=cfg.link.router
        )
    elif args.start_px4:
        try:
            autopilots = px4_sitl_vehicles(
                cfg,
                px4_dir=_px4_dir(args.px4_dir, args.px4_version, px4_places(args)),
                simulator=args.simulator,
            )
        except LinkError as exc:
            raise CliError(str(exc)) from None
        if cfg.link.router and cfg.link.signing is None:  # said once a run (docs/link_router.md)
            err.print(
                "note: PX4 v1.16 and v1.17 have no MAVLink signing (it first ships in "
                "v1.18): the link router latches each vehicle's partner only",
                markup=False,
                highlight=False,
            )
    view = None
    if args.view or args.view_port is not None:  # harness/flight/live_view.py
        from harness.flight.live_view import LiveView, LiveViewError

        view = LiveView(  # its own process; if it dies, the run goes on and says so once
            cfg.scenario_tuple(),
            args.view_port or 0,
            say=lambda line: err.print(line, markup=False, highlight=False),
        )
        try:
            err.print(f"live view: {view.start()}", markup=False, highlight=False)
        except LiveViewError as exc:
            raise CliError(str(exc)) from None
    try:
        try:
            with Live(bar, console=err, transient=False) if err.is_terminal else bar:
                result = asyncio.run(go())
        except asyncio.CancelledError:
            if terminated.is_set():
                raise Terminated() from None
            if interrupted.is_set():
                raise KeyboardInterrupt from None  # as asyncio.run's own Ctrl-C ends
            raise
        if err.is_terminal:
            err.print()
    except KeyboardInterrupt:
        if "result" in last:  # both vehicles were sent to AUTO.LOITER, the store is flushed
            s = summary(last["result"])
            err.print(
                f"interrupted after {s['episodes']} episodes: "
                + ", ".join(f"{k} {v}" for k, v in sorted(s["endings"].items()))
            )
        raise
    except LinkError as exc:
        raise CliError(str(exc)) from None
    except EmulatorStartError as exc:  # only this: any other RuntimeError is a bug to see
        raise CliError(str(exc)) from None
    finally:
        if view is not None:
            view.close()
    s = summary(result)
    say = err.print if args.json else out.print  # with --json stdout holds the JSON alone
    pairs = f" by {result.pairs} vehicle pairs" if result.pairs > 1 else ""
    rate = f" per pair, {s['episodes_per_wall_s']:.2f} episodes per wall s" if pairs else ""
    say(
        f"run {result.run_id}: {s['episodes']} episodes through MAVLink{pairs} "
        f"({s['counted']} counted), {s['realtime_factor']:.1f}× real time{rate}"
    )
    say("endings: " + ", ".join(f"{k} {v}" for k, v in sorted(s["endings"].items())))
    if s.get("policy"):
        pol = s["policy"]
        say(
            f"policy {pol['name']}: {timing_text(pol)}; {pol['faults']} faults",
            markup=False,
            soft_wrap=True,
        )
    ap = result.autopilot
    if ap.get("kind") == "px4_sitl":
        ulogs = sorted((result.run_dir or Path(".")).glob("ulog/*/**/*.ulg"))
        say(
            f"autopilot: PX4 SITL {ap.get('version')} ({ap.get('simulator')}, instances "
            f"{ap.get('instances')}), {len(ulogs)} ULog files in {result.run_dir}/ulog"
        )
    elif ap:
        say(f"autopilot: {ap.get('kind')} {ap.get('version', '')}".rstrip())
        if ap.get("kind") == "emulated":  # ULogs as PX4 SITL's (harness/flight/flight_logs.py)
            say(
                f"ulogs: {len(list((result.run_dir or Path('.')).glob('ulog/*/*/*.ulg')))} "
                f"files in {result.run_dir}/ulog"
            )
    tlogs = sorted(str(p) for p in (result.run_dir or Path(".")).glob("*.tlog"))
    if tlogs:
        say("tlogs: " + ", ".join(tlogs))
    if result.weights:
        say(f"weights: {result.weights}")
    if args.json:
        ulogs = sorted(str(p) for p in (result.run_dir or Path(".")).glob("ulog/*/*/*.ulg"))
        print(
            json.dumps(
                {"run_id": result.run_id, **s, "tlogs": tlogs, "ulogs": ulogs},
                indent=2,
                default=str,
            )
        )
    missing = len(s["not_counted"])
    if missing > args.tolerate:
        err.print(
            f"evade fly: {missing} of {s['episodes']} episodes aborted / not counted "
            f"(tolerated: {args.tolerate}); exit status 1",
            markup=False,
            highlight=False,
        )
        return 1
    return 0


def _px4_dir(px4_dir: str | None, version: str | None, places: Px4Places) -> str | None:
    """The build folder ``--px4-dir`` / ``--px4-version`` / the ``EVADE_PX4_*`` pick
    (:func:`harness.autopilots.locate.require_px4`), named on stderr; None (the shared tarball's
    rules, in :func:`harness.flight.provision.px4_sitl_vehicles`) when none of them is given."""
    from harness.autopilots.locate import NOWHERE, Px4NotFoundError, require_px4

    if px4_dir is None and version is None and places == NOWHERE:
        return None
    try:
        build = require_px4(px4_dir, version=version, places=places)
    except Px4NotFoundError as exc:  # Px4VersionError too: one line, exit 2
        raise CliError(str(exc)) from None
    err.print(
        f"px4 sitl: {build.version_hint or 'unknown version'} at {build.root} ({build.source})",
        markup=False,
        highlight=False,
    )
    return str(build.root)
