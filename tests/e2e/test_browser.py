"""Browser test: headless Chromium opens report.html of the reduced study (issue 14).

It asserts what a reader at 1280 px would otherwise find broken:

* no console error, uncaught exception or failed load;
* every image decoded (``naturalWidth > 0``) and shown at no less than
  :data:`MIN_SCALE` of its pixel width, the scale its fonts are chosen for
  (:mod:`verify.report.figstyle`);
* every table-of-contents link lands on its heading;
* no table is wider than the viewport unless it sits in a horizontal scroll
  container, and the page itself never scrolls sideways;

and saves screenshots (the top of the page and the whole page) for review,
printing their paths. ``$FLEXSTUDY_SCREENSHOT_DIR`` keeps them somewhere else
than the test's temporary directory.

How the browser is driven: the Chrome DevTools Protocol over
``--remote-debugging-pipe`` (the browser reads commands on fd 3 and writes
replies on fd 4, each a JSON text ended by a NUL byte), in the ~150 lines of
:class:`Browser` below. That needs no download (playwright would fetch its own
browser unless pointed at Debian's, and is a large dependency), no network port
(nothing listens, nothing clashes between parallel runs) and nothing outside
the standard library. Without Chromium the test skips with the reason, except
where ``$FLEXSTUDY_REQUIRE_BROWSER`` or ``$CI`` is set (``.ci/run`` sets it and
installs Debian's ``chromium``): there it fails.
"""

from __future__ import annotations

import base64
import fcntl
import json
import os
import queue
import shutil
import subprocess
import tempfile
import threading
import time
from pathlib import Path

import pytest

from verify.report.figstyle import FIGURE_DPI as DPI
from verify.report.figstyle import MIN_FONT_PT

#: A figure may be shown smaller than its pixel size by at most this factor (fonts >= 9 pt stay legible).
MIN_SCALE = 0.8
VIEWPORT = (1280, 900)
#: Issue 21: a main page a reader finishes (at 1280 px), and figure text of at least 12 px as shown.
MAX_MAIN_HEIGHT_PX = 25_000
MIN_TEXT_PX = 12.0
REPORTS = Path(__file__).resolve().parents[2] / "reports"

#: Debian's package installs the browser here (``apt-get install -y chromium``).
CHROMIUM = "/usr/bin/chromium"
#: Flags that work in a container without a display, a GPU or a network.
FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-extensions", "--disable-default-apps", "--mute-audio", "--hide-scrollbars")


class CDPError(RuntimeError):
    """The browser answered a command with an error, or did not answer in time."""


def find_chromium() -> str | None:
    """The Chromium executable: ``$CHROMIUM``, Debian's path, or one on ``PATH``."""
    for cand in (os.environ.get("CHROMIUM"), CHROMIUM, shutil.which("chromium"),
                 shutil.which("chromium-browser")):
        if cand and os.access(cand, os.X_OK):
            return cand
    return None


