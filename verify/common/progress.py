"""Progress of long work: a tqdm bar in a terminal, whole tagged lines under ``make -j2`` (issue 20).

Three modes, chosen by the environment variable :data:`ENV` (``FLEXSTUDY_PROGRESS``):

``bar``
    tqdm bars on stderr (the default when stderr is a terminal): ``python -m verify run
    sweep`` or a library call in a terminal or a notebook.
``lines``
    Every report is one whole line, tagged with the stage (``[sweep] noisy sweep: 40%
    80/201 alpha [00:12<00:18]``), at most one per bar every :data:`LINE_INTERVAL_S`
    seconds, plus a heartbeat (stage, time elapsed, the time the stage took last time)
    when a stage has printed nothing for :data:`HEARTBEAT_S` seconds. The Makefile runs
    the stages in this mode: under ``make -j2`` two stages write to one terminal, and
    tqdm's carriage-return redraws would overwrite each other; whole lines, each written
    in one call, never interleave.
``off``
    Nothing (the default when stderr is not a terminal, e.g. the test suite).

:class:`WholeLines` is the stream that turns any tqdm bar -- those of the study's
modules included, which know nothing of this -- into such lines; ``python -m verify``
installs it as ``sys.stderr`` (and ``sys.stdout``) in ``lines`` mode (:func:`stage_output`).
:func:`bar` is what the library calls (:func:`verify.api.certify`,
:func:`verify.api.robustness_margin`) use: ``progress=None`` shows a bar only for work that
lasts longer than :data:`AUTO_DELAY_S`, ``True`` always, ``False`` never.
"""

from __future__ import annotations

import contextlib
import io
import json
import math
import os
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, TextIO

__all__ = ["ENV", "MODES", "LINE_INTERVAL_S", "HEARTBEAT_S", "AUTO_DELAY_S", "mode", "bar",
           "WholeLines", "stage_output", "format_seconds"]

#: Environment variable choosing the mode.
ENV = "FLEXSTUDY_PROGRESS"
#: The modes (module docstring).
MODES = ("bar", "lines", "off")
#: ``lines`` mode: at most one line per bar in this many seconds [s].
LINE_INTERVAL_S = 10.0
#: ``lines`` mode: a heartbeat line after this many silent seconds [s].
HEARTBEAT_S = 15.0
#: ``progress=None``: a bar appears only once the work has lasted this long [s].
AUTO_DELAY_S = 5.0


def mode() -> str:
    """The progress mode: :data:`ENV` if set, else ``"bar"`` on a terminal, else ``"off"``.

    Raises
    ------
    ValueError
        If :data:`ENV` is set to anything but one of :data:`MODES`.
    """
    env = os.environ.get(ENV, "").strip()
    if env:
        if env not in MODES:
            raise ValueError(f"{ENV} must be one of {', '.join(MODES)}, got {env!r}")
        return env
    try:
        tty = sys.stderr.isatty()
    except (AttributeError, ValueError):  # a closed or replaced stream
        tty = False
    return "bar" if tty and not os.environ.get("CI") else "off"


def _in_notebook() -> bool:
    shell = sys.modules.get("IPython")
    get = getattr(shell, "get_ipython", None)
    ip = get() if callable(get) else None
    return ip is not None and type(ip).__name__ == "ZMQInteractiveShell"


def bar(total: float | None = None, desc: str = "", *, progress: bool | None = None,
        unit: str = "it", **kwargs: Any):
    """A tqdm bar for ``total`` steps, on or off as ``progress`` says.

    Parameters
    ----------
    total : float, optional
        Number of steps (None: a counter without an ETA).
    desc : str
        What is running (shown before the bar).
    progress : bool or None
        True: shown at once; False: never; None: shown in a terminal or a notebook
        (:func:`mode` not ``"off"``) once the work has lasted :data:`AUTO_DELAY_S`.
    unit : str
        What a step is.
    **kwargs
        Further tqdm options.

    Returns
    -------
    tqdm.tqdm
        Use as a context manager or close it; ``update(n)``, ``set_postfix_str(s)``.
    """
    from tqdm import tqdm

    if progress is None:
        show = mode() != "off" or _in_notebook()
        kwargs.setdefault("delay", AUTO_DELAY_S)
    else:
        show = bool(progress)
    if show and mode() == "lines":
        kwargs.setdefault("mininterval", LINE_INTERVAL_S)
        kwargs.setdefault("ascii", True)
        kwargs.setdefault("ncols", 100)
    return tqdm(total=total, desc=desc, unit=unit, disable=not show, file=sys.stderr,
                dynamic_ncols=False, **kwargs)


def format_seconds(s: float) -> str:
    """``"2 min 05 s"`` or ``"8.3 s"``."""
    if not math.isfinite(s):
        return "?"
    if s < 60:
        return f"{s:.1f} s"
    m, sec = divmod(int(round(s)), 60)
    return f"{m} min {sec:02d} s" if m < 60 else f"{m // 60} h {m % 60:02d} min"


