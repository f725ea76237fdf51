"""``evade reproduce`` end to end on a tiny budget (wire check included) and ``evade report``."""

import json

import pytest

from harness.cli import main
from harness.store import RunStore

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
