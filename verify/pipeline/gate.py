"""CI gate: ``python -m verify check`` fails unless every required certificate holds -- and is proved.

:func:`check` runs the ``certificates`` stage into the report directory (the
runner skips it when its stamp is up to date), then :func:`verify_report` judges
what is on disk without a solver and without trusting the table:

1. the table (:func:`evaluate`): the expected columns; exactly the required
   certificates of :func:`verify.study.required.required_set` -- derived from the study
   definition, not from the ``required`` column -- each once, marked required and
   holding; no other row marked required; a holding row with passing re-checks;
2. every row that says it holds has a proof artefact (:mod:`verify.certify.proofs`) that
   * re-runs: the exact check of every proof passes from the artefact alone
     (:func:`verify.certify.proofs.check_artefact`), at the printed margin and with the
     printed bounds substituted;
   * is about the row: the same kind, controller, model and interval;
   * is about the study: the row's model and controller are rebuilt from the
     study (:mod:`verify.certify.rows`) and the proof is checked on *their* system data,
     not on its own: data equal to the rebuilt loop entry by entry (exactly, as
     binary floats) were proved by the check above; data that differ anywhere (a
     proof posed on another system, or the loop rebuilt on another BLAS kernel)
     are replaced by the rebuilt loop's, exactly, and the proof's P and multipliers
     must prove that at the printed margin -- so no tolerance is needed, and the
     one that is used is the proof's own margin. A refusal names the first entry
     that differs. The fixed parameters (supply weights, nu, the residual index
     delta, the sector) are re-derived and must be equal exactly. For sampled rows
     the cells must cover the interval and each cell's hypothesis (delta, the tail's
     constants) is re-derived from the rebuilt loop in ball arithmetic and compared
     exactly (:mod:`verify.certify.sampled_proof`);
   * says what the row says: the certificate text is rendered again from the
     artefact's fields (:func:`verify.certify.claims.render`) and must equal the table's,
     each printed bound must be the value the proof substituted, and the derived
     numbers (an L2 gain, a growth rate) are recomputed from the proved ones; the
     bounded-real row's sup of the norm over the alpha grid is recomputed on the
     rebuilt loop and must be the printed one, and at most the proved gamma;
   and the table's ``margin``, ``exact_check`` (and for sampled rows the rows of
   ``tables/sampled_cells.csv``) must agree with it;
3. the optimised designs the rows are about are not taken from
   ``tables/design.json`` on trust (:func:`verify.study.design_check.design_problems`):
   inside the config's bounds, the same in ``design.csv``, and what the design
   model rebuilt from the config gives at those values (a design of another noise
   power, plant or limits is refused);
4. (:func:`check` only) every stage's stamp is sealed for the current config, code
   and upstream outputs (:func:`stale_stages`): no table of the report describes
   an older design or config.

:func:`evaluate` without the :class:`Findings` of step 2 refuses every holding
row: a table's flags are never evidence. It prints each required certificate with
PASS/FAIL and every problem found, and returns 1 if there is any, else 0. Nothing
here solves an optimisation problem for a proof; rebuilding the study's
controllers runs the corrected reading's H-infinity *synthesis* (the design, a
3-state LMI), whose solver noise from one BLAS kernel to another a proof's margin
must absorb (step 2).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
from collections.abc import Mapping
from fractions import Fraction
from pathlib import Path
from typing import Any, TextIO

import numpy as np
import pandas as pd

from design import interrupts, registry
from design.params import Study

__all__ = ["check", "judge", "evaluate", "verify_report", "verify_proofs", "stale_stages", "Findings",
           "TABLE", "CELLS",
           "NORM_RTOL"]

#: The table the gate reads, relative to the report directory.
TABLE = "tables/certificates.csv"
#: The cells table of the sampled-data certificates.
CELLS = "tables/sampled_cells.csv"
#: Relative agreement asked of the bounded-real row's printed sup of the norm over the alpha
#: grid (8 digits, a float diagnostic) with the gate's recomputation on the rebuilt loop: the
#: loop rebuilt on another BLAS kernel differs by the H-infinity synthesis' solver noise
#: (measured: 1.7e-8 relative, OPENBLAS_CORETYPE=Sandybridge vs SkylakeX) and the norm's
#: bisection stops at 1e-10; a printed value off by more is not the study's.
NORM_RTOL = 1e-6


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
        0 if every required certificate holds and every holding row is proved, else 1.
    """
    from verify.pipeline.runner import read_stamp, run_all, stage_locks

    stream = stream or sys.stdout
    out = Path(out)
    try:
        run_all(study, out, progress=progress, stages=["certificates"])
    except Exception as exc:  # any failure to produce the table is a failed gate
        interrupts.raise_if_signalled()  # a signal a library turned into an error
        return _fail(f"the certificates stage did not run: {type(exc).__name__}: {exc}", stream)
    # judged under shared locks: no other run replaces what is being judged meanwhile
    with stage_locks(out, shared=("design", "certificates")):
        code = verify_report(study, out, stream=stream)
        stale = stale_stages(study, out)
    for msg in stale:
        code = _fail(msg, stream)
    made = (read_stamp(out, "certificates") or {}).get("blas_kernel")
    here = os.environ.get("OPENBLAS_CORETYPE", "")
    if code and made is not None and made != here:
        # the loop rebuilt here differs from the stage's by the solvers' noise on this kernel: a
        # proof with no margin to spare for it is refused (honestly), not only a forged one
        print(f"verify check: note: the certificates were computed with OPENBLAS_CORETYPE={made or '(auto)'} "
              f"and are judged with OPENBLAS_CORETYPE={here or '(auto)'}; re-run the gate on the kernel the "
              "report was made with to tell a proof of another system from the solvers' noise", file=stream)
    return code


