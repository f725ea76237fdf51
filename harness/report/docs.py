"""The tables that README and docs carry between ``<!-- evade:table NAME -->`` markers, drawn
from a run's snapshot (``docs/results/NAME.json``, small enough to commit beside them), so the
committed tables cannot drift from what ``evade report --docs NAME`` prints
(``tests/test_reproduce.py`` checks)."""

from __future__ import annotations

from typing import Any

import numpy as np

from harness.report.analysis import paired, results, wire_comparison
from harness.report.data import Curves, RunData
from harness.report.tables import fidelity_rows, md_table, paired_rows, table_rows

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
    endings and facts."""
    s = data.summary
    test = {
        p: {
            "seeds": [int(x) for x in c.seeds],
            "endings": ["".join(_CHAR[str(e)] for e in row) for row in c.ending],
            "steps": [[int(v) for v in row] for row in c.steps],
        }
        for p, c in data.test.items()
    }
    keys = ("profile", "dynamics", "seeds", "train_episodes", "eval_episodes", "command")
    wire = {k: v for k, v in (s.get("wire") or {}).items() if k != "traceback"}
    return {
        "run_id": data.run_id,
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
    return RunData(snap["run_id"], snap["summary"], {}, None, test, wire, [])


def doc_tables(data: RunData, prefix: str) -> dict[str, str]:
    """The Markdown tables of a run for README and docs, by marker name: ``PREFIX-results``,
    ``PREFIX-paired`` and (with a wire check) ``PREFIX-wire``."""
    out = {f"{prefix}-results": md_table(*table_rows(results(data)))}
    pair = paired(data)
    if pair:
        out[f"{prefix}-paired"] = md_table(*paired_rows(pair))
    wc = wire_comparison(data)
    if wc and wc.get("fidelity"):
        out[f"{prefix}-wire"] = md_table(*fidelity_rows(wc))
    return out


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
