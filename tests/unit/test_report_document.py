"""The document model behind README.md and report.html (issue 14): anchors, tables, cells, figures."""

from __future__ import annotations

import html
import re
import struct
import zlib
from pathlib import Path

import matplotlib
import pandas as pd
import pytest

from verify.report.document import DETAILS_OVER, Document, _inline, _summary, fmt, slug
from verify.report.figstyle import FIGURE_RC, MIN_FONT_PT, TEXT_WIDTH_PX, legible


@pytest.mark.parametrize("text, anchor", [
    # GitHub's heading anchors (html-pipeline TocFilter: downcase, drop [^\p{Word}\- ], spaces to "-")
    ("Findings", "findings"),
    ("The paper's claims, tested", "the-papers-claims-tested"),
    ("The α sweep", "the-α-sweep"),
    ("Appendix A: the gain bound, step by step", "appendix-a-the-gain-bound-step-by-step"),
    ("The limit: how well can any linear controller track under this noise?",
     "the-limit-how-well-can-any-linear-controller-track-under-this-noise"),
    ("Fuzzy estimator (eq. 11, 17) and H∞", "fuzzy-estimator-eq-11-17-and-h"),
    ("θ̇ and d̂", "θ̇-and-d̂"),  # combining marks are kept (\p{M})
])
def test_slug_is_githubs_anchor(text, anchor):
    assert slug(text) == anchor


def test_repeated_headings_get_unique_anchors_and_the_toc_links_each():
    doc = Document("t")
    doc.toc()
    a = [doc.h(1, "Results"), doc.h(2, "Details"), doc.h(1, "Results"), doc.h(2, "Details")]
    assert a == ["results", "details", "results-1", "details-1"]
    page = doc.html(root=Path("."))
    ids = re.findall(r'<h\d id="([^"]+)"', page)
    assert sorted(ids) == sorted(a) and len(set(ids)) == len(ids)
    toc = re.search(r'<nav class="toc".*?</nav>', page).group(0)
    assert re.findall(r'href="#([^"]+)"', toc) == a
    md = doc.markdown()
    assert all(f"](#{x})" in md for x in a)


def _table_doc(df: pd.DataFrame, **kw) -> Document:
    doc = Document("t")
    doc.table(df, "caption", **kw)
    return doc


def test_numbers_right_text_left_in_both_renderings_and_headers_mapped():
    df = pd.DataFrame({"omega_rad_s": [1.23456, float("nan")], "note": ["a b", "c"]})
    doc = _table_doc(df, headers={"omega_rad_s": "ω [rad/s]"})
    md = doc.markdown()
    assert "| ω [rad/s] | note |" in md and "| ---: | :--- |" in md and "omega_rad_s" not in md
    page = doc.html(root=Path("."))
    assert '<th scope="col" class="num">ω [rad/s]</th>' in page and '<td class="num">1.235</td>' in page
    assert '<td class="txt">a b</td>' in page
    assert page.count('<div class="scroll"') == 1  # every table in a scroll container


def test_a_long_cell_is_never_cut_and_its_summary_ends_on_a_word():
    words = ("the truncation-robust certificate does not hold because the residual passivity index "
             "is zero without structural damping and every rolled-off controller leaves a shortage ") * 3
    assert len(words) > DETAILS_OVER
    page = _table_doc(pd.DataFrame({"why": [words]})).html(root=Path("."))
    m = re.search(r"<details><summary>(.*?)</summary>(.*?)</details>", page)
    assert m and html.unescape(m.group(2)) == words  # the whole text is there
    head = html.unescape(m.group(1)).removesuffix(" …")
    assert words.startswith(head) and words[len(head)] == " "  # cut at a space, never inside a word
    assert _summary("short") == "short"


def test_inline_markup_keeps_code_literal():
    s = _inline("a *lower* bound, `K*S` and **bold**, [x](#y) and 2 * 3 * 4")
    assert "<em>lower</em>" in s and "<code>K*S</code>" in s and "<strong>bold</strong>" in s
    assert '<a href="#y">x</a>' in s and "2 * 3 * 4" in s


def test_fmt_significant_figures():
    assert [fmt(3.0446837), fmt(0.235), fmt(-0.0), fmt(1.96e-5), fmt(float("inf")), fmt(True)] == \
        ["3.045", "0.235", "0", "1.96e-05", "∞", "yes"]


def _png(w: int, h: int) -> bytes:
    def chunk(kind: bytes, data: bytes) -> bytes:
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data))
    raw = b"".join(b"\x00" + b"\x00" * (3 * w) for _ in range(h))
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b""))


