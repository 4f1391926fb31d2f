"""CI gate: ``python -m verify check`` fails unless every required certificate holds.

:func:`check` runs the ``certificates`` stage into the report directory (the
runner skips it when its stamp is up to date), reads
``tables/certificates.csv`` and returns 1 if

* the stage cannot be run or the table cannot be read or has other columns,
* the table does not contain exactly the required certificates listed in
  :data:`verify.stage_certificates.REQUIRED` (none may go missing), or
* any row with ``required = yes`` does not have ``holds = yes``;

it prints each required certificate with PASS/FAIL and, for a failure, the
solver status and the float and exact re-check results. Otherwise it returns 0.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TextIO

import pandas as pd

from design.params import Study

__all__ = ["check", "evaluate", "TABLE"]

#: The table the gate reads, relative to the report directory.
TABLE = "tables/certificates.csv"


def _fail(msg: str, stream: TextIO) -> int:
    print(f"verify check: FAIL: {msg}", file=stream)
    return 1


def check(study: Study, out: str | Path, *, progress: bool = False,
          stream: TextIO | None = None) -> int:
    """Run (or reuse) the certificates stage and return the gate's exit code.

    Parameters
    ----------
    study : Study
    out : str or Path
        Report directory.
    progress : bool
        Passed to the stage.
    stream : file-like, optional
        Where the verdict is printed (default ``sys.stdout``).

    Returns
    -------
    int
        0 if every required certificate holds, else 1.
    """
    from verify.pipeline import run_stage

    stream = stream or sys.stdout
    out = Path(out)
    try:
        run_stage("certificates", study, out, progress=progress)
    except Exception as exc:  # any failure to produce the table is a failed gate
        return _fail(f"the certificates stage did not run: {type(exc).__name__}: {exc}", stream)
    try:
        df = pd.read_csv(out / TABLE, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as exc:
        return _fail(f"cannot read {TABLE}: {exc}", stream)
    return evaluate(df, stream=stream)


def evaluate(df: pd.DataFrame, *, stream: TextIO | None = None) -> int:
    """The gate's verdict on a certificates table (all cells as strings).

    Returns
    -------
    int
        0 if the table has the expected columns, exactly the required rows of
        :data:`verify.stage_certificates.REQUIRED`, and each holds; else 1.
    """
    from verify.stage_certificates import COLUMNS, REQUIRED

    stream = stream or sys.stdout
    if list(df.columns) != list(COLUMNS):
        return _fail(f"{TABLE} has columns {list(df.columns)}, expected {list(COLUMNS)}", stream)
    req = df[df["required"] == "yes"]
    bad_flags = df[~df["required"].isin(["yes", "no"]) | ~df["holds"].isin(["yes", "no"])]
    if len(bad_flags):
        return _fail(f"{len(bad_flags)} row(s) with holds/required not yes/no", stream)
    code = 0
    dup = req.duplicated(subset=["certificate", "model", "controller", "reading"], keep=False)
    if dup.any():
        code = _fail(f"{int(dup.sum())} duplicated required row(s) in {TABLE}", stream)
    if len(req) != len(REQUIRED):
        code = _fail(f"{len(req)} required certificate row(s) in {TABLE}, expected {len(REQUIRED)}",
                     stream)
    for _, r in req.iterrows():
        ok = r["holds"] == "yes"
        head = f"{'PASS' if ok else 'FAIL'}  {r['reading']}/{r['controller']} on {r['model']}, " \
               f"alpha in {r['alpha_range']}: {r['certificate']}"
        print(head, file=stream)
        if not ok:
            code = 1
            print(f"      solver {r['solver']} status {r['solver_status']}; float check: "
                  f"{r['float_check']}; exact check: {r['exact_check']}", file=stream)
    others = df[(df["required"] == "no") & (df["holds"] == "no")]
    print(f"verify check: {'OK' if code == 0 else 'FAIL'}: {len(req)} required certificate(s), "
          f"{int((req['holds'] == 'yes').sum())} hold; {len(others)} not-required row(s) do not "
          "hold (reported, not gated)", file=stream)
    return code
