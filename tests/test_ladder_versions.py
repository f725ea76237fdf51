"""``evade ladder``'s PX4-version rungs (harness/experiments/ladder_versions.py; docs/ladder.md).

* which PX4 build each PX4 rung asks for: a versioned rung its release line whatever
  ``--px4-dir`` says, ``px4`` as ``fly --start-px4`` (``--px4-dir``, ``EVADE_PX4_VERSION``);
  a missing build is one line and ``unavailable`` — on fake build folders, a fake
  ``px4_sitl_vehicles`` and a fake ``fly``: no PX4 is started and no socket opened;
* the version a run flew is in the record, and a resumed unversioned rung cannot change it;
* the version-against-version numbers on a hand-made record whose rungs flew different numbers of
  entries (a pairing off by one entry gives another table);
* ``--resume`` adding a rung to a record: plan.rungs, the resume recorded, the margin kept.
"""

from __future__ import annotations

import contextlib
import importlib
import json
from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest

import harness.autopilots.locate as locate
from agent.mdp import Ending
from groundstation.link_types import LinkError
from harness.autopilots.locate import Px4Places
from harness.cli.main import main
from harness.experiments import ladder as ladder_mod
from harness.experiments import ladder_record
from harness.experiments.ladder import LadderError, LadderPlan, run_ladder
from harness.experiments.ladder_report import markdown
from harness.experiments.ladder_stats import paired
from harness.experiments.ladder_versions import version_pairs
from harness.flight.result import FlyResult
from harness.runs.store import RunStore

N = 4


def _plan(**kw: Any) -> LadderPlan:
    base = {"policy": "fixed-rule", "entries": N, "rungs": ("px4",), "seed": 7, "margin": 0.03}
    return LadderPlan(**{**base, **kw})


def _build(root: Path, version: str) -> Path:
    """A fake PX4 SITL build folder (``bin/px4`` executable, ``etc/``) named by its version."""
    d = root / f"px4_sitl_v{version}"
    (d / "bin").mkdir(parents=True)
    (d / "etc").mkdir()
    (d / "bin" / "px4").write_text("#!/bin/sh\nexit 1\n")
    (d / "bin" / "px4").chmod(0o755)
    return d