class Browser:
    """A headless Chromium and one page, driven over the DevTools pipe.

    Parameters
    ----------
    executable : str
        The browser binary.
    width, height : int
        Viewport [CSS px].

    Use as a context manager; :meth:`close` ends the browser (and only it).
    """

    def __init__(self, executable: str, *, width: int = 1280, height: int = 900, timeout: float = 30.0):
        self.timeout = timeout
        self._profile = tempfile.mkdtemp(prefix="cdp-profile-")
        to_child_r, self._to_child = os.pipe()
        self._from_child, from_child_w = os.pipe()

        def _fds() -> None:  # in the child: the pipe ends become fds 3 and 4 (inheritable)
            a = fcntl.fcntl(to_child_r, fcntl.F_DUPFD, 10)  # first out of the way of 3 and 4
            b = fcntl.fcntl(from_child_w, fcntl.F_DUPFD, 10)
            os.dup2(a, 3)
            os.dup2(b, 4)

        args = [executable, *FLAGS, f"--user-data-dir={self._profile}", "--remote-debugging-pipe",
                f"--window-size={width},{height}", "about:blank"]
        self.proc = subprocess.Popen(args, preexec_fn=_fds, close_fds=False, stdin=subprocess.DEVNULL,
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        os.close(to_child_r)
        os.close(from_child_w)
        self._id = 0
        self._replies: dict[int, dict] = {}
        self._events: queue.Queue = queue.Queue()
        self._cv = threading.Condition()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        self._stderr: list[bytes] = []
        threading.Thread(target=lambda: self._stderr.extend(self.proc.stderr), daemon=True).start()
        target = self.send("Target.createTarget", url="about:blank")["targetId"]
        self.session = self.send("Target.attachToTarget", targetId=target, flatten=True)["sessionId"]
        for domain in ("Page", "Runtime", "Log"):
            self.call(f"{domain}.enable")
        self.call("Emulation.setDeviceMetricsOverride", width=width, height=height,
                  deviceScaleFactor=1, mobile=False)

    # ------------------------------------------------------------------ transport
    def _read(self) -> None:
        buf = b""
        with os.fdopen(self._from_child, "rb", buffering=0) as f:
            while True:
                chunk = f.read(65536)
                if not chunk:
                    break
                buf += chunk
                *msgs, buf = buf.split(b"\0")
                for m in msgs:
                    msg = json.loads(m)
                    if "id" in msg:
                        with self._cv:
                            self._replies[msg["id"]] = msg
                            self._cv.notify_all()
                    else:
                        self._events.put(msg)
        with self._cv:  # the browser went away: wake every waiter
            self._replies[-1] = {}
            self._cv.notify_all()

    def send(self, method: str, session: str | None = None, **params) -> dict:
        """Send one command and wait for its reply's ``result``."""
        self._id += 1
        mid = self._id
        msg = {"id": mid, "method": method, "params": params}
        if session:
            msg["sessionId"] = session
        os.write(self._to_child, json.dumps(msg).encode() + b"\0")
        deadline = time.monotonic() + self.timeout
        with self._cv:
            while mid not in self._replies:
                left = deadline - time.monotonic()
                if left <= 0 or -1 in self._replies:
                    err = b"".join(self._stderr).decode(errors="replace")[-2000:]
                    raise CDPError(f"no reply to {method} (browser stderr: {err})")
                self._cv.wait(left)
            reply = self._replies.pop(mid)
        if "error" in reply:
            raise CDPError(f"{method}: {reply['error']}")
        return reply.get("result", {})

    def call(self, method: str, **params) -> dict:
        """A command to the page's session."""
        return self.send(method, self.session, **params)

    def events(self) -> list[dict]:
        """Every event received so far (and not yet returned)."""
        out = []
        while True:
            try:
                out.append(self._events.get_nowait())
            except queue.Empty:
                return out

    # ------------------------------------------------------------------ page
    def open(self, url: str) -> list[dict]:
        """Navigate and wait for the load event; return the events seen meanwhile."""
        self.call("Page.navigate", url=url)
        seen, deadline = [], time.monotonic() + self.timeout
        while time.monotonic() < deadline:
            try:
                ev = self._events.get(timeout=0.2)
            except queue.Empty:
                continue
            seen.append(ev)
            if ev.get("method") == "Page.loadEventFired":
                return seen
        raise CDPError(f"{url} did not finish loading in {self.timeout} s")

    def eval(self, expression: str):
        """Evaluate JavaScript in the page; its value (JSON-able), awaiting promises."""
        r = self.call("Runtime.evaluate", expression=expression, returnByValue=True, awaitPromise=True)
        if "exceptionDetails" in r:
            raise CDPError(f"JavaScript error: {r['exceptionDetails']}")
        return r["result"].get("value")

    def screenshot(self, path: Path, *, full_page: bool = False, scale: float = 1.0) -> Path:
        """Save the viewport (or the whole page, at ``scale``) as PNG, or JPEG if ``path`` ends in .jpg."""
        jpeg = Path(path).suffix.lower() in (".jpg", ".jpeg")
        params: dict = {"format": "jpeg", "quality": 70} if jpeg else {"format": "png"}
        if full_page:
            w, h = self.eval("[document.documentElement.scrollWidth, document.documentElement.scrollHeight]")
            params.update(captureBeyondViewport=True, clip={"x": 0, "y": 0, "width": w, "height": h,
                                                            "scale": scale})
        data = self.call("Page.captureScreenshot", **params)["data"]
        path = Path(path)
        path.write_bytes(base64.b64decode(data))
        return path

    def close(self) -> None:
        try:
            self.send("Browser.close")
        except (CDPError, OSError):
            pass
        try:
            self.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        for fd in (self._to_child,):
            try:
                os.close(fd)
            except OSError:
                pass
        shutil.rmtree(self._profile, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def console_errors(events: list[dict]) -> list[str]:
    """Console errors, uncaught exceptions and failed loads among CDP events."""
    out = []
    for ev in events:
        m, p = ev.get("method"), ev.get("params", {})
        if m == "Runtime.consoleAPICalled" and p.get("type") in ("error", "assert"):
            out.append("console." + p["type"] + ": " + " ".join(str(a.get("value", a.get("description")))
                                                             for a in p.get("args", [])))
        elif m == "Runtime.exceptionThrown":
            det = p.get("exceptionDetails", {})
            out.append(f"exception: {det.get('text')} {det.get('exception', {}).get('description', '')}".strip())
        elif m == "Log.entryAdded" and p.get("entry", {}).get("level") == "error":
            e = p["entry"]
            out.append(f"log ({e.get('source')}): {e.get('text')} {e.get('url', '')}".strip())
    return out


# --------------------------------------------------------------------------- the test
def _browser_or_skip() -> str:
    exe = find_chromium()
    if exe is None:
        msg = "chromium not found (Debian: apt-get install -y chromium); .ci/run installs it"
        if os.environ.get("FLEXSTUDY_REQUIRE_BROWSER") or os.environ.get("CI"):
            pytest.fail(msg + " -- required here ($FLEXSTUDY_REQUIRE_BROWSER or $CI is set)")
        pytest.skip(msg)
    return exe


_PAGE_FACTS = """(() => {
  const vw = document.documentElement.clientWidth;
  const images = [...document.images].map(i => ({
    alt: i.alt.slice(0, 80), complete: i.complete, natural: i.naturalWidth,
    shown: i.getBoundingClientRect().width}));
  const tables = [...document.querySelectorAll('table')].map((t, k) => {
    const r = t.getBoundingClientRect();
    const box = t.closest('.scroll');
    const ov = box ? getComputedStyle(box).overflowX : 'none';
    const br = box ? box.getBoundingClientRect() : null;
    return {k, caption: (t.closest('.tbl')?.querySelector('.caption')?.textContent || '').slice(0, 80),
            width: r.width, right: r.right, scroller: ['auto', 'scroll'].includes(ov),
            boxRight: br ? br.right : null, boxWidth: box ? box.clientWidth : null};
  });
  const column = document.querySelector('body > p').getBoundingClientRect().width;
  return {vw, column, height: document.documentElement.scrollHeight,
          pageWidth: document.documentElement.scrollWidth, images, tables,
          tocLinks: document.querySelectorAll('nav.toc a').length,
          headings: document.querySelectorAll('h2[id], h3[id]').length};
})()"""

_TOC_LANDING = """(async () => {
  const frame = () => new Promise(r => requestAnimationFrame(() => requestAnimationFrame(r)));
  const out = [];
  for (const a of document.querySelectorAll('nav.toc a')) {
    const href = a.getAttribute('href');
    const el = document.getElementById(decodeURIComponent(href.slice(1)));
    window.scrollTo(0, 0);
    await frame();
    a.click();
    await frame();
    const maxY = document.documentElement.scrollHeight - innerHeight;
    out.push({href, text: a.textContent, found: !!el, tag: el ? el.tagName : null,
              heading: el ? el.textContent : null, top: el ? el.getBoundingClientRect().top : null,
              y: scrollY, maxY, vh: innerHeight, hash: decodeURIComponent(location.hash)});
  }
  return out;
})()"""


def _landed(r: dict) -> bool:
    """The heading is at the top of the viewport (below its scroll margin), or the page is at its end
    and the heading is in view."""
    if not r["found"] or r["tag"] not in ("H1", "H2", "H3", "H4") or r["hash"] != r["href"]:
        return False
    at_top = -1.0 <= r["top"] <= 24.0
    at_end = r["y"] >= r["maxY"] - 1 and 0 <= r["top"] < r["vh"]
    return at_top or at_end


def _page_facts(exe: str, html: Path, shots: Path, stem: str) -> tuple[dict, list, list, tuple[Path, Path]]:
    with Browser(exe, width=VIEWPORT[0], height=VIEWPORT[1]) as b:
        events = b.open(html.resolve().as_uri())
        facts = b.eval(_PAGE_FACTS)
        top = b.screenshot(shots / f"{stem}_top.png")
        full = b.screenshot(shots / f"{stem}_full.jpg", full_page=True, scale=0.5)
        toc = b.eval(_TOC_LANDING)
        errors = console_errors(events + b.events())
    return facts, toc, errors, (top, full)


def _assert_fits_the_column(facts: dict) -> None:
    """No table wider than the text column, every figure's smallest text >= MIN_TEXT_PX on screen."""
    col = facts["column"]
    wide = [t for t in facts["tables"] if t["width"] > col + 0.5]
    assert wide == [], f"tables wider than the {col:.0f} px text column: {wide}"
    small = [i for i in facts["images"]
             if i["natural"] and i["shown"] / i["natural"] * MIN_FONT_PT / 72 * DPI < MIN_TEXT_PX]
    assert small == [], f"figures whose {MIN_FONT_PT} pt text is under {MIN_TEXT_PX} px as shown: {small}"


def test_report_html_in_chromium(reduced_report, tmp_path, capsys):
    exe = _browser_or_skip()
    html = reduced_report / "report.html"
    assert html.exists(), "the reduced study wrote no report.html"
    shots = Path(os.environ.get("FLEXSTUDY_SCREENSHOT_DIR", tmp_path))
    shots.mkdir(parents=True, exist_ok=True)
    facts, toc, errors, (top, full) = _page_facts(exe, html, shots, "report")
    with capsys.disabled():
        for p in (top, full):
            print(f"\nscreenshot: {p}", end="")
    _assert_fits_the_column(facts)

    assert errors == [], errors
    assert facts["images"], "no figure in the report"
    bad_img = [i for i in facts["images"] if not (i["complete"] and i["natural"] > 0)]
    assert bad_img == [], f"images not decoded: {bad_img}"
    small = [i for i in facts["images"] if i["shown"] < MIN_SCALE * i["natural"] - 0.5]
    assert small == [], f"figures shown below {MIN_SCALE:.0%} of their size (fonts illegible): {small}"
    assert facts["tocLinks"] >= 10 and facts["tocLinks"] == len(toc)
    missed = [r for r in toc if not _landed(r)]
    assert missed == [], f"table-of-contents links that do not land on their heading: {missed}"
    assert all(r["heading"].startswith(r["text"]) for r in toc)
    vw = facts["vw"]
    assert facts["pageWidth"] <= vw, f"the page scrolls sideways: {facts['pageWidth']} px > {vw} px"
    for t in facts["tables"]:
        wide = t["right"] > vw + 0.5 or (t["boxWidth"] is not None and t["width"] > t["boxWidth"] + 0.5)
        if wide:
            assert t["scroller"] and t["boxRight"] <= vw + 0.5, f"table wider than the viewport, no scroll: {t}"
    assert (top.stat().st_size > 10_000) and (full.stat().st_size > top.stat().st_size)


def test_the_browser_client_reports_console_errors(tmp_path):
    """The check above would pass on a page it cannot see: make it see an error."""
    exe = _browser_or_skip()
    page = tmp_path / "broken.html"
    page.write_text('<!DOCTYPE html><html><body><img src="missing.png">'
                    "<script>console.error('boom'); undefined_function();</script></body></html>")
    with Browser(exe) as b:
        events = b.open(page.resolve().as_uri())
        time.sleep(0.2)
        errors = console_errors(events + b.events())
        decoded = b.eval("[...document.images].every(i => i.naturalWidth > 0)")
    assert any("boom" in e for e in errors) and any("undefined_function" in e for e in errors), errors
    assert decoded is False


@pytest.mark.parametrize("page", ["report.html", "appendix.html"])
def test_committed_default_report_reads_in_one_sitting(page, tmp_path):
    """The default study's pages as committed (what a reader opens): the main page within
    MAX_MAIN_HEIGHT_PX at 1280 px, every table within the text column, figure text legible, the
    contents links landing, and no console error on either page."""
    exe = _browser_or_skip()
    html = REPORTS / page
    assert html.exists(), f"{html} is missing: make report writes it"
    facts, toc, errors, _ = _page_facts(exe, html, tmp_path, page.removesuffix(".html"))
    assert errors == [], errors
    if page == "report.html":
        assert facts["height"] <= MAX_MAIN_HEIGHT_PX, f"the main page is {facts['height']} px tall"
    assert facts["tocLinks"] >= 5 and all(_landed(r) for r in toc)
    _assert_fits_the_column(facts)
