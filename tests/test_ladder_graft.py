"""``evade ladder --graft OTHER.json:RUNG=AS`` (harness/experiments/ladder_graft.py): a rung of
another record of the same plan moved in under another name and paired with this record's rungs;
the PX4 version it flew read from the record or, for a ladder interrupted before its runs were
written, from the run store's episodes; plans or declared tests that differ refused in one line.
On hand-made records and a run store in tmp_path: nothing is flown.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from agent.mdp import ENDING_NAMES
from harness.cli.main import main
from harness.experiments import ladder_record
from harness.experiments.ladder import LadderPlan
from harness.experiments.ladder_graft import graft, parse_graft
from harness.experiments.ladder_record import LadderError
from harness.runs.store import RunStore

MAIN = ["goal", "out", "goal", "goal", "collision", "goal"]  # px4 of the main record, v1.16
OTHER = ["out", "goal", "goal", "goal", None, None]  # px4 of the other record, v1.17


def _record(path: Path, rungs: dict[str, list[str | None]], **plan: Any) -> dict[str, Any]:
    base = {"policy": "learned", "entries": 6, "rungs": tuple(rungs), "seed": 100,
            "margin": 0.03, "k": 20.0}  # fmt: skip
    rec = ladder_record.declare(LadderPlan(**{**base, **plan}), "evade ladder …")
    for name, endings in rungs.items():
        rec["rungs"][name]["endings"] = list(endings)
    ladder_record.save(path, rec)
    return rec


def _px4_run(store: RunStore, version: str, endings: list[str | None]) -> str:
    """A fly run in ``store`` that PX4 ``version`` flew, with the flown ``endings``."""
    run = store.start_run("fly", {}, 100, via="mavlink")
    store.set_autopilot(run, {"kind": "px4_sitl", "version": version, "simulator": "jsbsim"})
    flown = [ENDING_NAMES.index(e) for e in endings if e is not None]
    z = np.zeros(len(flown))
    store.add_episodes(run, phase="fly", policy="learned", seed=100, first=0,
                       ending=np.array(flown), steps=z, ret=z, mean_q=z, sim_time=z)  # fmt: skip
    return run


@pytest.mark.process  # a run store's start_run asks git for the revision
def test_a_v117_record_grafted_beside_v116_is_paired_entry_by_entry(tmp_path: Path):
    main_path, other_path = tmp_path / "main.json", tmp_path / "v117.json"
    with RunStore(tmp_path / "v117.sqlite") as store:
        run = _px4_run(store, "v1.17.0", OTHER)
        # the other ladder was interrupted before its runs were written: none named
        _record(other_path, {"jsbsim": ["goal"] * 6, "px4": OTHER})
        _record(main_path, {"jsbsim": ["goal"] * 6, "px4": MAIN})
        with pytest.raises(LadderError, match="does not record the PX4 version"):
            graft(main_path, other_path, "px4", "px4-v1.17", command="c")
        rec = graft(
            main_path, other_path, "px4", "px4-v1.17", command="evade ladder --graft", store=store
        )
    v17 = rec["rungs"]["px4-v1.17"]
    assert v17["endings"] == OTHER and v17["runs"] == [run]
    assert rec["autopilots"][run]["rung"] == "px4-v1.17"
    assert rec["autopilots"][run]["version"] == "v1.17.0"
    assert "grafted: rung px4 of" in v17["notes"][-1]
    (g,) = rec["grafted"]
    assert (g["rung"], g["as"], g["versions"]) == ("px4", "px4-v1.17", ["v1.17.0"])
    assert g["sha256"] and g["command"] == "evade ladder --graft"
    assert rec["plan"]["rungs"] == ["jsbsim", "px4", "px4-v1.17"]
    # entries 0-3 paired (4, 5 not flown on v1.17): 0 only v1.16 goal, 1 only v1.17
    vs = rec["results"]["px4-v1.17"]["vs_versions"]["px4"]
    assert vs["pairs"] == 4 and vs["as_failures"]["table"] == [2, 1, 1, 0]
    assert json.loads(main_path.read_text())["rungs"]["px4"]["endings"] == MAIN  # untouched


@pytest.mark.process  # a run store's start_run asks git for the revision
def test_the_store_fallback_needs_runs_that_flew_those_very_endings(tmp_path: Path):
    main_path, other_path = tmp_path / "main.json", tmp_path / "v117.json"
    with RunStore(tmp_path / "v117.sqlite") as store:
        _px4_run(store, "v1.17.0", ["goal", "goal", "goal", "goal"])  # entry 0, 1 differ
        _record(other_path, {"px4": OTHER})
        _record(main_path, {"px4": MAIN})
        with pytest.raises(LadderError, match="does not record the PX4 version"):
            graft(main_path, other_path, "px4", "px4-v1.17", command="c", store=store)


@pytest.mark.parametrize(
    ("other", "spec", "says"),
    [
        ({"seed": 101}, "px4=px4-v1.17", "seed = 101"),
        ({"k": 25.0}, "px4=px4-v1.17", "k = 25.0"),
        ({"margin": 0.05}, "px4=px4-v1.17", "declared margin 0.05"),
        ({}, "px4=px4-v1.16", "flew PX4 v1.17.0, not v1.16"),
        ({}, "px4=sih-v1.17", "different rungs"),
        ({}, "wire=wire", "no flown entry on rung wire"),
        ({}, "px4=moon", "expected OTHER.json:RUNG[=AS]"),
    ],
)
def test_what_cannot_be_grafted_is_one_line(
    tmp_path: Path, capsys: Any, other: dict, spec: str, says: str
):
    main_path, other_path = tmp_path / "main.json", tmp_path / "v117.json"
    rec = _record(other_path, {"px4": OTHER, "wire": [None] * 6}, **other)
    rec["rungs"]["px4"]["runs"] = ["r1"]
    rec["autopilots"] = {"r1": {"rung": "px4", "kind": "px4_sitl", "version": "v1.17.0"}}
    ladder_record.save(other_path, rec)
    _record(main_path, {"px4": MAIN})
    argv = ["ladder", "--graft", f"{other_path}:{spec}", "--json", str(main_path),
            "--store", str(tmp_path / "none.sqlite")]  # fmt: skip
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert says in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "none.sqlite").exists()  # no store given: none made


def test_a_rung_flown_already_is_not_overwritten(tmp_path: Path):
    main_path, other_path = tmp_path / "main.json", tmp_path / "v117.json"
    rec = _record(other_path, {"px4": OTHER})
    rec["rungs"]["px4"]["runs"] = ["r1"]
    rec["autopilots"] = {"r1": {"rung": "px4", "kind": "px4_sitl", "version": "v1.17.0"}}
    ladder_record.save(other_path, rec)
    _record(main_path, {"px4": MAIN, "px4-v1.17": ["goal", None, None, None, None, None]})
    with pytest.raises(LadderError, match=r"flown entries on rung px4-v1\.17 already"):
        graft(main_path, other_path, "px4", "px4-v1.17", command="c")
    assert parse_graft("a/b.json:px4") == (Path("a/b.json"), "px4", "px4")


def test_replace_puts_a_rung_flown_again_in_place_and_keeps_the_old_one(tmp_path: Path):
    """--replace: the wire rung flown again in a record of its own takes the place of the old
    one; the old rung is kept whole in ``replaced``, and the new one pairs entry by entry."""
    main_path, other_path = tmp_path / "main.json", tmp_path / "wire.json"
    old = ["goal", "abort", "goal", "abort", "goal", "goal"]
    new = ["goal", "out", "goal", "collision", "goal", "out"]
    _record(main_path, {"jsbsim": MAIN, "wire": old})
    _record(other_path, {"wire": new})
    with pytest.raises(LadderError, match="--replace replaces it"):
        graft(main_path, other_path, "wire", "wire", command="c")
    rec = graft(main_path, other_path, "wire", "wire", command="c2", replace=True)
    assert rec["rungs"]["wire"]["endings"] == new
    assert [r["rung"] for r in rec["replaced"]] == ["wire"]
    assert rec["replaced"][0]["old"]["endings"] == old and rec["replaced"][0]["command"] == "c2"
    saved = json.loads(main_path.read_text())
    assert (
        saved["rungs"]["wire"]["endings"] == new and saved["replaced"][0]["old"]["endings"] == old
    )
    assert any("replaced" in n for n in saved["rungs"]["wire"]["notes"])
