"""Robust stability of an affine family A(alpha) over an interval, and gain sets.

Two independent ways to decide whether A(alpha) = A_lo + s (A_hi - A_lo),
s in [0, 1], is Hurwitz for **every** alpha of the interval (not a grid):

* :func:`robustly_hurwitz` -- the guardian map A -> A (+) A (Kronecker sum,
  eigenvalues lambda_i + lambda_j). If A(0) is Hurwitz and some A(s) is not,
  continuity puts an eigenvalue on the imaginary axis at a first s*, where
  lambda + conj(lambda) = 0 or 2 lambda = 0, so det(A(s*) (+) A(s*)) = 0.
  Conversely det(A (+) A) != 0 for a Hurwitz A. Hence: robustly Hurwitz iff
  A(0) is Hurwitz and det(M_lo + s dM) has no real root s in [0, 1], the
  roots being the finite real generalised eigenvalues of (M_lo, -dM).
  A candidate root is confirmed as a crossing if A(s*) or A(s* +- 1e-7) is
  not Hurwitz, or min |lambda_i + lambda_j| <= 1e-9 max|lambda| at s*, so a
  numerically spurious root is not taken for a crossing; real roots are those
  with |Im s| <= 1e-8 (1 + |s|). "Hurwitz" means Re lambda < -1e-15 max(1,
  ||A||_F), about five times the rounding error eps ||A|| of a well-conditioned
  eigenvalue (1.1e-10 1/s for the 4-mode closed loop, whose stiffest entries
  are ~1e5). A gain boundary is therefore where the least stable pole reaches
  that margin; the bisection bracket is reported as the tolerance.
* :func:`rigid_pd_gain_set` -- Routh-Hurwitz in closed form for the rigid link
  under a PD law on the filtered derivative (the linearisation of the
  ``paper`` controllers), giving the exact set of gains.

:func:`gain_set` finds the set of a scalar gain for which a family is
robustly stable by a scan and bisection, with the tolerance reported.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design.affine import interpolate

__all__ = [
    "hurwitz",
    "crossings",
    "robustly_hurwitz",
    "RobustVerdict",
    "Interval",
    "rigid_pd_gain_set",
    "gain_set",
    "format_set",
]

_REAL_TOL = 1e-8
_PAIR_TOL = 1e-9
_HURWITZ_TOL = 1e-15
_NEIGHBOUR = 1e-7


def hurwitz(A: np.ndarray, *, tol: float = _HURWITZ_TOL) -> bool:
    """True if every eigenvalue has Re < -tol max(1, ||A||_F) (default tol 1e-15)."""
    A = np.asarray(A, dtype=float)
    lam = np.linalg.eigvals(A)
    return bool(np.all(lam.real < -tol * max(1.0, float(np.linalg.norm(A)))))


def _kron_sum(A: np.ndarray) -> np.ndarray:
    n = A.shape[0]
    eye = np.eye(n)
    return np.kron(A, eye) + np.kron(eye, A)


def crossings(A_lo: np.ndarray, A_hi: np.ndarray) -> np.ndarray:
    """Values s in [0, 1] at which A_lo + s (A_hi - A_lo) has an eigenvalue on the axis.

    Returns
    -------
    ndarray
        Sorted confirmed crossings (see module docstring).
    """
    A_lo = np.asarray(A_lo, dtype=float)
    A_hi = np.asarray(A_hi, dtype=float)
    dA = A_hi - A_lo
    if not np.any(dA):
        return np.zeros(0)
    M0, dM = _kron_sum(A_lo), _kron_sum(dA)
    w = scipy.linalg.eigvals(M0, -dM, homogeneous_eigvals=True)
    a, b = w[0], w[1]
    finite = np.abs(b) > 1e-12 * np.maximum(np.abs(a), 1.0)
    s = a[finite] / b[finite]
    s = s[np.abs(s.imag) <= _REAL_TOL * (1 + np.abs(s))].real
    s = np.sort(s[(s >= -_REAL_TOL) & (s <= 1 + _REAL_TOL)])
    out = []
    for si in s:
        si = min(max(si, 0.0), 1.0)
        lam = np.linalg.eigvals(A_lo + si * dA)
        pair = np.min(np.abs(lam[:, None] + lam[None, :]))
        near = [min(max(si + d, 0.0), 1.0) for d in (-_NEIGHBOUR, 0.0, _NEIGHBOUR)]
        if pair <= _PAIR_TOL * max(1.0, float(np.max(np.abs(lam)))) or not all(
                hurwitz(A_lo + x * dA) for x in near):
            out.append(si)
    return np.asarray(out)


@dataclass(frozen=True)
class RobustVerdict:
    """Outcome of :func:`robustly_hurwitz`.

    Attributes
    ----------
    stable : bool
        A(alpha) Hurwitz for every alpha in the closed interval.
    worst_alpha : float
        Where it fails (first crossing or the unstable end), or the end with
        the largest spectral abscissa when it holds.
    abscissa : float
        max Re lambda(A(worst_alpha)).
    detail : str
    """

    stable: bool
    worst_alpha: float
    abscissa: float
    detail: str


def robustly_hurwitz(A_lo: np.ndarray, A_hi: np.ndarray, alpha_lo: float,
                     alpha_hi: float) -> RobustVerdict:
    """Is A(alpha) Hurwitz for every alpha in [alpha_lo, alpha_hi] (guardian map)?"""
    def alpha(s: float) -> float:
        return alpha_lo + s * (alpha_hi - alpha_lo)

    ab_lo = float(np.max(np.linalg.eigvals(A_lo).real))
    ab_hi = float(np.max(np.linalg.eigvals(A_hi).real))
    if not hurwitz(A_lo):
        return RobustVerdict(False, alpha_lo, ab_lo, f"A({alpha_lo:g}) is not Hurwitz")
    if not hurwitz(A_hi):
        return RobustVerdict(False, alpha_hi, ab_hi, f"A({alpha_hi:g}) is not Hurwitz")
    s = crossings(A_lo, A_hi)
    if s.size:
        a = alpha(float(s[0]))
        ab = float(np.max(np.linalg.eigvals(interpolate(A_lo, A_hi, float(s[0]), 0.0, 1.0)).real))
        return RobustVerdict(False, a, ab, f"eigenvalue crosses the imaginary axis at alpha = {a:.9g}")
    if ab_lo >= ab_hi:
        return RobustVerdict(True, alpha_lo, ab_lo, "no crossing in the interval")
    return RobustVerdict(True, alpha_hi, ab_hi, "no crossing in the interval")


@dataclass(frozen=True)
class Interval:
    """An open interval (lo, hi) of gains; lo = -inf / hi = inf allowed; empty if lo >= hi."""

    lo: float
    hi: float

    @property
    def empty(self) -> bool:
        return not self.lo < self.hi

    def __contains__(self, x: float) -> bool:
        return self.lo < x < self.hi


def rigid_pd_gain_set(
    J: float, b: float, c: float, alpha_lo: float, alpha_hi: float, tau_f: float,
    kp: tuple[float, float], kd: tuple[float, float],
) -> tuple[Interval, list[str]]:
    """Exact set of K for which the rigid PD loop is Hurwitz for every alpha (Routh-Hurwitz).

    Loop: J theta'' = tau + (c - b alpha) theta' (eq. 18 without the constant),
    tau = -(kp theta + kd theta_dot_m), theta_dot_m = s/(tau_f s + 1) theta, with
    kp = kp[0] + kp[1] K and kd = kd[0] + kd[1] K. With beta = c - b alpha in
    [beta_lo, beta_hi] (beta_hi = c - b alpha_lo for b >= 0):

    * tau_f = 0: J s^2 + (kd - beta) s + kp is Hurwitz iff kp > 0 and kd > beta;
      for every alpha iff kp > 0 and kd > beta_hi.
    * tau_f > 0: J tau_f s^3 + (J - beta tau_f) s^2 + (kd - beta + kp tau_f) s + kp;
      Routh: all coefficients > 0 and (J - beta tau_f)(kd - beta) > beta tau_f^2 kp.
      The last is a convex quadratic in beta whose minimiser lies beyond
      beta_hi once the others hold (J > beta_hi tau_f), so for every alpha iff
      J > beta_hi tau_f, kp > 0 and (J - beta_hi tau_f)(kd - beta_hi) > beta_hi tau_f^2 kp.

    Each condition is affine in K; the set is the intersection of half-lines.

    Returns
    -------
    (Interval, list of str)
        The set and the conditions in words.
    """
    betas = (c - b * alpha_lo, c - b * alpha_hi)
    bh = max(betas)
    conds: list[tuple[float, float, str]] = [(kp[0], kp[1], "kp > 0")]
    if tau_f == 0:
        conds.append((kd[0] - bh, kd[1], f"kd > max(c - b alpha) = {bh:.10g}"))
    else:
        if not J > bh * tau_f:
            return Interval(0.0, 0.0), [f"J <= beta_hi tau_f: never stable for alpha = {alpha_lo:g}"]
        g = J - bh * tau_f
        conds.append((g * (kd[0] - bh) - bh * tau_f**2 * kp[0], g * kd[1] - bh * tau_f**2 * kp[1],
                      f"(J - {bh:g} tau_f)(kd - {bh:g}) > {bh:g} tau_f^2 kp"))
    lo, hi = -math.inf, math.inf
    words = []
    for u, v, text in conds:
        words.append(text)
        if v == 0:
            if not u > 0:
                return Interval(0.0, 0.0), words + [f"{text} fails for every K"]
            continue
        root = -u / v
        if v > 0:
            lo = max(lo, root)
        else:
            hi = min(hi, root)
    return Interval(lo, hi), words


def gain_set(
    robust: Callable[[float], bool],
    grid: Sequence[float],
    *,
    rtol: float = 1e-9,
    atol: float = 1e-12,
    max_iter: int = 200,
) -> tuple[list[Interval], float]:
    """Set of gains K (within the grid's range) at which ``robust(K)`` holds.

    The predicate is evaluated on ``grid`` (sorted), and every change of
    verdict between neighbours is located by bisection to
    ``rtol |K| + atol``. Intervals that touch the ends of the grid are
    reported with that end (the set may extend beyond it).

    Returns
    -------
    (list of Interval, float)
        The intervals and the largest bisection bracket width (the tolerance).
    """
    g = np.sort(np.asarray(grid, dtype=float))
    v = [bool(robust(float(k))) for k in g]
    edges: list[tuple[float, bool]] = []
    tol_used = 0.0
    for i in range(len(g) - 1):
        if v[i] == v[i + 1]:
            continue
        a, b_ = float(g[i]), float(g[i + 1])
        va = v[i]
        for _ in range(max_iter):
            if b_ - a <= rtol * max(abs(a), abs(b_)) + atol:
                break
            m = 0.5 * (a + b_)
            if robust(m) == va:
                a = m
            else:
                b_ = m
        tol_used = max(tol_used, b_ - a)
        edges.append((0.5 * (a + b_), not va))
    intervals: list[Interval] = []
    start = float(g[0]) if v[0] else None
    for x, becomes_stable in edges:
        if becomes_stable:
            start = x
        elif start is not None:
            intervals.append(Interval(start, x))
            start = None
    if start is not None:
        intervals.append(Interval(start, float(g[-1])))
    return intervals, tol_used


def format_set(intervals: Sequence[Interval], *, grid_lo: float | None = None,
               grid_hi: float | None = None, digits: int = 10) -> str:
    """``"(0.2201, 1000]"``-style text; ends equal to the grid ends are shown as reached."""
    if not intervals or all(iv.empty for iv in intervals):
        return "empty"
    parts = []
    for iv in intervals:
        if iv.empty:
            continue
        lo = "-inf" if iv.lo == -math.inf else f"{iv.lo:.{digits}g}"
        hi = "inf" if iv.hi == math.inf else f"{iv.hi:.{digits}g}"
        lb = "[" if grid_lo is not None and iv.lo == grid_lo else "("
        rb = "]" if grid_hi is not None and iv.hi == grid_hi else ")"
        parts.append(f"{lb}{lo}, {hi}{rb}")
    return " U ".join(parts)
