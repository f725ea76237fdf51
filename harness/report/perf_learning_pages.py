"""docs/performance.md's numbers on the HIL simulator's steps and the learning loop, as generated
blocks rendered from committed JSON (through :func:`harness.report.perf_pages.perf_page_blocks`;
``tests/test_reproduce.py`` compares). CPU time throughout; load is the 1-minute load average.

* ``docs/results/hil_step_breakdown.json`` (``bench_hil_step --instances 1 2 --fdm``) and
  ``docs/results/hil_step_phases.json`` (``bench_hil_step --phases``) → ``perf-hil-breakdown``:
  JSBSim's bare step beside the simulator's, and the step's phases;
* ``docs/results/bench_hil_step.json`` (``python -m benchmarks.bench_hil_step``) →
  ``perf-hil-step``: the two aircraft's CPU per simulated s in the old and new tree, round by
  round, and the ``py-spy --gil`` profiles before and after the cuts;
* ``docs/results/bench_learning.json`` (``python -m benchmarks.bench_learning`` and the
  measurements kept beside it) → ``perf-learning-history`` (the runs before: ``previous``,
  ``before``), ``perf-learning-timer-split`` (``timer_split_us_per_decision``),
  ``perf-learning-world-loop`` (``profile_world_loop``, the split, ``step_guided_ab``,
  ``decision_share_world_loop``) and ``perf-learning-training``
  (``jsbsim_training_estimate``).
"""

from __future__ import annotations

import json
from pathlib import Path
from statistics import median
from typing import Any

from harness.report.perf_pages import proc_ms, span
from harness.report.tables import md_table


def hil_step_block(snap: dict[str, Any]) -> str:
    """The HIL simulator's two aircraft without PX4, old tree against new, and its profiles."""
    runs = snap["runs"]
    trees = list(dict.fromkeys(r["tree"] for r in runs))
    parts = []
    for t in trees:
        rs = [r for r in runs if r["tree"] == t]
        ms = " / ".join(f"{r['ms_per_simulated_s']:.1f}" for r in rs)
        us = span((r["us_per_step_per_aircraft"] for r in rs), "{:.0f}")
        parts.append(f"{t}: {ms} ms of CPU per simulated s (≈ {us} µs per step per aircraft)")
    old, new = (median(r["ms_per_simulated_s"] for r in runs if r["tree"] == t) for t in trees)
    lines = [
        f"From `docs/results/bench_hil_step.json` (`{snap['command']}`, {snap['date']}): "
        f"{runs[0]['instances']} aircraft, {runs[0]['steps']:,} steps a round, rounds "
        f"alternating, load {span(x for r in runs for x in r['load'])}; "
        + "; ".join(parts)
        + f" — medians {old:.1f} → {new:.1f} ({100 * (new / old - 1):+.0f} %).",
    ]
    profiles = snap.get("profiles") or {}
    if profiles:
        lines += ["", "The profiles (`py-spy --gil`, inclusive shares of the GIL samples):", ""]
        rows = []
        for key, p in profiles.items():
            top = "<br>".join(
                f"`{v:.1f} %` {k.split(' (')[0]}" for k, v in list(p["inclusive_pct"].items())[:9]
            )
            rows.append([f"`{key}`", p["what"], str(p["samples"]), top])
        lines.append(md_table(["profile", "what", "samples", "inclusive"], rows))
    return "\n".join(lines)


