"""``evade ladder``: one policy on the same entries on every rung from simulation to real PX4.

The rungs (:data:`RUNGS`), each flying entry i of the seed's evaluation entries as its episode i
(in-process: :func:`harness.experiments.compare.evaluate` on ``spawn_streams(seed, EVALUATE)``;
through the wire: :func:`harness.flight.fly.fly`, whose ground station draws its matched entries
from the same stream, as :func:`harness.experiments.fidelity.paired_with_inprocess` pairs them):

* ``kinematic`` — in-process, the kinematic vehicle model;
* ``jsbsim`` — in-process, evade's JSBSim aircraft: the **reference** of the paired differences;
* ``wire`` — the ground station through MAVSDK against two emulated PX4s flying JSBSim vehicles
  (``fly --start-sim --dynamics jsbsim``) at K = ``k``, on a free UDP port block;
* ``px4`` — two real PX4 SITL instances flying evade's JSBSim aircraft as PX4's HIL simulator
  (``fly --start-px4``, ``configs/px4_sitl.yaml``'s link: ports 14540 + i, sysid i + 1) at
  K = ``px4_k``;
* ``sih`` — the same with PX4's own SIH airplane (``fly --start-px4 --simulator sih``);
* ``px4-v1.16``, ``px4-v1.17``, ``sih-v1.16``, ``sih-v1.17`` — the same on the build of that
  PX4 release line (``fly --start-px4 --px4-version 1.17``), while ``px4`` and ``sih`` fly the
  build ``fly --start-px4`` picks (:mod:`harness.experiments.ladder_versions`). The version each
  run flew (AUTOPILOT_VERSION) is in the record's ``autopilots``; a resumed unversioned rung
  must pick the same release line it flew before.

The record (one JSON file, :func:`save` writes it atomically: a temporary file, fsync, rename)
holds the declared test — margin δ, α, the reference rung — written **before any episode is
flown**, the plan (policy, seed, entries, K, config, the weights' SHA-256), every rung's ending
per entry (``null`` until flown; rewritten after every wire episode) and the numbers
(:mod:`harness.experiments.ladder_stats`). ``resume``: a killed or interrupted ladder goes on
from its record; entries a wire rung has flown are not flown again (it goes on at its first
unflown entry: :func:`harness.flight.fly.fly`'s ``first``); an in-process rung is recomputed
whole when incomplete (bit for bit the same entries: same seed, same episode) and only its
missing entries are written.
"""

from __future__ import annotations

import asyncio
import datetime as dt
import functools
import signal
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from common.loop_signals import on_signals
from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, SIM_PORT
from harness.autopilots.locate import NOWHERE, Px4NotFoundError, Px4Places
from harness.config import EvadeConfig, load_config, with_overrides
from harness.config.shipped import shipped_config
from harness.experiments.ladder_record import (
    IN_PROCESS,
    WIRE,
    LadderError,
    LadderPlan,
    LadderTerminated,
    RungOutcome,
    Say,
    _load_1min,
    open_record,
    save,
)
from harness.experiments.ladder_versions import (
    claimed_runs,
    family,
    flown_versions,
    is_px4,
    line_of,
    pick_build,
    rung_line,
    rung_version,
    runs_in_store,
)
from harness.runs.store import RunStore


def rung_config(plan: LadderPlan, rung: str) -> EvadeConfig:
    """The config rung ``rung`` flies with: the base config (``plan.config``, default
    configs/emulated.yaml) at the plan's seed; JSBSim vehicles except on ``kinematic``; the wire
    at K = ``k`` on a free port block; the PX4 rungs (either family, versioned or not) with
    configs/px4_sitl.yaml's link section (PX4 SITL's ports) at K = ``px4_k``."""
    base = load_config(plan.config or str(shipped_config("emulated.yaml")))
    over: dict[str, Any] = {"seed": plan.seed, "dynamics.model": "jsbsim"}
    if rung == "kinematic":
        over["dynamics.model"] = "kinematic"
    elif rung == "wire":
        from common.ports import free_port_base

        port = free_port_base()
        over.update(
            {
                "link.speed_factor": plan.k,
                "link.f.url": f"udpin://127.0.0.1:{port}",
                "link.e.url": f"udpin://127.0.0.1:{port + 1}",
            }
        )
    elif is_px4(rung):
        px4 = load_config(str(shipped_config("px4_sitl.yaml")))
        i = free_px4_instances(sih=family(rung) == "sih")
        link = px4.link.model_dump()
        link["f"].update(url=f"udpin://127.0.0.1:{API_PORT + i}", sysid=i + 1)
        link["e"].update(url=f"udpin://127.0.0.1:{API_PORT + i + 1}", sysid=i + 2)
        over["link"] = {**link, "speed_factor": plan.px4_k}
    if rung in WIRE and plan.link_timeout is not None:
        if "link" in over:
            over["link"]["link_timeout"] = plan.link_timeout
        else:
            over["link.link_timeout"] = plan.link_timeout
    return with_overrides(base, over)


