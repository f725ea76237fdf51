"""The report as Markdown (``report.md``): figures as links to the PNGs beside it."""

from __future__ import annotations

from typing import TYPE_CHECKING

from harness.report.tables import md_table

if TYPE_CHECKING:
    from harness.report.document import Block


def to_markdown(blocks: list[Block]) -> str:
    """The blocks as one Markdown document."""
    parts = []
    for b in blocks:
        if b.kind == "h1":
            parts.append(f"# {b.text}")
        elif b.kind == "h2":
            parts.append(f"## {b.text}")
        elif b.kind == "p":
            parts.append(b.text)
        elif b.kind == "table":
            parts.append(md_table(b.header, b.rows))
        elif b.kind == "img":
            parts.append(f"![{b.text}]({b.image})\n\n*{b.text}*")
    return "\n\n".join(parts) + "\n"
