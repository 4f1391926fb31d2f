"""Ball arithmetic (python-flint ``arb``) for the sampled-data proofs: conversions and bounds.

Every function here returns a *rigorous* answer: a ball that contains the true value, an
upper bound that is at least it, or a positive-definiteness verdict that holds for every
matrix inside the ball matrix given. Floats enter only as exact dyadic rationals (a binary64
float *is* one) or as a heuristic candidate that is then proved (:func:`norm2_upper`
guesses the spectral norm in floats and proves the guess by a ball LDL').

Precision: :data:`PREC` bits, set with ``flint.ctx.workprec`` by the callers
(:func:`prec`); radii then come from the arithmetic itself, not from a tolerance.
"""

from __future__ import annotations

import math
from contextlib import contextmanager
from fractions import Fraction
from typing import Any

import numpy as np
from flint import arb, arb_mat, ctx, fmpq, fmpq_mat

__all__ = ["PREC", "prec", "ball", "bmat", "qmat", "mid", "upper_q", "lower_q", "upper_f",
           "ball_pd", "ball_ldl_pd", "frob_upper", "norm2_upper", "sym", "lam_max_upper", "lam_min_lower",
           "inv_exact", "entries_abs_upper"]

#: Working precision [bits] of the sampled-data enclosures.
PREC = 128


@contextmanager
def prec(bits: int = PREC):
    """Run the block at ``bits`` of working precision (flint's global context, restored)."""
    with ctx.workprec(int(bits)):
        yield


def ball(x: Any) -> arb:
    """An exact ball (radius 0) of a float, int, Fraction or fmpq; an arb is returned as is."""
    if isinstance(x, arb):
        return x
    if isinstance(x, fmpq):
        return arb(x)
    if isinstance(x, Fraction):
        return arb(fmpq(x.numerator, x.denominator))
    if isinstance(x, (int, np.integer)) and not isinstance(x, bool):
        return arb(int(x))
    xf = float(x)
    if not math.isfinite(xf):
        raise ValueError(f"cannot enclose the non-finite value {x!r}")
    return arb(xf)


def bmat(X: Any) -> arb_mat:
    """An arb_mat from a float array (exactly), an fmpq_mat, or an arb_mat (as is)."""
    if isinstance(X, arb_mat):
        return X
    if isinstance(X, fmpq_mat):
        return arb_mat(X)
    A = np.atleast_2d(np.asarray(X, dtype=float))
    if A.ndim != 2:
        raise ValueError(f"expected a matrix, found shape {A.shape}")
    if not np.all(np.isfinite(A)):
        raise ValueError("cannot enclose a matrix with non-finite entries")
    r, c = A.shape
    return arb_mat(r, c, [float(v) for v in A.ravel()]) if A.size else arb_mat(r, c)


def qmat(X: np.ndarray) -> fmpq_mat:
    """The exact rational matrix of a float array."""
    A = np.atleast_2d(np.asarray(X, dtype=float))
    r, c = A.shape
    M = fmpq_mat(r, c)
    for i in range(r):
        for j in range(c):
            n, d = float(A[i, j]).as_integer_ratio()
            M[i, j] = fmpq(n, d)
    return M


def mid(X: arb_mat) -> np.ndarray:
    """The midpoints as a float array (rounded to nearest: a heuristic, not a bound)."""
    return np.array([[float(X[i, j].mid()) for j in range(X.ncols())] for i in range(X.nrows())])


def _point_q(p: arb) -> fmpq:
    m, e = p.man_exp()
    m, e = int(m), int(e)
    return fmpq(m * 2**e) if e >= 0 else fmpq(m, 2 ** (-e))


def upper_q(x: arb) -> fmpq:
    """The exact upper end of a ball, as a rational.

    Raises
    ------
    ValueError
        If the ball is not finite.
    """
    if not x.is_finite():
        raise ValueError(f"the ball {x} is not finite")
    return _point_q(x.upper())


def lower_q(x: arb) -> fmpq:
    """The exact lower end of a ball, as a rational."""
    if not x.is_finite():
        raise ValueError(f"the ball {x} is not finite")
    return _point_q(x.lower())


def upper_f(x: arb) -> float:
    """A float >= the upper end of a ball (rounded up: a bound that may be used in floats)."""
    q = upper_q(x)
    f = int(q.p) / int(q.q)
    return f if fmpq(*Fraction(f).as_integer_ratio()) >= q else math.nextafter(f, math.inf)


def entries_abs_upper(X: arb_mat) -> float:
    """max |x_ij| over the ball matrix, rounded up (a float bound)."""
    best = 0.0
    for i in range(X.nrows()):
        for j in range(X.ncols()):
            best = max(best, upper_f(abs(X[i, j])))
    return best


