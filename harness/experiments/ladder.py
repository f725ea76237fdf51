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
* ``sih`` — the same with PX4's own SIH airplane (``fly --start-px4 --simulator sih``).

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
import hashlib
import json
import os
import signal
import threading
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from common.ports import API_BIND_PORT, API_PORT, GCS_BIND_PORT, SIM_PORT
from harness.config import EvadeConfig, load_config, with_overrides
from harness.config.shipped import shipped_config
from harness.experiments.ladder_stats import paired, rung_counts
from harness.runs.store import RunStore

RUNGS = ("kinematic", "jsbsim", "wire", "px4", "sih")
"""The ladder's rungs, from simulation to real PX4."""
REFERENCE = "jsbsim"
"""The rung the paired differences are taken to."""
IN_PROCESS = ("kinematic", "jsbsim")
WIRE = ("wire", "px4", "sih")
FORMAT = "evade-ladder/1"

Say = Callable[[str], None]


class LadderError(Exception):
    """A ladder that cannot be run or resumed as asked: one line for the user."""


class LadderTerminated(KeyboardInterrupt):
    """SIGTERM during a wire rung: the flight was cancelled as Ctrl-C cancels it (the command
    line exits 143)."""


@dataclass(frozen=True)
class LadderPlan:
    """What one ladder flies: ``policy`` (a ``--policy`` text), on ``entries`` entries of
    ``seed``'s evaluation streams, on ``rungs``; the wire rung at K = ``k``, the PX4 rungs at
    K = ``px4_k`` (autopilot s per wall s); ``margin`` δ of the TOST (goal fraction, declared
    before the run); ``config`` the base config's path (None: configs/emulated.yaml);
    ``weights`` for ``learned``; ``px4_dir`` the PX4 SITL build (None: harness.autopilots.locate's
    rules); ``link_timeout`` wall s of silence before a wire rung's link counts as lost (None:
    the config's; a loaded machine can starve the ground station for seconds). Neither of the
    last two changes how an episode flies, so a resume may change them (each rung's ``facts``
    say what each attempt had)."""

    policy: str
    entries: int
    rungs: tuple[str, ...]
    seed: int
    margin: float
    k: float = 25.0
    px4_k: float = 5.0
    config: str | None = None
    weights: str | None = None
    px4_dir: str | None = None
    alpha: float = 0.05
    link_timeout: float | None = None

    def identity(self) -> dict[str, Any]:
        """What a resumed ladder must share with the record: everything that makes its
        episodes comparable (not the entries or rungs, which may grow)."""
        return {
            "policy": self.policy,
            "seed": self.seed,
            "k": self.k,
            "px4_k": self.px4_k,
            "config": self.config,
            "weights_sha256": _sha256(self.weights),
        }


@dataclass
class RungOutcome:
    """What flying one rung added: its fly runs, speed and a note (why it stopped, if so)."""

    runs: list[str] = field(default_factory=list)
    status: str = "done"
    note: str | None = None
    facts: dict[str, Any] = field(default_factory=dict)
    aborts: dict[str, str] = field(default_factory=dict)
    """Entry → why its episode was aborted (the ground station's last phase detail)."""


def _sha256(path: str | None) -> str | None:
    if not path:
        return None
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def _now() -> str:
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ")


def _load_1min() -> float | None:
    try:
        return round(os.getloadavg()[0], 2)
    except OSError:
        return None


def save(path: Path, record: dict[str, Any], own: tuple[str, ...] | None = None) -> None:
    """Write ``record`` (with its numbers recomputed) to ``path`` atomically: a reader or a kill
    sees the old file or the new one, never half of one.

    ``own``: the rungs this process flies. Then the file is read again under a lock
    (``fcntl.flock`` on ``.NAME.lock`` beside it) and only those rungs are replaced; the others
    come from the file (into ``record`` too) — two ladders on disjoint rungs of one record, e.g.
    the wire and a PX4 rung at once, do not undo each other's episodes."""
    import fcntl

    path.parent.mkdir(parents=True, exist_ok=True)
    with (path.parent / f".{path.name}.lock").open("a") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if own is not None and path.exists():
            disk = json.loads(path.read_text(encoding="utf-8"))
            for name, rung in disk["rungs"].items():
                if name not in own:
                    record["rungs"][name] = rung
            record["plan"]["entries"] = max(record["plan"]["entries"], disk["plan"]["entries"])
            record["rungs"] = {r: record["rungs"][r] for r in RUNGS if r in record["rungs"]}
            record["plan"]["rungs"] = list(record["rungs"])
        record["results"] = results(record)
        tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
        with tmp.open("w", encoding="utf-8") as fh:
            json.dump(record, fh, indent=1, allow_nan=False)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)


