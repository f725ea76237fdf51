"""Behaviour fingerprints of evade, through its command line only, so a refactor can be checked
bit for bit: 3,000 learning episodes (weights and every episode row), a ``World`` batch (the
evaluation of all four policies) and one wire run's endings (``fly --start-sim``).

    .venv/bin/python scripts/behaviour_hashes.py --json runs/hashes-before.json

Each hash is SHA-256 over a canonical text of the numbers (floats as ``repr``), first 16 hex.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sqlite3
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

EVADE = str(Path(sys.executable).with_name("evade"))


def _digest(text: str) -> str:
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def _run(*args: str) -> str:
    done = subprocess.run([EVADE, *args], capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"evade {' '.join(args)} failed: {done.stderr.strip()[-400:]}")
    return done.stdout


def _episode_rows(store: Path, run_kind: str) -> list[tuple]:
    with sqlite3.connect(store) as db:
        return db.execute(
            "SELECT e.phase, e.policy, e.seed, e.episode, e.ending, e.steps, e.ret, e.mean_q,"
            " e.sim_time FROM episodes e JOIN runs r USING (run_id) WHERE r.kind = ?"
            " ORDER BY e.phase, e.policy, e.seed, e.episode",
            (run_kind,),
        ).fetchall()


def learning(tmp: Path) -> dict[str, str]:
    """3,000 Sarsa episodes, seed 0, kinematic: the weights and every stored episode row."""
    store, weights = tmp / "l.sqlite", tmp / "w.npz"
    _run("train", "--episodes", "3000", "--seed", "0", "--store", str(store), "--out", str(weights))
    with np.load(weights) as z:
        arrays = "|".join(
            f"{k}:{z[k].dtype}:{z[k].shape}:{z[k].tobytes().hex()}" for k in sorted(z)
        )
    rows = _episode_rows(store, "train")
    return {"weights": _digest(arrays), "train_episodes": _digest(repr(rows)), "n": str(len(rows))}


def world_batch(tmp: Path) -> dict[str, str]:
    """The four policies over 500 evaluation entries, seed 3 (the in-process ``World`` batch)."""
    weights = tmp / "w.npz"
    text = _run("evaluate", "--weights", str(weights), "--episodes", "500", "--seed", "3", "--json")
    return {"evaluate": _digest(json.dumps(json.loads(text), sort_keys=True))}


def wire(tmp: Path, port_base: int | None = None) -> dict[str, str]:
    """``fly --start-sim`` with the fixed rule, 4 episodes: each episode's ending (K = 5: at K = 25
    a loaded machine can change an ending; the decision count may differ by one between runs: the
    wire is paced by the wall clock)."""
    store = tmp / "f.sqlite"
    _run("fly", "--config", "configs/emulated.yaml", "--start-sim", "--policy", "fixed-rule",
         "--episodes", "4", "--speed-factor", "5", "--store", str(store),
         *(["--port-base", str(port_base)] if port_base is not None else []))  # fmt: skip
    rows = [(r[3], r[4]) for r in _episode_rows(store, "fly")]
    return {"wire_endings": _digest(repr(rows)), "wire": repr(rows)}


def main() -> int:
    """Print (and optionally save) the fingerprints."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--json", type=Path, help="also write the hashes here")
    ap.add_argument("--skip-wire", action="store_true", help="in-process hashes only")
    ap.add_argument("--wire-only", action="store_true", help="the wire's hash only")
    ap.add_argument("--port-base", type=int, help="the wire run's emulator ports (fly --port-base)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        out = {} if args.wire_only else learning(tmp) | world_batch(tmp)
        if not args.skip_wire:
            out |= wire(tmp, args.port_base)
    print(json.dumps(out, indent=2))
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(out, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
