"""Affine families of linear systems over an alpha interval (the polytopes the LMIs are posed on).

A :class:`Polytope` holds the two vertex systems of ``x_dot = A(alpha) x + B w,
y = C x + D w`` with A (and optionally B, C, D) affine in alpha on
``[alpha_lo, alpha_hi]``, plus the state coordinates T in which the LMIs are
posed (:func:`coordinates`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import control
import numpy as np
import scipy.linalg

from design.affine import interpolate
from verify.certify.norms import SystemDimensionError, as_statespace, check_matrices

__all__ = ["AFFINE_RTOL", "NotAffineError", "Polytope", "coordinates", "polytope",
           "polytope_from_function", "single_system"]

#: Relative tolerance of the affinity check of a family A(alpha).
AFFINE_RTOL = 1e-9


class NotAffineError(ValueError):
    """The family is not affine in alpha, or B, C, D depend on alpha where they may not."""


@dataclass(frozen=True, eq=False)
class Polytope:
    """Affine family of systems over an alpha interval, given by its two vertices.

    Attributes
    ----------
    A_lo, A_hi : ndarray, (n, n)
        A(alpha_lo) and A(alpha_hi); A(alpha) is their affine interpolation.
    B : ndarray, (n, m)
    C : ndarray, (p, n)
    D : ndarray, (p, m)
        B, C, D at alpha_lo.
    alpha_lo, alpha_hi : float
    T : ndarray, (n, n)
        State transformation x = T z in which the LMIs are posed:
        A_z = T^-1 A T, B_z = T^-1 B, C_z = C T (see :func:`coordinates`).
    name : str
        Free-text description (model, controller, input -> output).
    B_hi, C_hi, D_hi : ndarray or None
        B, C, D at alpha_hi when they vary with alpha too (affinely); None when
        constant. Only conditions that are affine in the varying matrices may
        be posed on such a polytope (:mod:`verify.certify.lmi.conditions` checks it).
    """

    A_lo: np.ndarray
    A_hi: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    alpha_lo: float
    alpha_hi: float
    T: np.ndarray
    name: str = ""
    B_hi: np.ndarray | None = None
    C_hi: np.ndarray | None = None
    D_hi: np.ndarray | None = None

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A_lo.shape[0]

    @property
    def io_varies(self) -> bool:
        """Whether B, C or D depend on alpha."""
        return any(m is not None for m in (self.B_hi, self.C_hi, self.D_hi))

    @property
    def vertices(self) -> list[np.ndarray]:
        """The distinct vertex matrices A (one for a single system)."""
        if np.array_equal(self.A_lo, self.A_hi) and not self.io_varies:
            return [self.A_lo]
        return [self.A_lo, self.A_hi]

    @property
    def alpha_range(self) -> str:
        """``"[lo, hi]"`` or ``"{alpha}"`` for a single system."""
        if self.alpha_lo == self.alpha_hi:
            return f"{{{self.alpha_lo:g}}}"
        return f"[{self.alpha_lo:g}, {self.alpha_hi:g}]"

    def _interp(self, lo: np.ndarray, hi: np.ndarray | None, alpha: float) -> np.ndarray:
        return interpolate(lo, hi, alpha, self.alpha_lo, self.alpha_hi)

    def A(self, alpha: float) -> np.ndarray:
        """A(alpha) by affine interpolation (float)."""
        return self._interp(self.A_lo, self.A_hi, alpha)

    def matrices(self, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(A, B, C, D) at ``alpha`` by affine interpolation (float)."""
        return (self.A(alpha), self._interp(self.B, self.B_hi, alpha),
                self._interp(self.C, self.C_hi, alpha), self._interp(self.D, self.D_hi, alpha))

    def data(self) -> dict[str, Any]:
        """The matrices the certificates are built from (floats)."""
        d = {"A_lo": self.A_lo, "A_hi": self.A_hi, "B": self.B, "C": self.C, "D": self.D,
             "T": self.T}
        for k in ("B_hi", "C_hi", "D_hi"):
            if getattr(self, k) is not None:
                d[k] = getattr(self, k)
        return d

    def ss(self, alpha: float) -> control.StateSpace:
        """The member system at ``alpha`` as a ``control.StateSpace``."""
        return control.ss(*self.matrices(alpha))


def _balance(A: np.ndarray) -> np.ndarray:
    """Powers-of-two diagonal scaling that balances ``A`` (LAPACK gebal, no permutation)."""
    if A.shape[0] == 0:
        return np.ones(0)
    _, (scale, _) = scipy.linalg.matrix_balance(A, permute=False, separate=True)
    return 2.0 ** np.round(np.log2(np.asarray(scale, dtype=float)))