def test_figures_carry_their_size_so_the_page_does_not_reflow(tmp_path):
    (tmp_path / "f.png").write_bytes(_png(40, 20))
    doc = Document("t")
    doc.figure("f.png", "cap")
    page = doc.html(tmp_path)
    assert 'width="40" height="20"' in page and "data:image/png;base64," in page
    assert f"max-width:{TEXT_WIDTH_PX}px" in page


def test_figure_fonts_are_legible_at_the_shown_width():
    # every text size of the style is >= MIN_FONT_PT, and a full-width figure (10 in at 110 dpi =
    # 1100 px) is shown at TEXT_WIDTH_PX: MIN_FONT_PT then spans >= 12 px on screen (issue 21)
    sizes = [v for k, v in FIGURE_RC.items() if k.endswith("size")]
    assert min(sizes) >= MIN_FONT_PT
    assert MIN_FONT_PT / 72 * 110 * TEXT_WIDTH_PX / 1100 >= 12.0

    @legible
    def draw():
        import matplotlib.pyplot as plt
        fig, ax = plt.subplots()
        ax.plot([0, 1], label="x")
        leg = ax.legend()
        out = (leg.get_texts()[0].get_fontsize(), ax.xaxis.label.get_fontsize())
        plt.close(fig)
        return out

    before = matplotlib.rcParams["legend.fontsize"]
    assert min(draw()) >= MIN_FONT_PT
    assert matplotlib.rcParams["legend.fontsize"] == before  # the style does not leak


def test_pages_render_apart_and_links_follow_the_heading_to_its_page():
    doc = Document("t")
    doc.page("appendix", "Appendix", "appendix.md", "appendix.html")
    doc.toc()
    doc.h(1, "Main section")
    doc.p("See [the long table](#long-tables) and [this section](#main-section).")
    with doc.on("appendix"):
        doc.toc()
        doc.h(1, "Long tables")
        doc.p("Back to [the section](#main-section).")
        doc.table(pd.DataFrame({"x": [1.0]}), "a [link](#main-section) in a caption")
    files = doc.files(Path("."))
    assert sorted(files) == ["README.md", "appendix.html", "appendix.md", "report.html"]
    md, app_md = files["README.md"], files["appendix.md"]
    # a link to a heading of the other page names that page's file; one to this page stays local
    assert "[the long table](appendix.md#long-tables)" in md and "[this section](#main-section)" in md
    assert "[the section](README.md#main-section)" in app_md and "(README.md#main-section) in a caption" in app_md
    html_main, html_app = files["report.html"], files["appendix.html"]
    assert 'href="appendix.html#long-tables"' in html_main and 'href="report.html#main-section"' in html_app
    # each page has its own contents (only its own headings) and a line linking the pages
    toc_main = re.search(r'<nav class="toc".*?</nav>', html_main).group(0)
    toc_app = re.search(r'<nav class="toc".*?</nav>', html_app).group(0)
    assert re.findall(r'href="#([^"]+)"', toc_main) == ["main-section"]
    assert re.findall(r'href="#([^"]+)"', toc_app) == ["long-tables"]
    assert 'href="appendix.html">Appendix</a>' in html_main and 'href="report.html">main report</a>' in html_app
    assert "Long tables" not in md and "Main section" not in app_md.split("Contents")[1].split("Back")[0]
    with pytest.raises(ValueError, match="unknown page"):
        with doc.on("nowhere"):
            pass
    with pytest.raises(ValueError, match="exists"):
        doc.page("appendix", "again", "a.md", "a.html")


def test_a_one_page_document_has_no_page_line():
    doc = Document("t")
    doc.h(1, "A")
    assert "Pages:" not in doc.markdown() and 'class="pages"' not in doc.html(Path("."))


def test_words_rewrite_prose_and_cells_but_not_code_or_link_targets():
    def words(text: str) -> str:
        return text.replace("adaptive/pid", "adaptive PID")

    doc = Document("T", words=words)
    doc.h(1, "A")
    doc.p("adaptive/pid wins; see `adaptive/pid` and [adaptive/pid](#adaptive/pid).")
    doc.ul(["adaptive/pid item"])
    doc.table(pd.DataFrame({"controller": ["adaptive/pid", "other"], "x": [1.0, 2.0]}), "adaptive/pid table")
    doc.figure("figures/adaptive/pid.png", "adaptive/pid figure")
    md = doc.markdown()
    assert "adaptive PID wins; see `adaptive/pid` and [adaptive PID](#adaptive/pid)." in md
    assert "- adaptive PID item" in md and "| adaptive PID | 1 |" in md and "| other | 2 |" in md
    assert "*adaptive PID table*" in md and "](figures/adaptive/pid.png)" in md and "*adaptive PID figure*" in md
    # without ``words`` a document is written as given
    plain = Document("T")
    plain.p("adaptive/pid")
    assert "\nadaptive/pid\n" in plain.markdown()
