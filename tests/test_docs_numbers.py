"""The number rule on the pages of docs/numbers.yaml's `files` (issue
27 item 2): their result numbers live in generated blocks rendered from committed JSON
(harness/report/px4_pages.py, dynamics_pages.py, fault_pages.py, fly_run_pages.py,
ladder_pages.py, perf_pages.py, perf_learning_pages.py), the rest is in docs/numbers.yaml's
allow-list; the checks fail on a number slipped in, an indented code block
and a wrapped code span are not prose."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PAGES = ("docs/px4_sitl.md", "docs/dynamics.md", "docs/conformance.md", "docs/link_router.md",
         "docs/policies.md", "docs/wire.md", "docs/faults.md", "docs/scenarios.md",
         "docs/README.md", "docs/architecture.md", "docs/cli.md", "docs/field.md",
         "docs/signing.md", "docs/ray.md", "docs/testing.md",
         "docs/flight_logs.md", "docs/live_view.md", "docs/rl_libraries.md",
         "docs/ladder.md", "docs/performance.md")  # fmt: skip


def test_the_pages_are_held_to_the_rule_and_their_blocks_come_from_json():
    from harness.cli.commands.report import committed_blocks
    from harness.report import marked_tables
    from harness.report.numbers import load_allowed

    allowed = load_allowed(ROOT / "docs" / "numbers.yaml")
    assert set(PAGES) <= set(allowed["files"])
    blocks = committed_blocks(ROOT)
    dynamics = ["thrust", "settling", "trajectories", "margin", "compare-tracks", "compare-endings"]
    pages = {
        "docs/conformance.md": {"conformance-run", "conformance-table"},
        "docs/px4_sitl.md": {
            "px4-fidelity",
            "px4-pin",
            "px4-hil-processes",
            "px4-nice",
            "px4-gil-switch",
            "px4-gs-realtime",
            "px4-gs-realtime-sih",
            "px4-max-defer-wall",
            "px4-sih-world-lead",
            "px4-sih-world-lead-long",
        },
        "docs/policies.md": {"ppo_px4_v116"},
        "docs/dynamics.md": {"fdm-rate-seeds", *(f"dynamics-{d}" for d in dynamics)},
        "docs/flight_logs.md": {"ulog-cost"},
        "docs/live_view.md": {"live-view-cost"},
        "docs/rl_libraries.md": {"sb3-results", "sb3-heldout-verdicts", "sb3-heldout-spread"},
        "docs/scenarios.md": {"scenarios-results", "scenarios-paired", "scenarios-fly"},
        "docs/ladder.md": {"ladder-run"},
        "docs/performance.md": {
            "perf-table-reading",
            "perf-px4-pacer-ab",
            "perf-wire-gs-realtime",
            "perf-wire-gil-switch",
            "perf-px4-router-rt",
            "perf-px4-timesync-sih",
            "perf-px4-timesync-jsbsim",
            "perf-profiles",
            "perf-profile-round2",
            "perf-emulator-step",
            "perf-wire-ab",
            "perf-wire-ab-round2",
            "perf-hil-step",
            "perf-hil-breakdown",
            "perf-hil-floor",
            "perf-wire-ab-round4",
            "perf-wire-ab-round5",
            "perf-wire-ab-round6",
            "perf-wire-ab-round7",
            "perf-wire-ab-round8",
            "perf-wire-gc",
            "perf-learning-history",
            "perf-learning-timer-split",
            "perf-learning-world-loop",
            "perf-learning-training",
        },
        "docs/faults.md": {
            "faults-summary",
            "faults-table",
            "faults-total",
            "faults-run",
            "faults-radio",
            "faults-radio-queue",
            "faults-gap-sweep",
        },
    }
    for page, names in pages.items():
        marked = marked_tables((ROOT / page).read_text())
        assert names <= set(marked), page
        assert all(marked[n] == blocks[n] for n in names), page


def test_a_number_slipped_into_one_of_the_pages_fails_the_check(tmp_path):
    """Each page as committed, plus one unbacked figure in its prose: the check names it (the
    committed pages themselves pass: tests/test_reproduce.py)."""
    from harness.report.numbers import load_allowed, stray_numbers

    allowed = load_allowed(ROOT / "docs" / "numbers.yaml")
    for page in PAGES:
        dst = tmp_path / page
        dst.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / page, dst)
        assert stray_numbers(tmp_path, allowed | {"files": [page]}) == [], page
        dst.write_text(dst.read_text() + "\nThe achieved speed was 3.3× real time.\n")
        strays = stray_numbers(tmp_path, allowed | {"files": [page]})
        assert [s.number for s in strays] == ["3.3"], page


def test_indented_code_blocks_and_wrapped_code_spans_are_not_prose(tmp_path):
    from harness.report.numbers import load_allowed, stray_numbers

    allowed = load_allowed(ROOT / "docs" / "numbers.yaml") | {"files": ["p.md"]}
    (tmp_path / "p.md").write_text(
        "1. **Step**:\n\n   ```sh\n   param set FW_THR_TRIM 0.49\n   ```\n\n"
        "See `simulator_mavlink start -h\n<host> 4560+i` and 0.7 here.\n\n"
        "`a blank line\n\nends a span` 0.8\n"
    )
    found = [(s.line, s.number) for s in stray_numbers(tmp_path, allowed)]
    assert found == [(8, "0.7"), (12, "0.8")]


def test_conformance_counts_are_the_verdicts_counted():
    from harness.report.px4_pages import conformance_blocks

    def row(key: str, same: str, same17: str, v17: str) -> dict:
        obs = {"px4-1.16": 1, "px4-1.17": {"a": 2}, "emulator": None, "emulator-1.17": "x|y"}
        verdicts = {"same": same, "same17": same17, "v17": v17}
        return {"key": key, "title": key, **obs, **verdicts, "source": "src"}

    rows = [
        row("a", "yes", "yes", "same"),
        row("b", "yes — fixed in abc", "yes", "differs — PR"),
        row("c", "no — intentional: why", "no — intentional (as emulated v1.16)", "same"),
    ]
    snap = {
        "conformance": {
            "date": "d",
            "k": 5.0,
            "autopilots": {},
            "unexplained": 0,
            "emulator_version": "emu",
            "rows": rows,
        }
    }
    blocks = conformance_blocks(snap)
    assert (
        "* 3 behaviours. Emulator against PX4 v1.16: 2 the same (1 of them after a fix in the "
        "emulator), 1 intentional differences. PX4 v1.17 against v1.16: 2 the same, 1 different"
        in blocks["conformance-run"]
    )
    assert (
        "Emulator as v1.17 against PX4 v1.17: 2 the same, 1 intentional"
        in (blocks["conformance-run"])
    )
    first = blocks["conformance-table"].splitlines()[2]
    assert first == '| a (`a`) | 1 | {"a": 2} | — | yes | x\\|y | yes | same | src |'


def test_the_px4_fidelity_block_follows_its_json(tmp_path):
    """A changed ending in the committed JSON changes the rendered block."""
    from harness.report.px4_pages import page_blocks

    res = tmp_path / "results"
    res.mkdir()
    for name in ("px4_learned_vs_kinematic.json", "px4_learned_vs_jsbsim.json"):
        shutil.copy(ROOT / "docs" / "results" / name, res / name)
    before = page_blocks(res)["px4-fidelity"]
    assert "**40/40 = 1.000 [0.912, 1.000]**" in before
    snap = json.loads((res / "px4_learned_vs_kinematic.json").read_text())
    snap["wire_endings"] = {"goal": 39, "collision": 1}
    (res / "px4_learned_vs_kinematic.json").write_text(json.dumps(snap))
    after = page_blocks(res)["px4-fidelity"]
    assert "**39/40 = 0.975" in after and "| 1 collision | 0 |" in after


def test_the_fault_blocks_follow_their_json_and_bound_the_wrong_counts(tmp_path):
    """One wrongly counted episode more in faults.json changes the table, the totals and the
    Clopper–Pearson bound (k = 0: 1 − 0.05^(1/n))."""
    from harness.report.fault_pages import faults_page_blocks, upper_bound

    assert abs(upper_bound(0, 56) - (1 - 0.05 ** (1 / 56))) < 1e-12
    assert upper_bound(3, 3) == 1.0 and upper_bound(0, 0) == 1.0
    res = tmp_path / "results"
    res.mkdir()
    shutil.copy(ROOT / "docs" / "results" / "faults.json", res / "faults.json")
    before = faults_page_blocks(res)
    assert "**0 wrongly counted**" in before["faults-total"]
    snap = json.loads((res / "faults.json").read_text())
    snap["rows"][0]["wrongly_counted"] = 1
    (res / "faults.json").write_text(json.dumps(snap))
    after = faults_page_blocks(res)
    counted = sum(r["counted"] for r in snap["rows"])
    bound = f"{100 * upper_bound(1, counted):.1f} %"
    assert "**1 wrongly counted**" in after["faults-total"] and bound in after["faults-total"]
    assert after["faults-table"] != before["faults-table"] and "faults-radio" not in after


def test_the_scenario_fly_block_follows_its_json(tmp_path):
    """A changed ending of a committed fly run, or a changed in-process fraction, changes the
    rendered scenarios-fly row."""
    from harness.report.fly_run_pages import fly_run_blocks

    res = tmp_path / "results"
    res.mkdir()
    for name in ("scenarios_fly.json", "scenarios.json"):
        shutil.copy(ROOT / "docs" / "results" / name, res / name)
    before = fly_run_blocks(res)["scenarios-fly"]
    snap = json.loads((res / "scenarios_fly.json").read_text())
    run = snap["runs"][0]
    run["fly"]["endings"] = {"goal": run["fly"]["episodes"]}
    (res / "scenarios_fly.json").write_text(json.dumps(snap))
    after = fly_run_blocks(res)["scenarios-fly"]
    assert after != before and f"| goal {run['fly']['episodes']} |" in after
    (res / "scenarios.json").unlink()
    assert "| — |" in fly_run_blocks(res)["scenarios-fly"]  # no in-process reference: said so


def test_the_benchmark_blocks_follow_their_json(tmp_path):
    """The ULog cost and the live view's lateness table change with their committed JSON."""
    from harness.report.bench_pages import bench_page_blocks

    res = tmp_path / "results"
    res.mkdir()
    for name in ("ulog_cost.json", "live_view_process.json"):
        shutil.copy(ROOT / "docs" / "results" / name, res / name)
    ulog = json.loads((res / "ulog_cost.json").read_text())
    ulog["result"]["log_cost_us_per_step_best"] = 1.5
    (res / "ulog_cost.json").write_text(json.dumps(ulog))
    view = json.loads((res / "live_view_process.json").read_text())
    view["vs_without"]["view"] = {"mean_lateness_minus_without_s": 0.5, "welch_95ci_s": [0.1, 0.9]}
    (res / "live_view_process.json").write_text(json.dumps(view))
    blocks = bench_page_blocks(res)
    assert "**+1.5 µs per step" in blocks["ulog-cost"]
    assert "| +0.500 [+0.100, +0.900] |" in blocks["live-view-cost"]