def results(record: dict[str, Any]) -> dict[str, Any]:
    """Every rung's counts and, beside the reference, its paired comparison with it."""
    rungs = record["rungs"]
    margin, alpha = record["declared"]["margin"], record["declared"]["alpha"]
    ref = rungs.get(REFERENCE, {}).get("endings")
    out: dict[str, Any] = {}
    for name, r in rungs.items():
        row: dict[str, Any] = {"counts": rung_counts(r["endings"])}
        if ref is not None and name != REFERENCE:
            row["vs_reference"] = paired(r["endings"], ref, margin, alpha)
        out[name] = row
    return out


def declare(plan: LadderPlan, command: str) -> dict[str, Any]:
    """A new record: the declared test and the plan, no episode flown yet."""
    return {
        "format": FORMAT,
        "declared": {
            "margin": plan.margin,
            "alpha": plan.alpha,
            "reference": REFERENCE,
            "test": "TOST of the paired goal-fraction difference rung − reference: equivalent "
            "when Newcombe's paired 90 % interval lies inside ±margin; aborted episodes "
            "excluded and counted as failures",
            "declared_at": _now(),
        },
        "plan": {**asdict(plan), "rungs": list(plan.rungs), **plan.identity()},
        "command": command,
        "rungs": {name: _empty_rung(plan.entries) for name in plan.rungs},
    }


def _empty_rung(n: int) -> dict[str, Any]:
    return {"endings": [None] * n, "status": "pending", "runs": [], "notes": [], "facts": []}


def open_record(path: Path, plan: LadderPlan, *, resume: bool, command: str, say: Say) -> dict:
    """The record at ``path``: a new one (written at once, before any episode), or with
    ``resume`` the existing one, checked against ``plan`` and grown to its entries and rungs.

    Raises:
        LadderError: ``path`` exists without ``resume``; an unreadable record; a resumed plan
            that differs in what makes the episodes comparable, or in the declared margin.
    """
    if not path.exists():
        record = declare(plan, command)
        save(path, record)
        say(
            f"ladder: declared before any episode: δ = {plan.margin:g}, α = {plan.alpha:g}, "
            f"reference {REFERENCE}; record {path}"
        )
        return record
    if not resume:
        raise LadderError(f"{path} exists: --resume to go on with it, or another --json")
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
        if record.get("format") != FORMAT:
            raise ValueError(f"not an {FORMAT} record")
        declared, was = record["declared"], record["plan"]
    except (ValueError, KeyError, TypeError) as exc:
        raise LadderError(f"{path}: cannot resume: {exc}") from None
    if declared["margin"] != plan.margin:
        raise LadderError(
            f"{path}: the margin was declared δ = {declared['margin']:g} before the run; "
            f"resume with --margin {declared['margin']:g} (or none)"
        )
    for key, value in plan.identity().items():
        if was.get(key) != value:
            raise LadderError(
                f"{path}: the ladder was started with {key} = {was.get(key)!r}, not {value!r}"
            )
    for name in plan.rungs:
        rung = record["rungs"].setdefault(name, _empty_rung(plan.entries))
        rung["endings"] += [None] * (plan.entries - len(rung["endings"]))
    record["plan"]["entries"] = max(was["entries"], plan.entries)
    save(path, record, own=plan.rungs)
    return record


def rung_config(plan: LadderPlan, rung: str) -> EvadeConfig:
    """The config rung ``rung`` flies with: the base config (``plan.config``, default
    configs/emulated.yaml) at the plan's seed; JSBSim vehicles except on ``kinematic``; the wire
    at K = ``k`` on a free port block; the PX4 rungs with configs/px4_sitl.yaml's link section
    (PX4 SITL's ports) at K = ``px4_k``."""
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
    elif rung in ("px4", "sih"):
        px4 = load_config(str(shipped_config("px4_sitl.yaml")))
        i = free_px4_instances(sih=rung == "sih")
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


