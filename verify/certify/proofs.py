"""Proof artefacts: what a certificate row's proof needs, in exact rationals, re-checked without a solver.

Every row of ``tables/certificates.csv`` that holds has an artefact
``tables/proofs/<row id>.json`` (:func:`verify.certify.rows.row_id`), written by the
certificates stage through the pipeline (atomically, hashed in its stamp). It
holds everything the exact check needs -- the system data the LMIs were posed on,
the coordinates T, the fixed parameters, the solver's decision matrices rounded
to the dyadic rationals that were proved, the printed bounds substituted where
the solver's values stood -- so that :func:`check_artefact` re-runs the proof
from the artefact alone, and :mod:`verify.pipeline.gate` compares the artefact with the
study (the row's model recomputed, the parameters re-derived) and with the table.

Format (``"format": "flexstudy-proof/1"``)
-------------------------------------------
Canonical JSON (:func:`dumps`): keys sorted, one matrix row per line, ``\\n``
line ends, no floats -- every number is an exact rational:

* a scalar is a string ``"p/q"`` or ``"p"`` (``"-3/4"``, ``"0"``);
* a matrix is ``{"shape": [r, c], "den": "q", "rows": ["p11 p12 ...", ...]}``:
  entry (i, j) is ``p_ij / q`` (one common denominator; system data are binary
  floats, so q is a power of two and the floats are recovered exactly).

Top level::

    {"format": ..., "row": {"kind", "reading", "controller", "model", "alpha_range"},
     "text": {the printed fields the certificate text is rendered from},
     "margin": scalar or null,         # proved: every matrix of proof "main" >= margin I
     "proofs": {"main": proof, ...}}   # "kappa", "nu_star": further printed claims

An LMI proof (``"type": "lmi"``) is ``{"pieces": [...], "neg_margin": scalar or null}``;
each piece ``{"condition", "alpha": [lo, hi], "data": {A_lo, A_hi, B, C, D, T, ...},
"values": {name: scalar or matrix}}`` is proved by building
:data:`verify.certify.lmi.CONDITIONS` ``[condition]`` in exact arithmetic
(:func:`verify.certify.exact.prove`) and checking every matrix ``- margin I`` (a negated
LMI also ``- neg_margin I``) positive definite by exact LDL' pivots. A sampled-data
proof (``"type": "cells"``) lists the cells of :mod:`verify.certify.sampled_certificate`
(:func:`check_cells`); a further claim may carry ``"level"`` checks (invariant
sets, :func:`check_level`).
"""

from __future__ import annotations

import json
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from fractions import Fraction
from typing import Any

import numpy as np
from flint import fmpq, fmpq_mat

from verify.certify import bounds
from verify.certify.exact import (
    ExactCheck,
    QMat,
    build_conditions,
    check_conditions,
    exact_values,
    is_positive_definite,
    prove,
    rational_matrix,
    to_fmpq,
)

__all__ = ["FORMAT", "ProofFormatError", "q_text", "q_value", "mat_text", "mat_value",
           "floats_value", "value_text", "value_value", "dumps", "loads", "lmi_piece",
           "decode_piece", "check_lmi", "check_cell", "check_cells", "check_level",
           "check_levels", "check_artefact", "sqrt_upper", "cell_mu", "norm_bounds_ok", "tail_condition",
           "check_tail",
           "Item", "Claimed",
           "lower_candidates", "prove_items", "fraction", "float_neg_margin", "ZERO"]

FORMAT = "flexstudy-proof/1"
_INT = re.compile(r"^-?\d+$")
_Q = re.compile(r"^-?\d+(/\d+)?$")


class ProofFormatError(ValueError):
    """An artefact that does not follow the format (the message says where)."""


# --------------------------------------------------------------------------- exact encoding
def q_text(x: Any) -> str:
    """``"p/q"`` (or ``"p"``) of a Fraction, fmpq, int or finite float, exactly."""
    q = to_fmpq(x)
    return str(q.p) if q.q == 1 else f"{q.p}/{q.q}"


def q_value(s: Any) -> fmpq:
    """The rational of a ``"p/q"`` string (strict: no spaces, no decimals, q > 0).

    Raises
    ------
    ProofFormatError
    """
    if not isinstance(s, str) or not _Q.match(s):
        raise ProofFormatError(f"expected an exact rational 'p/q', found {s!r}")
    if "/" in s:
        p, q = s.split("/")
        if int(q) == 0:
            raise ProofFormatError(f"zero denominator in {s!r}")
        return fmpq(int(p), int(q))
    return fmpq(int(s))


