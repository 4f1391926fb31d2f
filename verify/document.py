"""A tiny document model rendered to Markdown (for a code host) and HTML (for a browser).

The report is built once as a list of blocks; both renderings come from the
same blocks, so they cannot drift apart. Figures are referenced by path in
Markdown and embedded (base64 PNG) in HTML.
"""

from __future__ import annotations

import base64
import html
import math
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

__all__ = ["Document", "fmt"]


def fmt(x, digits: int = 4) -> str:
    """Format a table cell for reading: ``digits`` significant figures, no -0."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, (int,)) and not isinstance(x, bool):
        return str(x)
    if isinstance(x, float):
        if math.isnan(x):
            return ""
        if math.isinf(x):
            return "∞" if x > 0 else "−∞"
        if x == 0:
            return "0"
        s = f"{x:.{digits}g}"
        return "0" if s in ("-0", "0") else s
    return str(x)


@dataclass
class Document:
    """An ordered list of blocks: headings, paragraphs, lists, tables, figures."""

    title: str
    blocks: list[tuple] = field(default_factory=list)

    def h(self, level: int, text: str) -> None:
        self.blocks.append(("h", level, text))

    def p(self, text: str) -> None:
        self.blocks.append(("p", text))

    def ul(self, items: list[str]) -> None:
        self.blocks.append(("ul", list(items)))

    def table(self, df: pd.DataFrame, caption: str = "", digits: int = 4) -> None:
        self.blocks.append(("table", df.copy(), caption, digits))

    def figure(self, relpath: str, caption: str) -> None:
        self.blocks.append(("fig", relpath, caption))

    # ------------------------------------------------------------------ renderers
    def markdown(self) -> str:
        """The document as GitHub-flavoured Markdown."""
        out = [f"# {self.title}", ""]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                out += ["#" * (b[1] + 1) + " " + b[2], ""]
            elif kind == "p":
                out += [b[1], ""]
            elif kind == "ul":
                out += [f"- {it}" for it in b[1]] + [""]
            elif kind == "table":
                df, caption, digits = b[1], b[2], b[3]
                if caption:
                    out += [f"*{caption}*", ""]
                cols = [str(c) for c in df.columns]
                out.append("| " + " | ".join(cols) + " |")
                out.append("|" + "|".join(" --- " for _ in cols) + "|")
                for row in df.itertuples(index=False):
                    cells = [fmt(v, digits).replace("|", "\\|") for v in row]
                    out.append("| " + " | ".join(cells) + " |")
                out.append("")
            elif kind == "fig":
                out += [f"![{b[2]}]({b[1]})", "", f"*{b[2]}*", ""]
        return "\n".join(out).rstrip() + "\n"

    def html(self, root: Path) -> str:
        """The document as one self-contained HTML page (figures embedded)."""
        e = html.escape
        body = [f"<h1>{e(self.title)}</h1>"]
        for b in self.blocks:
            kind = b[0]
            if kind == "h":
                body.append(f"<h{b[1] + 1}>{e(b[2])}</h{b[1] + 1}>")
            elif kind == "p":
                body.append(f"<p>{_inline(b[1])}</p>")
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{_inline(it)}</li>" for it in b[1]) + "</ul>")
            elif kind == "table":
                df, caption, digits = b[1], b[2], b[3]
                head = "".join(f"<th>{e(str(c))}</th>" for c in df.columns)
                rows = "".join(
                    "<tr>" + "".join(f"<td>{e(fmt(v, digits))}</td>" for v in row) + "</tr>"
                    for row in df.itertuples(index=False)
                )
                cap = f"<caption>{_inline(caption)}</caption>" if caption else ""
                body.append(f"<table>{cap}<thead><tr>{head}</tr></thead><tbody>{rows}</tbody></table>")
            elif kind == "fig":
                p = root / b[1]
                src = ""
                if p.exists():
                    src = "data:image/png;base64," + base64.b64encode(p.read_bytes()).decode()
                body.append(
                    f'<figure><img src="{src}" alt="{e(b[2])}"><figcaption>{_inline(b[2])}</figcaption></figure>'
                )
        style = (
            "body{font-family:system-ui,sans-serif;max-width:60rem;margin:2rem auto;padding:0 1rem;"
            "line-height:1.45;color:#222}table{border-collapse:collapse;margin:1rem 0;font-size:.85rem}"
            "td,th{border:1px solid #ccc;padding:.2rem .45rem;text-align:right}th{background:#f3f3f3}"
            "caption{caption-side:top;text-align:left;font-style:italic;padding:.3rem 0}"
            "img{max-width:100%}figcaption{font-style:italic;font-size:.9rem}code{background:#f3f3f3}"
        )
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            f"<title>{e(self.title)}</title><style>{style}</style></head><body>\n"
            + "\n".join(body)
            + "\n</body></html>\n"
        )


def _inline(text: str) -> str:
    """Escape text, keeping `code` spans and **bold** from the Markdown source."""
    import re

    s = html.escape(text)
    s = re.sub(r"`([^`]+)`", r"<code>\1</code>", s)
    s = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)
    s = re.sub(r"\[([^\]]+)\]\(([^)]+)\)", r'<a href="\2">\1</a>', s)
    return s
