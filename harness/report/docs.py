"""The tables that README and docs carry between ``<!-- evade:table NAME -->`` markers, drawn
from a run's snapshot (``docs/results/NAME.json``, small enough to commit beside them), so the
committed tables cannot drift from what ``evade report --docs NAME`` prints
(``tests/test_reproduce.py`` checks)."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.config.protocol import load_protocol, seed_role
from harness.report.analysis import paired, results, wire_comparison
from harness.report.claims import headline_verdicts
from harness.report.data import Curves, RunData
from harness.report.tables import (
    fidelity_rows,
    md_table,
    p_text,
    paired_rows,
    table_rows,
    verdict_rows,
)

_CHAR = {
    "none": "n",
    "collision": "c",
    "goal": "g",
    "attack": "a",
    "out": "o",
    "timeout": "t",
    "link_lost": "l",
    "abort": "x",
}
_NAME = {v: k for k, v in _CHAR.items()}
MARKER = "<!-- evade:table {name} -->"
END_MARKER = "<!-- /evade:table -->"


def snapshot(data: RunData) -> dict[str, Any]:
    """What the docs' tables are drawn from, small enough to commit beside them: per policy and
    seed the test endings (one letter an episode, in episode order) and steps; the wire run's
    endings and facts; the declared seed split (``seeds``: tuning and test, disjoint;
    ``configs/protocol.yaml``) and which of them the run measured (``measured_on``)."""
    s = data.summary
    split = s.get("split") or load_protocol().seeds.as_dict()
    test = {
        p: {
            "seeds": [int(x) for x in c.seeds],
            "endings": ["".join(_CHAR[str(e)] for e in row) for row in c.ending],
            "steps": [[int(v) for v in row] for row in c.steps],
        }
        for p, c in data.test.items()
    }
    keys = (
        "profile",
        "dynamics",
        "seeds",
        "train_episodes",
        "eval_episodes",
        "command",
        "wall_s",
        "episodes_per_second",
        "workers",
        "load_1min",
    )
    wire = {k: v for k, v in (s.get("wire") or {}).items() if k != "traceback"}
    return {
        "run_id": data.run_id,
        "seeds": split,
        "measured_on": s.get("measured_on") or seed_role(s.get("seeds") or []),
        "summary": {**{k: s.get(k) for k in keys}, "wire": wire},
        "test": test,
        "wire_endings": [r["ending"] for r in data.wire],
    }


def from_snapshot(snap: dict[str, Any]) -> RunData:
    """A :class:`RunData` with the test episodes and wire endings of a :func:`snapshot`."""
    test = {}
    for p, t in snap["test"].items():
        ending = np.array([[_NAME[ch] for ch in row] for row in t["endings"]], dtype=object)
        steps = np.array(t["steps"], dtype=float)
        test[p] = Curves(list(t["seeds"]), ending, steps, np.full(steps.shape, np.nan))
    wire = [{"ending": e, "steps": 0} for e in snap.get("wire_endings", [])]
    summary = dict(snap["summary"])
    if "measured_on" in snap:
        summary["measured_on"] = snap["measured_on"]
    return RunData(snap["run_id"], summary, {}, None, test, wire, [])


def doc_tables(data: RunData, prefix: str) -> dict[str, str]:
    """The Markdown tables of a run for README and docs, by marker name: ``PREFIX-results``,
    ``PREFIX-paired``, ``PREFIX-verdicts`` (the headline's claims at the declared margins),
    ``PREFIX-summary`` (the same in one paragraph) and (with a wire check) ``PREFIX-wire``."""
    table = results(data)
    out = {f"{prefix}-results": md_table(*table_rows(table))}
    pair = paired(data)
    if pair:
        out[f"{prefix}-paired"] = md_table(*paired_rows(pair))
    verdicts = headline_verdicts(data)
    if verdicts:
        out[f"{prefix}-verdicts"] = md_table(*verdict_rows(verdicts))
        out[f"{prefix}-summary"] = summary_text(data, table, pair, verdicts)
    timing = timing_text(data.summary)
    if timing:
        out[f"{prefix}-timing"] = timing
    aborts = aborts_text(data)
    if aborts:
        out[f"{prefix}-aborts"] = aborts
    wc = wire_comparison(data)
    if wc and wc.get("fidelity"):
        out[f"{prefix}-wire"] = md_table(*fidelity_rows(wc))
    return out


def summary_text(
    data: RunData,
    table: dict[str, dict[str, Any]],
    pair: dict[str, dict[str, Any]],
    verdicts: list[tuple[str, str, str, str]],
) -> str:
    """The headline in one paragraph: the learned goal fraction, the paired differences to the
    baselines and the verdicts at the declared margins, every number from the run."""
    lrn = table["learned"]
    lo, hi = lrn["ci95"]["goal"]
    vs = [pair[f"learned vs {b}"] for b in ("random", "fixed-rule", "to-goal")]
    diffs = sorted(c["diff"] for c in vs)
    over = [c["ci95_over_seeds"] for c in vs]
    worst_p = max(c["p_exact"] for c in vs)
    beats = [v for v in verdicts if v[0].startswith("learned −")]
    yes = sum(v[3] == "yes" for v in beats)
    seeds = data.summary.get("seeds") or []
    where = f"seeds {seeds[0]}–{seeds[-1]}" if seeds else "its seeds"
    p_all = "< 1e-300 for each" if worst_p <= 0.0 else f"≤ {p_text(worst_p)}"  # McNemar, exact
    return (
        f"On {where} ({data.summary.get('measured_on', 'other')} seeds) the learned policy "
        f"reaches the goal on {lrn['goal']:.3f} [{lo:.3f}, {hi:.3f}] of the test entries "
        f"(t, {lrn['seeds']} seeds; worst seed {lrn['min']['goal']:.3f}, best "
        f"{lrn['max']['goal']:.3f}). Paired on the same {vs[0]['entries']:,} entries its goal "
        f"fraction is {diffs[0]:+.3f} to {diffs[-1]:+.3f} above the baselines' (per-seed t "
        f"95 % lower limits {min(o[0] for o in over):+.3f} to {max(o[0] for o in over):+.3f}; "
        f"McNemar p {p_all}): above the declared δ = {beats[0][1]} against {yes} of "
        f"{len(beats)} baselines."
    )


def aborts_text(data: RunData) -> str | None:
    """Why the wire check's episodes that were not counted ended so (the ground station's own
    reasons, numbers taken out, counted by kind); None without a wire check."""
    import re

    wire = data.summary.get("wire") or {}
    rows = wire.get("not_counted")
    if not data.wire or rows is None:
        return None
    kinds: dict[str, int] = {}
    for r in rows:
        reason = re.sub(r"\s*\([^)]*\)", "", str(r.get("reason", "")))
        reason = re.sub(r"\d+(?:\.\d+)?", "…", reason)
        kind = f"{r.get('ending')}: {reason}"
        kinds[kind] = kinds.get(kind, 0) + 1
    head = f"{len(rows)} of {len(data.wire)} wire episodes not counted"
    if not kinds:
        return head + "."
    return head + ": " + "; ".join(f"{n} × {k}" for k, n in kinds.items()) + "."


def timing_text(s: dict[str, Any]) -> str | None:
    """The run's wall time per phase, its episodes per second per process and the machine's
    load beside them, in one sentence; None for a run that did not record them."""
    wall, eps = s.get("wall_s"), s.get("episodes_per_second")
    if not wall or not eps:
        return None
    seeds = s.get("seeds") or []
    load = s.get("load_1min") or {}
    phases = ", ".join(f"{k} {v:.0f} s" for k, v in wall.items() if v >= 0.5)
    text = (
        f"Wall time: {phases} — {len(seeds)} seeds × {s.get('train_episodes'):,} learning "
        f"episodes and {len(seeds) * 4 * int(s.get('eval_episodes') or 0):,} test episodes "
        f"on {s.get('workers')} worker processes; per process {eps['train']:,.0f} learning "
        f"and {eps['evaluate']:,.0f} test episodes/s (JIT excluded)"
    )
    if load:
        text += f"; 1-min load {load['start']:.1f} at the start, {load['end']:.1f} at the end"
    return text + "."


def marked_tables(text: str) -> dict[str, str]:
    """Every ``<!-- evade:table NAME -->`` … ``<!-- /evade:table -->`` block of ``text``."""
    import re

    pat = re.compile(r"<!-- evade:table (\S+) -->\n(.*?)\n?<!-- /evade:table -->", re.S)
    return {m.group(1): m.group(2).strip("\n") for m in pat.finditer(text)}


def replace_tables(text: str, tables: dict[str, str]) -> tuple[str, list[str]]:
    """``text`` with every marked block whose name is in ``tables`` rewritten; and the names
    rewritten."""
    import re

    done: list[str] = []

    def sub(m: re.Match[str]) -> str:
        name = m.group(1)
        if name not in tables:
            return m.group(0)
        done.append(name)
        return f"{MARKER.format(name=name)}\n{tables[name]}\n{END_MARKER}"

    pat = re.compile(r"<!-- evade:table (\S+) -->\n.*?<!-- /evade:table -->", re.S)
    return pat.sub(sub, text), done