def free_px4_instances(*, sih: bool = False) -> int:
    """The first PX4 SITL instance i of a pair (i, i + 1), i in 0, 2, … 8, whose ports are free
    now (what :class:`harness.autopilots.sitl.Px4Sitl` checks: offboard API 14540 + i, its bind
    port, GCS 14550-side port, payload 14280 + i, gimbal 13030 + i, SIH 19450 + i, simulator TCP
    4560 + i; PX4's px4-rc.mavlink), so a ladder does not collide with another PX4 on the
    machine; 0 when none is free (the runner then says which port is busy)."""
    import socket

    from harness.autopilots.ports import port_free, tcp_listening

    for i in range(0, 10, 2):
        ok = True
        for j in (i, i + 1):
            udp = [API_PORT + j, API_BIND_PORT + j, GCS_BIND_PORT + j, 14280 + j, 13030 + j]
            udp += [19450 + j] if sih else []
            ok = ok and all(port_free(p, socket.SOCK_DGRAM) for p in udp)
            ok = ok and (sih or not tcp_listening(SIM_PORT + j))
        if ok:
            return i
    return 0


def _learner(cfg: EvadeConfig, plan: LadderPlan) -> Any:
    if plan.policy != "learned":
        return None
    from harness.inprocess.components import make_learner, weights_meta

    if not plan.weights:
        raise LadderError("--policy learned needs --weights W (from `evade train`)")
    learner = make_learner(cfg)
    learner.load(plan.weights, weights_meta(cfg))  # ConfigMismatchError: exit 2
    return learner


def fly_inprocess(
    plan: LadderPlan, rung: str, endings: list[str | None], on_done: Callable[[], None], say: Say
) -> RungOutcome:
    """An in-process rung: all ``len(endings)`` entries evaluated at once (deterministic), the
    missing ones written into ``endings``."""
    from agent.mdp import Ending
    from harness.experiments.compare import evaluate
    from harness.inprocess.user_policy import PolicyStoppedError

    cfg = rung_config(plan, rung)
    learner = _learner(cfg, plan)

    def fault(k: int, msg: str) -> None:
        say(f"ladder {rung}: episode {k}: {msg}; aborted, not counted")

    try:
        res = evaluate(
            cfg, plan.seed, plan.policy, episodes=len(endings), learner=learner,
            on_fault=fault,
        )  # fmt: skip
    except PolicyStoppedError as exc:
        return RungOutcome(status="failed", note=str(exc))
    for i, e in enumerate(res.ending):
        if endings[i] is None:
            endings[i] = Ending(int(e)).name.lower()
    on_done()
    return RungOutcome(facts={"wall_s": None})