def hil_breakdown_block(fdm: dict[str, Any] | None, phases: dict[str, Any] | None) -> str:
    """Where the HIL simulator's step goes: JSBSim's bare step against the whole step per
    aircraft (one instance and two, alternating), and each phase's thread CPU per step."""
    parts: list[str] = []
    if fdm is not None:
        runs = fdm["runs"]
        rows = [
            [str(r["round"]), str(r["instances"]), f"{r['us_per_step_per_aircraft']:.0f}",
             f"{r['fdm_us_per_step']:.1f}", f"{100 * r['fdm_share']:.0f} %",
             span(r["load"], "{:.2f}")]
            for r in runs
        ]  # fmt: skip
        by_n: dict[int, list[float]] = {}
        for r in runs:
            by_n.setdefault(r["instances"], []).append(r["us_per_step_per_aircraft"])
        per_n = "; ".join(f"{n} in the process: {span(v, '{:.0f}')} µs" for n, v in by_n.items())
        share = span((r["fdm_share"] for r in runs), "{:.2f}")
        head = (
            f"From `docs/results/hil_step_breakdown.json` (`{fdm['command']}`, {fdm['date']}): "
            f"the simulator's CPU per step per aircraft ({per_n}) beside JSBSim's bare `run()` "
            "of the same model at the same rate (airborne and trimmed, in a loop with no Python "
            f"between), a share of {share}."
        )
        table = md_table(
            ["round", "instances", "µs per step per aircraft", "bare JSBSim µs", "share", "load"],
            rows,
        )
        parts += [head, table]
    if phases is not None:
        runs = phases["runs"]
        labels = sorted({k for r in runs for k in r.get("phases_us_per_step", {})})
        rows = [
            [f"`{k}`", span((r["phases_us_per_step"].get(k) for r in runs), "{:.1f}")]
            for k in labels
        ]
        load = span((x for r in runs for x in r["load"]), "{:.2f}")
        head = (
            f"From `docs/results/hil_step_phases.json` (`{phases['command']}`, {phases['date']}; "
            f"{len(runs)} runs, load {load}): each phase's thread CPU per step, µs (a phase's "
            "inner calls are listed under its name; every call is wrapped, so read the shares)."
        )
        parts += [head, md_table(["phase", "µs per step"], rows)]
    return "\n\n".join(parts)


ITEM3_SHARE = 0.3
"""Issue 29 item 3's bound: evade's CPU per autopilot s at most this share of the two PX4s'."""


def hil_floor_block(floor: dict[str, Any], cpu: dict[str, Any] | None) -> str:
    """The HIL simulator against the floor of its lockstep (:mod:`benchmarks.hil_floor`: one
    send, one answer and JSBSim's step per step, nothing else), and item 3's arithmetic with
    the px4-jsbsim rows of ``bench_cpu.json``: what the bound leaves the HIL simulator once the
    ground station and link router are paid."""
    runs = floor["runs"]
    by: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        by.setdefault(r["tree"], []).append(r)
    names = {"this": "the simulator (`python -m sim_bridge --px4`)",
             "floor (threads)": "floor, one thread per instance (the simulator's layout)",
             "this, one core with its peer": "the simulator, on the fake PX4's core",
             "floor (select)": "floor, one thread for both (`select`)"}  # fmt: skip
    rows = []
    for tree, rs in by.items():
        rows.append([
            names.get(tree, f"`{tree}`"), str(len(rs)),
            span((r["ms_per_simulated_s"] for r in rs), "{:.1f}"),
            span((r["us_per_step_per_aircraft"] for r in rs), "{:.0f}"),
            span((1e3 * r["system_cpu_s"] / r["simulated_s"] for r in rs), "{:.1f}"),
        ])  # fmt: skip
    load = span((x for r in runs for x in r["load"]), "{:.2f}")
    parts = [
        f"From `docs/results/hil_floor.json` (`{floor['command']}`, {floor['date']}; rounds "
        f"alternating, load {load}): {runs[0]['instances']} aircraft, the fake lockstep PX4 "
        "of the table above.",
        md_table(
            [
                "what serves PX4's link",
                "runs",
                "ms CPU per simulated s",
                "µs per step per aircraft",
                "of which system, ms per simulated s",
            ],
            rows,
        ),
    ]
    px4 = [r for r in (cpu or {}).get("rows", []) if r["path"] == "px4-jsbsim" and r["px4_ms"]]
    sim, low = by.get("this", []), by.get("floor (threads)", []) + by.get("floor (select)", [])
    if px4 and sim and low:
        lines = []
        for r in px4:
            c = r["cpu_ms_per_autopilot_s"]
            paid = c["ground station"] + c["link router"]
            left = ITEM3_SHARE * r["px4_ms"] - paid
            lines.append(
                f"K = {r['k_asked']:g} asked: {ITEM3_SHARE:g} × PX4's {r['px4_ms']:.1f} − "
                f"(ground station + router {paid:.1f}) = **{left:.1f}** ms for the HIL "
                f"simulator (it took {proc_ms(r, 'HIL simulator') or 0.0:.1f} in that run)"
            )
        fl = min(r["ms_per_simulated_s"] for r in low)
        fh = max(r["ms_per_simulated_s"] for r in low)
        sl = min(r["ms_per_simulated_s"] for r in sim)
        same = by.get("this, one core with its peer", [])
        parts.append(
            "Item 3's arithmetic with the px4-jsbsim rows of `docs/results/bench_cpu.json`: "
            + "; ".join(lines)
            + f". The floor here is {fl:.1f}–{fh:.1f} "
            f"ms and the simulator at least {sl:.1f} where the scheduler puts it"
            + (
                f", {min(r['ms_per_simulated_s'] for r in same):.1f} on the fake PX4's core"
                if same
                else ""
            )
            + " (without PX4, at K = 0)."
        )
    return "\n\n".join(parts)