def test_the_heldout_spread_block_follows_its_json(tmp_path):
    """A PPO learner made perfect in sb3_heldout.json leaves one weak seed fewer in the block."""
    from harness.report.sb3_pages import sb3_page_blocks

    res = tmp_path / "results"
    res.mkdir()
    for name in ("sb3_heldout.json", "heldout.json"):
        shutil.copy(ROOT / "docs" / "results" / name, res / name)
    before = sb3_page_blocks(res)["sb3-heldout-spread"]
    snap = json.loads((res / "sb3_heldout.json").read_text())
    worst = min(snap["sb3"]["ppo tuned"], key=lambda r: r["endings"].count("g"))
    worst["endings"] = "g" * len(worst["endings"])
    (res / "sb3_heldout.json").write_text(json.dumps(snap))
    after = sb3_page_blocks(res)["sb3-heldout-spread"]
    runs = snap["sb3"]["ppo tuned"]
    good = sum(r["endings"][:1200].count("g") >= 0.98 * 1200 for r in runs)
    assert f"{good - 1} of {len(runs)} reach" in before and f"{good} of {len(runs)} reach" in after
    assert f"{worst['seed']}:" not in after.replace(", ", ":")


def test_a_fault_run_with_two_policies_gets_a_policy_column_and_a_bound_per_policy():
    """bench_faults --policies fixed-rule learned: rows through the router, one per policy."""
    from harness.report.fault_pages import fault_blocks, upper_bound

    def row(policy: str, counted: int, wrong: int) -> dict:
        return {"level": "none", "faults": "none", "k": 5.0, "policy": policy, "flown": counted,
                "counted": counted, "aborted": 0, "wrongly_counted": wrong, "abort_reasons": [],
                "run_stopped": None, "lateness_s": {"mean": 0.01, "p95": 0.1},
                "router_cpu_s": 2.5, "wall_s": 120.0, "loadavg": [3.0, 2.0, 1.0]}  # fmt: skip

    snap = {"rows": [row("fixed-rule", 150, 0), row("learned", 160, 1)], "command": "c",
            "loadavg_before": [2.0, 1.0, 1.0], "loadavg_after": [4.0, 1.0, 1.0]}  # fmt: skip
    b = fault_blocks(snap)
    assert b["faults-table"].splitlines()[0].startswith("| faults | K | policy | flown |")
    assert (
        "| none | 5 | learned | 160 | 160 | 0 | **1** | — | 0.010 / 0.100 | 2.50 |"
        in (b["faults-table"])
    )
    assert "policies fixed-rule and learned" in b["faults-summary"]
    assert (
        f"learned 1 of 160, exact one-sided 95 % upper bound {100 * upper_bound(1, 160):.1f} %"
        in (b["faults-total"])
    )
    assert "router process's CPU per cell: 2.50–2.50 s" in b["faults-run"]