def _round_matrix(T: np.ndarray, bits: int = 40) -> np.ndarray:
    """Round every entry to a multiple of 2^-k max|T| (k = bits): exact, short dyadics."""
    scale = float(np.max(np.abs(T)))
    if scale == 0:
        return T
    q = 2.0 ** (math.floor(math.log2(scale)) - bits)
    return np.round(T / q) * q


def _real_modal_basis(A: np.ndarray) -> np.ndarray | None:
    """Columns [Re v, Im v] (one pair per complex pair) and real v: A in real modal form.

    Each complex eigenvector is scaled to |v| = sqrt(2) so the pair block is
    [[sigma, omega], [-omega, sigma]] with columns of unit-order norm. Returns
    None if A is not (numerically) diagonalisable.
    """
    lam, V = np.linalg.eig(A)
    n = len(lam)
    order = np.lexsort((lam.imag, lam.real))
    done = np.zeros(n, dtype=bool)
    cols: list[np.ndarray] = []
    for i in order:
        if done[i]:
            continue
        v = V[:, i]
        tol = 1e-12 * max(1.0, abs(lam[i]))
        if abs(lam[i].imag) > tol:
            if lam[i].imag < 0:
                continue
            j = int(np.argmin(np.abs(lam - np.conj(lam[i])) + 1e300 * done))
            done[j] = True
            v = v * (math.sqrt(2.0) / np.linalg.norm(v))
            cols += [v.real, v.imag]
        else:
            k = int(np.argmax(np.abs(v)))
            v = (v * np.conj(v[k]) / abs(v[k])).real
            cols.append(v / np.linalg.norm(v))
        done[i] = True
    if len(cols) != n:
        return None
    T = np.column_stack(cols)
    if not np.all(np.isfinite(T)) or np.linalg.cond(T) > 1e8:
        return None
    return T


def coordinates(A_lo: np.ndarray, A_hi: np.ndarray, how: str = "modal") -> np.ndarray:
    """State transformation T (x = T z) in which the LMIs are posed.

    ``"none"``: T = I. ``"balance"``: the powers-of-two diagonal of LAPACK
    gebal on |A_lo| + |A_hi|. ``"modal"`` (default): the real modal basis of
    the centre A_c = (A_lo + A_hi)/2, in which A_c is block diagonal with
    blocks [[sigma, omega], [-omega, sigma]]; P = I is then a Lyapunov matrix
    of the centre with A'P + PA = 2 diag(sigma), so the eps margins are
    measured against the slowest decay rather than against products with the
    stiffest mode (with the paper's undamped beam the highest mode has a
    damping ratio of ~1e-7, which Clarabel cannot resolve in the physical
    coordinates). Falls back to ``"balance"`` if A_c is not diagonalisable
    with cond(T) < 1e8.

    T is rounded to 40-bit dyadic entries (any invertible T gives an
    equivalent LMI by congruence; the exact check uses this T and its exact
    rational inverse).
    """
    n = A_lo.shape[0]
    if how == "none" or n == 0:
        return np.eye(n)
    if how not in ("balance", "modal"):
        raise ValueError(f"coordinates must be 'none', 'balance' or 'modal', found {how!r}")
    D = np.diag(_balance(0.5 * (np.abs(A_lo) + np.abs(A_hi))))
    if how == "modal":
        T = _real_modal_basis(0.5 * (A_lo + A_hi))
        if T is not None:
            return _round_matrix(T)
    return D


def polytope(
    A_lo, A_hi, B, C, D, alpha_lo: float, alpha_hi: float, *, coords: str = "modal",
    name: str = "", B_hi=None, C_hi=None, D_hi=None,
) -> Polytope:
    """Build a :class:`Polytope` from vertex matrices, checking every shape.

    ``B_hi``, ``C_hi``, ``D_hi`` (optional) are B, C, D at ``alpha_hi`` when they
    vary with alpha; ``B``, ``C``, ``D`` are then their values at ``alpha_lo``.
    A ``*_hi`` equal to its ``alpha_lo`` value is stored as constant (None).

    Raises
    ------
    SystemDimensionError
        On a non-square, non-finite or mis-sized matrix.
    ValueError
        If ``alpha_lo > alpha_hi`` or a bound is not finite.
    """
    A_lo, B, C, D = check_matrices(A_lo, B, C, D)
    A_hi, B2, C2, D2 = check_matrices(A_hi, B if B_hi is None else B_hi,
                                      C if C_hi is None else C_hi, D if D_hi is None else D_hi)
    if A_hi.shape != A_lo.shape:
        raise SystemDimensionError(f"A_hi must have shape {A_lo.shape}, found {A_hi.shape}")
    for nm, lo_m, hi_m in (("B", B, B2), ("C", C, C2), ("D", D, D2)):
        if hi_m.shape != lo_m.shape:
            raise SystemDimensionError(f"{nm}_hi must have shape {lo_m.shape}, found {hi_m.shape}")
    lo, hi = float(alpha_lo), float(alpha_hi)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"alpha range must be finite with lo <= hi, found [{alpha_lo}, {alpha_hi}]")
    if lo == hi and not (np.array_equal(A_lo, A_hi) and np.array_equal(B, B2)
                         and np.array_equal(C, C2) and np.array_equal(D, D2)):
        raise ValueError("a degenerate alpha range needs equal vertices")
    T = coordinates(A_lo, A_hi, coords)
    var = {nm: (None if np.array_equal(lo_m, hi_m) else hi_m)
           for nm, lo_m, hi_m in (("B_hi", B, B2), ("C_hi", C, C2), ("D_hi", D, D2))}
    return Polytope(A_lo, A_hi, B, C, D, lo, hi, T, name, **var)