def fly_wire(
    plan: LadderPlan,
    rung: str,
    endings: list[str | None],
    on_done: Callable[[], None],
    say: Say,
    store: RunStore,
    stop: Callable[[], bool] | None = None,
    aborts: dict[str, str] | None = None,
    *,
    runs: list[str] | None = None,
    autopilots: dict[str, Any] | None = None,
    places: Px4Places = NOWHERE,
) -> RungOutcome:
    """A wire rung: the entries from its first unflown one to the end through
    :func:`harness.flight.fly.fly` (one fly run), each ending written into ``endings`` and the
    record saved (``on_done``) as it lands. A run that stops (a lost link, too many aborts in a
    row, PX4 not starting) keeps what it flew; the rung is ``partial`` and a resume goes on.

    ``runs`` (the rung's fly runs) and ``autopilots`` (run id → the autopilot that flew it:
    kind, version, build) are filled as the first episode of a run lands, so an interrupted or
    stopped attempt keeps them too. A PX4 rung flies :func:`ladder_versions.pick_build`'s build
    (``plan.px4_dir`` and ``places``: the ``EVADE_PX4_*`` the command line read); none found:
    ``unavailable`` with one line."""
    from groundstation.link_types import LinkError
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles, px4_sitl_vehicles

    first = next((i for i, e in enumerate(endings) if e is None), len(endings))
    if first == len(endings):
        return RungOutcome()
    n = len(endings)
    outcome = RungOutcome(
        aborts=aborts if aborts is not None else {}, runs=runs if runs is not None else []
    )
    if is_px4(rung):  # the build first: none, and no port is probed
        try:
            build = pick_build(rung, plan.px4_dir, places)
        except Px4NotFoundError as exc:
            return RungOutcome(status="unavailable", note=str(exc))
    cfg = rung_config(plan, rung)
    learner = _learner(cfg, plan)
    vehicles: Any = lambda run_dir: emulated_vehicles(  # noqa: E731
        cfg, run_dir=run_dir, sign=cfg.link.router
    )
    if is_px4(rung):
        try:
            vehicles = px4_sitl_vehicles(
                cfg, px4_dir=str(build.root), simulator="sih" if family(rung) == "sih" else "jsbsim"
            )
        except LinkError as exc:
            return RungOutcome(status="unavailable", note=str(exc))
        outcome.facts["px4_build"] = {
            "asked": rung_line(rung) or places.version,
            "version": build.version_hint,
            "root": str(build.root),
            "found_by": build.source,
        }
        say(f"ladder {rung}: PX4 {build.version_hint or '(unknown version)'} at {build.root}")
    flew = autopilots if autopilots is not None else {}

    def on_episode(res: Any) -> None:
        k, ep = res.indices[-1], res.episodes[-1]
        endings[k] = ep.stats.ending.name.lower()
        if res.run_id not in outcome.runs:
            outcome.runs.append(res.run_id)
        if res.run_id not in flew and res.autopilot:
            flew[res.run_id] = {"rung": rung, **res.autopilot}
        on_done()
        if ep.policy_fault:
            say(f"ladder {rung}: episode {k}: {ep.policy_fault}; aborted, not counted")
        if not ep.stats.ending.counted and ep.transitions:  # why, for the record's notes
            outcome.aborts[str(k)] = str(ep.transitions[-1].detail)
        flown = sum(e is not None for e in endings)
        say(
            f"ladder {rung}: {flown}/{n} entries, episode {k} {endings[k]}, "
            f"{res.realtime_factor:.1f}× real time"
        )

    say(f"ladder {rung}: flying entries {first}…{n - 1} (K = {cfg.link.speed_factor:g})")
    signalled: list[int] = []

    async def go() -> Any:
        # SIGINT / SIGTERM cancel the flight (fly() then tells both vehicles to hold and marks
        # its run interrupted), as `evade fly` does; asked again before every episode too
        loop, task = asyncio.get_running_loop(), asyncio.current_task()
        in_main = threading.current_thread() is threading.main_thread()

        def on_signal(sig: int) -> None:
            if not signalled and task is not None:
                signalled.append(sig)
                task.cancel()

        restore = (
            on_signals(
                loop, {s: functools.partial(on_signal, s) for s in (signal.SIGINT, signal.SIGTERM)}
            )
            if in_main
            else None
        )
        try:
            return await fly(
                cfg, policy=plan.policy, episodes=n, first=first, store=store,
                learner=learner, on_episode=on_episode,
                autopilots=vehicles,
                stop=lambda: bool(signalled) or (stop is not None and stop()),
            )  # fmt: skip
        finally:
            if restore is not None:
                restore()

    try:
        result = asyncio.run(go())
    except asyncio.CancelledError:
        if signalled and signalled[0] == signal.SIGTERM:
            raise LadderTerminated() from None
        raise KeyboardInterrupt from None
    except LinkError as exc:
        outcome.status, outcome.note = "partial", str(exc)
        return outcome
    if result.run_id not in outcome.runs:
        outcome.runs.append(result.run_id)
    outcome.facts = {
        **outcome.facts,
        "run": result.run_id,
        "first": first,
        "autopilot": result.autopilot,
        "realtime_factor": round(result.realtime_factor, 2),
        "link_timeout": cfg.link.link_timeout,
        "wall_s": round(result.wall_s, 1),
        "policy_timing": result.policy,
    }
    return outcome


