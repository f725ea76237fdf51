"""``evade ladder`` (harness/experiments/ladder.py): the same policy on the same entries per rung.

* the in-process rungs and the wire rung on a few entries, interrupted after the first wire
  episode and resumed: the resumed run flies only the entries not flown yet, every rung ends
  with an ending per entry, and entry i of the wire (both of its fly runs) is entry i of the
  in-process evaluation stream;
* the margin is in the record before any episode is flown, and a resume cannot change it;
* a rung without a PX4 build is one line and ``unavailable``; bad flags are one line, exit 2;
* the paired numbers (McNemar, Newcombe, TOST, power) on a hand-made pair of rungs.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from agent.mdp import Ending, sample_entry
from harness.cli.main import main
from harness.config import load_config, with_overrides
from harness.experiments import ladder as ladder_mod
from harness.experiments import ladder_record
from harness.experiments.compare import evaluate
from harness.experiments.ladder import LadderError, LadderPlan, run_ladder
from harness.experiments.ladder_report import markdown, write_doc
from harness.experiments.ladder_stats import paired, paired_tost_power, rung_counts
from harness.inprocess.world import EVALUATE, spawn_streams
from harness.runs.store import RunStore
from tests.emulated_config import emulated_config

ROOT = Path(__file__).resolve().parents[1]
N = 3


def _plan(config: Path | None, **kw: Any) -> LadderPlan:
    base = {"policy": "fixed-rule", "entries": N, "rungs": ("kinematic", "jsbsim"), "seed": 7,
            "margin": 0.03, "config": str(config) if config else None}  # fmt: skip
    return LadderPlan(**{**base, **kw})


def _lines() -> tuple[list[str], Any]:
    said: list[str] = []
    return said, said.append


@pytest.mark.network
@pytest.mark.process
def test_inprocess_and_wire_rungs_interrupted_then_resumed_on_the_same_entries(tmp_path: Path):
    pytest.importorskip("mavsdk.asyncio")
    # a loaded machine can starve a ground station for seconds: this test is about entries,
    # the record and resuming, not link loss
    config = emulated_config(tmp_path / "c.yaml", connect_timeout=30.0, link_timeout=15.0)
    plan = _plan(config, rungs=("kinematic", "jsbsim", "wire"), k=10.0)
    path, said = tmp_path / "ladder.json", []
    asked = [0]

    def stop() -> bool:  # asked before every wire episode: interrupt before the second
        asked[0] += 1
        return asked[0] > 1

    with RunStore(tmp_path / "s.sqlite") as store:
        with pytest.raises(KeyboardInterrupt):
            run_ladder(plan, path, store, say=said.append, stop=stop)
        rec = json.loads(path.read_text())
        wire = rec["rungs"]["wire"]
        assert wire["status"] == "interrupted"
        assert wire["endings"][0] is not None and wire["endings"][1:] == [None] * (N - 1)
        assert rec["rungs"]["kinematic"]["status"] == "done"
        rec = run_ladder(plan, path, store, resume=True, say=said.append)
        runs = [r.run_id for r in store.runs() if r.kind == "fly"]
        flown = {r: sorted(e["episode"] for e in store.episodes(r)) for r in runs}
    assert sorted(flown.values()) == [[0], list(range(1, N))]  # nothing flown twice
    assert any("all 3 entries flown already" in s for s in said)  # in-process not redone
    for name in ("kinematic", "jsbsim", "wire"):
        assert None not in rec["rungs"][name]["endings"]
        assert rec["results"][name]["counts"]["flown"] == N
    assert rec["results"]["wire"]["vs_reference"]["pairs"] == N
    # the in-process rungs are the seed's evaluation, entry by entry
    for name in ("kinematic", "jsbsim"):
        cfg = with_overrides(load_config(config), {"dynamics.model": name, "seed": 7})
        res = evaluate(cfg, 7, "fixed-rule", episodes=N)
        assert rec["rungs"][name]["endings"] == [Ending(int(e)).name.lower() for e in res.ending]
    # episode i of both wire runs started from entry i of the in-process entry stream
    cfg = load_config(config)
    rng = spawn_streams(7, EVALUATE).entry
    expected = [list(sample_entry(rng, cfg.scenario_tuple())) for _ in range(N)]
    got = {}
    for r in runs:
        for row in json.loads((tmp_path / r / "entries.json").read_text()):
            got[row["episode"]] = row["entry"]
    flat = [x for i in range(N) for x in got[i]]
    assert flat == pytest.approx([x for row in expected for x in row])


def test_the_margin_is_in_the_record_before_any_episode(tmp_path: Path, monkeypatch):
    path = tmp_path / "l.json"
    seen: list[dict] = []

    def fake(plan: Any, rung: str, endings: list, on_done: Any, say: Any) -> Any:
        seen.append(json.loads(path.read_text()))  # what is on disk as the first episode starts
        endings[:] = ["goal"] * len(endings)
        on_done()
        return ladder_mod.RungOutcome()

    monkeypatch.setattr(ladder_mod, "fly_inprocess", fake)
    with RunStore(tmp_path / "s.sqlite") as store:
        run_ladder(_plan(None, margin=0.05), path, store, say=lambda s: None)
        first = seen[0]
        assert first["declared"]["margin"] == 0.05 and first["declared"]["alpha"] == 0.05
        assert first["rungs"]["kinematic"]["endings"] == [None] * N
        with pytest.raises(LadderError, match=r"declared δ = 0\.05"):
            run_ladder(_plan(None, margin=0.03), path, store, resume=True)
        with pytest.raises(LadderError, match="exists: --resume"):
            run_ladder(_plan(None, margin=0.05), path, store)
        with pytest.raises(LadderError, match="started with seed = 7"):
            run_ladder(_plan(None, margin=0.05, seed=8), path, store, resume=True)


@pytest.mark.network  # picks the first free PX4 instance pair by binding its ports on 127.0.0.1
def test_a_rung_without_a_px4_build_is_one_line_and_unavailable(tmp_path: Path):
    said, say = _lines()
    plan = _plan(None, rungs=("px4",), px4_dir=str(tmp_path / "no-px4"))
    with RunStore(tmp_path / "s.sqlite") as store:
        rec = run_ladder(plan, tmp_path / "l.json", store, say=say)
    assert rec["rungs"]["px4"]["status"] == "unavailable"
    lines = [s for s in said if "unavailable" in s]
    assert len(lines) == 1 and "\n" not in lines[0]


@pytest.mark.parametrize(
    ("argv", "says"),
    [
        (["--rungs", "kinematic,moon"], "unknown rung moon"),
        (["--rungs", "wire,wire"], "named twice"),
        (["--k", "-1"], "--k must be a number > 0"),
        (["--margin", "2"], "below 1"),
        (["--policy", "learned"], "needs --weights"),
        (["--weights", "nope.npz"], "--weights goes with --policy learned"),
        (["--policy", "nope.py:act"], "--policy nope.py:act"),
        (["--render", "--json", "missing.json"], "no ladder record"),
        (["--doc", "x.md"], "--doc goes with --render"),
    ],
)
def test_bad_flags_are_one_line(tmp_path: Path, capsys: Any, argv: list[str], says: str):
    policy = [] if "--policy" in argv or "--render" in argv else ["--policy", "fixed-rule"]
    code = main(["ladder", *policy, *argv, "--json", str(tmp_path / "l.json")]
                if "--json" not in argv else ["ladder", *argv])  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert code == 2 and says in err and len(err.splitlines()) == 1, err


def test_an_existing_record_needs_resume(tmp_path: Path, capsys: Any):
    path = tmp_path / "l.json"
    path.write_text("{}")
    assert main(["ladder", "--policy", "fixed-rule", "--json", str(path)]) == 2
    assert "--resume" in capsys.readouterr().err
    assert main(["ladder", "--policy", "fixed-rule", "--json", str(path), "--resume"]) == 2
    assert "cannot resume" in capsys.readouterr().err


def test_paired_numbers_both_ways_and_power():
    ref = ["goal"] * 8 + ["collision", "goal"]
    rung = ["goal"] * 7 + ["abort", "goal", "out"]
    c = rung_counts([*rung, None])
    assert (c["goal"], c["out"], c["aborted"], c["flown"]) == (8, 1, 1, 10)
    v = paired([*rung, None], ref, 0.03)
    assert v["pairs"] == 10
    assert v["excluded"]["table"] == [7, 1, 1, 0] and v["excluded"]["pairs"] == 9
    assert v["as_failures"]["table"] == [7, 1, 2, 0]
    assert (
        v["as_failures"]["p_exact"] == pytest.approx(1.0)
        and not v["as_failures"]["tost"]["equivalent"]
    )
    # power: seeded, so the same; more pairs, more power; no discordance at a large n: certain
    assert paired_tost_power(300, 0.95, 0.06, 0.03) == paired_tost_power(300, 0.95, 0.06, 0.03)
    assert paired_tost_power(1000, 0.95, 0.06, 0.03) > paired_tost_power(100, 0.95, 0.06, 0.03)
    assert paired_tost_power(2000, 0.97, 0.0, 0.03) == 1.0


def test_the_committed_ladder_table_is_what_render_prints():
    """docs/ladder.md's block is :func:`markdown` of docs/results/ladder.json (no drift)."""
    rec_path, doc = ROOT / "docs" / "results" / "ladder.json", ROOT / "docs" / "ladder.md"
    if not rec_path.exists():
        pytest.skip("no committed ladder record yet")
    rec = json.loads(rec_path.read_text())
    rec["results"] = ladder_record.results(rec)
    text = doc.read_text()
    assert markdown(rec) in text


