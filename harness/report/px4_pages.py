"""Generated blocks of docs/conformance.md and docs/px4_sitl.md, rendered from committed JSON
(``evade report --all-docs`` through :func:`page_blocks`; ``tests/test_reproduce.py`` compares):

* ``docs/results/conformance.json`` (``"conformance"``: written by ``python -m
  tests.conformance.report``, the differential suite's rows with their verdicts) →
  ``conformance-run`` (the run's autopilots and the counts) and ``conformance-table`` (one row a
  behaviour);
* ``docs/results/px4_learned_vs_kinematic.json`` and ``px4_learned_vs_jsbsim.json`` (``evade
  fidelity --run RUN --weights W [--dynamics jsbsim]``) → ``px4-fidelity`` (the learned policy
  through real PX4 against in-process, paired on the same 40 entries);
* an ``evade fly --json`` output of :data:`FLY_SNAPSHOTS` → a block named as its file (one run:
  endings, aborts, decision time against the budget).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from harness.report.tables import md_table

CONFORMANCE_COLUMNS = [
    "behaviour",
    "PX4 v1.16",
    "PX4 v1.17",
    "emulated",
    "emulated = v1.16?",
    "emulated as v1.17",
    "emulated as v1.17 = v1.17?",
    "v1.17 = v1.16?",
    "PX4 v1.16 source",
]


def obs_cell(obs: object) -> str:
    """An observation as a table cell: ``—`` for none, a string as is, else its JSON."""
    if obs is None:
        return "—"
    text = obs if isinstance(obs, str) else json.dumps(obs, sort_keys=False, ensure_ascii=False)
    return text.replace("|", "\\|").replace("\n", " ")


def _line_info(aps: dict[str, Any], name: str) -> str:
    i = aps.get(name, {})
    return (
        f"{i.get('version', '?')} (git {i.get('git_hash', '?')}), {i.get('what', '?')}; boot "
        f"{i.get('boot_s', '?')} s, cases {i.get('cases_s', '?')} s wall"
    )


def conformance_blocks(snap: dict[str, Any]) -> dict[str, str]:
    """``conformance-run`` and ``conformance-table`` of a conformance snapshot (``snap
    ["conformance"]``: ``date``, ``k`` (the speed factor), ``autopilots`` (version, git hash,
    build, boot and cases wall s per line), ``emulator_version``, ``unexplained`` and ``rows``:
    per behaviour its ``key``, ``title``, the observations ``px4-1.16``, ``px4-1.17``,
    ``emulator``, ``emulator-1.17``, the verdicts ``same`` / ``same17`` / ``v17`` and
    ``source``). The counts are the verdicts counted."""
    c = snap["conformance"]
    rows = c["rows"]
    aps = c.get("autopilots", {})
    e_info, e17_info = aps.get("emulator", {}), aps.get("emulator-1.17", {})

    def n(field: str, prefix: str) -> int:
        return sum(str(r[field]).startswith(prefix) for r in rows)

    changed = n("v17", "differs — ")
    run = [
        f"* date: {c.get('date', '?')}",
        f"* PX4 v1.16: {_line_info(aps, 'px4-1.16')}",
        f"* PX4 v1.17: {_line_info(aps, 'px4-1.17')}",
        f"* emulator: {c.get('emulator_version', '?')}, reports flight_sw_version "
        f"{e_info.get('flight_sw_version', '?')}; boot {e_info.get('boot_s', '?')} s, cases "
        f"{e_info.get('cases_s', '?')} s wall; as v1.17 it reports "
        f"{e17_info.get('flight_sw_version', '?')}",
        f"* speed factor K = {c.get('k')} for all three (PX4_SIM_SPEED_FACTOR; PX4's rcS then "
        "sets COM_OF_LOSS_T = K s, COM_DL_LOSS_T = 10 K s)",
        f"* {len(rows)} behaviours. Emulator against PX4 v1.16: {n('same', 'yes')} the same "
        f"({n('same', 'yes — fixed')} of them after a fix in the emulator), "
        f"{n('same', 'no — intentional')} intentional differences. PX4 v1.17 against v1.16: "
        f"{len(rows) - changed} the same, {changed} different, each with the PX4 change behind "
        f"it. Emulator as v1.17 against PX4 v1.17: {n('same17', 'yes')} the same, "
        f"{n('same17', 'no — intentional')} intentional differences. "
        f"{c.get('unexplained', '?')} unexplained.",
    ]
    cells = [
        [
            f"{r['title']} (`{r['key']}`)",
            obs_cell(r["px4-1.16"]),
            obs_cell(r["px4-1.17"]),
            obs_cell(r["emulator"]),
            r["same"],
            obs_cell(r["emulator-1.17"]),
            r["same17"],
            r["v17"],
            r["source"],
        ]
        for r in rows
    ]
    return {
        "conformance-run": "\n".join(run),
        "conformance-table": md_table(CONFORMANCE_COLUMNS, cells),
    }


def _count(k: int, n: int, lo: float, hi: float) -> str:
    return f"{k}/{n} = {k / n:.3f} [{lo:.3f}, {hi:.3f}]"


def _others(endings: dict[str, int]) -> str:
    rest = {k: v for k, v in sorted(endings.items()) if k != "goal"}
    return ", ".join(f"{v} {k}" for k, v in rest.items()) or "—"


def px4_fidelity_block(kin: dict[str, Any], jsb: dict[str, Any]) -> str:
    """The learned policy through two real PX4 SITL instances against the same weights
    in-process (kinematic and JSBSim model), paired on the same drawn entries: each side's goal
    fraction (Wilson 95 %), its other endings, aborts; PX4 − in-process (kinematic) with
    Newcombe's paired 95 % interval and exact McNemar; then how many pairs a TOST at the
    declared wire margin would need (:func:`harness.report.stats.tost_sample_size`)."""
    from harness.report.stats import tost_sample_size

    ex = kin["excluded"]
    ap = kin.get("autopilot", {})
    simulator = {"jsbsim": "JSBSim", "sih": "PX4 SIH"}.get(ap.get("simulator"), "?")
    n = int(kin["entries"])
    wire_goal = int(kin["wire_endings"].get("goal", 0))
    head = [f"{kin['policy']} policy, {n} entries", "goal", "other endings", "aborted"]
    rows = [
        [
            f"through 2 × PX4 {ap.get('version', '?')} SITL ({simulator} aircraft, "
            f"K = {kin['speed_factor']:g})",
            f"**{_count(wire_goal, n, *ex['wire_ci95'])}**",
            _others(kin["wire_endings"]),
            str(kin["aborted"]),
        ]
    ]
    for snap, model in ((kin, "kinematic"), (jsb, "JSBSim")):
        e = snap["excluded"]
        goals = int(snap["inprocess_endings"].get("goal", 0))
        rows.append(
            [
                f"in-process, {model} model",
                _count(goals, n, *e["inprocess_ci95"]),
                _others(snap["inprocess_endings"]),
                "—",
            ]
        )
    lo, hi = ex["diff_ci95"]
    aborted = int(kin["aborted"])
    rows.append(
        [
            "**PX4 − in-process (kinematic)**, aborts excluded = counted as failures"
            + (" (none)" if aborted == 0 else f" ({aborted})"),
            f"**{ex['diff']:+.3f} [{lo:+.3f}, {hi:+.3f}]**, McNemar b = {ex['b']}, "
            f"c = {ex['c']}, p = {ex['p_exact']:.2g}",
            "",
            "",
        ]
    )
    rate, ref, margin = ex["inprocess_goal"], 1200, 0.03
    needed = tost_sample_size(rate, ref, margin)
    return (
        md_table(head, rows)
        + f"\n\n{n} paired entries cannot show equivalence at δ = {margin} (the interval is "
        f"±{(hi - lo) / 2:.2f} wide; {needed} would be needed at this goal rate, {rate} against "
        f"{ref:,} reference entries, for 80 % power: "
        f"`harness.report.stats.tost_sample_size({rate}, {ref}, {margin})`): the result is "
        "*no detectable difference*, not equivalence."
    )


FLY_SNAPSHOTS = ("ppo_px4_v116",)
CONFIG_AB_BLOCKS = {
    "px4-hil-processes": "px4_hil_processes_ab.json",
    "px4-nice": "px4_nice_ab.json",
    "px4-gil-switch": "px4_gil_switch_ab.json",
    "px4-gs-realtime": "px4_gs_realtime_ab.json",
    "px4-gs-realtime-sih": "px4_gs_realtime_sih_ab.json",
    "px4-max-defer-wall": "px4_max_defer_wall_ab.json",
    "px4-sih-world-lead": "px4_sih_world_lead_ab.json",
    "px4-sih-world-lead-long": "px4_sih_world_lead_long_ab.json",
}
"""docs/px4_sitl.md's blocks of ``benchmarks.px4_config_ab`` runs, by their JSON in docs/results."""
"""``evade fly --json`` outputs committed in docs/results whose block (named as the file) a page
shows: ``ppo_px4_v116`` in docs/policies.md."""


