"""The command line in CI: plain progress lines when stderr is not a terminal, full-width
output, ``fly --json`` and ``fly``'s exit status when episodes were aborted."""

from __future__ import annotations

import io
import json
from typing import Any

import pytest
from rich.console import Console

from agent.episode import EpisodeStats
from agent.mdp import Ending
from harness.cli.main import PlainProgress, main, make_progress

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py


def test_plain_progress_lines_carry_counts_rate_and_eta() -> None:
    buf = io.StringIO()
    console = Console(file=buf, width=60)  # narrower than the line: it must not be cut
    bar = make_progress(console=console)
    assert isinstance(bar, PlainProgress)
    with bar:
        a = bar.add_task("train", total=200)
        bar.add_task("wire", total=0)  # a phase with nothing to do is left out
        b = bar.add_task("fly", total=10, info="goal 3 collision 1 | 24.9× real time")
        bar.advance(a, 50)
        bar.update(b, completed=4)
        bar.line()
        bar.advance(a, 150)
    lines = buf.getvalue().splitlines()
    assert len(lines) == 2 and "\x1b" not in buf.getvalue()
    assert "train 50/200 (25 %), ETA" in lines[0] and "wire" not in lines[0]
    assert "fly 4/10 (40 %), ETA 0:00:00 goal 3 collision 1 | 24.9× real time" in lines[0]
    assert "train 200/200 (100 %) |" in lines[1]


def test_train_in_ci_prints_plain_progress_and_runs_lists_it(
    tmp_path: Any, capsys: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a short store path: the table's width must not depend on where pytest puts tmp_path
    # (an xdist worker's is longer, and squeezed the run-id column)
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("COLUMNS", raising=False)  # a CI log: no width given (xdist gives 80)
    store = "s.sqlite"
    assert main(["train", "--episodes", "300", "--store", store]) == 0
    err = capsys.readouterr().err
    assert "train 300/300 (100 %)" in err and "\x1b[" not in err
    assert main(["runs", "--store", store]) == 0
    table = capsys.readouterr().out
    assert "1 runs in" in table and "train__0__" in table and "last 300 episodes: goal" in table
    assert all(len(line) <= 200 for line in table.splitlines())  # full width, one line a row
    assert main(["runs", "--store", store, "--kind", "fly", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == []
    assert main(["runs", "--store", str(tmp_path / "none.sqlite")]) == 2  # one line, no trace


def test_version_and_help_examples(capsys: Any) -> None:
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.startswith("evade 0.1.0 (Python")
    for command in ("fly", "train", "runs"):
        with pytest.raises(SystemExit):
            main([command, "--help"])
        assert f"examples:\n  .venv/bin/evade {command}" in capsys.readouterr().out


def _fake_fly(endings: list[Ending]) -> Any:
    from groundstation.episode_types import Transition, WireEpisode
    from harness.flight.result import FlyResult

    async def fly(cfg: Any, **kw: Any) -> FlyResult:
        res = FlyResult("fly__0__fake", wall_s=2.0, autopilot_s=50.0)
        for e in endings:
            tr = [Transition(1.0, 1.0, "end", "mission upload failed")]  # type: ignore[arg-type]
            res.episodes.append(WireEpisode(EpisodeStats(e, 10, 1.0), 0.0, tr))
            kw["on_episode"](res)
        return res

    return fly


@pytest.mark.parametrize("tolerate, status", [(0, 1), (1, 0)])
def test_fly_json_and_exit_status_on_aborts(
    tmp_path: Any, capsys: Any, monkeypatch: Any, tolerate: int, status: int
) -> None:
    import harness.flight.fly

    monkeypatch.setattr(
        harness.flight.fly, "fly", _fake_fly([Ending.GOAL, Ending.ABORT, Ending.GOAL])
    )
    argv = ["fly", "--episodes", "3", "--json", "--tolerate", str(tolerate),
            "--store", str(tmp_path / "s.sqlite")]  # fmt: skip
    assert main(argv) == status
    cap = capsys.readouterr()
    s = json.loads(cap.out)  # stdout is the JSON alone
    assert s["run_id"] == "fly__0__fake" and s["episodes"] == 3 and s["counted"] == 2
    assert s["not_counted"][0]["ending"] == "abort" and s["fractions"]["goal"] == 1.0
    assert cap.err.count("fly 2/3 (67 %)") == 1  # a plain line per episode
    assert ("1 of 3 episodes aborted / not counted" in cap.err) == (status == 1)
