"""The report as one self-contained HTML page (``report.html``): the figures embedded as data
URIs, Markdown inline code (backticks) rendered as ``<code>``."""

from __future__ import annotations

import base64
import html
import re
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from harness.report.document import Block

_CODE = re.compile(r"`([^`\n]+)`")
STYLE = (
    "body{font-family:sans-serif;max-width:1000px;margin:2em auto;padding:0 1em}"
    "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:3px 8px}"
    "img{max-width:100%}figcaption{font-style:italic;margin-bottom:1.5em}"
    "code{font-family:monospace;font-size:90%;background:#f2f2f2;padding:0 3px;"
    "border-radius:3px}"
)


def inline(text: str) -> str:
    """``text`` escaped for HTML, each `span` in backticks as ``<code>span</code>``."""
    out, at = [], 0
    for m in _CODE.finditer(text):
        out += [html.escape(text[at : m.start()]), f"<code>{html.escape(m.group(1))}</code>"]
        at = m.end()
    out.append(html.escape(text[at:]))
    return "".join(out)


def to_html(blocks: list[Block], out_dir: Path) -> str:
    """The blocks as one page; ``out_dir`` holds the PNGs the img blocks name."""
    body = []
    for b in blocks:
        if b.kind in ("h1", "h2"):
            body.append(f"<{b.kind}>{inline(b.text)}</{b.kind}>")
        elif b.kind == "p":
            body.append(f"<p>{inline(b.text)}</p>")
        elif b.kind == "table":
            th = "".join(f"<th>{inline(h)}</th>" for h in b.header)
            trs = "".join(
                "<tr>" + "".join(f"<td>{inline(c)}</td>" for c in r) + "</tr>" for r in b.rows
            )
            body.append(f"<table><tr>{th}</tr>{trs}</table>")
        elif b.kind == "img":
            data = base64.b64encode((out_dir / b.image).read_bytes()).decode()
            body.append(
                f'<figure><img src="data:image/png;base64,{data}" alt="{html.escape(b.text)}">'
                f"<figcaption>{inline(b.text)}</figcaption></figure>"
            )
    return (
        f"<!doctype html><html><head><meta charset='utf-8'><title>evade report</title>"
        f"<style>{STYLE}</style></head><body>{''.join(body)}</body></html>\n"
    )