def ball_pd(M: arb_mat, shift: Any = 0, basis: np.ndarray | None = None) -> tuple[bool, str]:
    """Is every matrix in the ball matrix ``M - shift I`` positive definite?

    First in the float eigenbasis V of the midpoint: ``V' (M - shift I) V`` is congruent to it
    (same inertia, Sylvester's law, V invertible) and nearly diagonal; strict diagonal dominance
    with a positive diagonal, checked in balls, proves it positive definite. Failing that, the
    ball LDL' (:func:`ball_ldl_pd`).
    """
    n = M.nrows()
    if M.ncols() != n:
        return False, f"not square ({n}x{M.ncols()})"
    if n == 0:
        return True, ""
    s = ball(shift)
    A = M - arb_mat(n, n, [s if i == j else 0 for i in range(n) for j in range(n)]) if s != 0 else M
    V = basis
    if V is None:
        Mf = mid(A)
        try:
            _, V = np.linalg.eigh(0.5 * (Mf + Mf.T))
        except np.linalg.LinAlgError:
            V = None
    if V is not None and np.all(np.isfinite(V)):
        Vb = bmat(V)
        B = Vb.transpose() * A * Vb
        ok = True
        for i in range(n):
            off = sum((abs(B[i, j]) for j in range(n) if j != i), arb(0))
            if not B[i, i] - off > 0:
                ok = False
                break
        if ok:
            return True, ""
    return ball_ldl_pd(M, shift)


def ball_ldl_pd(M: arb_mat, shift: Any = 0) -> tuple[bool, str]:
    """Is every matrix in the ball matrix ``M - shift I`` positive definite? (ball LDL').

    Gaussian elimination without pivoting in ball arithmetic encloses the pivots of every
    matrix in the box; if every pivot ball is > 0, every symmetric member has positive
    leading minors (Sylvester), i.e. is positive definite. ``False`` means *not proved*
    (a pivot ball reaches 0 or below), with the pivot's index.
    """
    n = M.nrows()
    if M.ncols() != n:
        return False, f"not square ({n}x{M.ncols()})"
    s = ball(shift)
    A = [[M[i, j] - (s if i == j else 0) for j in range(n)] for i in range(n)]
    for k in range(n):
        d = A[k][k]
        if not d > 0:
            return False, f"ball LDL' pivot {k + 1} of {n} is not proved > 0"
        rk = A[k]
        for i in range(k + 1, n):
            f = A[i][k] / d
            ri = A[i]
            for j in range(k + 1, n):
                ri[j] = ri[j] - f * rk[j]
    return True, ""


def frob_upper(X: arb_mat) -> arb:
    """An exact point >= the Frobenius norm of every matrix in the ball matrix."""
    s = arb(0)
    for i in range(X.nrows()):
        for j in range(X.ncols()):
            a = abs(X[i, j]).upper()
            s += a * a
    return s.sqrt().upper() if s > 0 else arb(0)


def sym(X: arb_mat) -> arb_mat:
    """(X + X') / 2."""
    return (X + X.transpose()) * arb(0.5)


def lam_max_upper(S: arb_mat, *, rel: float = 1e-9) -> arb:
    """An exact point t >= lambda_max of every symmetric matrix in the ball ``S``.

    The float eigenvalue of the midpoint, raised by ``rel`` (relative to the spectral
    radius) and by the entries' radii, is proved by a ball LDL' of ``t I - S``; failing
    that, t is raised tenfold in the excess up to four times, then Gershgorin is used.
    """
    n = S.nrows()
    if n == 0:
        return arb(0)
    Mf = mid(S)
    ev, V = np.linalg.eigh(0.5 * (Mf + Mf.T))
    scale = max(float(np.max(np.abs(ev))), 1e-300)
    rad = max(float(S[i, j].rad()) for i in range(n) for j in range(n)) * n
    excess = rel * scale + 2.0 * rad
    for _ in range(5):
        t = ball(float(ev[-1]) + excess)
        ok, _ = ball_pd(arb_mat(n, n, [t if i == j else 0 for i in range(n) for j in range(n)]) - S,
                        basis=V)  # t I - S has S's eigenvectors
        if ok:
            return t
        excess *= 10.0
    g = max(S[i, i] + sum(abs(S[i, j]) for j in range(n) if j != i) for i in range(n))
    return g.upper()


def lam_min_lower(S: arb_mat, *, rel: float = 1e-9) -> arb:
    """An exact point t <= lambda_min of every symmetric matrix in the ball ``S`` (may be <= 0)."""
    return -lam_max_upper(-S, rel=rel)


def norm2_upper(X: arb_mat, *, rel: float = 1e-9) -> arb:
    """An exact point >= the spectral norm of every matrix in the ball ``X``.

    sqrt of :func:`lam_max_upper` of X'X, or the Frobenius norm if that is smaller.
    """
    if X.nrows() == 0 or X.ncols() == 0:
        return arb(0)
    if X.nrows() == 1 or X.ncols() == 1:  # a vector: its 2-norm is the Frobenius norm
        return frob_upper(X)
    G = X.transpose() * X if X.nrows() >= X.ncols() else X * X.transpose()
    t = lam_max_upper(G, rel=rel)
    a = t.sqrt().upper() if t > 0 else arb(0)
    f = frob_upper(X)
    return a if a < f else f


def inv_exact(S: np.ndarray) -> fmpq_mat:
    """The exact rational inverse of a float matrix.

    Raises
    ------
    ZeroDivisionError
        If it is singular.
    """
    return qmat(S).inv()