def _learner(cfg: EvadeConfig, plan: LadderPlan) -> tuple[Any, Any]:
    if plan.policy != "learned":
        return None, None
    from harness.inprocess.components import make_learner, weights_meta

    if not plan.weights:
        raise LadderError("--policy learned needs --weights W (from `evade train`)")
    coder, learner = make_learner(cfg)
    learner.load(plan.weights, weights_meta(cfg), coder)  # ConfigMismatchError: exit 2
    return coder, learner


def fly_inprocess(
    plan: LadderPlan, rung: str, endings: list[str | None], on_done: Callable[[], None], say: Say
) -> RungOutcome:
    """An in-process rung: all ``len(endings)`` entries evaluated at once (deterministic), the
    missing ones written into ``endings``."""
    from agent.mdp import Ending
    from harness.experiments.compare import evaluate
    from harness.inprocess.user_policy import PolicyStoppedError

    cfg = rung_config(plan, rung)
    coder, learner = _learner(cfg, plan)

    def fault(k: int, msg: str) -> None:
        say(f"ladder {rung}: episode {k}: {msg}; aborted, not counted")

    try:
        res = evaluate(
            cfg, plan.seed, plan.policy, episodes=len(endings), coder=coder, learner=learner,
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
) -> RungOutcome:
    """A wire rung: the entries from its first unflown one to the end through
    :func:`harness.flight.fly.fly` (one fly run), each ending written into ``endings`` and the
    record saved (``on_done``) as it lands. A run that stops (a lost link, too many aborts in a
    row, PX4 not starting) keeps what it flew; the rung is ``partial`` and a resume goes on."""
    from groundstation.link_types import LinkError
    from harness.flight.fly import fly
    from harness.flight.provision import emulated_vehicles, px4_sitl_vehicles

    first = next((i for i, e in enumerate(endings) if e is None), len(endings))
    if first == len(endings):
        return RungOutcome()
    cfg = rung_config(plan, rung)
    coder, learner = _learner(cfg, plan)
    if rung == "wire":
        autopilots = lambda run_dir: emulated_vehicles(  # noqa: E731
            cfg, run_dir=run_dir, sign=cfg.link.router
        )
    else:
        try:
            autopilots = px4_sitl_vehicles(
                cfg, px4_dir=plan.px4_dir, simulator="sih" if rung == "sih" else "jsbsim"
            )
        except LinkError as exc:
            return RungOutcome(status="unavailable", note=str(exc))
    n = len(endings)
    outcome = RungOutcome(aborts=aborts if aborts is not None else {})

    def on_episode(res: Any) -> None:
        k, ep = res.indices[-1], res.episodes[-1]
        endings[k] = ep.stats.ending.name.lower()
        if res.run_id not in outcome.runs:
            outcome.runs.append(res.run_id)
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

        if in_main:
            for sig in (signal.SIGINT, signal.SIGTERM):
                loop.add_signal_handler(sig, on_signal, sig)
        try:
            return await fly(
                cfg, policy=plan.policy, episodes=n, first=first, store=store, coder=coder,
                learner=learner, on_episode=on_episode, autopilots=autopilots,
                stop=lambda: bool(signalled) or (stop is not None and stop()),
            )  # fmt: skip
        finally:
            if in_main:
                for sig in (signal.SIGINT, signal.SIGTERM):
                    loop.remove_signal_handler(sig)

    try:
        result = asyncio.run(go())
    except asyncio.CancelledError:
        if signalled and signalled[0] == signal.SIGTERM:
            raise LadderTerminated() from None
        raise KeyboardInterrupt from None
    except LinkError as exc:
        outcome.status, outcome.note = "partial", str(exc)
        return outcome
    outcome.runs = outcome.runs or [result.run_id]
    outcome.facts = {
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
) -> dict[str, Any]:
    """Fly ``plan`` into the record at ``path`` (module docstring) and return the record.

    ``stop``: asked before every wire episode; True interrupts the ladder as Ctrl-C does (the
    vehicles are told to hold; the record keeps every episode flown; ``KeyboardInterrupt``).
    """
    record = open_record(path, plan, resume=resume, command=command, say=say)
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
                out = fly_wire(plan, name, endings, on_done, say, store, stop, aborts)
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
