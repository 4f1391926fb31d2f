"""Atomic, canonical writing of report artefacts (tables, figures, text).

Every artefact is written to a temporary file in its target directory and
renamed over the target, so an interrupted run never leaves a partial file.
Tables are canonical: fixed column order (the DataFrame's), ``%.10g`` floats,
``-0`` and values below 1e-12 in magnitude written as ``0``, ``\\n`` line ends.
"""

from __future__ import annotations

import hashlib
import io
import os
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd

__all__ = ["write_atomic", "canonical_csv", "write_table", "figure_png", "FLOAT_FORMAT"]

FLOAT_FORMAT = "%.10g"
_TINY = 1e-12


def write_atomic(path: str | Path, data: bytes) -> str:
    """Write ``data`` to ``path`` atomically; return its SHA-256 hex digest.

    Raises
    ------
    OSError
        If the directory cannot be created or written; the target is untouched.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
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


def figure_png(fig) -> bytes:
    """Render a matplotlib figure to PNG bytes without timestamps or software tags."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()
