"""A tiny document model rendered to Markdown (for a code host) and HTML (for a browser).

The report is built once as a list of blocks; both renderings come from the
same blocks, so they cannot drift apart. Figures are referenced by path in
Markdown and embedded (base64 PNG) in HTML.

What the renderings guarantee (``tests/e2e/test_browser.py`` checks the HTML in
Chromium):

* every heading has an anchor, its GitHub slug (:func:`slug`), so the table of
  contents (:meth:`Document.toc`) links work on a code host and in the browser;
* every table sits in a horizontal scroll container, so a wide table scrolls
  instead of widening the page; text columns are left-aligned, number columns
  right-aligned;
* no cell is ever cut: a long text cell is wrapped, and beyond
  :data:`DETAILS_OVER` characters it is an expandable ``<details>`` whose
  summary ends at a word boundary;
* every figure carries its pixel size, so the page does not reflow while the
  images decode, and is shown at most at :data:`TEXT_WIDTH_PX`, the width the
  figures' fonts are chosen for (:mod:`verify.report.figstyle`).
"""

from __future__ import annotations

import base64
import contextlib
import functools
import html
import math
import re
import struct
import unicodedata
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from verify.report.figstyle import TEXT_WIDTH_PX

__all__ = ["Document", "Page", "MAIN", "fmt", "slug", "reword", "DETAILS_OVER"]

#: The first page of every document (README.md, report.html).
MAIN = "main"

#: A text cell longer than this [characters] is rendered as an expandable ``<details>``.
DETAILS_OVER = 260


def fmt(x, digits: int = 4) -> str:
    """Format a table cell for reading: ``digits`` significant figures, no -0."""
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int):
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
    if x is None:
        return ""
    return str(x)


def slug(text: str) -> str:
    """The anchor GitHub gives a heading: lower case, punctuation and symbols dropped, spaces to ``-``.

    Letters, marks, digits, ``_``, ``-`` and spaces are kept (GitHub's
    ``[^\\p{L}\\p{M}\\p{N}\\p{Pc} -]`` filter).
    """
    keep = []
    for ch in text.strip().lower():
        cat = unicodedata.category(ch)
        if ch in " -" or cat[0] in "LMN" or cat == "Pc":
            keep.append(ch)
    return "".join(keep).replace(" ", "-")


def _png_size(data: bytes) -> tuple[int, int] | None:
    if data[:8] != b"\x89PNG\r\n\x1a\n" or data[12:16] != b"IHDR":
        return None
    return struct.unpack(">II", data[16:24])


def _summary(text: str, n: int = 140) -> str:
    """The first words of ``text``, at most ``n`` characters, ending at a word boundary."""
    if len(text) <= n:
        return text
    cut = text.rfind(" ", 0, n)
    return text[: cut if cut > 0 else n].rstrip(" ,;:(") + " …"


def _is_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


@dataclass
class Page:
    """One page of a :class:`Document`: its title, its two file names and its blocks."""

    title: str
    markdown_file: str
    html_file: str
    blocks: list[tuple] = field(default_factory=list)


