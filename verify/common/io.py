"""Atomic, canonical writing of report artefacts (tables, figures, text), and the locks around it.

Every artefact is written to a temporary file ``.<name>.<8 hex>.tmp`` in its
target directory and renamed over the target, so an interrupted run never
leaves a partial file. A run killed outright (SIGKILL) can leave such a
temporary file behind; :func:`remove_stale_temps` removes the ones named after
given targets, and the stage runner calls it for every file a stage writes --
while it holds that stage's exclusive lock (:func:`locked`), so the temporary
file it removes can belong to no live writer (a second run of the same stage
waits for the lock; other stages' files are never touched).
Files are created with mode ``0666`` less the umask, as ``open()`` would.
Tables are canonical: fixed column order (the DataFrame's), ``%.10g`` floats,
``-0`` and values below 1e-12 in magnitude written as ``0``, ``\\n`` line ends.
"""

from __future__ import annotations

import fcntl
import hashlib
import io
import os
import re
import secrets
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = [
    "write_atomic", "remove_stale_temps", "temp_name_pattern", "canonical_csv", "write_table",
    "figure_png", "locked", "FLOAT_FORMAT",
]

FLOAT_FORMAT = "%.10g"
_TINY = 1e-12
# 8 characters: our own hex names, and the [a-z0-9_] names that tempfile.mkstemp
# gave before, so leftovers of either are recognised.
_TMP_MIDDLE = "[a-z0-9_]{8}"
_TMP_SUFFIX = ".tmp"


def temp_name_pattern(name: str) -> re.Pattern[str]:
    """Regular expression matching the temporary files of target file ``name``."""
    return re.compile(rf"\.{re.escape(name)}\.{_TMP_MIDDLE}{re.escape(_TMP_SUFFIX)}")


def _open_temp(path: Path) -> tuple[int, Path]:
    """Create a new temporary file beside ``path``; return its descriptor and path.

    ``O_EXCL`` so that an existing file (or a symlink planted there) is never
    reused; mode ``0o666`` so that the umask decides the final permissions,
    as for any file the user creates (``mkstemp`` would force ``0o600``).
    """
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = path.with_name(f".{path.name}.{secrets.token_hex(4)}{_TMP_SUFFIX}")
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"no free temporary name beside {str(path)!r} after 100 tries")


def remove_stale_temps(paths: Iterable[str | Path]) -> list[Path]:
    """Remove leftover temporary files of the given target files; return those removed.

    Only files named ``.<target name>.<8 characters>.tmp`` in each target's own
    directory are touched: a concurrent stage writing *other* targets in the same
    directory is not disturbed. A concurrent writer of the *same* targets would be
    (its in-flight temporary file looks like a leftover): the caller must hold the
    lock that keeps such writers out (the stage runner holds the stage's
    exclusive :func:`locked` lock).

    Parameters
    ----------
    paths : iterable of str or Path
        Target files (they need not exist).
    """
    removed = []
    by_dir: dict[Path, set[str]] = {}
    for p in map(Path, paths):
        by_dir.setdefault(p.parent, set()).add(p.name)
    for d, names in sorted(by_dir.items()):
        try:
            entries = sorted(os.listdir(d))
        except (FileNotFoundError, NotADirectoryError):
            continue
        pats = [temp_name_pattern(n) for n in sorted(names)]
        for e in entries:
            if e.startswith(".") and any(pat.fullmatch(e) for pat in pats):
                try:
                    (d / e).unlink()
                except FileNotFoundError:  # removed meanwhile by another cleaner
                    continue
                removed.append(d / e)
    return removed


def write_atomic(path: str | Path, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically; return its SHA-256 hex digest.

    The file gets mode ``0o666`` less the process umask.

    Raises
    ------
    OSError
        If the directory cannot be created or written; the target is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = _open_temp(path)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return hashlib.sha256(data).hexdigest()


def _clean_float(x: float) -> float:
    if not np.isfinite(x):
        return x
    if abs(x) < _TINY:
        return 0.0
    return float(FLOAT_FORMAT % x) or 0.0


def canonical_csv(df: pd.DataFrame) -> bytes:
    """Serialise a table canonically (see module docstring)."""
    out = df.copy()
    for col in out.columns:
        if pd.api.types.is_float_dtype(out[col]):
            out[col] = out[col].map(_clean_float)
    buf = io.StringIO()
    out.to_csv(buf, index=False, float_format=FLOAT_FORMAT, lineterminator="\n", na_rep="")
    return buf.getvalue().encode("utf-8")


def write_table(df: pd.DataFrame, path: str | Path) -> str:
    """Write ``df`` canonically and atomically to ``path``; return its hash."""
    return write_atomic(path, canonical_csv(df))


#: Resolution every report figure is saved at [dots per inch] (:mod:`verify.report.figstyle`
#: chooses the fonts for it).
FIGURE_DPI = 110


def figure_png(fig) -> bytes:
    """Render a matplotlib figure to PNG bytes without timestamps or software tags."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=FIGURE_DPI, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()



@contextmanager
def locked(path: str | Path, *, shared: bool = False,
           on_wait: Callable[[], None] | None = None) -> Iterator[None]:
    """Hold an advisory lock on ``path`` (``fcntl.flock``) for the block.

    Exclusive by default; ``shared`` locks admit each other and exclude an
    exclusive one. If the lock is held elsewhere, ``on_wait()`` is called once
    (to say so) and the call blocks until it is free; a signal interrupts the
    wait as any other. The lock file is created when missing and never removed
    (two processes could then lock two different files of the same name); the
    lock goes with the process, so a killed holder leaves nothing to clean up.

    Raises
    ------
    OSError
        If the lock file cannot be created.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_CLOEXEC", 0), 0o666)
    try:
        op = fcntl.LOCK_SH if shared else fcntl.LOCK_EX
        try:
            fcntl.flock(fd, op | fcntl.LOCK_NB)
        except BlockingIOError:
            if on_wait is not None:
                on_wait()
            fcntl.flock(fd, op)
        yield
    finally:
        os.close(fd)  # releases the lock