def test_write_doc_replaces_only_the_block(tmp_path: Path):
    doc = tmp_path / "d.md"
    doc.write_text("before\n<!-- evade:ladder -->\nold\n<!-- /evade:ladder -->\nafter\n")
    rec = ladder_record.declare(_plan(None), "evade ladder")
    rec["rungs"]["kinematic"]["endings"] = ["goal", "out", "goal"]
    rec["rungs"]["jsbsim"]["endings"] = ["goal", "goal", "goal"]
    rec["results"] = ladder_record.results(rec)
    assert write_doc(doc, rec)
    text = doc.read_text()
    assert text.startswith("before\n") and text.endswith("after\n") and "old" not in text
    assert "| kinematic | excluded | 3 | −0.333" in text


def test_two_ladders_on_disjoint_rungs_of_one_record_keep_each_others_episodes(tmp_path: Path):
    """The wire and a PX4 rung flown at once by two processes into one record: each save
    replaces only its own rungs (under a lock), so neither undoes the other's episodes."""
    path = tmp_path / "l.json"
    say = lambda s: None  # noqa: E731
    a = ladder_mod.open_record(path, _plan(None, rungs=("wire",)), resume=True, command="", say=say)
    b = ladder_mod.open_record(path, _plan(None, rungs=("px4",)), resume=True, command="", say=say)
    a["rungs"]["wire"]["endings"][0] = "goal"
    ladder_mod.save(path, a, own=("wire",))
    b["rungs"]["px4"]["endings"][:2] = ["goal", "out"]
    ladder_mod.save(path, b, own=("px4",))  # b's stale copy of the wire rung is not written
    a["rungs"]["wire"]["endings"][1] = "collision"
    ladder_mod.save(path, a, own=("wire",))
    disk = json.loads(path.read_text())
    assert disk["rungs"]["wire"]["endings"] == ["goal", "collision", None]
    assert disk["rungs"]["px4"]["endings"] == ["goal", "out", None]
    assert disk["plan"]["rungs"] == ["wire", "px4"]