def _entries(M: Any) -> tuple[int, int, list[list[fmpq]]]:
    if isinstance(M, QMat):
        M = M.m
    if isinstance(M, fmpq_mat):
        r, c = M.nrows(), M.ncols()
        return r, c, [[M[i, j] for j in range(c)] for i in range(r)]
    arr = np.atleast_2d(np.asarray(M, dtype=float))
    if arr.ndim != 2:
        raise ValueError(f"expected a matrix, found shape {arr.shape}")
    r, c = arr.shape
    return r, c, [[to_fmpq(float(arr[i, j])) for j in range(c)] for i in range(r)]


def mat_text(M: Any) -> dict[str, Any]:
    """A matrix (fmpq_mat, QMat or float array, converted exactly) in the artefact format."""
    r, c, ent = _entries(M)
    den = 1
    for row in ent:
        for q in row:
            den = math.lcm(den, int(q.q))
    rows = [" ".join(str(int(q.p) * (den // int(q.q))) for q in row) for row in ent]
    return {"shape": [r, c], "den": str(den), "rows": rows}


def mat_value(obj: Any) -> fmpq_mat:
    """The exact matrix of :func:`mat_text`'s format.

    Raises
    ------
    ProofFormatError
        On a malformed matrix (the message names what is wrong).
    """
    if not isinstance(obj, Mapping) or set(obj) != {"shape", "den", "rows"}:
        raise ProofFormatError(f"a matrix needs exactly the keys shape, den, rows; found {obj!r:.80}")
    shape, den, rows = obj["shape"], obj["den"], obj["rows"]
    if (not isinstance(shape, list) or len(shape) != 2
            or not all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in shape)):
        raise ProofFormatError(f"matrix shape must be [rows, cols], found {shape!r}")
    if not isinstance(den, str) or not _INT.match(den) or int(den) <= 0:
        raise ProofFormatError(f"matrix denominator must be a positive integer string, found {den!r}")
    r, c = shape
    if not isinstance(rows, list) or len(rows) != r:
        found = len(rows) if isinstance(rows, list) else repr(rows)
        raise ProofFormatError(f"matrix of shape {shape} needs {r} rows, found {found}")
    M = fmpq_mat(r, c)
    d = int(den)
    for i, row in enumerate(rows):
        parts = row.split(" ") if isinstance(row, str) and row else []
        if len(parts) != c or not all(_INT.match(p) for p in parts):
            raise ProofFormatError(f"matrix row {i} must hold {c} integers, found {row!r:.80}")
        for j, p in enumerate(parts):
            M[i, j] = fmpq(int(p), d)
    return M


def floats_value(obj: Any) -> np.ndarray:
    """A matrix of the format whose entries are binary64 floats, as a float array (exactly).

    Raises
    ------
    ProofFormatError
        If an entry is not exactly a float (system data are floats; anything else
        would be converted inexactly).
    """
    M = mat_value(obj)
    r, c = M.nrows(), M.ncols()
    out = np.zeros((r, c))
    for i in range(r):
        for j in range(c):
            q = M[i, j]
            f = int(q.p) / int(q.q)
            if to_fmpq(f) != q:
                raise ProofFormatError(f"data entry ({i}, {j}) = {q} is not a binary64 float")
            out[i, j] = f
    return out


def value_text(v: Any) -> Any:
    """A scalar (string) or a matrix (dict) of a proof's values."""
    if isinstance(v, (QMat, fmpq_mat)) or (isinstance(v, np.ndarray) and v.ndim == 2):
        return mat_text(v)
    return q_text(v)


def value_value(obj: Any) -> Any:
    """Inverse of :func:`value_text`: fmpq for a scalar, QMat for a matrix."""
    if isinstance(obj, str):
        return q_value(obj)
    return QMat(mat_value(obj))


# --------------------------------------------------------------------------- canonical JSON
def _dump(obj: Any, depth: int) -> str:
    pad, pad1 = " " * depth, " " * (depth + 1)
    if isinstance(obj, Mapping):
        if not obj:
            return "{}"
        items = [f"{pad1}{json.dumps(str(k))}: {_dump(obj[k], depth + 1)}" for k in sorted(obj)]
        return "{\n" + ",\n".join(items) + "\n" + pad + "}"
    if isinstance(obj, (list, tuple)):
        flat = json.dumps(list(obj), ensure_ascii=False)
        if all(not isinstance(x, (Mapping, list, tuple)) for x in obj) and len(flat) <= 100:
            return flat
        if not obj:
            return "[]"
        return "[\n" + ",\n".join(pad1 + _dump(x, depth + 1) for x in obj) + "\n" + pad + "]"
    if isinstance(obj, float):
        raise TypeError(f"proof artefacts hold no floats (found {obj!r}): use q_text")
    return json.dumps(obj, ensure_ascii=False)


def dumps(obj: Any) -> bytes:
    """Canonical, diff-friendly JSON of an artefact (see the module docstring)."""
    return (_dump(obj, 0) + "\n").encode("utf-8")


def loads(data: bytes | str) -> Any:
    """Parse an artefact.

    Raises
    ------
    ProofFormatError
        If it is not JSON or not of this format.
    """
    try:
        obj = json.loads(data)
    except (ValueError, UnicodeDecodeError) as exc:
        raise ProofFormatError(f"not JSON: {exc}") from exc
    if not isinstance(obj, dict) or obj.get("format") != FORMAT:
        fmt = obj.get("format") if isinstance(obj, dict) else None
        raise ProofFormatError(f"not a {FORMAT} artefact (format {fmt!r})")
    return obj


# --------------------------------------------------------------------------- LMI proofs
def lmi_piece(condition: str, data: Mapping[str, Any], values: Mapping[str, Any],
              lo: float, hi: float) -> dict[str, Any]:
    """One piece of an LMI proof: the condition, its alpha interval, data and exact values.

    ``values`` are what :func:`verify.certify.exact.exact_values` gives (rationals, with
    the printed bounds substituted).
    """
    return {"condition": condition, "alpha": [q_text(lo), q_text(hi)],
            "data": {k: mat_text(np.asarray(v, dtype=float)) for k, v in data.items()},
            "values": {k: value_text(v) for k, v in values.items()}}


def decode_piece(piece: Mapping[str, Any]) -> tuple[str, dict[str, np.ndarray], dict[str, Any],
                                                    tuple[fmpq, fmpq]]:
    """(condition, float data, exact values, (lo, hi)) of a piece.

    Raises
    ------
    ProofFormatError
    """
    if not isinstance(piece, Mapping) or set(piece) != {"condition", "alpha", "data", "values"}:
        raise ProofFormatError("a piece needs exactly the keys condition, alpha, data, values")
    cond = piece["condition"]
    if not isinstance(cond, str):
        raise ProofFormatError(f"condition must be a string, found {cond!r}")
    al = piece["alpha"]
    if not isinstance(al, list) or len(al) != 2:
        raise ProofFormatError(f"alpha must be [lo, hi], found {al!r}")
    lo, hi = q_value(al[0]), q_value(al[1])
    if not isinstance(piece["data"], Mapping) or not isinstance(piece["values"], Mapping):
        raise ProofFormatError("data and values must be objects")
    data = {str(k): floats_value(v) for k, v in piece["data"].items()}
    values = {str(k): value_value(v) for k, v in piece["values"].items()}
    return cond, data, values, (lo, hi)


def check_lmi(proof: Mapping[str, Any], margin: Any = 0) -> ExactCheck:
    """Exact check of an LMI proof: every piece, every matrix ``- margin I`` (and neg_margin).

    Never raises: a malformed proof is a failed check with the reason.
    """
    try:
        if proof.get("type") != "lmi" or not isinstance(proof.get("pieces"), list) or not proof["pieces"]:
            raise ProofFormatError("an LMI proof needs type 'lmi' and a non-empty list of pieces")
        nm = proof.get("neg_margin")
        t = q_value(nm) if nm is not None else fmpq(0)
        m = to_fmpq(margin) if margin is not None else fmpq(0)
        n = 0
        for k, piece in enumerate(proof["pieces"]):
            cond, data, values, _ = decode_piece(piece)
            res = prove(cond, data, values, margin=m, neg_margin=t)
            if not res.passed:
                where = f"piece {k + 1} of {len(proof['pieces'])}: " if len(proof["pieces"]) > 1 else ""
                return ExactCheck(False, where + res.reason, n + res.n_matrices)
            n += res.n_matrices
        lv = check_levels(proof)
        if not lv.passed:
            return ExactCheck(False, lv.reason, n)
        return ExactCheck(True, "", n)
    except (ProofFormatError, ValueError, TypeError, KeyError, ZeroDivisionError) as exc:
        return ExactCheck(False, f"malformed proof: {exc}")


# --------------------------------------------------------------------------- sampled cells
def sqrt_upper(q: fmpq) -> fmpq:
    """A rational s >= sqrt(q), q >= 0, within a relative 1e-12 of it (exact check of s^2 >= q)."""
    if q <= 0:
        return fmpq(0)
    s = to_fmpq(math.sqrt(float(q)) * (1.0 + 1e-12))
    while s * s < q:
        s = s * fmpq(1000001, 1000000)
    return s


def _frob2(M: fmpq_mat) -> fmpq:
    s = fmpq(0)
    for i in range(M.nrows()):
        for j in range(M.ncols()):
            s += M[i, j] * M[i, j]
    return s


def cell_mu(P: fmpq_mat, T: fmpq_mat, d: fmpq, r2: fmpq, norms: tuple | None = None) -> fmpq:
    """mu = rho^2 (2 delta ||P T|| + delta^2 ||P||), exact.

    :mod:`verify.certify.sampled_certificate`, step 3: ``P - rho^2 (T + D)' P (T + D) >=
    P - rho^2 T'PT - mu I`` for every ``||D||_2 <= delta``. The norms are the given
    ``norms = (n_PT, n_P)``, upper bounds of the spectral norms (:func:`norm_bounds_ok`
    proves them), or else Frobenius norms rounded up.
    """
    if norms is not None:
        nPT, nP = norms
    else:
        PT = P * T
        nPT, nP = sqrt_upper(_frob2(PT)), sqrt_upper(_frob2(P))
    return r2 * (fmpq(2) * d * nPT + d * d * nP)


def norm_bounds_ok(P: fmpq_mat, T: fmpq_mat, norms: tuple) -> tuple[bool, str]:
    """Exact proof of ``||P T||_2 <= n_PT`` and ``||P||_2 <= n_P`` (P symmetric positive definite):
    ``n_PT^2 I - (PT)'(PT)`` and ``n_P I - P`` positive definite."""
    nPT, nP = norms
    if not (nPT > 0 and nP > 0):
        return False, "the norm bounds must be > 0"
    n = P.nrows()
    PT = P * T
    A = PT.transpose() * PT
    B = fmpq_mat(P)
    for i in range(n):
        A[i, i] -= nPT * nPT
        B[i, i] -= nP
    for M, what in ((-A, "||P T||"), (-B, "||P||")):
        ok, why = is_positive_definite(M)
        if not ok:
            return False, f"the bound of {what} is not proved ({why})"
    return True, ""


def check_cell(P: fmpq_mat, T: fmpq_mat, d: fmpq, r2: fmpq, margin: Any = 0,
               norms: tuple | None = None) -> tuple[bool, str]:
    """Exact check of one cell: P > 0 and ``P - r2 T'PT - mu I - margin I > 0``
    (``norms``: spectral-norm bounds for mu, each proved here too)."""
    margin = to_fmpq(margin)
    n = P.nrows()
    if P.ncols() != n or T.nrows() != n or T.ncols() != n:
        return False, f"P {P.nrows()}x{P.ncols()} and T {T.nrows()}x{T.ncols()} do not match"
    if d < 0 or r2 <= 0:
        return False, "delta must be >= 0 and rho^2 > 0"
    ok, why = is_positive_definite(P)
    if not ok:
        return False, f"P not positive definite ({why})"
    if norms is not None:
        ok, why = norm_bounds_ok(P, T, norms)
        if not ok:
            return False, why
    mu = cell_mu(P, T, d, r2, norms)
    M = P - r2 * (T.transpose() * (P * T))
    for i in range(n):
        M[i, i] -= mu + margin
    ok, why = is_positive_definite(M)
    return ok, "" if ok else f"P - rho^2 T'PT - mu I{' - margin I' if margin else ''}: {why}"


def tail_condition(a2: fmpq, b: fmpq, c: fmpq, d: fmpq) -> tuple[bool, str]:
    """Exact check of the small-gain condition ``a < 1, d < 1, (1 - a)(1 - d) > b c``, a = sqrt(a2).

    The every-mode sampled certificate (:mod:`verify.certify.sampled_certificate`): the kept loop's
    one-sample map has P-norm <= a, the tail's W-norm <= d, the couplings b and c. sqrt(a2)
    is rounded up (:func:`sqrt_upper`), so True is a proof.
    """
    if not (0 <= a2 < 1):
        return False, f"||T_ss||_P^2 <= {float(a2):.6g} is not < 1"
    a = sqrt_upper(a2)
    if not a < 1:
        return False, "||T_ss||_P rounds up to 1"
    if b < 0 or c < 0 or d < 0:
        return False, "the tail's constants must be >= 0"
    if not d < 1:
        return False, (f"the tail's one-sample map has ||T_yy||_W <= {float(d):.6g}, not < 1 (the omitted "
                       "modes are too weakly damped for one sample)")
    lhs, rhs = (1 - a) * (1 - d), b * c
    if not lhs > rhs:
        return False, (f"the coupling of the omitted modes b c = {float(rhs):.3g} is not below the loop's "
                       f"margin (1 - a)(1 - d) = {float(lhs):.3g}")
    return True, ""


def check_tail(P: fmpq_mat, margin: fmpq, tail: Mapping[str, Any]) -> tuple[bool, str]:
    """A cell's tail claim: ``P < lam_max I`` (exact LDL') and :func:`tail_condition` with
    ``a^2 = 1 - margin / lam_max`` (the cell's inequality gives ``||T_ss||_P^2 <= a^2``)."""
    hi = q_value(tail["lam_max"])
    if not (margin > 0 and hi >= margin):
        return False, "need lam_max >= margin > 0"
    n = P.nrows()
    up = fmpq_mat(n, n)
    for i in range(n):
        up[i, i] = hi
    ok, why = is_positive_definite(up - P)
    if not ok:
        return False, f"lam_max I - P is not positive definite ({why})"
    return tail_condition(1 - margin / hi, q_value(tail["b"]), q_value(tail["c"]), q_value(tail["d"]))


def check_cells(proof: Mapping[str, Any]) -> ExactCheck:
    """Exact check of a sampled-data proof: every cell at its printed margin (and its tail).

    Each cell is ``{"alpha", "radius", "lo", "hi", "S", "T_lo", "T_hi", "delta", "rho2", "P",
    "margin", ...}`` (the inequality at both ends of the cell, a vertex check: the maps between
    are within delta of their interpolation, and the bound is concave along it; with
    ``"tail"`` for the every-mode certificate: :func:`check_tail`);
    the covering and the cells' data are the gate's business (:mod:`verify.certify.sampled_proof`),
    the exact inequalities are checked here. Never raises.
    """
    try:
        cells = proof.get("cells")
        if proof.get("type") != "cells" or not isinstance(cells, list) or not cells:
            raise ProofFormatError("a sampled proof needs type 'cells' and a non-empty list of cells")
        for k, c in enumerate(cells):
            P, m = mat_value(c["P"]), q_value(c["margin"])
            norms = (q_value(c["norm_PT"]), q_value(c["norm_P"])) if "norm_PT" in c else None
            ends = [c["T"]] if "T" in c else [c["T_lo"], c["T_hi"]]  # a vertex check: both ends
            ok, why = True, ""
            for Tm in ends:
                ok, why = check_cell(P, mat_value(Tm), q_value(c["delta"]), q_value(c["rho2"]), m, norms)
                if not ok:
                    break
            if ok and "tail" in c:
                ok, why = check_tail(P, m, c["tail"])
                why = f"tail: {why}" if not ok else ""
            elif ok and "tail_facts" in proof:
                ok, why = False, "the proof has tail facts but the cell no tail claim"
            if not ok:
                return ExactCheck(False, f"cell {k}: {why}", k)
        return ExactCheck(True, "", len(cells))
    except (ProofFormatError, ValueError, TypeError, KeyError, AttributeError, ZeroDivisionError) as exc:
        return ExactCheck(False, f"malformed proof: {exc}")


# --------------------------------------------------------------------------- invariant levels
def check_level(level: fmpq, r: fmpq, P: fmpq_mat, c: fmpq_mat, extra: fmpq | None = None
                ) -> tuple[bool, str]:
    """Exact check that {z'Pz (+ lambda E) <= level} lies in {|c z (+ residual)| <= r}.

    Without ``extra``: ``level * c P^-1 c' <= r^2``. With ``extra = 2 S / lambda``
    (the residual's share, :mod:`verify.certify.truncation`): ``sqrt(level c P^-1 c') +
    sqrt(level extra) <= r`` with both square roots rounded up.
    """
    if level < 0 or r <= 0:
        return False, "level must be >= 0 and r > 0"
    ok, why = is_positive_definite(P)
    if not ok:
        return False, f"P not positive definite ({why})"
    x = P.solve(c.transpose())
    kept = (c * x)[0, 0]
    if extra is None:
        return (level * kept <= r * r), "level * c P^-1 c' > r^2"
    if extra < 0:
        return False, "the residual's share must be >= 0"
    ok = sqrt_upper(level * kept) + sqrt_upper(level * extra) <= r
    return ok, "" if ok else "sqrt(level c P^-1 c') + sqrt(level 2 S / lambda) > r"


def check_levels(proof: Mapping[str, Any]) -> ExactCheck:
    """The invariant-level claim of an LMI proof, checked on every piece (see :func:`check_level`).

    ``proof["level"] = {"value", "r", "residual_sum"}``; the output is the first row of
    C, in the piece's coordinates ``c = C T``; with ``residual_sum`` S the set is
    ``z'Pz + lambda E_residual <= level`` and the residual's share is ``2 S / lambda``.
    """
    lv = proof.get("level")
    if lv is None:
        return ExactCheck(True, "", 0)
    try:
        level, r = q_value(lv["value"]), q_value(lv["r"])
        S = q_value(lv["residual_sum"]) if lv.get("residual_sum") is not None else None
        for k, piece in enumerate(proof["pieces"]):
            _, data, values, _ = decode_piece(piece)
            P = values["P"].m
            CT = rational_matrix(data["C"]) * rational_matrix(data["T"])
            c = fmpq_mat(1, CT.ncols(), [CT[0, j] for j in range(CT.ncols())])
            extra = None
            if S is not None:
                lam = values["lam"]
                if not lam > 0:
                    return ExactCheck(False, f"piece {k + 1}: lambda must be > 0")
                extra = 2 * S / lam
            ok, why = check_level(level, r, P, c, extra)
            if not ok:
                return ExactCheck(False, f"invariant level, piece {k + 1}: {why}")
        return ExactCheck(True, "", 0)
    except (ProofFormatError, KeyError, TypeError, ValueError, AttributeError, ZeroDivisionError) as exc:
        return ExactCheck(False, f"malformed level claim: {exc}")


def check_artefact(art: Mapping[str, Any]) -> ExactCheck:
    """Re-run every proof of an artefact (no study, no solver); ``n_matrices`` of ``"main"``.

    The main proof is checked at the artefact's ``margin`` (LMI) or at each
    cell's own margin (cells). Never raises.
    """
    try:
        proofs = art["proofs"]
        if not isinstance(proofs, Mapping) or "main" not in proofs:
            raise ProofFormatError("an artefact needs proofs with a 'main' proof")
        margin = q_value(art["margin"]) if art.get("margin") is not None else fmpq(0)
        main = None
        for name in sorted(proofs, key=lambda k: (k != "main", k)):
            p = proofs[name]
            if not isinstance(p, Mapping):
                raise ProofFormatError(f"proof {name!r} is not an object")
            if p.get("type") == "cells":
                res = check_cells(p)
            else:
                res = check_lmi(p, margin if name == "main" else 0)
            if not res.passed:
                return ExactCheck(False, f"proof {name!r}: {res.reason}", res.n_matrices)
            if name == "main":
                main = res
        return ExactCheck(True, "", main.n_matrices if main else 0)
    except (ProofFormatError, KeyError, TypeError) as exc:
        return ExactCheck(False, f"malformed artefact: {exc}")


def fraction(q: Any) -> Fraction:
    """A Fraction of an fmpq (or anything :func:`verify.certify.exact.to_fmpq` takes)."""
    f = to_fmpq(q)
    return Fraction(int(f.p), int(f.q))


# --------------------------------------------------------------------------- building proofs
@dataclass(frozen=True)
class Item:
    """One certificate to prove as a piece of a proof.

    Attributes
    ----------
    cert : Certificate
        The solver's certificate (with its variables).
    lo, hi : float
        The alpha interval it covers.
    substitute : mapping
        Printed bounds replacing the solver's values (``{"gamma": Fraction(...)}``).
    """

    cert: Any
    lo: float
    hi: float
    substitute: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class Claimed:
    """The outcome of :func:`prove_items`.

    Attributes
    ----------
    passed : bool
        Every piece proved with its substitutions, at ``margin`` and ``neg_margin``.
    reason : str
    proof : dict
        The artefact's proof (``"type": "lmi"``).
    margin : Printed
        The proved margin (every matrix ``>= margin I``), ``0`` if no positive one was.
    neg_margin : Printed or None
    n_matrices : int
    """

    passed: bool
    reason: str
    proof: dict
    margin: bounds.Printed
    neg_margin: bounds.Printed | None
    n_matrices: int


ZERO = bounds.Printed("0", Fraction(0))


def lower_candidates(x: float | None, digits: int) -> list[bounds.Printed]:
    """Printed lower bounds of ``x`` to try, largest first: ``digits`` digits, a hair lower, then 0.

    The first is what the table prints when it proves; the next ones absorb the
    solver's own tolerance (a constraint met to 1e-9, not exactly) and the rounding
    of the decision variables; 0 always remains (plain positive definiteness).
    """
    out: list[bounds.Printed] = []
    if x is not None and math.isfinite(x) and x > 0:
        for v, d in ((x, digits), (x * (1 - 1e-6), digits), (x * (1 - 1e-3), digits), (0.5 * x, 1)):
            p = bounds.down(v, d)
            if p.value > 0 and p.value not in [q.value for q in out]:
                out.append(p)
    return out + [ZERO]


def prove_items(items: list[Item], *, margin: float | None = None,
                neg_margin: float | None = None, margin_digits: int = 3,
                neg_digits: int = 6, level: Mapping[str, Any] | None = None) -> Claimed:
    """Prove the pieces with their substitutions, at the largest printed margins that hold.

    Parameters
    ----------
    items : list of Item
    margin : float, optional
        The float re-check's smallest eigenvalue over every matrix (the table's
        ``margin``); the proved margin is the largest of :func:`lower_candidates`.
    neg_margin : float, optional
        A margin claimed of the negated LMIs only (a stability certificate's t).
    level : mapping, optional
        ``{"value": Printed, "r": float, "residual_sum": float or None}``: an invariant
        level claimed for every piece (:func:`check_level`).

    Returns
    -------
    Claimed
        ``passed`` False with the reason if a piece fails even at margin 0 (then the
        printed bounds are not proved: the row must not hold).
    """
    built, pieces = [], []
    for it in items:
        vals = exact_values(it.cert, substitute=it.substitute)
        pieces.append(lmi_piece(it.cert.kind, it.cert.data, vals, it.lo, it.hi))
        try:
            built.append(build_conditions(it.cert.kind, it.cert.data, vals))
        except (ValueError, TypeError, KeyError, ZeroDivisionError, AttributeError) as exc:
            return Claimed(False, f"cannot build the exact matrices: {exc}", {}, ZERO, None, 0)
    negs = lower_candidates(neg_margin, neg_digits) if neg_margin is not None else [None]
    last = ""
    for t in negs:
        for m in lower_candidates(margin, margin_digits):
            n, ok = 0, True
            for k, conds in enumerate(built):
                res = check_conditions(conds, margin=m.value, neg_margin=t.value if t else 0)
                if not res.passed:
                    ok = False
                    last = (f"piece {k + 1} of {len(built)}: " if len(built) > 1 else "") + res.reason
                    break
                n += res.n_matrices
            if ok:
                proof = {"type": "lmi", "pieces": pieces,
                         "neg_margin": q_text(t.value) if t is not None else None}
                if level is not None:
                    proof["level"] = {"value": q_text(level["value"].value), "r": q_text(level["r"]),
                                      "residual_sum": (q_text(level["residual_sum"])
                                                       if level.get("residual_sum") is not None else None)}
                    lv = check_levels(proof)
                    if not lv.passed:
                        return Claimed(False, lv.reason, proof, m, t, n)
                return Claimed(True, "", proof, m, t, n)
    return Claimed(False, f"the printed bounds are not proved: {last}", {}, ZERO, None, 0)


def float_neg_margin(cert: Any) -> float:
    """Smallest eigenvalue (float) over the negated LMIs of a certificate (role ``"neg"``)."""
    from verify.certify.lmi import CONDITIONS, FloatOps

    worst = math.inf
    for _, M, role in CONDITIONS[cert.kind](FloatOps, cert.data, cert.values()):
        if role == "neg":
            M = np.asarray(M, dtype=float)
            worst = min(worst, float(np.linalg.eigvalsh(0.5 * (M + M.T))[0]))
    return worst