@dataclass
class Document:
    """Pages of ordered blocks: headings, paragraphs, lists, tables, figures.

    Headings get unique anchors across every page (:func:`slug`, ``-1``, ``-2`` ... on a
    repeat); :meth:`toc` places a table of contents of the page's level-1 and level-2
    headings. The first page is :data:`MAIN` (README.md, report.html); :meth:`page` adds
    another and :meth:`on` writes to it for a while. A link ``[text](#anchor)`` to a heading
    of another page is rewritten to that page's file when rendered, so a section can move
    between pages without touching the sentences that cite it.

    ``words`` (optional) rewrites the prose of every paragraph, list item and caption as it is
    added (a study's code names to the words a reader uses), ``cell_words`` (column, text) ->
    text every text cell of a table (default: ``words``) but those of the table's ``verbatim``
    columns; code spans and link targets are left as written (:func:`reword`).
    """

    title: str
    blocks: list[tuple] = field(default_factory=list)
    words: Callable[[str], str] | None = None
    cell_words: Callable[[str, str], str] | None = None
    _anchors: dict[str, int] = field(default_factory=dict)
    pages: dict[str, Page] = field(default_factory=dict)
    _where: dict[str, str] = field(default_factory=dict)  # anchor -> page
    _current: str = MAIN

    def __post_init__(self) -> None:
        self.pages.setdefault(MAIN, Page(self.title, "README.md", "report.html", self.blocks))

    def page(self, name: str, title: str, markdown_file: str, html_file: str) -> None:
        """Declare page ``name`` (its title and files); blocks still go to the current page."""
        if name in self.pages:
            raise ValueError(f"page {name!r} exists")
        self.pages[name] = Page(title, markdown_file, html_file)

    @contextlib.contextmanager
    def on(self, name: str):
        """Within the block, blocks go to page ``name``."""
        if name not in self.pages:
            raise ValueError(f"unknown page {name!r}; declared: {', '.join(self.pages)}")
        before = self._current
        self._current = name
        try:
            yield self
        finally:
            self._current = before

    def _add(self, block: tuple) -> None:
        self.pages[self._current].blocks.append(block)

    def h(self, level: int, text: str) -> str:
        """Add a heading; return its anchor (for links ``[text](#anchor)``)."""
        base = slug(text)
        n = self._anchors.get(base, 0)
        self._anchors[base] = n + 1
        anchor = base if n == 0 else f"{base}-{n}"
        self._where[anchor] = self._current
        self._add(("h", level, text, anchor))
        return anchor

    def page_of(self, anchor: str) -> str | None:
        """The page a heading's anchor is on."""
        return self._where.get(anchor)

    def anchor_of(self, text: str) -> str:
        """The anchor a heading with ``text`` gets (or got first)."""
        return slug(text)

    def _w(self, text):
        return reword(text, self.words) if self.words is not None and isinstance(text, str) else text

    def p(self, text: str) -> None:
        self._add(("p", self._w(text)))

    def verdict(self, text: str) -> None:
        """The one-line verdict, set apart at the top."""
        self._add(("verdict", self._w(text)))

    def ul(self, items: list[str]) -> None:
        self._add(("ul", [self._w(it) for it in items]))

    def toc(self) -> None:
        """Place the table of contents here (filled in when rendering)."""
        self._add(("toc",))

    def table(self, df: pd.DataFrame, caption: str = "", digits: int = 4,
              headers: Mapping[str, str] | None = None, verbatim: tuple[str, ...] = ()) -> None:
        """A table; ``headers`` maps column names to the headers shown (others unchanged); the
        cells of the ``verbatim`` columns are shown as written (no ``cell_words``)."""
        shown = [str((headers or {}).get(c, c)) for c in df.columns]
        df = df.copy()
        cw = self.cell_words or ((lambda _c, t: self.words(t)) if self.words is not None else None)
        if cw is not None:
            for c in df.columns:
                if c not in verbatim and (df[c].dtype == object or pd.api.types.is_string_dtype(df[c])):
                    df[c] = df[c].map(lambda t, c=c: reword(t, lambda x: cw(c, x)) if isinstance(t, str) else t)
        self._add(("table", df, self._w(caption), digits, shown))

    def figure(self, relpath: str, caption: str) -> None:
        self._add(("fig", relpath, self._w(caption)))

    # ------------------------------------------------------------------ helpers
    def _headings(self, page: str = MAIN) -> list[tuple[int, str, str]]:
        return [(b[1], b[2], b[3]) for b in self.pages[page].blocks if b[0] == "h" and b[1] <= 2]

    def _relink(self, text: str, page: str, html_: bool) -> str:
        """``](#anchor)`` to a heading of another page becomes ``](file#anchor)``."""
        def sub(m: re.Match) -> str:
            other = self._where.get(m[1])
            if other is None or other == page:
                return m[0]
            pg = self.pages[other]
            return f"]({pg.html_file if html_ else pg.markdown_file}#{m[1]})"

        return re.sub(r"\]\(#([^)\s]+)\)", sub, text)

    def _nav(self, page: str, html_: bool) -> str:
        """One line linking every page (empty for a one-page document)."""
        if len(self.pages) < 2:
            return ""
        parts = []
        for name, pg in self.pages.items():
            label = "main report" if name == MAIN else pg.title
            if name == page:
                parts.append(f"**{label}** (this page)")
            else:
                parts.append(f"[{label}]({pg.html_file if html_ else pg.markdown_file})")
        return "Pages: " + " · ".join(parts)

    def files(self, root: Path) -> dict[str, str]:
        """Every page in both renderings: file name -> text."""
        out = {}
        for name, pg in self.pages.items():
            out[pg.markdown_file] = self.markdown(name)
            out[pg.html_file] = self.html(root, name)
        return out

    @staticmethod
    def _numeric_columns(df: pd.DataFrame) -> list[bool]:
        out = []
        for c in df.columns:
            vals = [v for v in df[c].tolist() if not (isinstance(v, float) and math.isnan(v))]
            out.append(bool(vals) and all(_is_number(v) for v in vals))
        return out

    # ------------------------------------------------------------------ renderers
    def markdown(self, page: str = MAIN) -> str:
        """Page ``page`` as GitHub-flavoured Markdown."""
        pg = self.pages[page]
        rl = functools.partial(self._relink, page=page, html_=False)
        out = [f"# {pg.title}", ""]
        nav = self._nav(page, False)
        if nav:
            out += [nav, ""]
        for b in pg.blocks:
            kind = b[0]
            if kind == "h":
                out += ["#" * (b[1] + 1) + " " + b[2], ""]
            elif kind == "p":
                out += [rl(b[1]), ""]
            elif kind == "verdict":
                out += [f"> {rl(b[1])}", ""]
            elif kind == "ul":
                out += [f"- {rl(it)}" for it in b[1]] + [""]
            elif kind == "toc":
                out += ["**Contents**", ""]
                for level, text, anchor in self._headings(page):
                    out.append("  " * (level - 1) + f"- [{text}](#{anchor})")
                out.append("")
            elif kind == "table":
                df, caption, digits, shown = b[1:]
                if caption:
                    out += [f"*{rl(caption)}*", ""]
                num = self._numeric_columns(df)
                out.append("| " + " | ".join(h.replace("|", "\\|") for h in shown) + " |")
                out.append("|" + "|".join(" ---: " if n else " :--- " for n in num) + "|")
                for row in df.itertuples(index=False):
                    cells = [fmt(v, digits).replace("|", "\\|").replace("\n", " ") for v in row]
                    out.append("| " + " | ".join(cells) + " |")
                out.append("")
            elif kind == "fig":
                out += [f"![{b[2]}]({b[1]})", "", f"*{rl(b[2])}*", ""]
        return "\n".join(out).rstrip() + "\n"

    def html(self, root: Path, page: str = MAIN) -> str:
        """Page ``page`` as one self-contained HTML page (figures embedded)."""
        e = html.escape
        pg = self.pages[page]

        def inl(text: str) -> str:
            return _inline(self._relink(text, page, True))

        body = [f"<h1>{e(pg.title)}</h1>"]
        nav = self._nav(page, True)
        if nav:
            body.append(f'<p class="pages">{inl(nav)}</p>')
        has_toc = any(b[0] == "toc" for b in pg.blocks)
        n_table = 0
        for b in pg.blocks:
            kind = b[0]
            if kind == "h":
                lv = b[1] + 1
                if lv == 2 and has_toc:
                    body.append('<p class="totop"><a href="#contents">↑ contents</a></p>')
                body.append(f'<h{lv} id="{e(b[3])}">{e(b[2])} <a class="anchor" href="#{e(b[3])}" '
                            f'aria-label="link to this section">#</a></h{lv}>')
            elif kind == "p":
                body.append(f"<p>{inl(b[1])}</p>")
            elif kind == "verdict":
                body.append(f'<p class="verdict">{inl(b[1])}</p>')
            elif kind == "ul":
                body.append("<ul>" + "".join(f"<li>{inl(it)}</li>" for it in b[1]) + "</ul>")
            elif kind == "toc":
                body.append(self._toc_html(page))
            elif kind == "table":
                n_table += 1
                df, caption, digits, shown = b[1:]
                body.append(self._table_html(df, self._relink(caption, page, True), digits, shown,
                                             ident=f"table-{n_table}"))
            elif kind == "fig":
                body.append(_figure_html(root, b[1], self._relink(b[2], page, True)))
        return (
            "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\">"
            "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">"
            f"<title>{e(pg.title)}</title><style>{_STYLE}</style></head><body>\n"
            + "\n".join(body)
            + "\n</body></html>\n"
        )

    def _toc_html(self, page: str = MAIN) -> str:
        e = html.escape
        out, open_sub = ['<nav class="toc" id="contents" aria-label="Contents"><p class="toc-title">Contents</p>'
                         '<ol>'], False
        for level, text, anchor in self._headings(page):
            link = f'<a href="#{e(anchor)}">{e(text)}</a>'
            if level == 1:
                if open_sub:
                    out.append("</ol></li>")
                    open_sub = False
                elif len(out) > 1:
                    out.append("</li>")
                out.append(f"<li>{link}")
            else:
                if not open_sub:
                    out.append("<ol>")
                    open_sub = True
                out.append(f"<li>{link}</li>")
        out.append("</ol></li>" if open_sub else "</li>")
        out.append("</ol></nav>")
        return "".join(out)

    def _table_html(self, df: pd.DataFrame, caption: str, digits: int, shown: list[str], *,
                    ident: str) -> str:
        e = html.escape
        num = self._numeric_columns(df)
        head = "".join(f'<th scope="col" class="{"num" if n else "txt"}">{e(h)}</th>'
                       for h, n in zip(shown, num, strict=True))
        rows = []
        for row in df.itertuples(index=False):
            cells = []
            for v, n in zip(row, num, strict=True):
                s = fmt(v, digits)
                if n:
                    cells.append(f'<td class="num">{e(s)}</td>')
                elif len(s) > DETAILS_OVER:
                    cells.append(f'<td class="txt long"><details><summary>{e(_summary(s))}</summary>'
                                 f"{e(s)}</details></td>")
                else:
                    cells.append(f'<td class="txt{" prose" if len(s) > 60 else ""}">{e(s)}</td>')
            rows.append("<tr>" + "".join(cells) + "</tr>")
        cap = f'<p class="caption" id="{ident}-caption">{_inline(caption)}</p>' if caption else ""
        label = f' aria-labelledby="{ident}-caption"' if caption else ' aria-label="table"'
        return (f'<div class="tbl" id="{ident}">{cap}<div class="scroll" role="region" tabindex="0"{label}>'
                f"<table><thead><tr>{head}</tr></thead><tbody>{''.join(rows)}</tbody></table></div></div>")