def _run_line(label: str, r: dict[str, Any]) -> str:
    k, j = r["kinematic"], r["jsbsim"]
    return (
        f"* {label} ({r['measured_utc']} UTC, load {r['load_1min_before']:.1f}–"
        f"{r['load_1min_after']:.1f}, {k['repeats']} repeats): kinematic "
        f"**{k['ratio_per_episode']:.2f}** per episode (yardstick "
        f"{k['yardstick_cpu_ms_per_episode']:.3f} ms, evade {k['evade_cpu_ms_per_episode']:.3f} "
        f"ms), {k['ratio_per_decision']:.2f} per decision step (yardstick "
        f"{k['yardstick_cpu_us_per_decision']:.1f} µs); JSBSim {j['ratio']:.2f} of bare `run()`."
    )


def learning_history_block(snap: dict[str, Any]) -> str:
    """The learning benchmark's earlier measurements kept in its JSON, beside the current one."""
    lines = ["From `docs/results/bench_learning.json`, the measurements before the table's:", ""]
    if "previous" in snap:
        lines.append(_run_line("`previous`, before this turn's JSBSim change", snap["previous"]))
    if "before" in snap:
        lines.append(_run_line("`before` the fast-loop changes", snap["before"]))
    lines.append(_run_line("the table's", snap))
    return "\n".join(lines)


_SPLIT = (
    ("10 control steps: guidance, f's and e's kinematic step, endings", ("fly 10",)),
    ("`q_values_into` (Q(s′, ·) of the six actions)", ("q_values_into",)),
    ("`encode_into` (the active tiles)", ("encode_into",)),
    ("Q(s, a) for the TD error (`_q_one`)", ("Q(s,a)",)),
    ("target Q(s′, a′) + `sarsa_update`", ("target",)),
    ("the rest (observe, choose, decision begin/end, copies, resets)", None),
    ("total", ("total",)),
)


def timer_split_block(snap: dict[str, Any]) -> str:
    """µs of CPU per decision step by part of ``run_batch``, before and after the changes."""
    split = snap["timer_split_us_per_decision"]

    def part(side: dict[str, float], keys: tuple[str, ...] | None) -> float:
        if keys is None:  # what the named parts leave of the total
            named = sum(part(side, k) for _, k in _SPLIT if k and k != ("total",))
            return side["total"] - named
        return sum(v for name, v in side.items() if name.startswith(keys))

    rows = [
        [label, f"{part(split['before'], keys):.2f}", f"{part(split['after'], keys):.2f}"]
        for label, keys in _SPLIT
    ]
    two = [sum(part(split[s], k) for k in (("Q(s,a)",), ("target",))) for s in ("before", "after")]
    return "\n".join(
        [
            f"From `docs/results/bench_learning.json`'s `timer_split_us_per_decision` "
            f"({split['note']}), µs of CPU per decision step:",
            "",
            md_table(["part", "before", "after"], rows),
            "",
            f"The two Q sums of the TD error and the target together: {two[0]:.2f} → "
            f"{two[1]:.2f} µs.",
        ]
    )