def test_the_other_generated_markers_are_blocks_to_the_number_check(tmp_path):
    """bench_cpu, bench_cpu:KEY, bench_learning and evade:ladder blocks are rendered and compared
    by their own commands and tests, so their numbers are not prose; one outside them is."""
    from harness.report.numbers import load_allowed, stray_numbers

    allowed = load_allowed(ROOT / "docs" / "numbers.yaml") | {"files": ["p.md"]}
    (tmp_path / "p.md").write_text(
        "<!-- bench_cpu:begin -->\n0.1\n<!-- bench_cpu:end -->\n"
        "<!-- bench_cpu:profile_px4:begin -->\n0.2\n<!-- bench_cpu:profile_px4:end -->\n"
        "<!-- bench_learning:begin -->\n0.3\n<!-- bench_learning:end -->\n"
        "<!-- evade:ladder -->\n0.4\n<!-- /evade:ladder -->\n"
        "<!-- bench_cpu:begin -->\n0.5\n<!-- bench_learning:end -->\n"
    )
    assert [(s.line, s.number) for s in stray_numbers(tmp_path, allowed)] == [(14, "0.5")]


def test_the_committed_learning_block_is_what_its_json_renders():
    """docs/performance.md's bench_learning block is ``python -m benchmarks.bench_learning
    --write-docs`` of docs/results/bench_learning.json."""
    from benchmarks.bench_learning import BEGIN, END, render

    text = (ROOT / "docs" / "performance.md").read_text()
    block = text.split(BEGIN, 1)[1].split(END, 1)[0]
    snap = json.loads((ROOT / "docs" / "results" / "bench_learning.json").read_text())
    assert block.strip("\n") == render(snap)
    snap["kinematic"]["ratio_per_episode"] = 0.5
    assert block.strip("\n") != render(snap)


