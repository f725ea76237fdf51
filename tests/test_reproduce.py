"""``evade reproduce`` end to end on a tiny budget (wire check included) and ``evade report``."""

import json
from pathlib import Path

import pytest

from harness.cli.main import main
from harness.runs.store import RunStore

pytest.importorskip("mavsdk.asyncio")

SEEDS, TRAIN, TEST, WIRE = 2, 300, 40, 2
FIGURES = [
    "fig07_q.png", "fig08_steps.png", "fig09_learning_endings.png", "fig10_test_steps.png",
    "fig11_random_endings.png", "fig12_random_totals.png", "fig13_fixed-rule_endings.png",
    "fig14_fixed-rule_totals.png", "fig15_learned_endings.png", "fig16_learned_totals.png",
    "tracks_random.png", "tracks_fixed-rule.png", "tracks_to-goal.png", "tracks_learned.png",
]  # fmt: skip


def _check_pngs(d):
    import matplotlib.image as mpimg

    pngs = sorted(d.glob("*.png"))
    assert {p.name for p in pngs} >= set(FIGURES)
    for p in pngs:
        assert p.stat().st_size > 1000, p
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 100 and img.shape[1] > 100, p


@pytest.mark.process
def test_reproduce_tiny_end_to_end_then_report(tmp_path, capsys):
    store_path = tmp_path / "evade.sqlite"
    rc = main([
        "reproduce", "--profile", "quick", "--seeds", str(SEEDS), "--workers", "2",
        "--episodes", str(TRAIN), "--eval-episodes", str(TEST), "--wire-episodes", str(WIRE),
        "--speed-factor", "10", "--track-episodes", "20", "--store", str(store_path), "--quiet",
    ])  # fmt: skip
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "learned" in text and "fixed-rule" in text and "report:" in text

    with RunStore(store_path) as store:
        run = next(r for r in store.runs() if r.kind == "reproduce")
        assert run.status == "done" and run.summary["seeds"] == [0, 1]
        train = store.episodes(run.run_id, phase="train")
        assert len(train) == SEEDS * TRAIN and {r["policy"] for r in train} == {"sarsa"}
        test = store.episodes(run.run_id, phase="test")
        assert len(test) == SEEDS * TEST * 4
        assert {r["policy"] for r in test} == {"random", "fixed-rule", "to-goal", "learned"}
        assert {r["via"] for r in train + test} == {"inprocess"}
        wire = run.summary["wire"]
        assert wire["status"] == "done" and wire["speed_factor"] == 10
        late = wire["decision_lateness_s"]  # autopilot s after the decision was due
        assert late["decisions"] > 0 and 0.0 <= min(late["mean"], late["p95"]) <= late["max"]
        rows = store.episodes(wire["run_id"])
        assert len(rows) == WIRE and {r["via"] for r in rows} == {"mavlink"}
        assert {r["policy"] for r in rows} == {"learned"} and store.run(wire["run_id"]).seed == 0

    d = tmp_path / run.run_id
    md = (d / "report.md").read_text()
    for name in FIGURES:
        assert f"]({name})" in md
    assert "## Results" in md and "| learned |" in md and "Through the wire" in md
    assert "Decisions were taken" in md
    html = (d / "report.html").read_text()
    assert html.count("data:image/png;base64,") == len(FIGURES)
    _check_pngs(d)
    assert "px4emu ready" in (d / "wire_emulator.log").read_text()  # the emulators' log is kept
    tracks = json.loads((d / "tracks.json").read_text())
    assert {t["policy"] for t in tracks} == {"random", "fixed-rule", "to-goal", "learned"}
    assert all(t["matches_store"] for t in tracks)  # re-flown episodes are the stored ones
    assert all(len(t["f"]) == len(t["e"]) > 1 for t in tracks)

    # the docs' tables: from the store and from the snapshot the same; --docs rewrites markers
    from harness.report import doc_tables, from_snapshot, load_run, marked_tables, snapshot

    with RunStore(store_path) as store:
        data = load_run(store, run.run_id)
    snap = json.loads(json.dumps(snapshot(data)))
    assert doc_tables(from_snapshot(snap), "tiny") == doc_tables(data, "tiny")
    assert set(doc_tables(data, "tiny")) == {
        f"tiny-{k}"
        for k in ("results", "paired", "wire", "verdicts", "summary", "timing", "aborts")
    }
    assert snap["measured_on"] == "tuning" and set(snap["seeds"]) == {"tuning", "test"}
    (tmp_path / "README.md").write_text(
        "x\n<!-- evade:table tiny-results -->\nstale\n<!-- /evade:table -->\ny\n"
    )
    assert main(["report", run.run_id, "--store", str(store_path), "--docs", "tiny",
                 "--root", str(tmp_path)]) == 0  # fmt: skip
    written = marked_tables((tmp_path / "README.md").read_text())
    assert written == {"tiny-results": doc_tables(data, "tiny")["tiny-results"]}
    assert (tmp_path / "docs" / "results" / "tiny.json").exists()
    assert "Smoke check, not a fidelity test" in md
    assert "A vs B" in md and "McNemar" in md

    # the report again, from the store and artefacts alone
    for p in d.glob("*.png"):
        p.unlink()
    (d / "report.md").unlink()
    assert main(["report", run.run_id, "--store", str(store_path)]) == 0
    assert (d / "report.md").read_text() == md
    _check_pngs(d)