def stale_stages(study: Study, out: str | Path) -> list[str]:
    """Stages of ``out`` whose stamp does not seal their outputs for the current inputs.

    A stamp is sealed with the stage key (config sections, upstream outputs, code,
    versions: :func:`verify.pipeline.runner.stamp_valid`); the tables of a stage whose seal
    fails are not those of this config and these designs -- e.g. simulation, sweep and
    Monte Carlo tables left from an older ``tables/design.json``. Stages without a
    stamp are not judged (not run here).
    """
    from verify.pipeline import runner as pipeline

    out = Path(out)
    found = []
    for name in pipeline.stage_order():
        st = pipeline.read_stamp(out, name)
        if st is None:
            continue
        try:
            key = pipeline.stage_key(pipeline.STAGES[name], study, out)
        except RuntimeError as exc:
            found.append(f"stage {name!r}: {exc}")
            continue
        why = pipeline.stamp_valid(st, name, key, out)
        if why:
            found.append(f"stage {name!r}: its outputs are not those of this config and its upstream "
                         f"outputs ({why}): run `python -m verify all` (or `make report`)")
    return found


def judge(study: Study, out: str | Path, *, cache: dict | None = None
          ) -> tuple[int, str, pd.DataFrame]:
    """The gate's verdict on ``out`` as it is on disk: (exit code, printed verdict, per-row table).

    The table has one row per row of ``tables/certificates.csv``: ``kind, reading,
    controller, required, holds`` (what the table says), ``proved`` (``yes`` only for
    a holding row whose proof the gate checked and found nothing wrong with) and
    ``problems`` (what it found; ``; ``-separated). What the report prints
    (:mod:`verify.pipeline.stages.gate`).
    """
    import io

    buf = io.StringIO()
    code = verify_report(study, out, stream=buf, cache=cache, _findings=(box := {}))
    cols = ["kind", "reading", "controller", "required", "holds", "proved", "problems"]
    df, fnd = box.get("df"), box.get("findings")
    if df is None:
        return code, buf.getvalue(), pd.DataFrame(columns=cols)
    rows = []
    for _, r in df.iterrows():
        k = f"{r['kind']}|{r['reading']}/{r['controller']}"
        probs = list(fnd.get(k, [])) if fnd is not None else ["not proved (no evidence)"]
        if fnd is not None and r["holds"] == "yes" and fnd.general and r["reading"] == "optimised":
            probs += fnd.general
        ok = r["holds"] == "yes" and fnd is not None and k in fnd.checked and not probs
        rows.append({"kind": r["kind"], "reading": r["reading"], "controller": r["controller"],
                     "required": r["required"], "holds": r["holds"], "proved": "yes" if ok else "no",
                     "problems": "; ".join(probs)})
    return code, buf.getvalue(), pd.DataFrame(rows, columns=cols)


