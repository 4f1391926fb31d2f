"""Exact-arithmetic re-check of an LMI certificate (python-flint rationals).

A solver's answer is a floating-point matrix that satisfies the LMI up to
the solver's tolerances. This module turns it into a proof:

1. every decision matrix is symmetrised and rounded to a short dyadic
   rational (entries on the grid 2^-bits max|X|, ``bits = 40``), scalars
   likewise; fixed parameters and the system matrices are converted exactly
   (a binary float *is* a dyadic rational);
2. the condition matrices are built **exactly** by the very same builder that
   posed the cvxpy problem (:data:`verify.certify.lmi.CONDITIONS`), with an exact
   backend (:class:`ExactOps`: ``flint.fmpq_mat``; the coordinate change
   T^-1 is the exact rational inverse);
3. each matrix is checked to be exactly symmetric and positive definite: by the
   sign pattern of its exact characteristic polynomial (:func:`symmetric_integer_pd`,
   on the matrix scaled to integers, or first on a 64-bit rounding of it minus the
   rounding's bound), and when that fails, Sylvester's criterion by fraction-free
   elimination names the first leading minor that is not > 0.

Parameters whose float value is a rounding of an exact one (the sector product
k1 k2) are taken exactly (``Certificate.exact``); a printed bound can replace the
solver's value (``substitute``: gamma rounded up, rho down, the printed sector), and
every matrix can be asked to exceed a printed margin (``margin``, ``neg_margin``), so
the check proves what a table prints (:mod:`verify.certify.proofs` stores exactly these
values for the gate).

The proof is for the system matrices as stored in floating point (the FE
model is itself a float approximation). A certificate *holds* only when this
exact check passes, the solver status is ``optimal`` and the float re-check
passes (:func:`check_certificate`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from fractions import Fraction
from typing import Any

import numpy as np
from flint import fmpq, fmpq_mat

from verify.certify.lmi import CONDITIONS, Certificate, float_check

__all__ = [
    "to_fmpq",
    "rational_matrix",
    "round_dyadic",
    "QMat",
    "ExactOps",
    "ldl_pivots",
    "is_positive_definite",
    "bareiss_minors_positive",
    "symmetric_integer_pd",
    "leading_minors",
    "ExactCheck",
    "exact_check",
    "exact_values",
    "build_conditions",
    "check_conditions",
    "prove",
    "CheckedCertificate",
    "check_certificate",
    "ROUND_BITS",
]

#: Bits kept when rounding the solver's decision variables.
ROUND_BITS = 40


def to_fmpq(x: Any) -> fmpq:
    """Exact rational value of a finite float, int, Fraction or fmpq.

    Raises
    ------
    ValueError
        For NaN or infinity.
    """
    if isinstance(x, fmpq):
        return x
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return fmpq(int(x))
    if isinstance(x, Fraction):
        return fmpq(x.numerator, x.denominator)
    xf = float(x)
    if not math.isfinite(xf):
        raise ValueError(f"cannot convert non-finite value {x!r} to a rational")
    num, den = xf.as_integer_ratio()
    return fmpq(num, den)


def round_dyadic(x: float, quantum_exp: int) -> fmpq:
    """``x`` rounded to the nearest multiple of 2^quantum_exp, as an exact rational."""
    xf = float(x)
    if not math.isfinite(xf):
        raise ValueError(f"cannot round non-finite value {x!r}")
    k = round(math.ldexp(xf, -quantum_exp))
    return fmpq(k) * (fmpq(2) ** quantum_exp if quantum_exp >= 0 else fmpq(1, 2 ** (-quantum_exp)))


def _quantum(X: np.ndarray, bits: int) -> int:
    m = float(np.max(np.abs(X))) if X.size else 0.0
    if m == 0.0:
        return 0
    return math.floor(math.log2(m)) - bits


def rational_matrix(X, *, bits: int | None = None, symmetric: bool = False) -> fmpq_mat:
    """An ``fmpq_mat`` from a float matrix: exact (``bits=None``) or rounded.

    Parameters
    ----------
    X : array_like, (r, c)
    bits : int or None
        None converts every float exactly; an int rounds every entry to the
        grid 2^(floor(log2 max|X|) - bits).
    symmetric : bool
        Symmetrise (X + X')/2 first and fill the lower triangle from the upper
        one, so the result is exactly symmetric.

    Raises
    ------
    ValueError
        If ``X`` is not 2-D or not finite, or ``symmetric`` and not square.
    """
    X = np.asarray(X, dtype=float)
    if X.ndim != 2:
        raise ValueError(f"expected a 2-D matrix, found shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ValueError("matrix has non-finite entries")
    r, c = X.shape
    if symmetric:
        if r != c:
            raise ValueError(f"a symmetric matrix must be square, found {X.shape}")
        X = 0.5 * (X + X.T)
    q = _quantum(X, bits) if bits is not None else None
    M = fmpq_mat(r, c)
    for i in range(r):
        for j in range(c):
            if symmetric and j < i:
                M[i, j] = M[j, i]
                continue
            M[i, j] = to_fmpq(X[i, j]) if q is None else round_dyadic(X[i, j], q)
    return M


class QMat:
    """Thin wrapper of ``fmpq_mat`` with numpy-like operators (@, +, -, .T, scalar *)."""

    __slots__ = ("m",)

    def __init__(self, m: fmpq_mat):
        self.m = m

    @property
    def shape(self) -> tuple[int, int]:
        return (self.m.nrows(), self.m.ncols())

    @property
    def T(self) -> QMat:
        return QMat(self.m.transpose())

    def __matmul__(self, other: QMat) -> QMat:
        return QMat(self.m * _as_mat(other).m)

    def __add__(self, other: QMat) -> QMat:
        return QMat(self.m + _as_mat(other).m)

    def __sub__(self, other: QMat) -> QMat:
        return QMat(self.m - _as_mat(other).m)

    def __neg__(self) -> QMat:
        return QMat(-self.m)

    def __getitem__(self, key: tuple[slice, slice]) -> QMat:
        """A 2-D block ``M[rows, cols]`` (slices only), as numpy slices it."""
        if not (isinstance(key, tuple) and len(key) == 2 and all(isinstance(k, slice) for k in key)):
            raise TypeError("QMat supports 2-D slicing M[r0:r1, c0:c1] only")
        rows = range(*key[0].indices(self.m.nrows()))
        cols = range(*key[1].indices(self.m.ncols()))
        out = fmpq_mat(len(rows), len(cols))
        for i, r in enumerate(rows):
            for j, c in enumerate(cols):
                out[i, j] = self.m[r, c]
        return QMat(out)

    def __mul__(self, s: Any) -> QMat:
        if isinstance(s, QMat):
            raise TypeError("use @ for matrix products")
        return QMat(self.m * to_fmpq(s))

    __rmul__ = __mul__

    def __eq__(self, other: object) -> bool:
        return isinstance(other, QMat) and self.m == other.m

    __hash__ = None  # type: ignore[assignment]


def _as_mat(x: Any) -> QMat:
    if isinstance(x, QMat):
        return x
    raise TypeError(f"expected an exact matrix, found {type(x).__name__}")


def _scalar_or_mat(x: Any) -> Any:
    """Values for the builders: matrices as QMat, scalars as fmpq (floats and Fractions exactly)."""
    if isinstance(x, (QMat, fmpq)):
        return x
    if isinstance(x, Fraction):
        return to_fmpq(x)
    if isinstance(x, fmpq_mat):
        return QMat(x)
    arr = np.asarray(x)
    if arr.dtype == object:  # exact entries (Fractions, ints)
        arr = np.atleast_2d(arr)
        M = fmpq_mat(arr.shape[0], arr.shape[1])
        for i in range(arr.shape[0]):
            for j in range(arr.shape[1]):
                M[i, j] = to_fmpq(arr[i, j])
        return QMat(M) if np.asarray(x).ndim else M[0, 0]
    arr = arr.astype(float)
    if arr.ndim == 0:
        return to_fmpq(float(arr))
    return QMat(rational_matrix(np.atleast_2d(arr)))


class ExactOps:
    """Exact rational backend of :data:`verify.certify.lmi.CONDITIONS`."""

    @staticmethod
    def const(x: Any) -> QMat:
        if isinstance(x, QMat):
            return x
        return QMat(rational_matrix(np.atleast_2d(np.asarray(x, dtype=float))))

    @staticmethod
    def eye(n: int) -> QMat:
        M = fmpq_mat(n, n)
        for i in range(n):
            M[i, i] = 1
        return QMat(M)

    @staticmethod
    def zeros(r: int, c: int) -> QMat:
        return QMat(fmpq_mat(r, c))

    @staticmethod
    def bmat(rows: Sequence[Sequence[QMat]]) -> QMat:
        heights = [row[0].shape[0] for row in rows]
        widths = [b.shape[1] for b in rows[0]]
        M = fmpq_mat(sum(heights), sum(widths))
        r0 = 0
        for row, h in zip(rows, heights, strict=True):
            c0 = 0
            for b, w in zip(row, widths, strict=True):
                if b.shape != (h, w):
                    raise ValueError(f"block of shape {b.shape} where ({h}, {w}) was expected")
                for i in range(h):
                    for j in range(w):
                        M[r0 + i, c0 + j] = b.m[i, j]
                c0 += w
            r0 += h
        return QMat(M)

    @staticmethod
    def inv(x: Any) -> QMat:
        m = ExactOps.const(x).m
        if m.nrows() == 0:
            return QMat(m)
        return QMat(m.inv())


def ldl_pivots(M: fmpq_mat, *, stop_at_nonpositive: bool = True) -> list[fmpq]:
    """Pivots of the LDL^T factorisation (Gaussian elimination, no pivoting) of ``M``.

    For a symmetric M, M is positive definite iff all n pivots are > 0. With
    ``stop_at_nonpositive`` the elimination stops at (and includes) the first
    pivot <= 0.

    Raises
    ------
    ValueError
        If ``M`` is not square.
    """
    n = M.nrows()
    if M.ncols() != n:
        raise ValueError(f"expected a square matrix, found {n}x{M.ncols()}")
    A = [[M[i, j] for j in range(n)] for i in range(n)]
    piv: list[fmpq] = []
    for k in range(n):
        d = A[k][k]
        piv.append(d)
        if d <= 0:
            if stop_at_nonpositive:
                return piv
            if d == 0:
                return piv
        rk = A[k]
        for i in range(k + 1, n):
            f = A[i][k] / d
            if f == 0:
                continue
            ri = A[i]
            for j in range(k + 1, n):
                ri[j] -= f * rk[j]
    return piv


def leading_minors(M: fmpq_mat) -> list[fmpq]:
    """Leading principal minors det(M[:k, :k]), k = 1..n (flint exact determinants)."""
    n = M.nrows()
    out = []
    for k in range(1, n + 1):
        sub = fmpq_mat(k, k)
        for i in range(k):
            for j in range(k):
                sub[i, j] = M[i, j]
        out.append(sub.det())
    return out


def bareiss_minors_positive(M: fmpq_mat) -> int:
    """Fraction-free (Bareiss) elimination of ``M`` scaled to integers: the number of leading
    principal minors proved > 0 before the first that is not (``n`` if all are).

    The k-th Bareiss pivot of the integer matrix ``c M`` (c > 0 the common denominator) is
    ``c^k det(M[:k, :k])``; every division is exact, so the integers stay the size of the
    minors (no gcds, as the rational LDL' needs): the same verdict as :func:`ldl_pivots`,
    about 50 times faster on the 35-state cells of the sampled proofs.
    """
    return _integer_bareiss_count(_scaled_integers(M))


def _scaled_integers(M: fmpq_mat) -> list[list[int]]:
    """``c M`` as integers, c > 0 the least common denominator of the entries."""
    n, m = M.nrows(), M.ncols()
    den = 1
    for i in range(n):
        for j in range(m):
            den = math.lcm(den, int(M[i, j].q))
    return [[int(M[i, j].p) * (den // int(M[i, j].q)) for j in range(m)] for i in range(n)]


def _integer_bareiss_count(A: list[list[int]]) -> int:
    """Bareiss elimination of the integer matrix ``A`` in place: the number of leading pivots
    (principal minors) > 0 before the first that is not (``len(A)`` if all are)."""
    n = len(A)
    prev = 1
    for k in range(n):
        akk = A[k][k]
        if akk <= 0:
            return k
        rk = A[k]
        for i in range(k + 1, n):
            ri = A[i]
            aik = ri[k]
            for j in range(k + 1, n):
                ri[j] = (akk * ri[j] - aik * rk[j]) // prev
        prev = akk
    return n


def symmetric_integer_pd(A) -> bool:
    """Is the *symmetric* integer matrix ``A`` positive definite? By its characteristic polynomial.

    A symmetric matrix has only real eigenvalues, so they are all > 0 exactly when the
    coefficients c_k of ``det(x I - A) = sum c_k x^k`` alternate strictly in sign
    (``(-1)^(n - k) c_k > 0``): the c_k are then the elementary symmetric functions of the
    eigenvalues with alternating signs, and conversely ``p(-x)`` has coefficients of one sign,
    so no root <= 0. FLINT's exact integer charpoly (C) is about ten times faster than the
    Python Bareiss elimination on the sampled proofs' 30-60-state cells; the caller checks
    symmetry.
    """
    from flint import fmpz_mat

    M = A if isinstance(A, fmpz_mat) else fmpz_mat([[int(v) for v in row] for row in A])
    n = M.nrows()
    if n == 0:
        return True
    c = M.charpoly().coeffs()
    return len(c) == n + 1 and all((ck > 0) if (n - k) % 2 == 0 else (ck < 0) for k, ck in enumerate(c))


#: Bits kept by the rounded fast path of :func:`is_positive_definite`.
_FAST_BITS = 64


def _rounded_pd(M: fmpq_mat) -> bool:
    """A sufficient test: M rounded to the grid q = 2^(floor(log2 max|M|) - 64), minus n q / 2 I,
    is positive definite (then so is M: ||M - round(M)||_2 <= ||.||_F <= n q / 2), by the
    characteristic polynomial of its 65-bit integer entries (:func:`symmetric_integer_pd`)."""
    n = M.nrows()
    m = max(abs(M[i, j]) for i in range(n) for j in range(n))
    if m == 0:
        return False
    e = math.floor(math.log2(float(m))) - _FAST_BITS if math.isfinite(float(m)) and float(m) > 0 else None
    if e is None:
        return False
    sh = (n + 1) // 2 + 1  # >= n / 2 grid steps, as an integer
    A = []
    for i in range(n):
        row = []
        for j in range(n):
            q = M[i, j]
            num, den = int(q.p), int(q.q)
            # round(q / 2^e) exactly
            if e >= 0:
                v = (2 * num + den * 2**e) // (2 * den * 2**e)
            else:
                v = (2 * num * 2 ** (-e) + den) // (2 * den)
            row.append(v - sh if i == j else v)
        A.append(row)
    return symmetric_integer_pd(A)  # M is exactly symmetric (checked first), so is A


def is_positive_definite(M: fmpq_mat) -> tuple[bool, str]:
    """Exact test of symmetry and positive definiteness.

    The sign pattern of the characteristic polynomial of ``c M`` (integers, c > 0 the common
    denominator; :func:`symmetric_integer_pd`); first, for a matrix with room, the same on M
    rounded to 64 bits minus the rounding's bound (:func:`_rounded_pd`, a sufficient test on
    short integers): the verdict is exact either way. A matrix that fails gets Sylvester's
    criterion by fraction-free elimination (:func:`bareiss_minors_positive`) for the message: which
    leading minor is not > 0. Should the two exact tests ever disagree (a bug), the matrix is
    refused, saying so.

    Returns
    -------
    (bool, str)
        The verdict and, if negative, which test failed (asymmetric entry or
        the index and sign of the first non-positive pivot).
    """
    n = M.nrows()
    if M.ncols() != n:
        return False, f"not square ({n}x{M.ncols()})"
    if n == 0:
        return True, ""
    if M != M.transpose():
        for i in range(n):
            for j in range(i + 1, n):
                if M[i, j] != M[j, i]:
                    return False, f"not exactly symmetric at ({i}, {j})"
    if n >= 6 and _rounded_pd(M):
        return True, ""
    A = _scaled_integers(M)
    if symmetric_integer_pd(A):
        return True, ""
    k = _integer_bareiss_count(A)  # which leading minor fails: the message
    if k < n:
        # the pivot's value is a diagnostic of the solver's point, not reproducible: not printed
        return False, f"LDL' pivot {k + 1} of {n} is not > 0"
    return False, "the characteristic polynomial and the leading minors disagree (a bug): not certified"


@dataclass(frozen=True)
class ExactCheck:
    """Result of the exact re-check.

    Attributes
    ----------
    passed : bool
    reason : str
        Empty when passed; else the failing matrix and test.
    n_matrices : int
        Number of matrices proved positive definite.
    """

    passed: bool
    reason: str
    n_matrices: int = 0


def exact_values(cert: Certificate, *, bits: int = ROUND_BITS,
                 substitute: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The rational values the exact check builds the conditions from.

    Fixed parameters exactly (``cert.exact`` overrides a parameter whose float
    value is a rounding of an exact one, e.g. the sector product k1 k2);
    decision variables rounded to ``bits``-bit dyadics (matrices symmetrised);
    ``substitute`` replaces a value by a printed bound (e.g. gamma by the
    outward-rounded gamma the table prints), so the check proves the printed claim.
    """
    vals: dict[str, Any] = {}
    exact = dict(getattr(cert, "exact", {}) or {})
    for k, v in cert.params.items():
        vals[k] = _scalar_or_mat(exact.get(k, v))
    for k, v in cert.variables.items():
        arr = np.asarray(v, dtype=float)
        if arr.ndim == 0:
            f = float(arr)
            q = math.floor(math.log2(abs(f))) - bits if f != 0 else 0
            vals[k] = round_dyadic(f, q)
        else:
            vals[k] = QMat(rational_matrix(arr, bits=bits, symmetric=arr.shape[0] == arr.shape[1]))
    for k, v in (substitute or {}).items():
        if k not in vals:
            raise ValueError(f"cannot substitute {k!r}: the certificate has no value of that name")
        vals[k] = _scalar_or_mat(v)
    return vals


def _shifted(M: fmpq_mat, m: fmpq) -> fmpq_mat:
    if m == 0:
        return M
    S = fmpq_mat(M)
    for i in range(S.nrows()):
        S[i, i] -= m
    return S


def build_conditions(condition: str, data: Mapping[str, Any], values: Mapping[str, Any]
                     ) -> list[tuple[str, fmpq_mat, str]]:
    """The exact matrices ``(label, M, role)`` of ``condition`` (see :func:`prove`).

    Raises
    ------
    ValueError, TypeError, KeyError, ZeroDivisionError, AttributeError
        If the condition cannot be built from these data and values.
    """
    if condition not in CONDITIONS:
        raise KeyError(f"unknown condition {condition!r}")
    out = []
    for label, M, role in CONDITIONS[condition](ExactOps, data, values):
        if not isinstance(M, QMat):
            raise TypeError(f"{label}: not an exact matrix ({type(M).__name__})")
        out.append((label, M.m, role))
    return out


def check_conditions(conds: Sequence[tuple[str, fmpq_mat, str]], *, margin: Any = 0,
                     neg_margin: Any = 0) -> ExactCheck:
    """Prove every matrix of :func:`build_conditions` ``- margin I`` positive definite.

    A negated LMI (role ``"neg"``) is shifted by ``max(margin, neg_margin)``.
    """
    m, t = to_fmpq(margin), to_fmpq(neg_margin)
    for k, (label, M, role) in enumerate(conds):
        shift = max(m, t) if role == "neg" else m
        ok, why = is_positive_definite(_shifted(M, shift))
        if not ok:
            what = f" - {float(shift):.3g} I" if shift != 0 else ""
            return ExactCheck(False, f"{label}{what}: {why}", k)
    return ExactCheck(True, "", len(conds))


def prove(condition: str, data: Mapping[str, Any], values: Mapping[str, Any], *,
          margin: Any = 0, neg_margin: Any = 0) -> ExactCheck:
    """Build the conditions of ``condition`` exactly and prove each positive definite.

    Parameters
    ----------
    condition : str
        Key of :data:`verify.certify.lmi.CONDITIONS`.
    data : mapping
        The system matrices (floats, converted exactly; ``T`` inverted exactly).
    values : mapping
        Rational values (``fmpq``, :class:`QMat`) of every parameter and variable.
    margin : rational, optional
        Prove every matrix ``>= margin I`` strictly (``M - margin I > 0``).
    neg_margin : rational, optional
        Prove every negated LMI (role ``"neg"``) ``- neg_margin I > 0`` (e.g. the
        maximised margin t of a stability certificate).

    Returns
    -------
    ExactCheck
        Never raises on bad input: an unbuildable condition is a failed check.
    """
    try:
        conds = build_conditions(condition, data, values)
    except (ValueError, TypeError, KeyError, ZeroDivisionError, AttributeError) as exc:
        return ExactCheck(False, f"cannot build the exact matrices: {type(exc).__name__}: {exc}")
    return check_conditions(conds, margin=margin, neg_margin=neg_margin)


def exact_check(cert: Certificate, *, bits: int = ROUND_BITS,
                substitute: Mapping[str, Any] | None = None, margin: Any = 0,
                neg_margin: Any = 0) -> ExactCheck:
    """Prove (or refute) the certificate's conditions in exact rational arithmetic.

    Parameters
    ----------
    cert : Certificate
        From :mod:`verify.certify.lmi`; needs the solver's variables.
    bits : int
        Bits kept when rounding the decision variables.
    substitute, margin, neg_margin
        See :func:`exact_values` and :func:`prove`.

    Returns
    -------
    ExactCheck
        ``passed`` iff every condition matrix is exactly symmetric and
        positive definite.
    """
    if not cert.variables:
        return ExactCheck(False, f"no solution to check (solver status {cert.status!r})")
    try:
        vals = exact_values(cert, bits=bits, substitute=substitute)
    except (ValueError, ZeroDivisionError) as exc:
        return ExactCheck(False, f"cannot build the exact matrices: {exc}")
    return prove(cert.kind, cert.data, vals, margin=margin, neg_margin=neg_margin)


@dataclass(frozen=True)
class CheckedCertificate:
    """A certificate with both re-checks and the verdict.

    Attributes
    ----------
    cert : Certificate
    float_passed : bool
    margin : float
        Smallest eigenvalue over the matrices that must be positive definite
        (float re-check; the solver was asked for >= eps).
    float_reason : str
    exact : ExactCheck
    holds : bool
        Solver status optimal, float re-check and exact check passed, and the
        bound (if the caller gave a requirement) met.
    reason : str
        Why it does not hold ('' if it does).
    """

    cert: Certificate
    float_passed: bool
    margin: float
    float_reason: str
    exact: ExactCheck
    holds: bool
    reason: str


def check_certificate(cert: Certificate, *, bits: int = ROUND_BITS,
                      require: str = "") -> CheckedCertificate:
    """Float and exact re-check of ``cert``; ``holds`` only if both pass.

    Parameters
    ----------
    cert : Certificate
    bits : int
        Rounding of the decision variables for the exact check.
    require : str
        Optional extra requirement already evaluated by the caller and failed
        (e.g. ``"rho > 0"``); non-empty makes ``holds`` False with that reason.
    """
    fc = float_check(cert)
    ex = exact_check(cert, bits=bits)
    reasons = []
    if not cert.solver_ok:
        reasons.append(cert.reason or f"solver status {cert.status!r}")
    if not fc.passed:
        reasons.append(f"float check: {fc.reason}")
    if not ex.passed:
        reasons.append(f"exact check: {ex.reason}")
    if require:
        reasons.append(require)
    return CheckedCertificate(cert, fc.passed, fc.margin, fc.reason, ex, not reasons,
                              "; ".join(reasons))