def test_report_of_an_unknown_run_is_a_clear_error(tmp_path, capsys):
    RunStore(tmp_path / "s.sqlite").close()
    assert main(["report", "nope", "--store", str(tmp_path / "s.sqlite")]) == 2
    assert "no run 'nope'" in capsys.readouterr().err


def test_committed_doc_tables_match_what_the_commands_print_for_their_runs():
    """Every generated block (``<!-- evade:table NAME -->``) of README.md and every docs/*.md is
    what its committed JSON renders (``evade report --all-docs``;
    :func:`harness.cli.commands.report.committed_blocks` names the command of each JSON);
    a block that no JSON renders fails too."""
    from pathlib import Path

    from harness.cli.commands.report import check_docs, committed_blocks, doc_files
    from harness.report import marked_tables

    root = Path(__file__).resolve().parent.parent
    assert sum(len(marked_tables(f.read_text())) for f in doc_files(root)) > 15
    assert {"heldout-results", "ablations-verdicts", "period-claims"} <= set(committed_blocks(root))
    assert check_docs(root, write=False) == []


def test_the_drift_check_fails_on_a_changed_number_and_an_unknown_block(tmp_path):
    import shutil

    from harness.cli.commands.report import check_docs
    from harness.cli.main import main

    root = Path(__file__).resolve().parent.parent
    shutil.copytree(root / "docs" / "results", tmp_path / "docs" / "results")
    readme = (root / "README.md").read_text()
    assert readme.count("| learned | 0.984 [0.970, 0.999]") == 1
    (tmp_path / "README.md").write_text(readme.replace("| learned | 0.984", "| learned | 0.985"))
    (tmp_path / "docs" / "x.md").write_text(
        "<!-- evade:table nosuch -->\nx\n<!-- /evade:table -->\n"
    )
    problems = check_docs(tmp_path, write=False)
    assert problems == [
        "README.md: block heldout-results differs from what its JSON renders",
        "docs/x.md: block nosuch: no docs/results JSON renders it",
    ]
    assert main(["report", "--all-docs", "--check", "--root", str(tmp_path)]) == 1
    assert main(["report", "--all-docs", "--root", str(tmp_path)]) == 1  # nosuch stays unknown
    assert (tmp_path / "README.md").read_text() == readme  # rewritten from the JSON


