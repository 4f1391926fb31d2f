"""CI gate: ``python -m verify check`` fails unless every required certificate holds.

:func:`check` runs the ``certificates`` stage into the report directory (the
runner skips it when its stamp is up to date), reads
``tables/certificates.csv`` and returns 1 if

* the stage cannot be run or the table cannot be read or has other columns,
* the table does not contain exactly the required certificates of
  :func:`verify.required.required_set` (none may go missing or be relabelled),
* a row claims to hold without passing re-checks, or
* a required certificate does not hold;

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
    from verify.pipeline import run_all

    stream = stream or sys.stdout
    out = Path(out)
    try:
        run_all(study, out, progress=progress, stages=["certificates"])
    except Exception as exc:  # any failure to produce the table is a failed gate
        return _fail(f"the certificates stage did not run: {type(exc).__name__}: {exc}", stream)
    try:
        df = pd.read_csv(out / TABLE, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as exc:
        return _fail(f"cannot read {TABLE}: {exc}", stream)
    return evaluate(df, stream=stream)


def evaluate(df: pd.DataFrame, *, stream: TextIO | None = None) -> int:
    """The gate's verdict on a certificates table (all cells as strings).

    The required set is derived from the study definition
    (:func:`verify.required.required_set`), not from the table's ``required``
    column: every required (kind, controller) must appear exactly once, be marked
    required, and hold; no other row may be marked required; and a row that says
    it holds must carry passing re-checks (``float_check`` and ``exact_check``
    "pass", solver status ``optimal`` for a solved LMI).

    Returns
    -------
    int
        0 if all of that is so; else 1.
    """
    from verify.required import COLUMNS, required_set

    stream = stream or sys.stdout
    if list(df.columns) != list(COLUMNS):
        return _fail(f"{TABLE} has columns {list(df.columns)}, expected {list(COLUMNS)}", stream)
    bad_flags = df[~df["required"].isin(["yes", "no"]) | ~df["holds"].isin(["yes", "no"])]
    if len(bad_flags):
        return _fail(f"{len(bad_flags)} row(s) with holds/required not yes/no", stream)
    code = 0
    key = df["kind"] + "|" + df["reading"] + "/" + df["controller"]
    want = {f"{k}|{lab}" for k, lab in required_set()}
    for k in sorted(want):
        n = int((key == k).sum())
        if n != 1:
            code = _fail(f"required certificate {k.replace('|', ' of ')} appears {n} time(s) in "
                         f"{TABLE}, expected once", stream)
    marked = set(key[df["required"] == "yes"])
    for k in sorted(marked - want):
        code = _fail(f"row {k.replace('|', ' of ')} is marked required but is not in the study's "
                     "required set", stream)
    for k in sorted(want - marked):
        if (key == k).any():
            code = _fail(f"required certificate {k.replace('|', ' of ')} is not marked required", stream)
    holding = df[df["holds"] == "yes"]
    for _, r in holding.iterrows():
        lmi_row = r["solver_status"] not in ("n/a",)
        ok = r["float_check"].startswith("pass") and (
            r["exact_check"].startswith("pass") or r["exact_check"].startswith("n/a"))
        if lmi_row:
            ok = ok and r["solver_status"] == "optimal"
        if not ok:
            code = _fail(f"row {r['kind']} of {r['reading']}/{r['controller']} says it holds but its "
                         f"checks do not (solver {r['solver_status']}, float {r['float_check']}, "
                         f"exact {r['exact_check'][:60]})", stream)
    req = df[key.isin(want)]
    for _, r in req.iterrows():
        ok = r["holds"] == "yes"
        head = f"{'PASS' if ok else 'FAIL'}  {r['kind']}: {r['reading']}/{r['controller']} on " \
               f"{r['model']}, alpha in {r['alpha_range']}: {r['certificate']}"
        print(head, file=stream)
        if not ok:
            code = 1
            print(f"      solver {r['solver']} status {r['solver_status']}; float check: "
                  f"{r['float_check']}; exact check: {r['exact_check']}", file=stream)
    others = df[~key.isin(want) & (df["holds"] == "no")]
    print(f"verify check: {'OK' if code == 0 else 'FAIL'}: {len(req)} required certificate(s) of "
          f"{len(want)}, {int((req['holds'] == 'yes').sum())} hold; {len(others)} other row(s) do not "
          "hold (reported, not gated)", file=stream)
    return code