@pytest.fixture
def builds(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> dict[str, Path]:
    """Fake v1.16.0 and v1.17.0 builds; no shared tarball (nothing real is found or unpacked);
    no port probed (instance pair 0)."""
    shared = tmp_path / "shared"
    shared.mkdir()
    monkeypatch.setattr(locate, "SHARED_DIR", shared)
    monkeypatch.setattr(ladder_mod, "free_px4_instances", lambda sih=False: 0)
    return {v: _build(tmp_path / "builds", v) for v in ("1.16.0", "1.17.0")}


@pytest.fixture
def fake_px4(monkeypatch: pytest.MonkeyPatch) -> list[dict[str, Any]]:
    """``px4_sitl_vehicles`` and ``fly`` replaced: each PX4 rung "flies" its entries, every
    episode a goal, the autopilot reporting the version in the build folder's name; the calls
    are listed (build asked, simulator)."""
    asked: list[dict[str, Any]] = []
    provision = importlib.import_module("harness.flight.provision")
    fly_mod = importlib.import_module("harness.flight.fly")

    def vehicles(cfg: Any, *, px4_dir: str | None = None, simulator: str = "jsbsim") -> Any:
        asked.append({"px4_dir": px4_dir, "simulator": simulator, "k": cfg.link.speed_factor})

        @contextlib.contextmanager
        def start(run_dir: Path) -> Iterator[dict[str, Any]]:
            version = Path(px4_dir or "").name.removeprefix("px4_sitl_")
            yield {"kind": "px4_sitl", "version": version, "build": px4_dir}

        return start

    async def fly(cfg: Any, *, episodes: int, first: int, on_episode: Any, autopilots: Any,
                  **_: Any) -> FlyResult:  # fmt: skip
        res = FlyResult(f"run-{len(asked)}")
        with autopilots(Path()) as ap:
            res.autopilot = ap
            for k in range(first, episodes):
                res.indices.append(k)
                stats = SimpleNamespace(ending=Ending.GOAL)
                res.episodes.append(SimpleNamespace(stats=stats, policy_fault=None, transitions=[]))
                on_episode(res)
        return res

    monkeypatch.setattr(provision, "px4_sitl_vehicles", vehicles)
    monkeypatch.setattr(fly_mod, "fly", fly)
    return asked


def test_each_px4_rung_asks_for_its_build(tmp_path, builds, fake_px4):
    v116, v117 = builds["1.16.0"], builds["1.17.0"]
    said: list[str] = []
    # --px4-dir is v1.16, EVADE_PX4_DIR v1.17: px4 takes --px4-dir, px4-v1.17 its line (from
    # EVADE_PX4_DIR), sih-v1.16 ignores --px4-dir and finds no v1.16 build elsewhere
    plan = _plan(rungs=("px4", "px4-v1.17", "sih-v1.16"), px4_dir=str(v116))
    with RunStore(tmp_path / "s.sqlite") as store:
        rec = run_ladder(
            plan, tmp_path / "l.json", store, say=said.append, places=Px4Places(dir=str(v117))
        )
    assert [(a["px4_dir"], a["simulator"], a["k"]) for a in fake_px4] == [
        (str(v116.resolve()), "jsbsim", 5.0),
        (str(v117.resolve()), "jsbsim", 5.0),
    ]
    px4, v17 = rec["rungs"]["px4"], rec["rungs"]["px4-v1.17"]
    assert px4["status"] == v17["status"] == "done"
    assert px4["facts"][0]["px4_build"]["asked"] is None
    assert px4["facts"][0]["px4_build"]["found_by"] == "--px4-dir"
    assert v17["facts"][0]["px4_build"] == {
        "asked": "1.17", "version": "v1.17.0", "root": str(v117.resolve()),
        "found_by": "EVADE_PX4_DIR",
    }  # fmt: skip
    # the version each run flew, as its autopilot reported it
    flew = {a["rung"]: a["version"] for a in rec["autopilots"].values()}
    assert flew == {"px4": "v1.16.0", "px4-v1.17": "v1.17.0"}
    sih = rec["rungs"]["sih-v1.16"]
    assert sih["status"] == "unavailable" and sih["endings"] == [None] * N
    lines = [s for s in said if "unavailable" in s]
    assert len(lines) == 1 and "\n" not in lines[0] and "no PX4 SITL 1.16 build found" in lines[0]
    # the two versions paired on their entries
    assert version_pairs(rec) == [("px4-v1.17", "px4")]
    assert rec["results"]["px4-v1.17"]["vs_versions"]["px4"]["as_failures"]["table"] == [N, 0, 0, 0]


def test_the_unversioned_rung_follows_evade_px4_version(tmp_path, builds, fake_px4):
    v117 = builds["1.17.0"]
    places = Px4Places(dir=str(v117), version="1.17")
    with RunStore(tmp_path / "s.sqlite") as store:
        rec = run_ladder(_plan(), tmp_path / "l.json", store, say=lambda s: None, places=places)
    assert fake_px4[0]["px4_dir"] == str(v117.resolve())
    assert rec["rungs"]["px4"]["facts"][0]["px4_build"]["asked"] == "1.17"


def test_a_resumed_unversioned_rung_keeps_the_version_it_flew(tmp_path, builds, fake_px4):
    path = tmp_path / "l.json"
    v116, v117 = builds["1.16.0"], builds["1.17.0"]
    with RunStore(tmp_path / "s.sqlite") as store:
        run_ladder(_plan(entries=2, px4_dir=str(v116)), path, store, say=lambda s: None)
        with pytest.raises(LadderError, match=r"flown on PX4 v1\.16.*px4-v1\.17"):
            run_ladder(_plan(px4_dir=str(v117)), path, store, resume=True, say=lambda s: None)
        rec = run_ladder(_plan(px4_dir=str(v116)), path, store, resume=True, say=lambda s: None)
    assert rec["rungs"]["px4"]["endings"] == ["goal"] * N
    assert len(fake_px4) == 2  # the refused resume asked for no PX4


def _record(rungs: dict[str, list[str | None]], autopilots: dict[str, Any]) -> dict[str, Any]:
    rec = ladder_record.declare(_plan(rungs=tuple(rungs)), "evade ladder")
    for name, endings in rungs.items():
        rec["rungs"][name]["endings"] = endings
    for run, ap in autopilots.items():
        rec["rungs"][ap["rung"]]["runs"].append(run)
    rec["autopilots"] = autopilots
    rec["results"] = ladder_record.results(rec)
    return rec


def test_version_against_version_on_the_entries_both_flew():
    # px4 (flew v1.16.0) has 10 entries flown; px4-v1.17 a shorter list, 7 flown
    px4 = ["goal", "out", "goal", "goal", "collision", "goal", "abort", "goal", "goal", "out"]
    v17: list[str | None] = ["out", "goal", "goal", "goal", "goal", "goal", "goal", None, None]
    ref: list[str | None] = ["goal"] * 10
    rec = _record(
        {"jsbsim": ref, "px4": px4, "px4-v1.17": v17},
        {"r1": {"rung": "px4", "kind": "px4_sitl", "version": "v1.16.0"},
         "r2": {"rung": "px4-v1.17", "kind": "px4_sitl", "version": "v1.17.0"}},
    )  # fmt: skip
    vs = rec["results"]["px4-v1.17"]["vs_versions"]["px4"]
    assert "vs_versions" not in rec["results"]["px4"]  # one row per pair: newer − older
    # entry i with entry i: 0 only v1.16 goal (c), 1 and 4 only v1.17 (b), 6 v1.16 aborted
    assert vs["pairs"] == 7
    assert vs["as_failures"]["table"] == [3, 3, 1, 0]
    assert vs["excluded"]["table"] == [3, 2, 1, 0]
    assert vs["as_failures"]["diff"] == pytest.approx(2 / 7)
    assert vs["excluded"]["diff"] == pytest.approx(1 / 6)
    assert vs == paired(v17[:7], px4[:7], 0.03)  # the functions of the jsbsim comparison
    shifted = paired(v17[:7], px4[1:8], 0.03)  # one entry off: another table
    assert shifted["as_failures"]["table"] != vs["as_failures"]["table"]
    text = markdown(rec)
    assert "| px4-v1.17 (v1.17.0) − px4 (v1.16.0) | as failures | 7 | +0.286 [" in text
    assert "| px4-v1.17 (v1.17.0) − px4 (v1.16.0) | excluded | 6 | +0.167 [" in text
    assert "| px4-v1.17 | excluded | 7 | " in text  # and the usual difference to jsbsim
    assert "PX4 v1.17 SITL, JSBSim HIL, K = 5" in text


def test_rungs_of_one_version_are_not_paired_and_an_unknown_version_says_so():
    same = _record(
        {"px4": ["goal"], "px4-v1.17": ["goal"], "sih-v1.16": ["out"]},
        {"r1": {"rung": "px4", "kind": "px4_sitl", "version": "v1.17.0"}},
    )
    assert version_pairs(same) == []  # px4 flew v1.17 too; sih is another family
    unknown = _record({"px4": ["goal", "goal"], "px4-v1.17": ["goal", "out"]}, {})
    assert version_pairs(unknown) == [("px4-v1.17", "px4")]
    assert "| px4-v1.17 (v1.17) − px4 (version not recorded) | as failures | 2 |" in (
        markdown(unknown)
    )


def test_resume_adds_a_rung_to_a_record(tmp_path: Path, monkeypatch, capsys):
    path = tmp_path / "l.json"

    def fake_inprocess(plan: Any, rung: str, endings: list, on_done: Any, say: Any) -> Any:
        endings[:] = ["goal"] * len(endings)
        on_done()
        return ladder_mod.RungOutcome()

    added: list[tuple[int, int]] = []

    def fake_wire(plan: Any, rung: str, endings: list, on_done: Any, *a: Any, **kw: Any) -> Any:
        added.append((len(endings), plan.entries))
        endings[:2] = ["goal", "out"]  # stopped after two entries
        on_done()
        return ladder_mod.RungOutcome(status="partial", note="stopped")

    monkeypatch.setattr(ladder_mod, "fly_inprocess", fake_inprocess)
    monkeypatch.setattr(ladder_mod, "fly_wire", fake_wire)
    with RunStore(tmp_path / "s.sqlite") as store:
        run_ladder(
            _plan(rungs=("kinematic", "jsbsim"), margin=0.05, k=20.0), path, store,
            command="evade ladder --first", say=lambda s: None,
        )  # fmt: skip
    # the resume names only what it adds: policy, seed, K, margin come from the record
    store_arg = ["--store", str(tmp_path / "s.sqlite")]
    argv = ["ladder", "--resume", "--json", str(path), "--rungs", "px4-v1.17", "--entries", "6"]
    assert main([*argv, "--plot", str(tmp_path / "l.png"), *store_arg]) == 0
    assert "adding rung px4-v1.17" in capsys.readouterr().err
    rec = json.loads(path.read_text())
    assert added == [(6, 6)]
    assert rec["plan"]["rungs"] == ["kinematic", "jsbsim", "px4-v1.17"]
    assert rec["plan"]["entries"] == 6 and rec["plan"]["k"] == 20.0
    assert rec["declared"]["margin"] == 0.05 and rec["command"] == "evade ladder --first"
    (resumed,) = rec["resumed"]
    assert resumed["rungs"] == ["px4-v1.17"] and resumed["added"] == ["px4-v1.17"]
    assert resumed["entries"] == 6 and resumed["command"].startswith("evade ")
    v17 = rec["rungs"]["px4-v1.17"]
    assert v17["endings"] == ["goal", "out", None, None, None, None]
    assert v17["status"] == "partial"
    assert rec["rungs"]["kinematic"]["endings"] == ["goal"] * N  # the others untouched
    assert rec["results"]["px4-v1.17"]["vs_reference"]["pairs"] == 2
    # a resume still refuses what makes the episodes incomparable, and another margin
    assert main([*argv, "--k", "25", *store_arg]) == 2
    assert "started with k = 20.0" in capsys.readouterr().err
    assert main([*argv, "--margin", "0.03", *store_arg]) == 2
    assert "declared δ = 0.05" in capsys.readouterr().err


def test_a_rung_that_cannot_start_px4_is_unavailable(tmp_path, builds, monkeypatch):
    provision = importlib.import_module("harness.flight.provision")

    def refuse(cfg: Any, **kw: Any) -> Any:
        raise LinkError("--start-px4: enemy link is not PX4 SITL instance 2")

    monkeypatch.setattr(provision, "px4_sitl_vehicles", refuse)
    places = Px4Places(dir=str(builds["1.17.0"]))
    with RunStore(tmp_path / "s.sqlite") as store:
        rec = run_ladder(
            _plan(rungs=("px4-v1.17",)), tmp_path / "l.json", store, say=lambda s: None,
            places=places,
        )  # fmt: skip
    assert rec["rungs"]["px4-v1.17"]["status"] == "unavailable"
    assert rec["rungs"]["px4-v1.17"]["notes"] == [
        "unavailable: --start-px4: enemy link is not PX4 SITL instance 2"
    ]


@pytest.mark.process  # a run store's start_run asks git for the revision
def test_a_resume_reads_the_version_of_runs_the_record_does_not_name(tmp_path, builds, fake_px4):
    """A ladder from before the runs were written as they flew, interrupted: its PX4 rung names
    no run, so the version is read from the run store's run that flew those very endings."""
    import numpy as np

    path = tmp_path / "l.json"
    rec = ladder_record.declare(_plan(), "evade ladder …")
    rec["rungs"]["px4"]["endings"] = ["goal", "out", None, None]
    ladder_record.save(path, rec)
    with RunStore(tmp_path / "s.sqlite") as store:
        run = store.start_run("fly", {}, 7, via="mavlink")
        store.set_autopilot(run, {"kind": "px4_sitl", "version": "v1.16.0", "simulator": "jsbsim"})
        z, goal_out = np.zeros(2), np.array([2, 4])  # agent.mdp.ENDING_NAMES
        store.add_episodes(run, phase="fly", policy="fixed-rule", seed=7, first=0,
                           ending=goal_out, steps=z, ret=z, mean_q=z, sim_time=z)  # fmt: skip
        plan = _plan(px4_dir=str(builds["1.17.0"]))
        with pytest.raises(LadderError, match=r"flown on PX4 v1\.16"):
            run_ladder(plan, path, store, resume=True, say=lambda s: None)
        plan = _plan(px4_dir=str(builds["1.16.0"]))
        rec = run_ladder(plan, path, store, resume=True, say=lambda s: None)
    assert rec["autopilots"][run]["rung"] == "px4"
    assert rec["rungs"]["px4"]["endings"] == ["goal", "out", "goal", "goal"]
    assert "resumed" in rec and len(rec["resumed"]) == 1  # the refused resume left no trace