def test_the_ladder_run_block_follows_its_json(tmp_path):
    """One more aborted entry in ladder.json changes the abort counts of ladder-run."""
    from harness.report.ladder_pages import ladder_page_blocks

    res = tmp_path / "results"
    res.mkdir()
    shutil.copy(ROOT / "docs" / "results" / "ladder.json", res / "ladder.json")
    before = ladder_page_blocks(res)["ladder-run"]
    rec = json.loads((res / "ladder.json").read_text())
    n = len(rec["rungs"]["px4"]["aborts"])
    assert f"* px4: {n} of 300 aborted — {n} × the trust check's impossible state" in before
    rec["rungs"]["px4"]["aborts"]["3"] = "f entered 300 m from the drawn entry (tolerance 250 m)"
    (res / "ladder.json").write_text(json.dumps(rec))
    after = ladder_page_blocks(res)["ladder-run"]
    assert f"* px4: {n + 1} of 300 aborted" in after
    assert "1 × f entered off the drawn entry" in after


def test_the_performance_blocks_follow_their_json(tmp_path):
    """A changed number in each of docs/performance.md's JSON changes its block: the wire's
    emulator in bench_cpu.json, a best block of emulator_step.json, an after row of the wire
    A/B, the HIL simulator's round, the learning history and the timer split."""
    from harness.report.perf_pages import perf_page_blocks

    res = tmp_path / "results"
    res.mkdir()
    names = ("bench_cpu.json", "emulator_step.json", "wire_ab.json", "wire_ab_round2.json",
             "profile_wire_round2.json", "bench_hil_step.json", "bench_learning.json",
             "hil_step_breakdown.json", "hil_step_phases.json", "wire_ab_round4.json",
             "hil_floor.json")  # fmt: skip
    for name in names:
        shutil.copy(ROOT / "docs" / "results" / name, res / name)
    before = perf_page_blocks(res)

    def edit(name: str, change) -> None:
        snap = json.loads((res / name).read_text())
        change(snap)
        (res / name).write_text(json.dumps(snap))

    edit("bench_cpu.json", lambda s: s["rows"][0]["cpu_ms_per_autopilot_s"].update(emulator=99.0))
    edit("emulator_step.json", lambda s: s[1].update(min_ms=1.0))
    edit("wire_ab.json", lambda s: s["runs"][1]["rows"][0].update(total_ms=999.0))
    edit("wire_ab_round2.json", lambda s: s["rows"][1].update(counted=0))
    edit("bench_hil_step.json", lambda s: s["runs"][1].update(ms_per_simulated_s=1.5))
    edit("bench_learning.json", lambda s: s["before"]["kinematic"].update(ratio_per_episode=2.5))
    edit("bench_learning.json", lambda s: s["timer_split_us_per_decision"]["after"].update(total=9))
    edit("hil_step_breakdown.json", lambda s: s["runs"][0].update(fdm_us_per_step=77.7))
    edit("hil_step_phases.json", lambda s: s["runs"][0]["phases_us_per_step"].update(emit=999.9))
    edit("wire_ab_round4.json", lambda s: s["rows"][0].update(counted=0))
    edit("hil_floor.json", lambda s: next(r for r in s["runs"] if r["tree"] == "floor (threads)")
         .update(ms_per_simulated_s=1.25))  # fmt: skip
    after = perf_page_blocks(res)
    assert re.search(r"emulator \d+\.\d–99\.0,", after["perf-table-reading"])  # the new maximum
    assert "→ 1.0 / " in after["perf-emulator-step"]
    assert "Σ fell in 4 of the 6 pairs" in after["perf-wire-ab"]
    assert "counted 14 of 16 before, 12 of 16 after" in after["perf-wire-ab-round2"]
    assert "this: 1.5 / 101.5 / 115.7 ms" in after["perf-hil-step"]
    assert "The floor here is 1.2–" in after["perf-hil-floor"]  # the floor run's new minimum
    assert "kinematic **2.50** per episode" in after["perf-learning-history"]
    assert "| total | 5.17 | 9.00 |" in after["perf-learning-timer-split"]
    assert "| 0 | 1 | 158 | 77.7 |" in after["perf-hil-breakdown"]
    assert "| `emit` | 80.8–999.9 |" in after["perf-hil-breakdown"]
    assert "counted 18 of 24 before" in after["perf-wire-ab-round4"]
    changed = {k for k in before if before[k] != after[k]}
    assert changed >= {"perf-table-reading", "perf-emulator-step", "perf-wire-ab",
                       "perf-wire-ab-round2", "perf-hil-step", "perf-learning-history",
                       "perf-learning-timer-split", "perf-hil-breakdown",
                       "perf-wire-ab-round4"}  # fmt: skip
