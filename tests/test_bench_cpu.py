"""benchmarks/bench_cpu.py: processes named by role, CPU between two marks, the table and its
blocks in README.md and docs/performance.md."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.bench_cpu import complete
from benchmarks.bench_cpu_docs import BEGIN, END, DocsError, render, table, write_docs
from benchmarks.proc_cpu import EMULATOR, GROUND_STATION, EpisodeWindow, role

ROOT = Path(__file__).resolve().parent.parent
ROW = {
    "path": "px4-jsbsim", "k_asked": 10.0, "episodes": 3, "counted": 3, "k_achieved": 2.3,
    "cpu_ms_per_autopilot_s": {"PX4 f": 95.0, "PX4 e": 96.5, "HIL simulator": 142.0,
                               "ground station": 36.3, "link router": 20.6},
    "total_ms": 390.4, "px4_share": 0.49, "evade_over_px4": 1.04, "limit_k": 5.1,
    "px4_only_limit_k": 10.5, "achieved_over_limit": 0.45, "load": [3.5, 7.3],
}  # fmt: skip


def test_roles_from_the_command_lines_evade_starts():
    py = sys.executable
    assert role([py, "-m", "sim_bridge", "--config", "/tmp/e.json"]) == EMULATOR
    assert role([py, "-m", "sim_bridge", "--px4", "--instances", "2"]) == "HIL simulator"
    assert role([py, "-m", "groundstation.link_router"]) == "link router"
    assert role(["/c/px4_sitl/bin/px4", "-d", "-i", "3", "-w", "/w", "/c/etc"]) == "PX4 3"
    assert role(["/bin/sh", "etc/init.d-posix/rcS"]) is None  # counts for its PX4
    assert role([]) is None


@pytest.mark.process
def test_a_childs_cpu_between_two_marks_is_its_own():
    """A child named as an emulator burns 0.2 s of its own CPU between the two marks: the
    window gives it at least that (in /proc's clock ticks), per autopilot s of the marks."""
    code = (
        "import sys, time\n"
        "sys.stdin.readline()\n"
        "t0 = time.process_time()\n"  # its start-up CPU came before the window's first mark
        "while time.process_time() - t0 < 0.2: pass\n"
        "print('done', flush=True)\n"
        "sys.stdin.readline()\n"
    )
    child = subprocess.Popen(
        [sys.executable, "-c", code, "sim_bridge"],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert child.stdin is not None and child.stdout is not None
        w = EpisodeWindow()

        class Result:
            autopilot_s = 10.0

        w.on_episode(Result())
        assert w.procs is not None
        name = w.procs.names[child.pid]  # "emulator", or "emulator N" beside another test's
        assert name.startswith(EMULATOR)
        child.stdin.write("go\n")
        child.stdin.flush()
        assert child.stdout.readline().strip() == "done"  # bounded: it ends its loop
        Result.autopilot_s = 12.0
        w.on_episode(Result())
        per_ap = w.per_autopilot_s()
        assert per_ap is not None and w.autopilot_s() == 2.0
        assert per_ap[name] * 2.0 >= 0.19  # 0.2 CPU s, one tick of rounding
        assert GROUND_STATION in per_ap
    finally:
        child.kill()
        child.wait(10)


def test_the_busiest_python_process_caps_k_on_one_core():
    row = complete(ROW)
    assert row["busiest_python"] == "HIL simulator"  # PX4 is not Python: not a candidate
    assert row["busiest_python_limit_k"] == pytest.approx(1e3 / 142.0, abs=0.05)


def test_the_table_has_every_number_in_code_and_the_page_check_passes(tmp_path):
    """README is held to docs/numbers.yaml: the rendered block leaves no stray number."""
    from harness.report.numbers import load_allowed, stray_numbers

    rows = [complete(ROW), {"path": "px4-sih", "k_asked": 10.0, "episodes": 2,
                            "error": "LinkError: PX4 SITL did not start (1 attempt)",
                            "load": [7.3, 8.4]}]  # fmt: skip
    md = table(rows)
    assert "`142.0`" in md and "`0.49`" not in md and "`49 %`" in md
    assert md.count("\n") == 3 and "no run: `LinkError" in md
    data = {"command": "python -m benchmarks.bench_cpu", "date": "2026-12-24", "cores": 2,
            "rows": rows}  # fmt: skip
    page = tmp_path / "README.md"
    page.write_text(f"# x\n\n{BEGIN}\nold\n{END}\n\nafter\n")
    write_docs(data, {page: "## Speed\n\n"})
    text = page.read_text()
    assert "old" not in text and text.endswith("after\n") and "## Speed" in text
    allowed = load_allowed(ROOT / "docs" / "numbers.yaml")
    allowed["files"] = ["README.md"]
    assert [str(s) for s in stray_numbers(tmp_path, allowed)] == []


def test_a_page_without_the_markers_is_one_line_and_nothing_is_written(tmp_path):
    good, bad = tmp_path / "a.md", tmp_path / "b.md"
    good.write_text(f"{BEGIN}\n{END}\n")
    bad.write_text("no markers\n")
    data = {"command": "c", "date": "2026-12-24", "cores": 2, "rows": [ROW]}
    with pytest.raises(DocsError, match="has no"):
        write_docs(data, {good: "", bad: ""})
    assert good.read_text() == f"{BEGIN}\n{END}\n"
    with pytest.raises(DocsError):
        render("x", data, "x.md")


def test_the_committed_results_render_the_committed_pages():
    """README.md's and docs/performance.md's blocks are what the committed JSON renders."""
    from benchmarks.bench_cpu_docs import PAGES

    data = json.loads((ROOT / "docs" / "results" / "bench_cpu.json").read_text())
    data["rows"] = [complete(r) for r in data["rows"]]
    for page, heading in PAGES.items():
        text = page.read_text(encoding="utf-8")
        assert render(text, data, str(page), heading) == text, page


def test_a_path_run_again_replaces_only_its_rows():
    from benchmarks.bench_cpu import merge

    old = {"rows": [dict(ROW, path="wire", k_asked=25.0), dict(ROW, k_asked=5.0),
                    {"path": "px4-sih", "k_asked": 5.0, "error": "timeout", "load": [1, 2]}],
           "profile": {"runs": []}}  # fmt: skip
    sih = [dict(ROW, path="px4-sih", k_asked=2.0), dict(ROW, path="px4-sih", k_asked=5.0)]
    new = {"command": "x", "date": "2026-12-24", "cores": 2, "rows": sih}
    out = merge(old, new, ("px4-sih",))
    assert [(r["path"], r["k_asked"]) for r in out["rows"]] == [
        ("wire", 25.0), ("px4-jsbsim", 5.0), ("px4-sih", 2.0), ("px4-sih", 5.0)]  # fmt: skip
    assert "timeout" not in out["table"] and out["table"].count("\n") == 5


def test_a_profile_renders_only_into_its_own_markers(tmp_path):
    from benchmarks.profile_wire import parse_raw

    raw = tmp_path / "raw.txt"
    raw.write_text(
        'process 1:"python -m sim_bridge";thread (1);main (sim_bridge/__main__.py:1);'
        "EmulatedVehicle._step (sim_bridge/px4emu/vehicle_node.py:368) 3\n"
        'process 1:"python -m sim_bridge";thread (1);main (sim_bridge/__main__.py:1);'
        "EpollSelector.select (selectors.py:451) 1\n"
    )
    self_s, incl, total = parse_raw(raw)
    assert total == 4 and self_s.most_common(1)[0] == (
        "EmulatedVehicle._step (sim_bridge/px4emu/vehicle_node.py:368)", 3)  # fmt: skip
    assert incl["main (sim_bridge/__main__.py:1)"] == 4 and "EpollSelector" not in str(incl)
    run = {"k": 10.0, "episodes": 3, "sampled_wall_s": 60.0, "rate_hz": 50, "load": [1, 2],
           "k_achieved_run": 2.0, "processes": {"HIL simulator": {
               "cpu_s": 9.0, "ms_per_autopilot_s": 75.0, "threads_cpu_s": {"main": 9.0},
               "self": [[f, c / total] for f, c in self_s.most_common()],
               "inclusive": [[f, c / total] for f, c in incl.most_common()]}}}  # fmt: skip
    data = {"command": "c", "date": "2026-12-24", "cores": 2, "rows": [ROW],
            "profile_px4": {"command": "p --px4", "date": "2026-12-24", "runs": [run]}}  # fmt: skip
    page = tmp_path / "p.md"
    page.write_text(
        f"{BEGIN}\n{END}\n<!-- bench_cpu:profile:begin -->\nwire\n<!-- bench_cpu:profile:end -->\n"
        "<!-- bench_cpu:profile_px4:begin -->\n<!-- bench_cpu:profile_px4:end -->\n"
    )
    write_docs(data, {page: ""})
    text = page.read_text()
    assert "\nwire\n" in text  # no wire profile in the data: its block is left as it was
    assert "| HIL simulator | `9.00` (main `9.00`) | `75.0` | `75 %` `EmulatedVehicle._step" in text
