"""benchmarks.bench_learning: the yardstick learns, the table renders between its markers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from benchmarks import bench_learning, yardstick_sarsa
from harness.config import load_config
from harness.inprocess.components import make_learner


def test_yardstick_has_evades_tile_coding_size_and_is_seeded() -> None:
    learner = make_learner(load_config(None))
    assert yardstick_sarsa.tile_layout()[2] == learner.w.shape[0]
    a, b = yardstick_sarsa.run(50, seed=3), yardstick_sarsa.run(50, seed=3)
    assert np.array_equal(a, b)
    assert (a >= 1).all() and (a <= 300).all()


def _result() -> dict:
    k = {"episodes": 10, "repeats": 1, "yardstick_cpu_ms_per_episode": 0.1,
         "evade_cpu_ms_per_episode": 0.2, "yardstick_cpu_us_per_decision": 5.0,
         "evade_cpu_us_per_decision": 9.0, "ratio_per_episode": 0.5, "ratio_per_decision": 0.55,
         "yardstick_decisions_per_episode": 20.0, "evade_decisions_per_episode": 18.0,
         "ratios_per_episode_each_repeat": [0.5]}  # fmt: skip
    j = {"bare_steps_per_cpu_s": 1000, "world_steps_per_cpu_s": 400, "ratio": 0.4,
         "ratios_each_repeat": [0.4], "bare_fcs_steps_per_cpu_s": 800, "ratio_to_bare_fcs": 0.5,
         "reset_cpu_ms_per_vehicle": 10.0}  # fmt: skip
    return {"measured_utc": "x", "cpus": 2, "load_1min_before": 1.0, "load_1min_after": 2.0,
            "kinematic": k, "jsbsim": j}  # fmt: skip


def test_write_docs_replaces_only_between_markers(tmp_path: Path) -> None:
    doc = tmp_path / "p.md"
    doc.write_text(f"head\n{bench_learning.BEGIN}\nold\n{bench_learning.END}\ntail\n")
    bench_learning.write_docs(_result(), doc)
    text = doc.read_text()
    assert text.startswith("head\n") and text.endswith("tail\n") and "old" not in text
    assert "**0.50**" in text and "**0.40**" in text


def test_write_docs_without_json_is_one_line(tmp_path: Path) -> None:
    with pytest.raises(SystemExit, match="no result yet"):
        bench_learning.main(["--write-docs", "--json", str(tmp_path / "none.json")])
    doc = tmp_path / "p.md"
    doc.write_text("no markers\n")
    with pytest.raises(SystemExit, match="markers"):
        bench_learning.write_docs(json.loads(json.dumps(_result())), doc)


def test_committed_table_is_what_the_committed_json_renders() -> None:
    res = json.loads(bench_learning.JSON_PATH.read_text())
    text = bench_learning.DOC_PATH.read_text()
    block = text.split(bench_learning.BEGIN, 1)[1].split(bench_learning.END, 1)[0]
    assert block.strip() == bench_learning.render(res).strip()


def test_jsbsim_split_parts_add_up_to_the_world_loop() -> None:
    pytest.importorskip("jsbsim")
    from benchmarks.jsbsim_split import split

    sp = split(episodes=2)
    assert sp["frames"] == sp["world_frames"] > 0  # the replay flew the world's own frames
    parts = ("fdm", "check", "reset", "rest_python")
    total = sum(sp[f"{p}_us_per_fdm_step"] for p in parts)
    assert total == pytest.approx(sp["world_us_per_fdm_step"], abs=0.01)
    assert sp["fdm_us_per_fdm_step"] > 0.0 and sp["reset_us_per_fdm_step"] > 0.0


def test_render_shows_the_split_when_measured() -> None:
    res = _result()
    res["jsbsim"].update(
        bare_us_per_fdm_step=5.0, ceiling_without_python=0.5, ceiling_without_python_or_resets=0.7,
        split_us_per_fdm_step={"world_us_per_fdm_step": 16.0, "fdm_us_per_fdm_step": 8.0,
                               "check_us_per_fdm_step": 1.0, "reset_us_per_fdm_step": 3.0,
                               "rest_python_us_per_fdm_step": 4.0})  # fmt: skip
    text = bench_learning.render(res)
    assert "| the resets (new `FGFDMExec`, model load, RunIC) | 3.00 | 19 % |" in text
    assert "**0.50**" in text and "bench_learning.render" not in text
    assert "µs per FDM step" not in bench_learning.render(_result())  # older JSON: no split