def _select(sys: control.StateSpace, inputs, outputs) -> control.StateSpace:
    def idx(labels, want, what):
        if want is None:
            return list(range(len(labels)))
        want = [want] if isinstance(want, (str, int)) else list(want)
        out = []
        for w in want:
            if isinstance(w, int):
                out.append(w)
            elif w in labels:
                out.append(labels.index(w))
            else:
                raise SystemDimensionError(f"no {what} named {w!r}; the system has {labels}")
        return out

    i = idx(list(sys.input_labels), inputs, "input")
    o = idx(list(sys.output_labels), outputs, "output")
    return control.ss(sys.A, sys.B[:, i], sys.C[o, :], sys.D[np.ix_(o, i)])


def polytope_from_function(
    fn: Callable[[float], Any],
    alpha_lo: float,
    alpha_hi: float,
    *,
    inputs=None,
    outputs=None,
    coords: str = "modal",
    name: str = "",
    n_check: int = 3,
    io_affine: bool = False,
) -> Polytope:
    """Polytope of ``fn(alpha)`` (a StateSpace) over ``[alpha_lo, alpha_hi]``.

    ``fn`` is evaluated at both ends and at ``n_check`` interior points, which
    must lie on the affine interpolation to ``AFFINE_RTOL`` (relative to the
    largest entry of each matrix). B, C, D must be constant unless
    ``io_affine`` (then they are interpolated affinely like A and checked the same way).

    Parameters
    ----------
    fn : callable
        ``alpha -> control.StateSpace``.
    inputs, outputs : str, int, list or None
        Channels to keep (names or indices); None keeps all.
    io_affine : bool
        Allow B, C, D to depend (affinely) on alpha.

    Raises
    ------
    NotAffineError
        If a matrix is not affine in alpha, or B, C, D vary and ``io_affine`` is False.
    """
    lo_sys = _select(as_statespace(fn(alpha_lo)), inputs, outputs)
    hi_sys = _select(as_statespace(fn(alpha_hi)), inputs, outputs)

    def scale_of(*ms: np.ndarray) -> float:
        return max([1.0] + [float(np.max(np.abs(m))) for m in ms if m.size])

    if not io_affine:
        for nm in "BCD":
            a, b = getattr(lo_sys, nm), getattr(hi_sys, nm)
            if not np.allclose(a, b, rtol=0, atol=AFFINE_RTOL * scale_of(a, b)):
                raise NotAffineError(f"{nm} depends on alpha; only A(alpha) may (io_affine=False)")
    extra = {} if not io_affine else {"B_hi": hi_sys.B, "C_hi": hi_sys.C, "D_hi": hi_sys.D}
    poly = polytope(lo_sys.A, hi_sys.A, lo_sys.B, lo_sys.C, lo_sys.D, alpha_lo, alpha_hi,
                    coords=coords, name=name, **extra)
    if alpha_hi > alpha_lo:
        for k in range(1, n_check + 1):
            a = alpha_lo + (alpha_hi - alpha_lo) * k / (n_check + 1)
            mid = _select(as_statespace(fn(a)), inputs, outputs)
            for nm, want in zip("ABCD", poly.matrices(a), strict=True):
                got = getattr(mid, nm)
                sc = scale_of(getattr(lo_sys, nm), getattr(hi_sys, nm))
                err = float(np.max(np.abs(got - want))) / sc if got.size else 0.0
                if err > AFFINE_RTOL:
                    raise NotAffineError(
                        f"{nm}(alpha) is not affine: at alpha = {a:g} it differs from the "
                        f"interpolation of the vertices by {err:.3g} (relative), tolerance "
                        f"{AFFINE_RTOL:g}")
    return poly


def single_system(sys, *, inputs=None, outputs=None, coords: str = "modal",
                  name: str = "") -> Polytope:
    """A degenerate polytope holding one system (alpha range {0})."""
    s = _select(as_statespace(sys), inputs, outputs)
    return polytope(s.A, s.A, s.B, s.C, s.D, 0.0, 0.0, coords=coords, name=name)