def fly_block(snap: dict[str, Any]) -> str:
    """One ``evade fly --json`` run as a table row: the autopilot, K asked and achieved
    (autopilot s / wall s), episodes flown and counted, the endings, aborts, and the policy's
    wall time per decision (ms: mean / p95 / max) against its budget, and its faults."""
    ap = snap.get("autopilot", {})
    sim = {"jsbsim": "JSBSim", "sih": "PX4 SIH"}.get(ap.get("simulator"), "?")
    ends = {k: v for k, v in sorted(snap["endings"].items()) if k != "abort"}
    pol = snap.get("policy", {})
    head = ["autopilot", "K asked / achieved", "flown", "counted", "endings", "aborted",
            "decision ms: mean / p95 / max", "budget ms", "faults"]  # fmt: skip
    row = [
        f"2 × PX4 {ap.get('version', '?')} SITL ({sim} aircraft)",
        f"{ap.get('speed_factor', 0):g} / {snap['realtime_factor']:.1f}",
        str(snap["episodes"]),
        str(snap["counted"]),
        ", ".join(f"{k} {v}" for k, v in ends.items()),
        str(snap["endings"].get("abort", 0)),
        f"{pol['mean_ms']:.1f} / {pol['p95_ms']:.0f} / {pol['max_ms']:.0f}",
        f"{pol['budget_ms']:.0f}",
        str(pol.get("faults", 0)),
    ]
    return md_table(head, [row])


