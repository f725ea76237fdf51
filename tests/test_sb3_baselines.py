"""evade sb3: the SB3 pipeline end to end on a tiny budget (skipped without the optional extra
``sb3``), and the tables beside Sarsa's paired on the same entries (no SB3 needed)."""

import json

import numpy as np
import pytest

from agent.mdp import ENDING_NAMES
from harness.cli.main import main
from harness.experiments.sb3_tables import _codes, sb3_tables, snapshot
from harness.report.stats import paired_comparison

QUICK = json.loads(open("docs/results/quick.json").read())  # noqa: SIM115


def _fake_run(algo, seed, endings):
    return {"algo": algo, "preset": "tuned", "seed": seed, "timesteps": 1000,
            "endings": endings, "steps": [20] * len(endings)}  # fmt: skip


def test_tables_pair_each_learner_with_sarsa_on_the_same_entries():
    t = QUICK["test"]
    seeds = [0, 1, 2]
    # a "PPO" that ends exactly as to-goal did on each seed's entries, a "DQN" exactly as Sarsa
    ppo = [_fake_run("ppo", s, t["to-goal"]["endings"][t["to-goal"]["seeds"].index(s)])
           for s in seeds]  # fmt: skip
    dqn = [_fake_run("dqn", s, t["learned"]["endings"][t["learned"]["seeds"].index(s)])
           for s in seeds]  # fmt: skip
    tables = sb3_tables(snapshot(ppo + dqn), QUICK)
    res, paired = tables["sb3-results"], tables["sb3-paired"]
    rows = {r.split(" | ")[0].strip("| "): r for r in res.splitlines()[2:]}
    assert set(rows) == {"random", "fixed-rule", "to-goal", "Sarsa (evade train)", "PPO (tuned)",
                         "DQN (tuned)"}  # fmt: skip
    # DQN = Sarsa entry for entry: identical goal cells; PPO vs to-goal: no discordant pair
    assert rows["DQN (tuned)"].split(" | ")[2] == rows["Sarsa (evade train)"].split(" | ")[2]
    prow = {r.split(" | ")[0].strip("| "): r.split(" | ") for r in paired.splitlines()[2:]}
    assert prow["DQN (tuned) vs Sarsa (evade train)"][3] == "0 / 0"
    assert prow["PPO (tuned) vs to-goal"][3] == "0 / 0"
    goal = ENDING_NAMES.index("goal")
    ref = paired_comparison(
        [_codes(r["endings"]) == goal for r in ppo],
        [_codes(r["endings"]) == goal for r in dqn],
        over_seeds=True,
    )
    assert prow["PPO (tuned) vs Sarsa (evade train)"][3] == f"{ref['b']} / {ref['c']}"
    assert ref["c"] > 100  # Sarsa reaches the goal on far more of these entries


def test_a_seed_missing_from_quick_is_a_clear_error(tmp_path, capsys):
    snap = tmp_path / "sb3.json"
    snap.write_text(json.dumps(snapshot([_fake_run("ppo", 99, "g" * 1200)])))
    assert main(["sb3", "table", "--snapshot", str(snap)]) == 2
    assert "seeds [99]" in capsys.readouterr().err


@pytest.mark.process  # starts a child process
def test_run_collect_table_end_to_end(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "sb3"
    args = ["sb3", "run", "--algo", "dqn", "--seed", "0", "--steps", "300", "--episodes", "4",
            "--curve-every", "150", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    res = json.loads((out / "dqn-tuned-seed0.json").read_text())
    assert len(res["endings"]) == 4 and len(res["steps"]) == 4 and res["timesteps"] == 300
    assert [p["timesteps"] for p in res["curve"]] == [150, 300]
    assert (out / "dqn-tuned-seed0.zip").exists()
    assert main(["sb3", "run", "--algo", "dqn", "--seed", "0", "--steps", "300", "--episodes",
                 "4", "--curve-every", "150", "--out", str(tmp_path / "again")]) == 0  # fmt: skip
    again = json.loads((tmp_path / "again" / "dqn-tuned-seed0.json").read_text())
    assert (
        again["endings"] == res["endings"] and again["curve"][0]["goal"] == res["curve"][0]["goal"]
    )
    # a curve point's model, tested again: the run's own curve up to it, the same endings
    assert main(["sb3", "test", str(out / "dqn-tuned-seed0-at300.zip"), "--algo", "dqn",
                 "--seed", "0", "--episodes", "4", "--out", str(tmp_path / "t")]) == 0  # fmt: skip
    tested = json.loads((tmp_path / "t" / "dqn-tuned-seed0.json").read_text())
    assert tested["endings"] == res["endings"] and tested["timesteps"] == 300
    assert [p["timesteps"] for p in tested["curve"]] == [150, 300]
    assert main(["sb3", "test", str(tmp_path / "nope.zip"), "--algo", "dqn", "--seed", "0"]) == 2
    assert main(["sb3", "collect", str(out), "--out", str(tmp_path / "snap.json")]) == 0
    snap = json.loads((tmp_path / "snap.json").read_text())
    assert [r["seed"] for r in snap["sb3"]["dqn tuned"]] == [0]
    assert np.isfinite(res["goal"])


HELDOUT = json.loads(open("docs/results/heldout.json").read())  # noqa: SIM115


def test_heldout_seeds_pair_with_heldout_json_and_get_the_seed_level_verdict():
    t = HELDOUT["test"]
    seeds = t["learned"]["seeds"]  # the protocol's test seeds 100-109

    def like(policy):
        return [_fake_run("ppo", s, t[policy]["endings"][t[policy]["seeds"].index(s)])
                for s in seeds]  # fmt: skip

    snap = snapshot(like("learned"))
    assert snap["sarsa_snapshot"] == "heldout.json"
    assert snapshot([_fake_run("ppo", 0, "g")])["sarsa_snapshot"] == "quick.json"
    same = sb3_tables(snap, HELDOUT)
    assert set(same) == {"sb3-heldout-results", "sb3-heldout-paired", "sb3-heldout-verdicts"}
    row = same["sb3-heldout-verdicts"].splitlines()[2].split(" | ")
    assert row[1] == "10" and row[-1].strip(" |") == "within ±0.03"  # PPO = Sarsa entry for entry
    worse = sb3_tables(snapshot(like("to-goal")), HELDOUT)["sb3-heldout-verdicts"]
    assert worse.splitlines()[2].split(" | ")[-1].strip(" |") == "below Sarsa"
    # a learner equal to Sarsa on nine seeds and 0.2 below on one: neither below nor within
    runs = like("learned")
    e = runs[0]["endings"]
    k = round(0.2 * len(e))
    runs[0] = {**runs[0], "endings": "c" * k + e[k:]}
    mixed = sb3_tables(snapshot(runs), HELDOUT)["sb3-heldout-verdicts"]
    assert mixed.splitlines()[2].split(" | ")[-1].strip(" |") == "unresolved"