def verify_report(study: Study, out: str | Path, *, stream: TextIO | None = None,
                  cache: dict | None = None, _findings: dict | None = None) -> int:
    """The gate's verdict on a report directory as it is on disk (no stage is run).

    ``cache`` (optional, for tests that judge many variants of one report): results
    of :func:`verify_proofs` per row, keyed by everything they depend on.

    Returns
    -------
    int
        0 if the table passes :func:`evaluate` and every holding row is proved by its
        artefact (:func:`verify_proofs`); else 1.
    """
    stream = stream or sys.stdout
    out = Path(out)
    try:
        df = pd.read_csv(out / TABLE, dtype=str, keep_default_na=False)
    except (OSError, ValueError) as exc:
        return _fail(f"cannot read {TABLE}: {exc}", stream)
    try:
        designs = json.loads((out / "tables" / "design.json").read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        return _fail(f"cannot read tables/design.json (the designs the rows are about): {exc}", stream)
    try:
        cells = pd.read_csv(out / CELLS, dtype=str, keep_default_na=False)
    except (OSError, ValueError):
        cells = None
    from verify.study.required import COLUMNS

    if list(df.columns) != list(COLUMNS):
        return _fail(f"{TABLE} has columns {list(df.columns)}, expected {list(COLUMNS)}", stream)
    problems = verify_proofs(study, out, df, designs, cells, cache=cache)
    if _findings is not None:
        _findings.update(df=df, findings=problems)
    return evaluate(df, stream=stream, problems=problems)


class Findings(dict):
    """What :func:`verify_proofs` found: row key -> problems, and what it looked at.

    Attributes
    ----------
    checked : frozenset of str
        Keys of the holding rows whose proofs were checked (with or without problems).
    general : list of str
        Problems of the report as a whole (the designs the rows are about).
    recommended : str or None
        The recommended design ``tables/design.json`` names (whose required set
        :func:`evaluate` asks for; its choice is re-derived in ``general``).

    :func:`evaluate` passes a holding row only if it is in ``checked`` without
    problems, so a table judged without this evidence -- ``problems=None``, or a
    plain mapping -- is refused, never passed on its flags.
    """

    def __init__(self, found: Mapping[str, list[str]] = (), *, checked=(), general=(),
                 recommended: str | None = None):
        super().__init__(found)
        self.checked = frozenset(checked)
        self.general = list(general)
        self.recommended = recommended


def evaluate(df: pd.DataFrame, *, stream: TextIO | None = None,
             problems: Findings | None = None) -> int:
    """The gate's verdict on a certificates table (all cells as strings).

    The required set is derived from the study definition
    (:func:`verify.study.required.required_set`), not from the table's ``required``
    column: every required (kind, controller) must appear exactly once, be marked
    required, and hold; no other row may be marked required; and a row that says
    it holds must carry passing re-checks (``float_check`` and ``exact_check``
    "pass", solver status ``optimal`` for a solved LMI) and be proved: ``problems``
    is the evidence, the :class:`Findings` of :func:`verify_proofs` (row key
    ``"<kind>|<reading>/<controller>"`` -> messages); a holding row it did not check
    fails, its problems fail the rows they name, and its general problems fail the
    whole table. Without it (``None``, or a plain mapping) every holding row fails:
    the flags of a table are never evidence.

    Returns
    -------
    int
        0 if all of that is so; else 1.
    """
    from verify.study.required import COLUMNS, required_set

    stream = stream or sys.stdout
    evidence = problems if isinstance(problems, Findings) else None
    problems = dict(problems or {})
    if list(df.columns) != list(COLUMNS):
        return _fail(f"{TABLE} has columns {list(df.columns)}, expected {list(COLUMNS)}", stream)
    bad_flags = df[~df["required"].isin(["yes", "no"]) | ~df["holds"].isin(["yes", "no"])]
    if len(bad_flags):
        return _fail(f"{len(bad_flags)} row(s) with holds/required not yes/no", stream)
    key = df["kind"] + "|" + df["reading"] + "/" + df["controller"]
    # the recommended design named by design.json -- which the evidence re-derived (design_check)
    rec = evidence.recommended if evidence is not None and evidence.recommended else None
    want = {f"{k}|{lab}" for k, lab in (required_set(rec) if rec else required_set())}
    code = _rows_failures(df, key, want, stream)
    holding = df[df["holds"] == "yes"]
    code = _holding_failures(holding, evidence, problems, stream) or code
    return _print_required(df, key, want, problems, stream, code)


def _rows_failures(df: pd.DataFrame, key: pd.Series, want: set, stream: TextIO) -> int:
    """1 (each reported) if a row is duplicated, or the required set is not exactly the rows
    marked required, each once; else 0."""
    code = 0
    for k, n in key.value_counts().items():
        if n > 1:
            code = _fail(f"row {k.replace('|', ' of ')} appears {n} times in {TABLE}", stream)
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
    return code


def _holding_failures(holding: pd.DataFrame, evidence, problems: dict, stream: TextIO) -> int:
    """1 (each reported) if a holding row's checks do not pass, there is no evidence, the
    evidence has general problems, or a row has problems (``problems`` gains the rows whose
    proof was not checked); else 0."""
    code = 0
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
    if evidence is None:
        code = _fail("no proof was checked: evaluate() needs the Findings of verify_proofs() (use "
                     "verify_report); a table's holds flags are not evidence", stream)
    else:
        for msg in evidence.general:
            code = _fail(msg, stream)
    for _, r in holding.iterrows():
        k = f"{r['kind']}|{r['reading']}/{r['controller']}"
        if evidence is None or k not in evidence.checked:
            problems.setdefault(k, [])
            if evidence is not None:
                problems[k].append("says it holds but its proof was not checked")
            else:
                problems[k].append("not proved (no evidence)")
    for k in sorted(problems):
        for msg in problems[k]:
            code = _fail(f"row {k.replace('|', ' of ')}: {msg}", stream)
    return code


def _print_required(df: pd.DataFrame, key: pd.Series, want: set, problems: dict, stream: TextIO,
                    code: int) -> int:
    """Print a PASS/FAIL line per required row and the summary (OK only if ``code``, the verdict so
    far, is 0 and every required row passes); return the verdict."""
    req = df[key.isin(want)]
    for i, r in req.iterrows():
        ok = r["holds"] == "yes" and not problems.get(key[i])
        head = f"{'PASS' if ok else 'FAIL'}  {r['kind']}: {r['reading']}/{r['controller']} on " \
               f"{r['model']}, alpha in {r['alpha_range']}: {r['certificate']}"
        print(head, file=stream)
        if not ok:
            code = 1
            print(f"      solver {r['solver']} status {r['solver_status']}; float check: "
                  f"{r['float_check']}; exact check: {r['exact_check']}", file=stream)
    others = df[~key.isin(want) & (df["holds"] == "no")]
    n = int((df["holds"] == "yes").sum()) - len({k for k in problems if problems[k]})
    proved = f" {n} holding row(s) proved by their artefacts;"
    print(f"verify check: {'OK' if code == 0 else 'FAIL'}: {len(req)} required certificate(s) of "
          f"{len(want)}, {int((req['holds'] == 'yes').sum())} hold;{proved} {len(others)} other row(s) "
          "do not hold (reported, not gated)", file=stream)
    return code


# --------------------------------------------------------------------------- the proofs
class _Mismatch(Exception):
    """A proof artefact that does not prove its row (the message says how)."""


def _need(cond: bool, msg: str) -> None:
    if not cond:
        raise _Mismatch(msg)


class _Study:
    """The study's controllers and models, built once per label for the gate."""

    def __init__(self, study: Study, designs: Any):
        self.study, self.designs = study, designs
        self._ctrl: dict[str, Any] = {}
        self._model: dict[tuple[str, str], Any] = {}

    def ctrl(self, label: str):
        from design import registry

        if label not in self._ctrl:
            self._ctrl[label] = registry.build_loop(self.study, label, self.designs)
        return self._ctrl[label]

    def model(self, kind: str, label: str):
        from verify.certify.rows import row_model

        k = ("rigid" if kind == "rigid_robust_stability" else "flex", label)
        if k not in self._model:
            self._model[k] = row_model(self.study, kind, label)
        return self._model[k]


def verify_proofs(study: Study, out: str | Path, df: pd.DataFrame, designs: Any,
                  cells: pd.DataFrame | None = None, *, cache: dict | None = None
                  ) -> dict[str, list[str]]:
    """Check every holding row of ``df`` against its proof artefact and the study.

    ``cache``: a dict reused across calls; a row whose inputs (the row, its artefact's
    bytes, its cells, the study and the designs) are unchanged is not checked again.

    Returns
    -------
    Findings
        Row key ``"<kind>|<reading>/<controller>"`` -> problems (only rows with some),
        the holding rows checked, and the problems of the designs the rows are about
        (:func:`verify.study.design_check.design_problems`: ``tables/design.json`` is not
        trusted). Never raises: an unreadable or malformed artefact, or a study that
        cannot be rebuilt, is a problem of the row.
    """
    from verify.certify.rows import proof_path
    from verify.study.design_check import design_problems

    out = Path(out)
    ctx = _Study(study, designs)
    found: dict[str, list[str]] = {}
    checked: set[str] = set()
    general = design_problems(study, out, designs)
    context = hashlib.sha256(json.dumps([dataclasses.asdict(study), designs], sort_keys=True,
                                        default=str).encode()).hexdigest()
    for _, r in df[df["holds"] == "yes"].iterrows():
        key = f"{r['kind']}|{r['reading']}/{r['controller']}"
        checked.add(key)
        try:
            path = proof_path(r["kind"], r["reading"], r["controller"])
        except ValueError as exc:
            found[key] = [f"no proof artefact can be named for it: {exc}"]
            continue
        try:
            raw = (out / path).read_bytes()
        except OSError:
            found[key] = [f"says it holds but has no proof artefact ({path} is missing)"]
            continue
        ck = None
        if cache is not None:
            mine = b"" if cells is None else cells[(cells["controller"] == r["controller"])
                                                   & (cells["reading"] == r["reading"])].to_csv().encode()
            ck = (tuple(r), hashlib.sha256(raw).hexdigest(), hashlib.sha256(mine).hexdigest(), context)
            if ck in cache:
                if cache[ck]:
                    found[key] = list(cache[ck])
                continue
        msgs = _check_row(ctx, r, raw, path, cells)
        if msgs:
            found[key] = msgs
        if ck is not None:
            cache[ck] = tuple(msgs)
    return Findings(found, checked=checked, general=general, recommended=registry.recommended(designs))


def _check_row(ctx: _Study, r: pd.Series, raw: bytes, path: str, cells: pd.DataFrame | None
               ) -> list[str]:
    from verify.certify import proofs

    try:
        art = proofs.loads(raw)
    except proofs.ProofFormatError as exc:
        return [f"{path}: {exc}"]
    try:
        _verify_row(ctx, r, art, cells)
    except _Mismatch as exc:
        return [f"{path} does not prove it: {exc}"]
    except (proofs.ProofFormatError, KeyError, TypeError, ValueError, IndexError,
            AttributeError, ZeroDivisionError, ArithmeticError, RuntimeError,
            np.linalg.LinAlgError) as exc:
        return [f"{path} cannot be checked: {type(exc).__name__}: {exc}"]
    return []


def _verify_row(ctx: _Study, r: pd.Series, art: Mapping[str, Any], cells: pd.DataFrame | None) -> None:
    from verify.certify import claims, lmi, proofs, rows

    kind, reading, name = r["kind"], r["reading"], r["controller"]
    label = f"{reading}/{name}"
    study = ctx.study
    # 1. about this row, of this study
    want_row = {"kind": kind, "reading": reading, "controller": name, "model": r["model"],
                "alpha_range": r["alpha_range"]}
    _need(art.get("row") == want_row, f"it is about {art.get('row')}, the row is {want_row}")
    _need(kind in claims.KINDS, f"kind {kind!r} has no proof (only {', '.join(claims.KINDS)} do)")
    model = ctx.model(kind, label)
    mlabel = rows.row_model_label(study, kind, label, model)
    _need(r["model"] == mlabel, f"the row names the model {r['model']!r}; the study's is {mlabel!r}")
    _need(r["alpha_range"] == rows.alpha_range(study),
          f"alpha range {r['alpha_range']} is not the study's {rows.alpha_range(study)}")
    # 2. the proofs re-run from the artefact alone
    res = proofs.check_artefact(art)
    _need(res.passed, f"its exact check fails: {res.reason}")
    # 3. the table says what the artefact says
    fields = art.get("text")
    _need(isinstance(fields, Mapping) and all(isinstance(v, str) for v in fields.values()),
          "its text fields are not strings")
    try:
        text = claims.render(kind, fields)
    except KeyError as exc:
        raise _Mismatch(f"its text fields cannot render the certificate: missing {exc}") from None
    _need(r["certificate"] == text, "the table's certificate text is not the one its proof renders "
          f"(table: {r['certificate'][:160]!r}; proof: {text[:160]!r})")
    margin = proofs.q_value(art["margin"])
    try:
        printed = bounds_parse(r["margin"])
    except ValueError:
        raise _Mismatch(f"margin {r['margin']!r} is not a number") from None
    _need(printed == proofs.fraction(margin),
          f"the table's margin {r['margin']} is not the proved one ({float(margin):.6g})")
    unit = "cells" if kind.startswith("sampled_") else "matrices"
    _need(r["exact_check"] == f"pass ({res.n_matrices} {unit})",
          f"exact_check {r['exact_check']!r}, the proof has {res.n_matrices} {unit}")
    _need(r["float_check"] == "pass", f"float_check {r['float_check']!r}")
    if kind.startswith("sampled_"):
        _need(r["solver_status"] == "n/a", f"solver status {r['solver_status']!r} for a sampled row")
    else:
        _need(r["solver"] in lmi.SOLVERS or r["solver"] in ("CLARABEL", "SCS"),
              f"solver {r['solver']!r} is not a pinned solver")
    # 4. the proofs are about the study's model and say what the text says
    ctrl = ctx.ctrl(label)
    if kind in rows.KEPT_OUTPUT:
        _kept(study, kind, model, ctrl, fields, art["proofs"], margin)
    elif kind.startswith("truncation_"):
        _truncation(study, kind[len("truncation_"):], model, ctrl, fields, art["proofs"], margin)
    else:
        _sampled(study, kind, model, ctrl, fields, art, cells, reading, name)


def bounds_parse(text: str) -> Fraction:
    from verify.certify import bounds

    return bounds.parse(text)


def _q(x: Any) -> Fraction:
    from verify.certify import proofs

    return proofs.fraction(x)


def _same_data(v: Mapping[str, Any], poly, where: str, proof: Mapping[str, Any], k: int,
               margin: Any) -> None:
    """The proof of piece ``k`` of ``proof`` must hold on the study's system data ``poly``.

    ``v`` is the decoded piece. Its data equal to the study's entry by entry (exactly,
    as the binary floats they are) were proved already (:func:`verify.certify.proofs.check_artefact`).
    Otherwise the study's data replace the proof's -- exactly, every matrix but the
    coordinates T (any invertible T: the LMIs are congruent, the exact check inverts it)
    -- and the piece is proved again with its own P and multipliers, at ``margin`` and
    the proof's neg_margin and invariant level. So the tolerance is what the proof's
    margin absorbs, entry by entry, and nothing else.

    Raises
    ------
    _Mismatch
        Naming the first entry that differs, if the proof fails on the study's data.
    """
    from verify.certify import proofs

    data, want = v["data"], poly.data()
    _need(set(data) == set(want), f"{where}: data {sorted(data)}, the model's are {sorted(want)}")
    diffs: list[tuple[str, tuple[int, ...], float, float]] = []
    n_total = 0
    for key in sorted(want):
        A, B = np.asarray(data[key], dtype=float), np.asarray(want[key], dtype=float)
        _need(A.shape == B.shape, f"{where}: {key} has shape {A.shape}, the model's {B.shape}")
        if key == "T":
            continue
        n_total += A.size
        for idx in np.argwhere(A != B):
            i = tuple(int(x) for x in idx)
            diffs.append((key, i, float(A[i]), float(B[i])))
    if not diffs:
        return
    raw = proof["pieces"][k]
    on_study = {**raw, "data": {**raw["data"], **{key: proofs.mat_text(np.asarray(M, dtype=float))
                                                  for key, M in want.items() if key != "T"}}}
    res = proofs.check_lmi({**proof, "pieces": [on_study]}, margin)
    if res.passed:
        return  # e.g. the loop rebuilt on another BLAS kernel: the proof's margin absorbs it
    key, i, a, b = max(diffs, key=lambda d: abs(d[2] - d[3]) / max(abs(d[3]), 1e-300))
    first = diffs[0]
    raise _Mismatch(
        f"{where}: {len(diffs)} of {n_total} entries of its system data are not the study's model's; "
        f"{first[0]}[{', '.join(map(str, first[1]))}] = {first[2]!r} in the proof, the study's is "
        f"{first[3]!r} (largest relative difference at {key}[{', '.join(map(str, i))}]: {a!r} vs {b!r}); "
        f"on the study's data its proof fails: {res.reason}")


def _values(piece, where: str, *, free: set[str], fixed: Mapping[str, Any]) -> dict:
    """Decode a piece; its values must be exactly ``free`` (any) plus ``fixed`` (equal)."""
    from verify.certify import proofs
    from verify.certify.exact import QMat, _scalar_or_mat

    cond, data, values, (lo, hi) = proofs.decode_piece(piece)
    names = set(values)
    _need(names == free | set(fixed), f"{where}: values {sorted(names)}, expected "
          f"{sorted(free | set(fixed))}")
    for k, want in fixed.items():
        got, exp = values[k], _scalar_or_mat(want)
        same = (got.m == exp.m) if isinstance(exp, QMat) and isinstance(got, QMat) else got == exp
        _need(bool(same), f"{where}: {k} is not the study's value")
    return {"condition": cond, "data": data, "values": values, "alpha": (_q(lo), _q(hi))}


def _one_piece(proof: Mapping[str, Any], study: Study, where: str) -> Mapping[str, Any]:
    d = study.disturbance
    _need(proof.get("type") == "lmi" and len(proof.get("pieces", [])) == 1,
          f"{where}: expected one LMI piece")
    p = proof["pieces"][0]
    _need(p.get("alpha") == [_qt(d.alpha_min), _qt(d.alpha_max)], f"{where}: not posed on the "
          f"study's interval [{d.alpha_min:g}, {d.alpha_max:g}]")
    return p


def _qt(x: float) -> str:
    from verify.certify import proofs

    return proofs.q_text(x)


def _extra_proofs(proofs_: Mapping[str, Any], allowed: set[str]) -> None:
    _need(set(proofs_) <= allowed | {"main"}, f"unexpected proofs {sorted(set(proofs_) - allowed - {'main'})}")


def _kept(study: Study, kind: str, model, ctrl, f: Mapping[str, str], pr: Mapping[str, Any],
          margin: Any) -> None:
    from verify.certify import bounds, claims, rows

    d, cfg = study.disturbance, study.certificates
    poly = rows.kept_polytope(model, ctrl, d.alpha_min, d.alpha_max, rows.KEPT_OUTPUT[kind])
    main = pr["main"]
    piece = _one_piece(main, study, "main")
    cond = piece["condition"]
    if kind in ("robust_stability", "rigid_robust_stability"):
        free = {"quadratic_stability": {"P"}, "pdlf_stability": {"P0", "P1", "Q"}}
        _need(cond in free, f"condition {cond!r} is not a Lyapunov certificate")
        v = _values(piece, "main", free=free[cond], fixed={})
        _need(f["which"] == claims.WHICH[cond], f"the text names a {f['which']!r}, the proof is {cond}")
        _need(main.get("neg_margin") is not None and
              _q(bounds_parse(f["t"])) == _q(_qv(main["neg_margin"])),
              f"the printed margin t = {f['t']} is not the proved one")
        _extra_proofs(pr, set())
    elif kind == "bounded_real":
        _need(cond == "bounded_real", f"condition {cond!r}")
        v = _values(piece, "main", free={"P"}, fixed={"gamma": bounds_parse(f["gamma"])})
        _need(f["n_grid"] == str(rows.NORM_GRID), "the norm grid is not the study's")
        _extra_proofs(pr, set())
    elif kind == "qsr_passivity":
        _need(cond == "qsr_ifofp", f"condition {cond!r}")
        rho = bounds_parse(f["rho"])
        _need(rho > 0, f"rho = {f['rho']} is not > 0")
        _need(f["nu"] == f"{cfg.qsr_nu:.6g}", f"nu = {f['nu']} is not the study's {cfg.qsr_nu:.6g}")
        v = _values(piece, "main", free={"P"}, fixed={"rho": rho, "nu": float(cfg.qsr_nu)})
        gain = bounds.qsr_l2_gain(rho, Fraction(cfg.qsr_nu)).text
        _need(f["gain"] == gain, f"the printed L2 gain {f['gain']} is not what rho implies ({gain})")
        _extra_proofs(pr, set())
    else:  # circle_sector
        _need(cond == "sector", f"condition {cond!r}")
        sec = _printed_sector_ok(study, f)
        v = _values(piece, "main", free={"P"}, fixed=sec)
        _need(f["r"] == f"{cfg.theta_dot_region:.6g}", "the region is not the study's")
        lv = main.get("level")
        _need(lv is not None and _q(_qv(lv["value"])) == bounds_parse(f["level"])
              and _q(_qv(lv["r"])) == Fraction(cfg.theta_dot_region) and lv.get("residual_sum") is None,
              "the printed invariant level is not the proved one")
        if f["kappa"] != "nan":
            _need("kappa" in pr, "the text prints kappa without its proof")
            kp = bounds_parse(f["kappa"])
            _need(kp > 0, "kappa must be > 0")
            kpiece = _one_piece(pr["kappa"], study, "kappa")
            kc = kpiece["condition"]
            _need(kc in ("sector_q", "sector"), f"kappa: condition {kc!r}")
            fixed = {"q": kp * kp} if kc == "sector_q" else {"k1k2": -kp * kp, "k1pk2": Fraction(0)}
            kv = _values(kpiece, "kappa", free={"P"}, fixed=fixed)
            _same_data(kv, poly, "kappa", pr["kappa"], 0, 0)
        _extra_proofs(pr, {"kappa"})
    _same_data(v, poly, "main", main, 0, margin)
    if kind == "bounded_real":  # a diagnostic of the proved loop: after the proof is the study's
        _printed_norm_ok(poly, f["norm"], bounds_parse(f["gamma"]))


def _printed_norm_ok(poly, printed: str, gamma: Fraction) -> None:
    """The printed sup of the H-infinity norm over the alpha grid is the rebuilt loop's, and <= gamma.

    It is a float estimate from below of the norm the proof bounds by gamma (printed
    rounded down to 8 digits); recomputed here on the study's loop
    (:func:`verify.certify.norms.sup_hinf_norm` on the same :data:`verify.certify.rows.NORM_GRID` alphas)
    it must agree to :data:`NORM_RTOL`, and a value above gamma would contradict the proof.
    """
    from verify.certify import rows
    from verify.certify.norms import sup_hinf_norm

    _need(_is_number(printed), f"the printed sup of the norm over the alpha grid, {printed!r}, is not a "
          "number (a loop the proof shows stable has a finite norm)")
    value = bounds_parse(printed)
    _need(value <= gamma, f"the printed sup of the norm over the alpha grid, {printed}, exceeds the proved "
          f"gamma = {float(gamma):.10g}")
    norm = sup_hinf_norm(poly.ss, np.linspace(poly.alpha_lo, poly.alpha_hi, rows.NORM_GRID)).value
    _need(math.isfinite(norm) and abs(float(value) - norm) <= NORM_RTOL * norm,
          f"the printed sup of the norm over the alpha grid, {printed}, is not the study's loop's "
          f"({norm:.10g}, recomputed; agreement asked {NORM_RTOL:g} relative)")


def _qv(s: str):
    from verify.certify import proofs

    return proofs.q_value(s)


def _is_number(s: str) -> bool:
    try:
        bounds_parse(s)
    except ValueError:
        return False
    return True


def _printed_sector_ok(study: Study, f: Mapping[str, str]) -> dict[str, Fraction]:
    """The printed sector must contain the exponential term's (rigorous); its exact product and sum."""
    from verify.certify import lmi

    d, r = study.disturbance, study.certificates.theta_dot_region
    lo, hi = lmi.exp_term_sector_exact(d.b, r, d.alpha_min, d.alpha_max)
    k1, k2 = bounds_parse(f["k1"]), bounds_parse(f["k2"])
    _need(k1 <= lo and hi <= k2, f"the printed sector [{f['k1']}, {f['k2']}] does not contain the "
          f"exponential term's [{float(lo):.10g}, {float(hi):.10g}]")
    return {"k1k2": k1 * k2, "k1pk2": k1 + k2}


def _truncation(study: Study, tkind: str, model, ctrl, f: Mapping[str, str], pr: Mapping[str, Any],
                margin: Any) -> None:
    from verify.certify import bounds, lmi, truncation

    d, cfg = study.disturbance, study.certificates
    label_plant = model.plant
    res = truncation.posed_residual(truncation.residual_bound(label_plant, model.n_modes, model.n_elements),
                                    model, ctrl)
    head = truncation.head_fields(model, res)
    for k, v in head.items():
        _need(f.get(k) == v, f"the text's {k} = {f.get(k)!r} is not the study's {v!r}")
    main = pr["main"]
    pieces = main.get("pieces", [])
    k = len(pieces)
    _need(main.get("type") == "lmi" and k in truncation.SPLITS,
          f"{k} pieces: expected one of {truncation.SPLITS}")
    _need(f.get("pieces") == str(k), "the text's sub-interval count is not the proof's")
    _need(f.get("alpha_min") == f"{d.alpha_min:g}" and f.get("alpha_max") == f"{d.alpha_max:g}",
          "the text's interval is not the study's")
    edges = np.linspace(d.alpha_min, d.alpha_max, k + 1)
    sub: dict[str, Any] = {}
    if tkind == "bounded_real":
        g = bounds_parse(f["gamma"])
        sub = {"g": g * g}
        _need(k == 1 or f["worst"] == f["gamma"], "the worst bound printed is not the proved gamma")
    elif tkind == "qsr_passivity":
        rho = bounds_parse(f["rho"])
        _need(rho > 0, f"rho = {f['rho']} is not > 0")
        sub = {"rho": rho}
        _need(f["nu"] == f"{cfg.qsr_nu:.6g}", "nu is not the study's")
        gain = bounds.qsr_l2_gain(rho, Fraction(cfg.qsr_nu)).text
        _need(f["gain"] == gain, f"the printed L2 gain {f['gain']} is not what rho implies ({gain})")
        _need(k == 1 or f["worst"] == f["rho"], "the worst bound printed is not the proved rho")
    elif tkind == "robust_stability":
        _need(k > 1 or (f["lo"] == f"{d.alpha_min:g}" and f["hi"] == f"{d.alpha_max:g}"),
              "the text's interval is not the proof's")
        _need(k == 1 or f["worst"] == f["nu_star"], "the worst nu* printed is not the proved one")
    else:  # circle
        sub = {"Pi0": truncation.circle_supply(**_printed_sector_ok(study, f))}
        _need(f["r"] == f"{cfg.theta_dot_region:.6g}", "the region is not the study's")
        lv = main.get("level")
        if f.get("level"):
            _need(lv is not None and _q(_qv(lv["value"])) == bounds_parse(f["level"])
                  and _q(_qv(lv["r"])) == Fraction(cfg.theta_dot_region)
                  and lv.get("residual_sum") is not None
                  and _q(_qv(lv["residual_sum"])) == Fraction(res.participation_sum),
                  "the printed invariant level is not the proved one (or not with the study's residual)")
    # the circle's supply weight is the printed sector's (substituted above), whatever was posed
    sector = lmi.printed_sector(0.0, 0.0)
    prob = truncation.piece_problem(tkind, ctrl.name, res.delta, qsr_nu=cfg.qsr_nu, sector=sector, d=d)
    fixed = _supply_fixed(prob, sub)
    free = {"P"} | (set(prob.variables) - set(sub))
    polys = []
    for i, piece in enumerate(pieces):
        where = f"piece {i + 1} of {k}"
        _need(piece.get("alpha") == [_qt(float(edges[i])), _qt(float(edges[i + 1]))],
              f"{where}: not the sub-interval [{edges[i]:g}, {edges[i + 1]:g}]")
        _need(piece.get("condition") == "supply", f"{where}: condition {piece.get('condition')!r}")
        v = _values(piece, where, free=free, fixed=fixed)
        poly = truncation.port_polytope(model, ctrl, list(prob.inputs), list(prob.outputs), prob.name,
                                        float(edges[i]), float(edges[i + 1]))
        _same_data(v, poly, where, main, i, margin)
        polys.append(poly)
    if tkind == "robust_stability":
        if f["nu_star"] != "none":
            _need("nu_star" in pr, "the text prints nu* without its proof")
            need = truncation.piece_problem(tkind, ctrl.name, res.delta, qsr_nu=cfg.qsr_nu, sector=sector,
                                            d=d, need=True)
            nfixed = _supply_fixed(need, {"nu": bounds_parse(f["nu_star"])})
            npieces = pr["nu_star"].get("pieces", [])
            _need(len(npieces) == k, "nu*: not one piece per sub-interval")
            for i, piece in enumerate(npieces):
                where = f"nu* piece {i + 1} of {k}"
                _need(piece.get("alpha") == pieces[i].get("alpha"), f"{where}: another sub-interval")
                v = _values(piece, where, free={"P"}, fixed=nfixed)
                _same_data(v, polys[i], where, pr["nu_star"], i, 0)
        _extra_proofs(pr, {"nu_star"})
    else:
        _extra_proofs(pr, set())


def _supply_fixed(prob, sub: Mapping[str, Any]) -> dict[str, Any]:
    """The values a supply piece must hold exactly: weights, flags, fixed scalars, substitutions."""
    fixed: dict[str, Any] = {"Pi0": prob.exact.get("Pi0", prob.Pi0)}
    for t, M in prob.terms.items():
        fixed[f"Pi_{t}"] = M
    for p in prob.positive:
        fixed[f"pos_{p}"] = 1.0
    for k, v in prob.fixed.items():
        fixed[k] = v
    fixed.update(sub)
    return fixed


def _sampled(study: Study, kind: str, model, ctrl, f: Mapping[str, str], art: Mapping[str, Any],
             cells_table: pd.DataFrame | None, reading: str, name: str) -> None:
    """A sampled row: its text from its cells, and each cell re-derived from the study
    (:func:`verify.certify.sampled_proof.recheck`: ball arithmetic, exact comparisons, no tolerance)."""
    from verify.certify import bounds, rows, sampled_proof
    from verify.common.io import canonical_csv

    sim = study.simulation
    main = art["proofs"]["main"]
    _extra_proofs(art["proofs"], set())
    cells = main["cells"]
    _need(f["fs"] == f"{sim.sample_rate_hz:g}", "the sample rate is not the study's")
    _need(f["cells"] == str(len(cells)), "the text's cell count is not the proof's")
    # the text's diagnostics, recomputed from the cells
    sr = max(float(_q(_qv(c["spectral_radius"]))) for c in cells)
    _need(f["spectral_radius"] == bounds.up(sr, rows.CELL_DIGITS).text, "the spectral radius printed is not the cells'")
    _need(f["growth_rate"] == bounds.up(math.log(sr) * sim.sample_rate_hz, 4).text,
          "the growth rate printed is not the cells'")
    _need(_q(_qv(art["margin"])) == min(_q(_qv(c["margin"])) for c in cells),
          "the row's margin is not the smallest cell margin")
    if kind == sampled_proof.TAIL_KIND:
        facts = sampled_proof.facts_of(main["tail_facts"])
        for k, v in sampled_proof.tail_text(facts, model).items():
            _need(f.get(k) == v, f"the text's {k} = {f.get(k)!r} is not the proof's {v!r}")
    try:
        sampled_proof.recheck(kind, study, model, ctrl, main)
    except sampled_proof.ProofMismatch as exc:
        raise _Mismatch(str(exc)) from None
    if cells_table is not None:
        kcol = cells_table["kind"] if "kind" in cells_table else kind
        mine = cells_table[(cells_table["controller"] == name) & (cells_table["reading"] == reading)
                           & (kcol == kind)]
        want = rows.cell_table(name, reading, cells, kind)
        _need(canonical_csv(mine.reset_index(drop=True)).split(b"\n", 1)[1]
              == canonical_csv(want).split(b"\n", 1)[1],
              f"the rows of {CELLS} for this certificate are not its proof's cells")
    else:
        raise _Mismatch(f"{CELLS} is missing")