def _figure_html(root: Path, relpath: str, caption: str) -> str:
    e = html.escape
    p = root / relpath
    src, size = "", ""
    if p.exists():
        data = p.read_bytes()
        src = "data:image/png;base64," + base64.b64encode(data).decode()
        wh = _png_size(data)
        if wh:
            size = f' width="{wh[0]}" height="{wh[1]}"'
    return (f'<figure><img src="{src}"{size} alt="{e(caption)}" decoding="sync">'
            f"<figcaption>{_inline(caption)}</figcaption></figure>")


_STYLE = (
    "body{font-family:system-ui,sans-serif;max-width:" + f"{TEXT_WIDTH_PX}px" + ";margin:2rem auto;"
    "padding:0 1rem;line-height:1.5;color:#222;font-size:16px}"
    "h1,h2,h3{line-height:1.25;scroll-margin-top:.5rem}"
    "h2{margin-top:2.2rem;border-bottom:1px solid #ddd;padding-bottom:.2rem}"
    "a.anchor{visibility:hidden;text-decoration:none;color:#999;font-weight:normal}"
    "h2:hover a.anchor,h3:hover a.anchor{visibility:visible}"
    ".verdict{border-left:4px solid #b35900;background:#fff6ec;padding:.6rem .9rem}"
    "nav.toc{background:#f7f7f7;border:1px solid #e3e3e3;padding:.4rem 1rem .6rem;margin:1rem 0}"
    "nav.toc .toc-title{font-weight:bold;margin:.3rem 0}nav.toc ol{margin:.1rem 0;padding-left:1.4rem}"
    ".tbl{margin:1rem 0}.scroll{overflow-x:auto;max-width:100%}"
    "table{border-collapse:collapse;font-size:.8rem}"
    "td,th{border:1px solid #ccc;padding:.2rem .45rem;vertical-align:top}"
    "th{background:#f3f3f3;text-align:left}th.num,td.num{text-align:right}"
    "td.num{white-space:nowrap;font-variant-numeric:tabular-nums}"
    "td.txt{text-align:left}td.prose{min-width:9rem}td.long{min-width:12rem}"
    "details summary{cursor:pointer}"
    ".caption{font-style:italic;margin:.3rem 0;overflow-wrap:anywhere}"
    "figure{margin:1.2rem 0}img{max-width:100%;height:auto}"
    "figcaption{font-style:italic;font-size:.9rem}code{background:#f3f3f3;overflow-wrap:anywhere}"
    "p.totop{margin:1.6rem 0 -1.6rem;text-align:right;font-size:.85rem}p.totop a{color:#777}"
    "p.pages{font-size:.9rem;color:#555}"
)