class WholeLines(io.TextIOBase):
    """A text stream that writes only whole lines, each tagged with ``prefix``.

    A line ended by ``\\n`` goes out at once; text ended by ``\\r`` (a tqdm redraw) is a
    status, and the latest status goes out as a line at most every ``interval`` seconds
    (the first at once; a bar's last state when it closes). Each line is one ``write``
    and ``flush`` of the underlying stream, so two processes sharing a terminal never cut
    each other's lines.

    Parameters
    ----------
    out : text stream
        Where the lines go (the original ``sys.stderr``).
    prefix : str
        Put before every line that does not already start with it (``"[sweep] "``).
    interval : float
        Seconds between two status lines [s].
    clock : callable
        Monotonic clock [s] (a test's own).

    Examples
    --------
    >>> out = io.StringIO()
    >>> w = WholeLines(out, "[demo] ", interval=10.0, clock=lambda: 0.0)
    >>> _ = w.write("\\rstep 1/3\\rstep 2/3\\rstep 3/3\\n")  # a bar's three redraws, then its close
    >>> _ = w.write("[demo] done\\n")
    >>> print(out.getvalue(), end="")
    [demo] step 1/3
    [demo] step 3/3
    [demo] done
    """

    def __init__(self, out: TextIO, prefix: str, *, interval: float = LINE_INTERVAL_S,
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__()
        self._out, self._prefix, self._interval, self._clock = out, prefix, float(interval), clock
        self._buf = ""
        self._after_cr = False
        self._last_text = ""
        self._status_at = -math.inf
        self.last_line_at = clock()
        self._lock = threading.Lock()

    # a text stream's plumbing
    def writable(self) -> bool:
        return True

    def isatty(self) -> bool:
        return False

    @property
    def encoding(self) -> str:  # type: ignore[override]
        return getattr(self._out, "encoding", None) or "utf-8"

    def fileno(self) -> int:
        return self._out.fileno()

    def write(self, s: str) -> int:
        with self._lock:
            self._buf += s
            while True:
                cut = [i for i in (self._buf.find("\n"), self._buf.find("\r")) if i >= 0]
                if not cut:
                    break
                i = min(cut)
                seg, end, self._buf = self._buf[:i], self._buf[i], self._buf[i + 1:]
                if seg.strip() and (end == "\n" or self._due()):
                    self._emit(seg, status=end == "\r" or self._after_cr)
                self._after_cr = end == "\r"
            # a redraw is written as "\r" + status: show it now if one is due, not at the next one
            if self._after_cr and self._buf.strip() and self._due():
                self._emit(self._buf, status=True)
        return len(s)

    def _due(self) -> bool:
        return self._clock() - self._status_at >= self._interval

    def line(self, text: str) -> None:
        """Write ``text`` as one tagged line now."""
        with self._lock:
            self._emit(text)

    def _emit(self, seg: str, *, status: bool = False) -> None:
        text = seg.strip()
        if not text.startswith(self._prefix.strip()):
            text = self._prefix + text
        if status:
            self._status_at = self._clock()
            if text == self._last_text:  # a bar's last state, already shown
                return
        self._out.write(text + "\n")
        self._out.flush()
        self._last_text = text
        self.last_line_at = self._clock()

    def flush(self) -> None:
        self._out.flush()


def _timing_path(out: Path, stage: str) -> Path:
    return out / "logs" / "timing" / f"{stage}.json"


def _last_seconds(out: Path, stage: str) -> float | None:
    try:
        s = float(json.loads(_timing_path(out, stage).read_text())["seconds"])
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return s if math.isfinite(s) and s > 0 else None


def record_seconds(out: Path, stage: str, seconds: float) -> None:
    """Remember how long ``stage`` took (``<out>/logs/timing/<stage>.json``: a log, in no stamp)."""
    from verify.common.io import write_atomic

    p = _timing_path(out, stage)
    try:
        p.parent.mkdir(parents=True, exist_ok=True)
        write_atomic(p, (json.dumps({"stage": stage, "seconds": round(float(seconds), 1)}) + "\n").encode())
    except OSError:
        pass  # a timing hint is never worth failing a stage for


def heartbeat_text(stage: str, elapsed: float, last: float | None) -> str:
    """``"[design] running: 40.0 s elapsed, about 25.0 s left (it took 1 min 05 s last time)"``."""
    text = f"[{stage}] running: {format_seconds(elapsed)} elapsed"
    if last is not None:
        left = last - elapsed
        text += (f", about {format_seconds(left)} left" if left > 0 else ", longer than last time") + \
            f" (it took {format_seconds(last)} last time)"
    return text


@contextlib.contextmanager
def stage_output(stage: str | None, out: Path, *, heartbeat: float = HEARTBEAT_S) -> Iterator[str]:
    """Route this process's output for ``stage`` as :func:`mode` says; yields the mode.

    In ``lines`` mode ``sys.stderr`` and ``sys.stdout`` become :class:`WholeLines` tagged
    ``[stage]`` and a daemon thread writes a heartbeat after ``heartbeat`` silent seconds,
    with the time the stage took last time (read from and, on success, written to
    ``<out>/logs/timing/``) as its ETA. In the other modes nothing changes. The streams are
    restored on exit.
    """
    m = mode()
    if m != "lines" or stage is None:
        yield m
        return
    old_err, old_out = sys.stderr, sys.stdout
    err = WholeLines(old_err, f"[{stage}] ")
    outw = WholeLines(old_out, f"[{stage}] ")
    last = _last_seconds(out, stage)
    t0 = time.monotonic()
    stop = threading.Event()

    def beat() -> None:
        while not stop.wait(min(1.0, heartbeat / 4)):
            quiet = time.monotonic() - max(err.last_line_at, outw.last_line_at)
            if quiet >= heartbeat:
                err.line(heartbeat_text(stage, time.monotonic() - t0, last))

    th = threading.Thread(target=beat, name=f"progress-{stage}", daemon=True)
    sys.stderr, sys.stdout = err, outw
    th.start()
    try:
        yield m
    finally:
        stop.set()
        th.join(timeout=2.0)
        sys.stderr, sys.stdout = old_err, old_out
