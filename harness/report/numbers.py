"""Numbers in prose: every result number of README.md and docs/*.md lives in a generated block
(``<!-- evade:table NAME -->`` … ``<!-- /evade:table -->``, or the other markers of
:data:`_BLOCK`, rendered from a committed JSON by a command); a number outside the blocks must
be in ``docs/numbers.yaml``'s short allow-list of constants and config values, each with its
reason. ``tests/test_reproduce.py`` runs
:func:`stray_numbers` over the files that list names.

Not prose, so not checked: fenced code blocks, inline code spans (commands, config keys and
values written as code), link targets, and the blocks themselves.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

_BLOCK = re.compile(
    r"<!-- evade:table (\S+) -->\n.*?<!-- /evade:table -->"
    r"|<!-- (bench_\w+(?::\w+)?):begin -->\n.*?<!-- \2:end -->"
    r"|<!-- evade:ladder -->\n.*?<!-- /evade:ladder -->",
    re.S,
)
"""A generated block: ``evade:table NAME`` (``evade report --all-docs [--check]``), or one whose
own command renders and whose own test compares it with the committed JSON: ``bench_cpu`` and
``bench_cpu:KEY`` (``python -m benchmarks.bench_cpu --write-docs``, tests/test_bench_cpu.py),
``bench_learning`` (``python -m benchmarks.bench_learning --write-docs``,
tests/test_docs_numbers.py), ``evade:ladder`` (``evade ladder --render``, tests/test_ladder.py)."""
_FENCE = re.compile(r"^[ \t]*```.*?^[ \t]*```", re.S | re.M)  # also in a list item, indented
_CODE = re.compile(r"`(?:[^`\n]|\n(?!\s*\n))*`")  # a code span may wrap, not over a blank line
_LINK = re.compile(r"\]\([^)]*\)")
NUMBER = re.compile(r"(?<![\w.])[−+\-]?\d(?:[\d,]*\d)?(?:\.\d+)?(?:e-?\d+)?(?![\w])")


@dataclass(frozen=True)
class Stray:
    """A number outside the generated blocks that the allow-list does not name."""

    file: str
    line: int
    number: str
    text: str

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: {self.number!r} in: {self.text.strip()[:120]}"


def _blank(m: re.Match[str]) -> str:
    """The match replaced by as many newlines as it spans (line numbers stay right)."""
    return "\n" * m.group(0).count("\n")


def prose(text: str) -> str:
    """``text`` without its generated blocks, fenced code, inline code and link targets."""
    for pat in (_BLOCK, _FENCE, _CODE, _LINK):
        text = pat.sub(_blank, text)
    return text


def _canon(number: str) -> str:
    return number.replace("−", "-").strip(",")


def load_allowed(path: Path) -> dict[str, Any]:
    """``docs/numbers.yaml``: ``files`` (the checked files), ``patterns`` (regex → reason: a
    number inside a match is allowed, e.g. citations, dates, versions) and ``values`` (number →
    reason: constants and config values, allowed anywhere in the checked files)."""
    data = yaml.safe_load(path.read_text())
    return {
        "files": list(data["files"]),
        "patterns": [re.compile(p) for p in data.get("patterns", {})],
        "values": {str(k) for k in data.get("values", {})},
    }


def stray_numbers(root: Path, allowed: dict[str, Any]) -> list[Stray]:
    """Every number outside the generated blocks of the checked files that neither a pattern
    nor a value of ``allowed`` admits."""
    out = []
    for rel in allowed["files"]:
        text = prose((root / rel).read_text())
        for i, line in enumerate(text.splitlines(), 1):
            spans = [m.span() for p in allowed["patterns"] for m in p.finditer(line)]
            for m in NUMBER.finditer(line):
                if _canon(m.group(0)) in allowed["values"]:
                    continue
                if any(a <= m.start() and m.end() <= b for a, b in spans):
                    continue
                out.append(Stray(rel, i, m.group(0), line))
    return out