def run_ladder(
    plan: LadderPlan,
    path: Path,
    store: RunStore,
    *,
    resume: bool = False,
    command: str = "",
    say: Say = print,
    stop: Callable[[], bool] | None = None,
    places: Px4Places = NOWHERE,
) -> dict[str, Any]:
    """Fly ``plan`` into the record at ``path`` (module docstring) and return the record.

    ``stop``: asked before every wire episode; True interrupts the ladder as Ctrl-C does (the
    vehicles are told to hold; the record keeps every episode flown; ``KeyboardInterrupt``).
    ``places``: the ``EVADE_PX4_*`` the command line read (the PX4 rungs' builds, as ``fly``'s).

    Raises:
        LadderError: as :func:`open_record`; an unversioned PX4 rung resumed on a build of
            another release line than it flew (``EVADE_PX4_VERSION`` or ``--px4-dir`` changed).
    """

    def check(record: dict[str, Any]) -> None:
        _backfill_autopilots(record, store)
        _same_line_as_flown(record, plan, places)

    record = open_record(path, plan, resume=resume, command=command, say=say, check=check)
    for name in plan.rungs:
        rung = record["rungs"][name]
        endings = rung["endings"][: plan.entries]
        if all(e is not None for e in endings):
            say(f"ladder {name}: all {plan.entries} entries flown already")
            continue
        t0, load0 = dt.datetime.now(dt.UTC), _load_1min()

        def on_done(rung: dict[str, Any] = rung, endings: list[str | None] = endings) -> None:
            rung["endings"][: len(endings)] = endings
            save(path, record, own=plan.rungs)

        try:
            if name in IN_PROCESS:
                say(f"ladder {name}: {plan.entries} entries in-process")
                out = fly_inprocess(plan, name, endings, on_done, say)
            else:
                aborts = rung.setdefault("aborts", {})  # written as they happen (on_done)
                out = fly_wire(
                    plan, name, endings, on_done, say, store, stop, aborts, runs=rung["runs"],
                    autopilots=record.setdefault("autopilots", {}), places=places,
                )  # fmt: skip
        except (KeyboardInterrupt, asyncio.CancelledError) as exc:
            rung["status"] = "interrupted"
            save(path, record, own=plan.rungs)
            if isinstance(exc, KeyboardInterrupt):
                raise
            raise KeyboardInterrupt from None
        rung["runs"] += [r for r in out.runs if r not in rung["runs"]]
        rung["status"] = (
            out.status
            if out.status != "done" or all(e is not None for e in rung["endings"])
            else "partial"
        )
        if out.status != "unavailable":  # flown after all: an earlier "unavailable" is moot
            rung["notes"] = [t for t in rung["notes"] if not t.startswith("unavailable: ")]
        if out.note:
            rung["notes"].append(f"{out.status}: {out.note}")
            say(f"ladder {name}: {out.status}: {out.note}")
        rung["facts"].append(
            {
                **out.facts,
                "started": t0.strftime("%Y-%m-%dT%H:%M:%SZ"),
                "wall_s": round((dt.datetime.now(dt.UTC) - t0).total_seconds(), 1),
                "load_1min": [load0, _load_1min()],
            }
        )
        save(path, record, own=plan.rungs)
        counts = record["results"][name]["counts"]
        say(
            f"ladder {name}: {counts['flown']} flown: "
            + ", ".join(f"{k} {counts[k]}" for k in ("goal", "collision", "attack", "out"))
            + f", timeout {counts['timeout']}, aborted {counts['aborted']}"
        )
    return record


def _backfill_autopilots(record: dict[str, Any], store: RunStore) -> None:
    """Fill the record's ``autopilots`` from ``store`` for the rungs' fly runs it lacks (runs
    flown by a ladder from before the versions were kept; a PX4 rung interrupted before its
    runs were written: :func:`ladder_versions.runs_in_store`); runs not in ``store``: left
    out."""
    known = record.setdefault("autopilots", {})
    for name, rung in record["rungs"].items():
        if is_px4(name) and not rung.get("runs") and not flown_versions(record, name):
            found = runs_in_store(rung["endings"], family(name), store, claimed_runs(record))
            known.update({run: {"rung": name, **ap} for run, ap in found.items()})
        for run in rung.get("runs", []):
            if run in known:
                continue
            try:
                ap = store.run(run).autopilot
            except KeyError:
                continue
            if ap:
                known[run] = {"rung": name, **ap}


def _same_line_as_flown(record: dict[str, Any], plan: LadderPlan, places: Px4Places) -> None:
    """Refuse (one line) to resume an unversioned PX4 rung on a build of another release line
    than the one its entries were flown on: one rung, one PX4 version."""
    for name in plan.rungs:
        was = rung_version(record, name) if is_px4(name) and not rung_line(name) else None
        if was is None:
            continue
        try:
            now = line_of(pick_build(name, plan.px4_dir, places).version_hint)
        except Px4NotFoundError:
            continue  # flown as unavailable, one line, by fly_wire
        if now is not None and now != was:
            raise LadderError(
                f"ladder {name}: its entries were flown on PX4 v{was}, the build picked now is "
                f"v{now}: fly rung {family(name)}-v{now} for that version (or pick v{was} "
                f"again: EVADE_PX4_VERSION, --px4-dir)"
            )