def page_blocks(results: Path) -> dict[str, str]:
    """The blocks above that ``results`` (``docs/results``) renders, by marker name, and
    docs/dynamics.md's (:func:`harness.report.dynamics_pages.dynamics_blocks`) and
    docs/faults.md's (:func:`harness.report.fault_pages.faults_page_blocks`) and the fly-runs
    files' (:func:`harness.report.fly_run_pages.fly_run_blocks`) and the small benchmarks'
    (:func:`harness.report.bench_pages.bench_page_blocks`, and
    :func:`harness.report.sb3_pages.sb3_page_blocks`), and docs/ladder.md's and
    docs/performance.md's (:mod:`harness.report.ladder_pages`, :mod:`harness.report.perf_pages`)."""
    from harness.report.bench_pages import bench_page_blocks
    from harness.report.dynamics_pages import dynamics_blocks
    from harness.report.fault_pages import faults_page_blocks
    from harness.report.fly_run_pages import fly_run_blocks
    from harness.report.ladder_pages import ladder_page_blocks
    from harness.report.perf_pages import perf_page_blocks
    from harness.report.sb3_pages import sb3_page_blocks

    out: dict[str, str] = dynamics_blocks(results) | faults_page_blocks(results)
    out |= fly_run_blocks(results)  # docs/scenarios.md's scenarios-fly
    out |= bench_page_blocks(results)  # docs/flight_logs.md's and docs/live_view.md's
    out |= sb3_page_blocks(results)  # docs/rl_libraries.md's sb3-heldout-spread
    out |= ladder_page_blocks(results)  # docs/ladder.md's ladder-run
    out |= perf_page_blocks(results)  # docs/performance.md's perf-*
    pin = results / "px4_pin_ab.json"
    if pin.exists():
        from harness.report.px4_pin_pages import px4_pin_block

        out["px4-pin"] = px4_pin_block(json.loads(pin.read_text()))
    for block, file in CONFIG_AB_BLOCKS.items():  # benchmarks.px4_config_ab's A/Bs
        if (results / file).exists():
            from harness.report.px4_pin_pages import px4_config_block

            out[block] = px4_config_block(json.loads((results / file).read_text()), file)
    conf = results / "conformance.json"
    if conf.exists():
        out |= conformance_blocks(json.loads(conf.read_text()))
    for name in FLY_SNAPSHOTS:
        if (results / f"{name}.json").exists():
            out[name] = fly_block(json.loads((results / f"{name}.json").read_text()))
    kin, jsb = results / "px4_learned_vs_kinematic.json", results / "px4_learned_vs_jsbsim.json"
    if kin.exists() and jsb.exists():
        out["px4-fidelity"] = px4_fidelity_block(
            json.loads(kin.read_text()), json.loads(jsb.read_text())
        )
    return out