#: What :func:`reword` leaves alone: code spans and the target of a Markdown link.
_VERBATIM = re.compile(r"(`[^`]*`|\]\([^)]*\))")


def reword(text: str, words: Callable[[str], str]) -> str:
    """``words`` applied to ``text`` outside its code spans and link targets.

    ``words`` sees the whole text, each verbatim piece replaced by a placeholder of NUL
    characters (so it can tell where a sentence starts), which are put back afterwards.
    """
    kept: list[str] = []

    def hide(m: re.Match) -> str:
        kept.append(m[0])
        return f"\0{len(kept) - 1}\0"

    out = words(_VERBATIM.sub(hide, text))
    return re.sub(r"\0(\d+)\0", lambda m: kept[int(m[1])], out)


def _inline(text: str) -> str:
    """Escape text, keeping `code` spans, **bold**, *emphasis* and [links](#x) from the Markdown source."""
    out = []
    for part in re.split(r"(`[^`]+`)", text):
        if len(part) > 1 and part[0] == part[-1] == "`":
            out.append(f"<code>{html.escape(part[1:-1], quote=False)}</code>")
            continue
        s = html.escape(part, quote=False)
        s = re.sub(r"\*\*([^*]+)\*\*", r"<strong>\1</strong>", s)
        s = re.sub(r"(?<![\w*])\*([^*\s][^*]*?)\*(?![\w*])", r"<em>\1</em>", s)
        s = re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", lambda m: f'<a href="{html.escape(m[2])}">{m[1]}</a>', s)
        out.append(s)
    return "".join(out)
