"""The one command registry (``harness.cli.commands.COMMANDS``), the pass-through of ``evade sim``,
``evade doctor --config`` (ports read without binding, a vehicle's HEARTBEAT), the commands that
replaced scripts/ (``evade ablate``, ``evade fidelity``), ``--port-base``, and the report's HTML
and figure fixes."""

from __future__ import annotations

import argparse
import json
import socket
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from common.ports import free_port_base
from harness.cli import commands
from harness.cli.main import build_parser, main

pytestmark = [pytest.mark.network, pytest.mark.process]  # tiers: tests/conftest.py

ROOT = Path(__file__).resolve().parent.parent


def _subcommands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def test_every_command_comes_from_the_one_table() -> None:
    subs = _subcommands(build_parser())
    names = {m.__name__.rsplit(".", 1)[1].replace("_", "-") for m in commands.modules()}
    assert set(subs) == names  # one module a command, nothing registered elsewhere
    assert list(subs)[:3] == ["train", "evaluate", "compare"]  # the table's order is --help's
    for name, p in subs.items():
        assert callable(p.get_default("func")), name
    assert {n for n, p in subs.items() if p.get_default("sigterm")} == {"train", "fly", "ladder"}
    assert not list((ROOT / "harness").glob("cmd_*.py"))  # no second way of registering


def test_help_of_the_new_commands_ends_with_examples(capsys: Any) -> None:
    for command in ("fidelity", "ablate", "doctor", "reproduce", "report", "sweep"):
        with pytest.raises(SystemExit) as done:
            main([command, "--help"])
        assert done.value.code == 0
        text = capsys.readouterr().out
        assert "\nexamples:\n" in text and f".venv/bin/evade {command} " in text


def test_sim_arguments_pass_through_untouched(monkeypatch: Any) -> None:
    import sim_bridge.__main__ as sim

    seen: list[list[str]] = []
    monkeypatch.setattr(sim, "main", lambda argv: seen.append(argv) or 7)
    argv = ["--vehicles", "2", "--help", "--origin", "-33.9,151.2,10", "x"]
    assert main(["sim", *argv]) == 7 and seen == [argv]


def test_unknown_arguments_and_misplaced_port_base_are_one_line(capsys: Any) -> None:
    with pytest.raises(SystemExit) as done:
        main(["train", "--bogus"])
    assert done.value.code == 2 and "unrecognized arguments: --bogus" in capsys.readouterr().err
    assert main(["fly", "--port-base", "30000", "--episodes", "1"]) == 2
    assert "--port-base goes with --start-sim" in capsys.readouterr().err
    with pytest.raises(SystemExit) as done:
        main(["reproduce", "--port-base", "80"])
    assert done.value.code == 2


# -- doctor ------------------------------------------------------------------------------------


def _heartbeat(sysid: int, v1: bool = False) -> bytes:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=1)
    if v1:
        mav.WIRE_PROTOCOL_VERSION = "1.0"
    msg = mavlink.MAVLink_heartbeat_message(1, 12, 0, 0, 4, 3)
    return msg.pack(mav, force_mavlink1=v1)


def test_heartbeat_is_recognised_in_mavlink_1_and_2() -> None:
    from harness.cli.commands.doctor import heartbeat_sysid

    assert heartbeat_sysid(_heartbeat(7)) == 7
    assert heartbeat_sysid(_heartbeat(9, v1=True)) == 9
    assert heartbeat_sysid(b"\x00\x01garbage") is None


def _config(tmp_path: Path, pf: int, pe: int) -> str:
    path = tmp_path / "c.yaml"
    path.write_text(f'link:\n  f: {{url: "udpin://127.0.0.1:{pf}", sysid: 1}}\n'
                    f'  e: {{url: "udpin://127.0.0.1:{pe}", sysid: 2}}\n')  # fmt: skip
    return str(path)


def test_doctor_config_reports_a_held_port_without_binding_and_hears_a_vehicle(
    tmp_path: Path,
) -> None:
    from harness.cli.commands.doctor import bound_ports, config_rows
    from harness.config import load_config

    base = free_port_base()
    held = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    held.bind(("127.0.0.1", base))  # a ground station / vehicle on f's port
    stop = threading.Event()
    frame = _heartbeat(2)

    def vehicle_e() -> None:  # e sends heartbeats to its ground-station port, 20 Hz, bounded
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(200):
                if stop.wait(0.05):
                    return
                s.sendto(frame, ("127.0.0.1", base + 1))

    t = threading.Thread(target=vehicle_e, daemon=True)
    t.start()
    try:
        assert base in (bound_ports("udp") or {base})
        rows = config_rows(load_config(_config(tmp_path, base, base + 1)), listen_s=3.0)
    finally:
        stop.set()
        t.join(5)
        held.close()
    (vf, _, state_f, ok_f), (ve, _, state_e, ok_e) = rows
    assert (vf, ve) == ("f", "e")
    assert "in use" in state_f and not ok_f
    assert state_e == "vehicle sending, sysid 2" and ok_e


def test_doctor_config_flags_a_wrong_sysid(tmp_path: Path) -> None:
    from harness.cli.commands.doctor import config_rows
    from harness.config import load_config

    base = free_port_base()
    stop = threading.Event()

    def vehicle() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(200):
                if stop.wait(0.05):
                    return
                s.sendto(_heartbeat(5), ("127.0.0.1", base))

    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    try:
        cfg = load_config(_config(tmp_path, base, base + 1))
        row = config_rows(cfg, listen_s=3.0)[0]
    finally:
        stop.set()
        t.join(5)
    assert row[2] == "vehicle sending, sysid 5 (config: 1)" and row[3] is False