def test_no_result_number_outside_the_generated_blocks():
    """README.md and every page docs/numbers.yaml's ``files`` lists (all of docs/): every number
    outside a generated block, a code span or a code block is a constant or config value that
    docs/numbers.yaml names with its reason; and the check fails on a number slipped in."""
    from harness.report.numbers import load_allowed, stray_numbers

    root = Path(__file__).resolve().parent.parent
    allowed = load_allowed(root / "docs" / "numbers.yaml")
    assert {"README.md", "docs/reproduction.md"} <= set(allowed["files"])
    pages = {f"docs/{p.name}" for p in (root / "docs").glob("*.md")}
    assert pages <= set(allowed["files"])
    assert [str(s) for s in stray_numbers(root, allowed)] == []


def test_the_number_check_fails_on_a_stray_result(tmp_path):
    from harness.report.numbers import load_allowed, stray_numbers

    root = Path(__file__).resolve().parent.parent
    allowed = load_allowed(root / "docs" / "numbers.yaml")
    allowed["files"] = ["page.md"]
    (tmp_path / "page.md").write_text(
        "Learned 0.988 of 1,200 entries (Fig. 15, seed 0, `--seeds 5`).\n"
        "<!-- evade:table x -->\n| 0.5 |\n<!-- /evade:table -->\n```\nrun 3.7 s\n```\n"
    )
    assert [(s.line, s.number) for s in stray_numbers(tmp_path, allowed)] == [(1, "0.988")]


def test_the_headline_is_measured_on_the_held_out_seeds_only():
    """docs/results/heldout.json (README's table) was measured on exactly the test seeds of
    configs/protocol.yaml, and records the split; every other results JSON that records its
    seeds measured tuning seeds only: nothing was chosen on the test seeds."""
    from pathlib import Path

    from harness.config.protocol import load_protocol, seed_role

    split = load_protocol().seeds
    root = Path(__file__).resolve().parent.parent / "docs" / "results"
    heldout = json.loads((root / "heldout.json").read_text())
    assert heldout["seeds"] == split.as_dict()
    assert set(heldout["seeds"]["tuning"]).isdisjoint(heldout["seeds"]["test"])
    assert heldout["measured_on"] == "test"
    assert heldout["summary"]["seeds"] == split.test
    assert sorted(int(s) for s in heldout["test"]["learned"]["seeds"]) == split.test
    assert heldout["summary"]["profile"] == "heldout"
    for path in sorted(root.glob("*.json")):
        if path.name == "heldout.json":
            continue
        snap = json.loads(path.read_text())
        if isinstance(snap, dict) and "measured_on" in snap:
            assert snap["seeds"] == split.as_dict(), path.name
            run_seeds = snap.get("run_seeds") or snap["summary"]["seeds"]
            assert snap["measured_on"] == seed_role(run_seeds) == "tuning", path.name


def test_load_weights_restores_joint_tilings_hash_table(tmp_path):
    """reproduce.load_weights gives the same Q as the learner that wrote the file, also with
    joint tilings (whose index hash table lives in the coder; issue 14's bug)."""
    import numpy as np

    from harness.config import load_config, with_overrides
    from harness.experiments.compare import train
    from harness.experiments.reproduce import load_weights
    from harness.inprocess.components import make_learner, weights_meta

    cfg = with_overrides(load_config(None), {"tiles.joint": [["d_fg", "om_g"]],
                                             "train.episodes": 300})  # fmt: skip
    learner, _ = train(cfg, 0)
    path = learner.save(tmp_path / "w.npz", weights_meta(cfg))
    loaded = load_weights(cfg, str(path))
    fresh = make_learner(cfg)
    x = np.array([15.0, 10.0, 300.0, 20.0, 15.0, 200.0, 30.0, 40.0])
    assert np.array_equal(loaded.encode(x), learner.encode(x))
    assert not np.array_equal(fresh.encode(x), learner.encode(x))  # the table was restored