def world_loop_block(snap: dict[str, Any]) -> str:
    """Where the JSBSim world loop's CPU goes: the profile, the split against bare ``run()``,
    step_guided's A/B and the decisions' share, from bench_learning.json."""
    j = snap["jsbsim"]
    prof = snap.get("profile_world_loop") or {}
    rows = [[k, f"{v:.1f} %"] for k, v in prof.items() if k != "note"]
    bare_fcs_us = 1e6 / j["bare_fcs_steps_per_cpu_s"]
    fdm = j["split_us_per_fdm_step"]["fdm_us_per_fdm_step"]
    reset = j["split_us_per_fdm_step"]["reset_us_per_fdm_step"]
    lines = [
        f"From `docs/results/bench_learning.json`. The profile (`profile_world_loop`: "
        f"{prof.get('note', '')}):",
        "",
        md_table(["where", "inclusive share"], rows),
        "",
        f"* Bare `run()` with the FCS inner loops engaged costs {bare_fcs_us:.1f} µs a step "
        f"({bare_fcs_us - j['bare_us_per_fdm_step']:.1f} µs more than bare without them); the "
        f"FDM with its FCS on the world's trajectories {fdm:.1f} µs, **"
        f"{j['bare_us_per_fdm_step'] / fdm:.2f} of bare `run()`** on its own; against bare "
        f"`run()` with the FCS the ceilings are {bare_fcs_us / (fdm + reset):.2f} with the "
        f"resets and {bare_fcs_us / fdm:.2f} without them.",
    ]
    ab = snap.get("step_guided_ab")
    world = j["split_us_per_fdm_step"]["world_us_per_fdm_step"]
    if ab:
        plain, guided = (
            ab["plain_us_per_vehicle_control_step"],
            ab["step_guided_us_per_vehicle_control_step"],
        )
        ratios = ab["world_loop_median_ratio_guided_over_plain"]
        lines.append(
            f"* `step_guided` (`step_guided_ab`): {plain:.2f} → {guided:.2f} µs of Python per "
            f"vehicle per control step ({plain - guided:.2f} saved), "
            f"{ab['saved_us_per_fdm_step']:.2f} µs per FDM step, "
            f"{100 * ab['saved_us_per_fdm_step'] / world:.1f} % "
            f"of the loop; in the world loop guided / plain "
            + ", ".join(f"{v:.3f} ({k})" for k, v in ratios.items())
            + "."
        )
    share = snap.get("decision_share_world_loop")
    if share:
        text = "; ".join(
            f"{name}: `finish_step` {d['finish_step_us_per_decision']} µs a decision, "
            f"{d['finish_step_share_pct']:.1f} % of the loop, the flight "
            f"{d['fly_share_pct']:.1f} %, the resets {d['reset_share_pct']:.1f} %"
            for name, d in share.items()
            if name != "note"
        )
        lines.append(f"* The decisions (`decision_share_world_loop`, {share['note']}): {text}.")
    return "\n".join(lines)


def training_block(snap: dict[str, Any]) -> str:
    """What a seed's JSBSim training costs, measured and extrapolated (jsbsim_training_estimate)."""
    t = snap["jsbsim_training_estimate"]
    lo, hi = sorted(
        (
            t["train_14362_min_per_sim_second_extrapolation"],
            t["train_14362_min_per_episode_extrapolation"],
        )
    )
    return (
        f"From `docs/results/bench_learning.json`'s `jsbsim_training_estimate` ({t['note']}): "
        f"{t['train_episodes_measured']} Sarsa learning episodes took "
        f"{t['train_measured_cpu_s']:.1f} s of CPU ({t['train_measured_wall_s']:.1f} s wall), "
        f"which extrapolates to **{lo:.1f}–{hi:.1f} min of CPU** for the paper's learning "
        "episodes on one core (per simulated second with the kinematic run's episode lengths, "
        "and per episode)."
    )


def learning_page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name."""
    out: dict[str, str] = {}
    hil = results / "bench_hil_step.json"
    if hil.exists():
        out["perf-hil-step"] = hil_step_block(json.loads(hil.read_text()))
    fdm, phases = results / "hil_step_breakdown.json", results / "hil_step_phases.json"
    if fdm.exists() or phases.exists():
        out["perf-hil-breakdown"] = hil_breakdown_block(
            json.loads(fdm.read_text()) if fdm.exists() else None,
            json.loads(phases.read_text()) if phases.exists() else None,
        )
    floor, cpu = results / "hil_floor.json", results / "bench_cpu.json"
    if floor.exists():
        out["perf-hil-floor"] = hil_floor_block(
            json.loads(floor.read_text()), json.loads(cpu.read_text()) if cpu.exists() else None
        )
    learn = results / "bench_learning.json"
    if learn.exists():
        snap = json.loads(learn.read_text())
        out["perf-learning-history"] = learning_history_block(snap)
        if "timer_split_us_per_decision" in snap:
            out["perf-learning-timer-split"] = timer_split_block(snap)
        if "split_us_per_fdm_step" in snap["jsbsim"]:
            out["perf-learning-world-loop"] = world_loop_block(snap)
        if "jsbsim_training_estimate" in snap:
            out["perf-learning-training"] = training_block(snap)
    return out
