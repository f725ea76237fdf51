"""A generated block of docs/rl_libraries.md beside the ``sb3-heldout-*`` tables (which
:func:`harness.experiments.sb3_tables.sb3_tables` renders), rendered by ``evade report
--all-docs`` through :func:`harness.report.px4_pages.page_blocks`; ``tests/test_reproduce.py``
compares:

* ``docs/results/sb3_heldout.json`` (``evade sb3 collect``: one PPO learner per held-out test
  seed) with the Sarsa learners of the snapshot it names (``sarsa_snapshot``, heldout.json) →
  ``sb3-heldout-spread``: how PPO's per-seed goal fractions spread against Sarsa's on the same
  entries (the first n of each seed, n the shortest test), and the runs' wall times.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

GOOD = 0.98
"""A learner at or above this goal fraction counts as "about as Sarsa's" in the sentence."""


def _goal(letters: str) -> float:
    return letters.count("g") / len(letters) if letters else 0.0


def heldout_spread_block(snap: dict[str, Any], sarsa: dict[str, Any]) -> str:
    """PPO's per-seed goal fractions (the learners at or above :data:`GOOD`, the seeds below
    with their fractions), the lowest of Sarsa's on the same entries, and the runs' training
    and testing wall time per seed (min) and in all."""
    runs = sorted(snap["sb3"]["ppo tuned"], key=lambda r: r["seed"])
    learned = sarsa["test"]["learned"]
    by_seed = dict(zip(learned["seeds"], learned["endings"], strict=True))
    n = min(
        min(len(r["endings"]) for r in runs),
        min(len(by_seed[r["seed"]]) for r in runs),
    )
    ppo = {r["seed"]: _goal(r["endings"][:n]) for r in runs}
    sar = {r["seed"]: _goal(by_seed[r["seed"]][:n]) for r in runs}
    good = [g for g in ppo.values() if g >= GOOD]
    weak = [(s, g) for s, g in ppo.items() if g < GOOD]
    train = [r["train_wall_s"] / 60 for r in runs]
    test = [r["eval_wall_s"] / 60 for r in runs]
    text = (
        f"PPO's learners, on the first {n:,} entries of each seed: {len(good)} of {len(runs)} "
        f"reach the goal on {min(good):.3f}–{max(good):.3f} of their entries"
        if good
        else f"PPO's learners, on the first {n:,} entries of each seed: none at {GOOD}"
    )
    if weak:
        seeds = ", ".join(str(s) for s, _ in weak)
        goals = ", ".join(f"{g:.3f}" for _, g in weak)
        text += f"; {len(weak)} below {GOOD} (seeds {seeds}: {goals})"
    text += (
        f". Sarsa's {len(sar)} learners on the same entries: {min(sar.values()):.3f} to "
        f"{max(sar.values()):.3f}. A PPO seed took {min(train):.0f}–{max(train):.0f} min of "
        f"training and {min(test):.0f}–{max(test):.0f} min of testing (the JSON's "
        f"`train_wall_s`, `eval_wall_s`; two processes side by side), "
        f"{(sum(train) + sum(test)) / 60:.1f} process-hours in all."
    )
    return text


def sb3_page_blocks(results: Path) -> dict[str, str]:
    """The block above, when ``results`` (``docs/results``) has its two JSONs."""
    path = results / "sb3_heldout.json"
    if not path.exists():
        return {}
    snap = json.loads(path.read_text())
    sarsa = results / snap.get("sarsa_snapshot", "heldout.json")
    if "ppo tuned" not in snap.get("sb3", {}) or not sarsa.exists():
        return {}
    return {"sb3-heldout-spread": heldout_spread_block(snap, json.loads(sarsa.read_text()))}