# -- ablate, fidelity ----------------------------------------------------------------------------


def test_ablate_period_renders_the_committed_tables_without_running(capsys: Any) -> None:
    from harness.report import marked_tables

    assert main(["ablate", "--period", "--from", str(ROOT / "docs/results/period.json")]) == 0
    printed = marked_tables(capsys.readouterr().out)
    committed = marked_tables((ROOT / "docs/reproduction.md").read_text())
    assert printed and all(committed[k] == v for k, v in printed.items())


def test_ablate_bad_group_is_one_line(capsys: Any) -> None:
    assert main(["ablate", "--only", "nosuch", "--seeds", "1"]) == 2
    assert "no such group" in capsys.readouterr().err


def test_ablate_runs_one_group_on_a_tiny_budget(tmp_path: Path, capsys: Any) -> None:
    out = tmp_path / "a.json"
    argv = ["ablate", "--only", "q_init", "--seeds", "1", "--workers", "1", "--episodes", "200",
            "--eval-episodes", "20", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    table = capsys.readouterr().out
    assert "| sarsa.q_init = 0 |" in table
    res = json.loads(out.read_text())
    ((label, per),) = res["arms"].items()
    assert res["groups"] == {label: "q_init"} and res["run_seeds"] == [0]
    assert res["measured_on"] == "tuning" and set(res["seeds"]) == {"tuning", "test"}
    assert label == "sarsa.q_init = 0" and per[0]["seed"] == 0
    assert per[0]["learned"]["episodes"] == 20 and per[0]["fixed-rule"]["episodes"] == 20


def test_fidelity_run_options_and_missing_runs_are_one_line(tmp_path: Path, capsys: Any) -> None:
    from harness.runs.store import RunStore

    store = str(tmp_path / "s.sqlite")
    RunStore(store).close()
    assert main(["fidelity", "--run", "latest", "--store", store]) == 2
    assert "no fly run" in capsys.readouterr().err
    assert main(["fidelity", "--run", "x", "--episodes", "3", "--store", store]) == 2
    assert "--episodes do not apply" in capsys.readouterr().err
    assert main(["fidelity", "--weights", "w.npz", "--store", store]) == 2


def test_fidelity_end_to_end_then_paired_with_its_fly_run(tmp_path: Path, capsys: Any) -> None:
    pytest.importorskip("mavsdk.asyncio")
    store = str(tmp_path / "s.sqlite")
    base = free_port_base()
    argv = ["fidelity", "--train-episodes", "300", "--inprocess-episodes", "40", "--episodes",
            "2", "--speed-factor", "10", "--port-base", str(base), "--store", store, "--quiet",
            "--out", str(tmp_path / "f.json")]  # fmt: skip
    assert main(argv) == 0, capsys.readouterr().err
    res = json.loads(capsys.readouterr().out)
    assert res == json.loads((tmp_path / "f.json").read_text())
    assert res["wire"]["port_base"] == base and res["wire"]["status"] == "done"
    assert res["mavlink"]["episodes"] + res["mavlink"]["aborted"] == 2
    assert res["inprocess"]["episodes"] == 40 and res["tost"]["excluded"]["test"][1] <= 2
    fly_run = res["wire"]["run_id"]
    assert main(["fidelity", "--run", fly_run, "--weights", res["weights"], "--store", store]) == 0
    paired = json.loads(capsys.readouterr().out)
    assert paired["run"] == fly_run and paired["entries"] == 2 and paired["policy"] == "learned"
    assert paired["as_failures"]["pairs"] == 2


# -- report ------------------------------------------------------------------------------------


def test_report_html_renders_inline_code() -> None:
    from harness.report.document import Block
    from harness.report.html_page import inline, to_html
    from harness.report.markdown import to_markdown

    assert inline("run `evade report <run>` & see") == (
        "run <code>evade report &lt;run&gt;</code> &amp; see"
    )
    blocks = [Block("p", "Command: `evade reproduce`."), Block("table", header=["a `b`"],
                                                               rows=[["`c`"]])]  # fmt: skip
    page = to_html(blocks, Path("."))
    assert "`" not in page and page.count("<code>") == 3
    assert "Command: `evade reproduce`." in to_markdown(blocks)  # Markdown keeps its backticks


def test_cumulative_figure_shows_the_band_at_its_own_scale(tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    from harness.report import Curves
    from harness.report.plots import fig_cumulative

    rng = np.random.default_rng(0)
    names = np.array(["goal", "collision"], dtype=object)
    one = Curves([0], names[rng.integers(0, 2, (1, 300))], np.ones((1, 300)), np.ones((1, 300)))
    five = Curves(list(range(5)), names[rng.integers(0, 2, (5, 300))], np.ones((5, 300)),
                  np.ones((5, 300)))  # fmt: skip
    fig_cumulative(one, "one", tmp_path / "one.png")
    fig_cumulative(five, "five", tmp_path / "five.png")
    h1 = mpimg.imread(tmp_path / "one.png").shape[0]
    h5 = mpimg.imread(tmp_path / "five.png").shape[0]
    assert h5 > h1 * 1.2  # the band panel is added for several seeds only
