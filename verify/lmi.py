"""LMI certificates in cvxpy for an affine family of linear systems.

Every certificate here is about a *polytope* of continuous-time systems

    x_dot = A(alpha) x + B w,   y = C x + D w,   alpha in [alpha_lo, alpha_hi],

with ``A(alpha)`` affine in alpha and B, C, D constant (the linearised closed
loop of the flexible link, :func:`design.controllers.closed_loop_linear`, has
this form: alpha enters only through the theta_dot coefficient c - b alpha of
the linearised disturbance, eq. 18). Because every LMI below is affine in A
for fixed decision variables, feasibility at the two vertices proves it for
every alpha in between -- the whole interval, not a grid.

Certificates (``kind``)
-----------------------
``quadratic_stability``
    One P with P > 0 and A_i' P + P A_i < 0 at both vertices: a common
    quadratic Lyapunov function, hence asymptotic stability for every alpha
    in the interval (even time-varying alpha).
``pdlf_stability``
    P(s) = P0 + s P1 with alpha = mid + s half, s in [-1, 1]. L(s) = A(s)'P(s)
    + P(s)A(s) = L0 + s L1 + s^2 L2 is quadratic in s; the S-procedure with a
    multiplier Q > 0 for 1 - s^2 >= 0 gives the sufficient LMI
    ``[[L0 + Q, L1/2], [L1/2, L2 - Q]] < 0`` (then v'L(s)v <= -(1 - s^2) v'Qv < 0),
    plus P(-1) > 0, P(1) > 0 (P is affine, so P(s) > 0 in between). It proves
    stability for every *constant* alpha in the interval.
``bounded_real``
    Bounded-real lemma: P > 0 and [[A'P+PA, PB, C'], [B'P, -g I, D'], [C, D, -g I]] < 0
    at both vertices prove ||C (sI - A(alpha))^-1 B + D||_inf < g for every alpha.
``qsr`` / ``qsr_ifofp``
    Dissipativity (Willems; Hill & Moylan) with the quadratic supply rate
    s(w, y) = y'Qy + 2 y'Sw + w'Rw: P > 0 and
    [[A'P+PA, PB], [B'P, 0]] - [[C, D], [0, I]]' [[Q, S], [S', R]] [[C, D], [0, I]] < 0
    at both vertices, i.e. V = x'Px satisfies dV/dt < s(w, y). ``qsr_ifofp`` is
    the supply of input-feedforward / output-feedback passivity
    s = y'w - rho y'y + nu w'w: with rho > 0, Q = -rho I < 0, which implies
    finite-gain L2 stability from w to y (Hill & Moylan 1980) with gain
    <= (1 + sqrt(1 + 4 rho nu)) / (2 rho); and, the LMI being strict, the loop
    stays asymptotically stable under any additional feedback w = k y with
    k + nu k^2 <= rho (k: extra anti-damping at the hub).
``sector``
    Circle criterion by the S-procedure for w = phi(y, t) in the sector
    (phi - k1 y)(k2 y - phi) >= 0: P > 0 and
    [[A'P+PA - k1 k2 C'C, PB + (k1+k2)/2 C'], [B'P + (k1+k2)/2 C, -1]] < 0
    at both vertices (the S-procedure multiplier is normalised to 1). Valid
    globally if the sector holds globally; *regional* otherwise (see
    :func:`exp_term_sector` and :func:`invariant_level`).

Margins and solvers
-------------------
Every matrix that must be positive definite is asked to be >= eps I (P >= eps I,
LMI <= -eps I, multipliers >= eps I), or >= t I with the margin t maximised
where the certificate has no other objective (then P <= I fixes the scale).
Decision matrices are ``cp.Variable((n, n), symmetric=True)`` and every LMI is
symmetrised explicitly before ``>>`` (cvxpy's ``X >> 0`` on a non-symmetric
expression silently constrains only its symmetric part). Solvers are pinned:
Clarabel first, SCS as a second opinion; any status other than ``optimal``
(including ``optimal_inaccurate``) is "not certified". A solver's answer is
only a candidate: :func:`float_check` and :func:`verify.exact.exact_check`
re-check it, and a certificate holds only when the exact check passes.

The conditions of each certificate are written once, in :data:`CONDITIONS`,
as functions of an arithmetic backend; the same code builds the cvxpy
constraints, the float re-check and the exact rational re-check.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import control
import cvxpy as cp
import numpy as np
import scipy.linalg

from verify.norms import SystemDimensionError, as_statespace, check_matrices

__all__ = [
    "SOLVERS",
    "DEFAULT_EPS",
    "SolverUnavailableError",
    "NotAffineError",
    "Polytope",
    "polytope",
    "polytope_from_function",
    "single_system",
    "coordinates",
    "Certificate",
    "CONDITIONS",
    "FloatOps",
    "quadratic_stability",
    "pdlf_stability",
    "robust_stability",
    "unstable_vertex",
    "bounded_real",
    "hinf_norm_lmi",
    "qsr_dissipativity",
    "passivity_indices",
    "sector_certificate",
    "max_symmetric_sector",
    "exp_term_sector",
    "invariant_level",
    "float_check",
    "FloatCheck",
]

#: Solvers in the order they are tried: the first is the primary, the rest second opinions.
SOLVERS: tuple[str, ...] = ("CLARABEL", "SCS")
#: Default strictness margin (``CertificateParams.eps``).
DEFAULT_EPS = 1e-6
#: Settings per solver (pinned so that results do not drift with cvxpy defaults).
_SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"max_iter": 400},
    "SCS": {"max_iters": 2000, "eps_abs": 1e-7, "eps_rel": 1e-7},
}
#: Solver statuses that are a definite answer (no point in bisecting around them).
_DEFINITE = ("infeasible", "unbounded")
#: Relative tolerance of the affinity check of a family A(alpha).
AFFINE_RTOL = 1e-9


class SolverUnavailableError(ValueError):
    """A requested solver is unknown to cvxpy or not installed."""


class NotAffineError(ValueError):
    """The family A(alpha) is not affine in alpha, or B, C, D depend on alpha."""


# --------------------------------------------------------------------------- polytope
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
    alpha_lo, alpha_hi : float
    T : ndarray, (n, n)
        State transformation x = T z in which the LMIs are posed:
        A_z = T^-1 A T, B_z = T^-1 B, C_z = C T (see :func:`coordinates`).
    name : str
        Free-text description (model, controller, input -> output).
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

    @property
    def n(self) -> int:
        """Number of states."""
        return self.A_lo.shape[0]

    @property
    def vertices(self) -> list[np.ndarray]:
        """The distinct vertex matrices (one for a single system)."""
        if np.array_equal(self.A_lo, self.A_hi):
            return [self.A_lo]
        return [self.A_lo, self.A_hi]

    @property
    def alpha_range(self) -> str:
        """``"[lo, hi]"`` or ``"{alpha}"`` for a single system."""
        if self.alpha_lo == self.alpha_hi:
            return f"{{{self.alpha_lo:g}}}"
        return f"[{self.alpha_lo:g}, {self.alpha_hi:g}]"

    def A(self, alpha: float) -> np.ndarray:
        """A(alpha) by affine interpolation (float)."""
        if self.alpha_hi == self.alpha_lo:
            return self.A_lo.copy()
        s = (alpha - self.alpha_lo) / (self.alpha_hi - self.alpha_lo)
        return (1 - s) * self.A_lo + s * self.A_hi

    def data(self) -> dict[str, Any]:
        """The matrices the certificates are built from (floats)."""
        return {"A_lo": self.A_lo, "A_hi": self.A_hi, "B": self.B, "C": self.C, "D": self.D,
                "T": self.T}

    def ss(self, alpha: float) -> control.StateSpace:
        """The member system at ``alpha`` as a ``control.StateSpace``."""
        return control.ss(self.A(alpha), self.B, self.C, self.D)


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
    name: str = "",
) -> Polytope:
    """Build a :class:`Polytope` from vertex matrices, checking every shape.

    Raises
    ------
    SystemDimensionError
        On a non-square, non-finite or mis-sized matrix.
    ValueError
        If ``alpha_lo > alpha_hi`` or a bound is not finite.
    """
    A_lo, B, C, D = check_matrices(A_lo, B, C, D)
    A_hi, _, _, _ = check_matrices(A_hi, B, C, D)
    if A_hi.shape != A_lo.shape:
        raise SystemDimensionError(f"A_hi must have shape {A_lo.shape}, found {A_hi.shape}")
    lo, hi = float(alpha_lo), float(alpha_hi)
    if not (math.isfinite(lo) and math.isfinite(hi)) or lo > hi:
        raise ValueError(f"alpha range must be finite with lo <= hi, found [{alpha_lo}, {alpha_hi}]")
    if lo == hi and not np.array_equal(A_lo, A_hi):
        raise ValueError("a degenerate alpha range needs A_lo == A_hi")
    T = coordinates(A_lo, A_hi, coords)
    return Polytope(A_lo, A_hi, B, C, D, lo, hi, T, name)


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
) -> Polytope:
    """Polytope of ``fn(alpha)`` (a StateSpace) over ``[alpha_lo, alpha_hi]``.

    ``fn`` is evaluated at both ends and at ``n_check`` interior points, which
    must lie on the affine interpolation to ``AFFINE_RTOL`` (relative to the
    largest entry of A), with identical B, C, D.

    Parameters
    ----------
    fn : callable
        ``alpha -> control.StateSpace``.
    inputs, outputs : str, int, list or None
        Channels to keep (names or indices); None keeps all.

    Raises
    ------
    NotAffineError
        If A is not affine in alpha or B, C, D vary with alpha.
    """
    lo_sys = _select(as_statespace(fn(alpha_lo)), inputs, outputs)
    hi_sys = _select(as_statespace(fn(alpha_hi)), inputs, outputs)
    poly = polytope(lo_sys.A, hi_sys.A, lo_sys.B, lo_sys.C, lo_sys.D, alpha_lo, alpha_hi,
                    coords=coords, name=name)
    scale = max(1.0, float(np.max(np.abs(poly.A_lo))), float(np.max(np.abs(poly.A_hi))))
    for other in (hi_sys,):
        for nm in "BCD":
            if not np.allclose(getattr(other, nm), getattr(poly, nm), rtol=0, atol=AFFINE_RTOL * scale):
                raise NotAffineError(f"{nm} depends on alpha; only A(alpha) may")
    if alpha_hi > alpha_lo:
        for k in range(1, n_check + 1):
            a = alpha_lo + (alpha_hi - alpha_lo) * k / (n_check + 1)
            mid = _select(as_statespace(fn(a)), inputs, outputs)
            err = float(np.max(np.abs(mid.A - poly.A(a)))) / scale
            if err > AFFINE_RTOL:
                raise NotAffineError(
                    f"A(alpha) is not affine: at alpha = {a:g} it differs from the interpolation "
                    f"of the vertices by {err:.3g} (relative), tolerance {AFFINE_RTOL:g}"
                )
            for nm in "BCD":
                if not np.allclose(getattr(mid, nm), getattr(poly, nm), rtol=0,
                                   atol=AFFINE_RTOL * scale):
                    raise NotAffineError(f"{nm} depends on alpha; only A(alpha) may")
    return poly


def single_system(sys, *, inputs=None, outputs=None, coords: str = "modal",
                  name: str = "") -> Polytope:
    """A degenerate polytope holding one system (alpha range {0})."""
    s = _select(as_statespace(sys), inputs, outputs)
    return polytope(s.A, s.A, s.B, s.C, s.D, 0.0, 0.0, coords=coords, name=name)



# --------------------------------------------------------------------------- backends
class FloatOps:
    """numpy backend of the condition builders."""

    @staticmethod
    def const(x) -> np.ndarray:
        return np.asarray(x, dtype=float)

    @staticmethod
    def eye(n: int) -> np.ndarray:
        return np.eye(n)

    @staticmethod
    def zeros(r: int, c: int) -> np.ndarray:
        return np.zeros((r, c))

    @staticmethod
    def bmat(rows) -> np.ndarray:
        return np.block([[np.asarray(b, dtype=float) for b in row] for row in rows])

    @staticmethod
    def inv(M) -> np.ndarray:
        return np.linalg.inv(np.asarray(M, dtype=float))


class CvxOps(FloatOps):
    """cvxpy backend: data stay numpy, decision variables are cvxpy expressions."""

    @staticmethod
    def bmat(rows):
        return cp.bmat([list(row) for row in rows])


def _scaled(ops, d) -> tuple[list, Any, Any, Any, Any, Any]:
    """Vertex matrices, B, C, D in the coordinates z = T^-1 x (exact T^-1 in the exact backend)."""
    T = ops.const(d["T"])
    Ti = ops.inv(d["T"])
    A_lo = Ti @ ops.const(d["A_lo"]) @ T
    A_hi = Ti @ ops.const(d["A_hi"]) @ T
    B = Ti @ ops.const(d["B"])
    C = ops.const(d["C"]) @ T
    D = ops.const(d["D"])
    same = bool(np.array_equal(np.asarray(d["A_lo"]), np.asarray(d["A_hi"])))
    verts = [A_lo] if same else [A_lo, A_hi]
    return verts, A_lo, A_hi, B, C, D


def _sym_t(M):
    return M.T


def _cond_quadratic(ops, d, z):
    verts, *_ = _scaled(ops, d)
    P = z["P"]
    out = [("P", P, "pos")]
    for i, A in enumerate(verts):
        out.append((f"-(A'P+PA) at vertex {i}", -(_sym_t(A) @ P + P @ A), "neg"))
    return out


def _cond_pdlf(ops, d, z):
    _, A_lo, A_hi, *_ = _scaled(ops, d)
    Ac = 0.5 * (A_lo + A_hi)
    Ad = 0.5 * (A_hi - A_lo)
    P0, P1, Q = z["P0"], z["P1"], z["Q"]
    L0 = _sym_t(Ac) @ P0 + P0 @ Ac
    L1 = _sym_t(Ac) @ P1 + P1 @ Ac + _sym_t(Ad) @ P0 + P0 @ Ad
    L2 = _sym_t(Ad) @ P1 + P1 @ Ad
    M = ops.bmat([[L0 + Q, 0.5 * L1], [0.5 * L1, L2 - Q]])
    return [
        ("P(-1) = P0 - P1", P0 - P1, "pos"),
        ("P(+1) = P0 + P1", P0 + P1, "pos"),
        ("Q (S-procedure multiplier)", Q, "pos"),
        ("-[[L0+Q, L1/2], [L1/2, L2-Q]]", -M, "neg"),
    ]


def _cond_brl(ops, d, z):
    verts, _, _, B, C, D = _scaled(ops, d)
    P, g = z["P"], z["gamma"]
    m, p = np.asarray(d["B"]).shape[1], np.asarray(d["C"]).shape[0]
    out = [("P", P, "pos")]
    for i, A in enumerate(verts):
        M = ops.bmat([
            [_sym_t(A) @ P + P @ A, P @ B, _sym_t(C)],
            [_sym_t(B) @ P, -g * ops.eye(m), _sym_t(D)],
            [C, D, -g * ops.eye(p)],
        ])
        out.append((f"-BRL at vertex {i}", -M, "neg"))
    return out


def _qsr_blocks(ops, d, z, Q, S, R):
    verts, _, _, B, C, D = _scaled(ops, d)
    P = z["P"]
    out = [("P", P, "pos")]
    for i, A in enumerate(verts):
        M11 = _sym_t(A) @ P + P @ A - _sym_t(C) @ Q @ C
        M12 = P @ B - _sym_t(C) @ S - _sym_t(C) @ Q @ D
        M22 = -(_sym_t(D) @ Q @ D + _sym_t(D) @ S + _sym_t(S) @ D + R)
        M = ops.bmat([[M11, M12], [_sym_t(M12), M22]])
        out.append((f"-QSR at vertex {i}", -M, "neg"))
    return out


def _cond_qsr(ops, d, z):
    return _qsr_blocks(ops, d, z, ops.const(z["Q"]), ops.const(z["S"]), ops.const(z["R"]))


def _cond_qsr_ifofp(ops, d, z):
    m, p = np.asarray(d["B"]).shape[1], np.asarray(d["C"]).shape[0]
    if m != p:
        raise SystemDimensionError(f"passivity needs as many outputs as inputs, found {p} and {m}")
    Q = -z["rho"] * ops.eye(p)
    S = 0.5 * ops.eye(p)
    R = z["nu"] * ops.eye(m)
    return _qsr_blocks(ops, d, z, Q, S, R)


def _cond_sector_q(ops, d, z):
    return _cond_sector(ops, d, {**z, "k1k2": -z["q"], "k1pk2": 0.0})


def _cond_sector(ops, d, z):
    verts, _, _, B, C, _ = _scaled(ops, d)
    P = z["P"]
    k12, ks = z["k1k2"], z["k1pk2"]
    out = [("P", P, "pos")]
    for i, A in enumerate(verts):
        M11 = _sym_t(A) @ P + P @ A - k12 * (_sym_t(C) @ C)
        M12 = P @ B + ks * (0.5 * _sym_t(C))
        M = ops.bmat([[M11, M12], [_sym_t(M12), -1.0 * ops.eye(1)]])
        out.append((f"-sector LMI at vertex {i}", -M, "neg"))
    return out


#: Condition builders: ``kind -> f(ops, data, values) -> [(label, matrix, role)]``.
#: Every matrix must be positive definite; role "pos" (P, multipliers) or "neg"
#: (the negated LMI) says which margin the solver imposes.
CONDITIONS: dict[str, Callable] = {
    "quadratic_stability": _cond_quadratic,
    "pdlf_stability": _cond_pdlf,
    "bounded_real": _cond_brl,
    "qsr": _cond_qsr,
    "qsr_ifofp": _cond_qsr_ifofp,
    "sector": _cond_sector,
    "sector_q": _cond_sector_q,
}


# --------------------------------------------------------------------------- certificate record
@dataclass(frozen=True)
class Certificate:
    """A solver's candidate certificate and everything needed to re-check it.

    Attributes
    ----------
    kind : str
        Key of :data:`CONDITIONS`.
    data : dict
        Float system matrices (``Polytope.data()``).
    params : dict
        Numbers fixed before solving (e.g. ``gamma`` when checked at a given
        bound, ``nu``, sector products), as floats or arrays.
    variables : dict
        The solver's values of the decision variables (symmetrised), empty if
        it gave none.
    eps : float
        Margin asked of the solver.
    solver : str
        Solver whose answer is recorded (the first one with status optimal,
        else the primary).
    status : str
        Its status; anything but ``"optimal"`` means "not certified".
    bound : float or None
        The optimised number (``bound_name``: t, gamma, rho, kappa2), if any.
    bound_name : str
    opinions : tuple of (solver, status, objective)
        Every solver tried, in order.
    reason : str
        Why it is not certified (empty when the solver status is optimal).
    polytope_name, alpha_range : str
    """

    kind: str
    data: Mapping[str, Any]
    params: Mapping[str, Any]
    variables: Mapping[str, Any]
    eps: float
    solver: str
    status: str
    bound: float | None
    bound_name: str
    opinions: tuple[tuple[str, str, float | None], ...] = ()
    reason: str = ""
    polytope_name: str = ""
    alpha_range: str = ""

    @property
    def solver_ok(self) -> bool:
        """True only for status ``optimal`` (``optimal_inaccurate`` is not)."""
        return self.status == "optimal"

    def values(self) -> dict[str, Any]:
        """``params`` and ``variables`` merged (what the builders read)."""
        return {**self.params, **self.variables}

    def opinions_text(self) -> str:
        """E.g. ``"CLARABEL: optimal (gamma=0.85); SCS: optimal (gamma=0.8501)"``."""
        parts = []
        for s, st, obj in self.opinions:
            parts.append(f"{s}: {st}" + (f" ({self.bound_name}={obj:.6g})" if obj is not None else ""))
        return "; ".join(parts)


def _check_solvers(solvers: Sequence[str]) -> tuple[str, ...]:
    if isinstance(solvers, str):
        solvers = (solvers,)
    solvers = tuple(solvers)
    if not solvers:
        raise SolverUnavailableError("no solver given; expected e.g. ('CLARABEL', 'SCS')")
    installed = set(cp.installed_solvers())
    for s in solvers:
        if s not in installed:
            raise SolverUnavailableError(
                f"solver {s!r} is not installed (installed: {', '.join(sorted(installed))})"
            )
    return solvers


def _check_eps(eps: float) -> float:
    if isinstance(eps, bool) or not isinstance(eps, (int, float)) or not (0 < eps < 1):
        raise ValueError(f"eps must be a number in (0, 1), found {eps!r}")
    return float(eps)


def _solve(
    kind: str,
    poly: Polytope,
    *,
    variables: Mapping[str, tuple],
    params: Mapping[str, Any],
    objective: tuple[str, str] | None,
    extra: Callable[[dict], list] | None,
    eps: float,
    solvers: Sequence[str],
    margin: float | None = None,
) -> Certificate:
    """Pose and solve one certificate with each solver in turn.

    ``variables``: name -> shape; a 2-tuple (n, n) is a symmetric matrix, () a
    scalar. ``objective``: ("min" | "max", variable name), or None to maximise
    the margin t of the "neg" conditions (``margin=None``) or just find a
    feasible point with margin ``margin``.
    """
    eps = _check_eps(eps)
    solvers = _check_solvers(solvers)
    opinions = []
    recorded: tuple | None = None
    data = poly.data()
    bound_name = objective[1] if objective else "t"
    for s in solvers:
        vs = {
            k: (cp.Variable(shape, symmetric=True, name=k) if len(shape) == 2 else cp.Variable(name=k))
            for k, shape in variables.items()
        }
        if objective is None and margin is None:
            t = cp.Variable(name="t")
            obj = cp.Maximize(t)
        else:
            t = eps if margin is None else float(margin)
            if objective is None:
                obj = cp.Minimize(0)
            elif objective[0] == "min":
                obj = cp.Minimize(vs[objective[1]])
            else:
                obj = cp.Maximize(vs[objective[1]])
        cons = []
        for _, M, role in CONDITIONS[kind](CvxOps, data, {**params, **vs}):
            Ms = 0.5 * (M + M.T)
            k = Ms.shape[0]
            cons.append(Ms >> (eps if role == "pos" else t) * np.eye(k))
        if extra is not None:
            cons += extra(vs)
        prob = cp.Problem(obj, cons)
        try:
            with warnings.catch_warnings():  # the status says it; cvxpy's warning adds nothing
                warnings.simplefilter("ignore", UserWarning)
                prob.solve(solver=s, **_SOLVER_OPTS.get(s, {}))
            status = str(prob.status)
        except cp.error.SolverError:
            status = "solver_error"
        except (ValueError, ArithmeticError) as exc:  # pragma: no cover - defensive
            status = f"solver_error: {type(exc).__name__}: {exc}"
        value = None
        if status == "optimal":
            if objective is None and margin is None:
                value = float(t.value)
            elif objective is not None:
                value = float(vs[objective[1]].value)
        opinions.append((s, status, value))
        if recorded is None and status == "optimal":
            vals = {}
            for k, v in vs.items():
                arr = np.asarray(v.value, dtype=float)
                vals[k] = 0.5 * (arr + arr.T) if arr.ndim == 2 else float(arr)
            recorded = (s, status, value, vals)
    if recorded is None:
        s, status, _ = opinions[0]
        reason = f"not certified: {s} status {status!r}"
        return Certificate(kind, data, dict(params), {}, eps, s, status, None, bound_name,
                           tuple(opinions), reason, poly.name, poly.alpha_range)
    s, status, value, vals = recorded
    if margin is not None and objective is None:
        value = float(margin)
    reason = ""
    if s != solvers[0]:
        reason = f"primary solver {solvers[0]} status {opinions[0][1]!r}; answer from {s}"
    return Certificate(kind, data, dict(params), vals, eps, s, status, value, bound_name,
                       tuple(opinions), reason, poly.name, poly.alpha_range)


# --------------------------------------------------------------------------- certificates
def unstable_vertex(poly: Polytope) -> str:
    """'' if every vertex matrix is Hurwitz, else a sentence naming the offending eigenvalue.

    A certificate whose (1,1) block contains A'P + PA < 0 cannot exist then.
    """
    for k, A in enumerate(poly.vertices):
        lam = np.linalg.eigvals(A)
        worst = lam[int(np.argmax(lam.real))]
        if worst.real >= 0:
            alpha = poly.alpha_lo if k == 0 else poly.alpha_hi
            return (f"A(alpha = {alpha:g}) has the eigenvalue {worst:.4g} with Re >= 0, so no "
                    "P > 0 with A'P + PA < 0 exists")
    return ""



def _usable(c: Certificate) -> bool:
    """Solver status optimal and the float re-check passes (what the bisection trusts)."""
    return c.solver_ok and float_check(c).passed


def _optimise(
    fixed: Callable[[float, Sequence[str]], Certificate],
    direct: Callable[[Sequence[str]], Certificate] | None,
    sense: str,
    start: float,
    solvers: Sequence[str],
    *,
    floor: float | None = None,
    rtol: float = 1e-4,
    atol: float = 1e-12,
    max_iter: int = 80,
) -> Certificate:
    """Optimise a certificate's bound: directly, else by bisection on feasibility problems.

    The direct problem (one SDP with the bound as a variable) is tried first;
    if its status is not optimal or its answer fails the float re-check --
    which happens for the lightly damped flexible modes, where the optimum sits
    where the eps margins are hardest to meet -- the bound is bisected with
    the primary solver on feasibility problems ``fixed(value)``, and the
    certificate at the best value found is solved again with every solver.
    The returned bound is thus one at which a certificate *was found*: the
    tightness tests check that it fails just beyond.

    ``sense`` is "min" (feasible above the optimum, e.g. gamma) or "max"
    (feasible below, e.g. rho, kappa^2, the margin t). ``floor`` bounds the
    search from below for "max" problems whose bound cannot be negative.
    """
    solvers = _check_solvers(solvers)
    primary = solvers[:1]
    if direct is not None:
        c = direct(primary)
        if _usable(c) or c.status in _DEFINITE:
            return direct(solvers) if len(solvers) > 1 else c

    def ok(v: float) -> bool:
        return _usable(fixed(v, primary))

    x0 = float(start) if math.isfinite(start) and start != 0 else 1.0
    step = max(abs(x0), 1e-6)
    if sense == "min":
        good = bad = None
        if ok(x0):
            good, x = x0, x0
            for _ in range(60):
                x = x - step if x - step > 0 else 0.5 * x
                if x <= atol or not ok(x):
                    bad = max(x, 0.0)
                    break
                good, step = x, 2 * step
            if bad is None:
                bad = 0.0
        else:
            bad, x = x0, x0
            for _ in range(40):
                x = x + step
                if ok(x):
                    good = x
                    break
                bad, step = x, 2 * step
        if good is None:
            return fixed(x0, solvers)
        for _ in range(max_iter):
            if good - bad <= rtol * abs(good) + atol:
                break
            mid = 0.5 * (good + bad)
            if ok(mid):
                good = mid
            else:
                bad = mid
        return fixed(good, solvers)
    good = bad = None
    if ok(x0):
        good, x = x0, x0
        for _ in range(40):
            x = x + step
            if not ok(x):
                bad = x
                break
            good, step = x, 2 * step
        if bad is None:
            return fixed(good, solvers)
    else:
        bad, x = x0, x0
        for _ in range(60):
            x = x - step
            if floor is not None and x <= floor:
                x = floor
                if ok(x):
                    good = x
                break
            if ok(x):
                good = x
                break
            bad, step = x, 2 * step
    if good is None:
        return fixed(x0 if floor is None else max(x0, floor), solvers)
    for _ in range(max_iter):
        if bad - good <= rtol * max(abs(good), abs(bad)) + atol:
            break
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return fixed(good, solvers)


def quadratic_stability(
    poly: Polytope, *, eps: float = DEFAULT_EPS, solvers: Sequence[str] = SOLVERS,
    margin: float | None = None,
) -> Certificate:
    """Common quadratic Lyapunov function at the vertices (robust stability on the interval).

    Maximises t in ``eps I <= P <= I,  -(A_i'P + P A_i) >= t I`` (bound "t");
    with ``margin`` given, a feasibility problem at that t. A certificate with
    t >= eps proves asymptotic stability of every A(alpha), alpha in the interval.

    Parameters
    ----------
    poly : Polytope
    eps : float
        Margin of P.
    solvers : sequence of str
        Clarabel first, SCS as second opinion by default.
    margin : float, optional
        Fixed margin t (feasibility problem) instead of maximising it.
    """
    n = poly.n

    def fixed(t: float, slv) -> Certificate:
        c = _solve("quadratic_stability", poly, variables={"P": (n, n)}, params={},
                   objective=None, extra=lambda v: [v["P"] << np.eye(n)], eps=eps,
                   solvers=slv, margin=t)
        return Certificate(**{**c.__dict__, "bound": t if c.solver_ok else None})

    if margin is not None:
        return fixed(float(margin), solvers)

    def direct(slv) -> Certificate:
        return _solve("quadratic_stability", poly, variables={"P": (n, n)}, params={},
                      objective=None, extra=lambda v: [v["P"] << np.eye(n)], eps=eps,
                      solvers=slv)

    return _optimise(fixed, direct, "max", max(eps, 1e-3), solvers, floor=eps)


def pdlf_stability(
    poly: Polytope, *, eps: float = DEFAULT_EPS, solvers: Sequence[str] = SOLVERS,
    margin: float | None = None,
) -> Certificate:
    """Parameter-dependent Lyapunov function P0 + s P1 with an S-procedure multiplier.

    Maximises the margin t of ``-[[L0+Q, L1/2], [L1/2, L2-Q]] >= t I`` with
    ``eps I <= P(+-1) <= I`` and ``Q >= eps I`` (module docstring). Proves
    stability for every constant alpha in the interval.
    """
    n = poly.n
    extra = lambda v: [v["P0"] - v["P1"] << np.eye(n), v["P0"] + v["P1"] << np.eye(n)]  # noqa: E731
    var = {"P0": (n, n), "P1": (n, n), "Q": (n, n)}

    def fixed(t: float, slv) -> Certificate:
        c = _solve("pdlf_stability", poly, variables=var, params={}, objective=None,
                   extra=extra, eps=eps, solvers=slv, margin=t)
        return Certificate(**{**c.__dict__, "bound": t if c.solver_ok else None})

    if margin is not None:
        return fixed(float(margin), solvers)

    def direct(slv) -> Certificate:
        return _solve("pdlf_stability", poly, variables=var, params={}, objective=None,
                      extra=extra, eps=eps, solvers=slv)

    return _optimise(fixed, direct, "max", max(eps, 1e-3), solvers, floor=eps)


def robust_stability(
    poly: Polytope, *, eps: float = DEFAULT_EPS, solvers: Sequence[str] = SOLVERS
) -> Certificate:
    """Common quadratic Lyapunov function; if none with margin >= eps, a parameter-dependent one.

    Returns the common-P certificate if it is usable (status optimal, float
    re-check passed, t >= eps), else the parameter-dependent one if usable,
    else the parameter-dependent attempt with a reason naming both failures.
    ``Certificate.kind`` says which was used; the caller re-checks exactly.
    """
    why = unstable_vertex(poly)
    if why:
        q = quadratic_stability(poly, eps=eps, solvers=solvers, margin=eps)
        return Certificate(**{**q.__dict__, "reason": why + ": no Lyapunov function, common or "
                                                          "parameter-dependent"})
    q = quadratic_stability(poly, eps=eps, solvers=solvers)
    if (_usable(q) and q.bound is not None and q.bound >= eps) or len(poly.vertices) == 1:
        return q
    p = pdlf_stability(poly, eps=eps, solvers=solvers)
    if _usable(p) and p.bound is not None and p.bound >= eps:
        return p
    reason = (f"no common quadratic Lyapunov function ({q.opinions_text() or q.status}) and no "
              f"parameter-dependent one ({p.opinions_text() or p.status})")
    return Certificate(**{**p.__dict__, "reason": reason})


def bounded_real(
    poly: Polytope, *, gamma: float | None = None, eps: float = DEFAULT_EPS,
    solvers: Sequence[str] = SOLVERS, start: float | None = None,
) -> Certificate:
    """Bounded-real lemma over the polytope: minimise gamma (or test a given gamma).

    ``min g  s.t.  P >= eps I,  -[[A_i'P+PA_i, PB, C'], [B'P, -g I, D'], [C, D, -g I]] >= eps I``.
    A feasible point proves ``sup_alpha ||G_alpha||_inf < g`` and internal
    stability of every member (the (1,1) block is a Lyapunov inequality).

    Parameters
    ----------
    gamma : float, optional
        If given, a feasibility problem at this gamma.
    start : float, optional
        Starting guess for the bisection fallback (e.g. the largest vertex norm).
    """
    n = poly.n

    def fixed(g: float, slv) -> Certificate:
        if not (math.isfinite(g) and g > 0):
            raise ValueError(f"gamma must be positive and finite, found {g!r}")
        c = _solve("bounded_real", poly, variables={"P": (n, n)}, params={"gamma": float(g)},
                   objective=None, extra=None, eps=eps, solvers=slv, margin=eps)
        return Certificate(**{**c.__dict__, "bound": float(g) if c.solver_ok else None,
                              "bound_name": "gamma"})

    if gamma is not None:
        return fixed(float(gamma), solvers)

    def direct(slv) -> Certificate:
        return _solve("bounded_real", poly, variables={"P": (n, n), "gamma": ()}, params={},
                      objective=("min", "gamma"), extra=None, eps=eps, solvers=slv)

    why = unstable_vertex(poly)
    if why:
        return Certificate(**{**direct(solvers).__dict__, "reason": why})
    if start is None or not (math.isfinite(start) and start > 0):
        start = 1.0
    return _optimise(fixed, direct, "min", start, solvers)


def hinf_norm_lmi(
    sys, *, rtol: float = 1e-6, eps: float = 1e-9, solver: str = "CLARABEL", max_iter: int = 80
) -> float:
    """H-infinity norm by bisection on gamma of the bounded-real-lemma LMI.

    An independent third method for the tests (python-control's two methods
    being the others). Feasible at gamma means ``||G||_inf < gamma`` (strict,
    margin ``eps``); the result is the upper end of the final bracket.

    Raises
    ------
    ValueError
        If no gamma up to 1e12 is feasible (an unstable system).
    """
    poly = single_system(sys)
    D = poly.D

    def feasible(g: float) -> bool:
        return bounded_real(poly, gamma=g, eps=eps, solvers=(solver,)).solver_ok

    lo = float(np.linalg.norm(D, 2)) if D.size else 0.0
    hi = max(1.0, 2 * lo)
    while not feasible(hi):
        lo, hi = hi, 4.0 * hi
        if hi > 1e12:
            raise ValueError("no gamma <= 1e12 satisfies the bounded-real LMI: the system is not "
                             "asymptotically stable (or its norm exceeds 1e12)")
    for _ in range(max_iter):
        if hi - lo <= rtol * hi:
            break
        mid = 0.5 * (lo + hi)
        if feasible(mid):
            hi = mid
        else:
            lo = mid
    return hi


def qsr_dissipativity(
    poly: Polytope, Q, S, R, *, eps: float = DEFAULT_EPS, solvers: Sequence[str] = SOLVERS
) -> Certificate:
    """Dissipativity w.r.t. the fixed supply s(w, y) = y'Qy + 2 y'Sw + w'Rw (feasibility).

    Parameters
    ----------
    Q : array_like, (p, p) symmetric
    S : array_like, (p, m)
    R : array_like, (m, m) symmetric
    """
    p, m = poly.C.shape[0], poly.B.shape[1]
    Q, S, R = (np.atleast_2d(np.asarray(x, dtype=float)) for x in (Q, S, R))
    for nm, M, shp in (("Q", Q, (p, p)), ("S", S, (p, m)), ("R", R, (m, m))):
        if M.shape != shp:
            raise SystemDimensionError(f"{nm} must have shape {shp}, found {M.shape}")
        if not np.all(np.isfinite(M)):
            raise SystemDimensionError(f"{nm} has non-finite entries")
    n = poly.n
    c = _solve("qsr", poly, variables={"P": (n, n)}, params={"Q": Q, "S": S, "R": R},
               objective=None, extra=None, eps=eps, solvers=solvers, margin=eps)
    return Certificate(**{**c.__dict__, "bound": None, "bound_name": ""})


def passivity_indices(
    poly: Polytope, *, nu: float, rho: float | None = None, eps: float = DEFAULT_EPS,
    solvers: Sequence[str] = SOLVERS, start: float | None = None,
) -> Certificate:
    """Largest output-feedback passivity index rho for s = y'w - rho y'y + nu w'w.

    With ``rho`` given, a feasibility problem at that rho. ``nu`` > 0 is the
    input shortage the strict LMI needs when D = 0 (the (2,2) block is -nu I).
    """
    nu = float(nu)
    if not (math.isfinite(nu) and nu > 0):
        raise ValueError(f"nu must be positive and finite, found {nu!r}")
    n = poly.n

    def fixed(r: float, slv) -> Certificate:
        c = _solve("qsr_ifofp", poly, variables={"P": (n, n)}, params={"nu": nu, "rho": float(r)},
                   objective=None, extra=None, eps=eps, solvers=slv, margin=eps)
        return Certificate(**{**c.__dict__, "bound": float(r) if c.solver_ok else None,
                              "bound_name": "rho"})

    if rho is not None:
        return fixed(float(rho), solvers)

    def direct(slv) -> Certificate:
        return _solve("qsr_ifofp", poly, variables={"P": (n, n), "rho": ()}, params={"nu": nu},
                      objective=("max", "rho"), extra=lambda v: [v["rho"] <= 1e6], eps=eps,
                      solvers=slv)

    return _optimise(fixed, direct, "max", start if start is not None else 0.1, solvers)


def sector_certificate(
    poly: Polytope, k1: float, k2: float, *, eps: float = DEFAULT_EPS,
    solvers: Sequence[str] = SOLVERS,
) -> Certificate:
    """Circle criterion for w = phi(y) with (phi - k1 y)(k2 y - phi) >= 0 (feasibility).

    ``poly`` must have one input (where phi enters) and one output (its argument).
    """
    if poly.B.shape[1] != 1 or poly.C.shape[0] != 1:
        raise SystemDimensionError(
            f"the sector certificate needs a single-input single-output channel, found "
            f"{poly.C.shape[0]} output(s) and {poly.B.shape[1]} input(s)")
    k1, k2 = float(k1), float(k2)
    if not (math.isfinite(k1) and math.isfinite(k2) and k1 <= k2):
        raise ValueError(f"sector needs finite k1 <= k2, found [{k1}, {k2}]")
    n = poly.n
    c = _solve("sector", poly, variables={"P": (n, n)},
               params={"k1k2": k1 * k2, "k1pk2": k1 + k2},
               objective=None, extra=None, eps=eps, solvers=solvers, margin=eps)
    why = unstable_vertex(poly) if k1 * k2 <= 0 else ""  # then A'P + PA < k1 k2 C'C <= 0
    return Certificate(**{**c.__dict__, "bound": None, "bound_name": "",
                          "reason": why or c.reason})


def max_symmetric_sector(
    poly: Polytope, *, eps: float = DEFAULT_EPS, solvers: Sequence[str] = SOLVERS,
    start: float | None = None,
) -> Certificate:
    """Largest kappa^2 such that every phi in the sector [-kappa, kappa] is certified.

    Maximises q = kappa^2 in the ``sector`` LMI with k1 k2 = -q, k1 + k2 = 0;
    equivalent to the bounded-real lemma from w to y with gamma = 1 / kappa.
    """
    if poly.B.shape[1] != 1 or poly.C.shape[0] != 1:
        raise SystemDimensionError(
            f"the sector certificate needs a single-input single-output channel, found "
            f"{poly.C.shape[0]} output(s) and {poly.B.shape[1]} input(s)")
    n = poly.n

    def fixed(q: float, slv) -> Certificate:
        k = math.sqrt(max(q, 0.0))
        c = sector_certificate(poly, -k, k, eps=eps, solvers=slv)
        return Certificate(**{**c.__dict__, "bound": float(q) if c.solver_ok else None,
                              "bound_name": "kappa2"})

    def direct(slv) -> Certificate:
        c = _solve("sector_q", poly, variables={"P": (n, n), "q": ()}, params={},
                   objective=("max", "q"), extra=lambda v: [v["q"] <= 1e8, v["q"] >= 0],
                   eps=eps, solvers=slv)
        return Certificate(**{**c.__dict__, "bound_name": "kappa2"})

    why = unstable_vertex(poly)
    if why:
        return Certificate(**{**direct(solvers).__dict__, "reason": why})
    return _optimise(fixed, direct, "max", start if start else 0.01, solvers, floor=0.0)


def exp_term_sector(b: float, r: float, alpha_lo: float, alpha_hi: float) -> tuple[float, float]:
    """Sector [k1, k2] of phi(v) = b (exp(-alpha v) - 1 + alpha v) on |v| <= r, all alpha.

    phi is d minus its linearisation at v = 0 (eq. 4 vs eq. 18). For fixed
    v, phi(v)/v is convex in alpha for v > 0 and concave for v < 0, and
    (exp(-u) - 1 + u)/u is increasing in u, so the extremes are at v = +-r and
    the alpha endpoints (and alpha = 0, where phi = 0):

        k2 = max_{alpha in {lo, hi}} b (exp(-alpha r) - 1 + alpha r) / r   (>= 0)
        k1 = min_{alpha in {lo, hi}} -b (exp(alpha r) - 1 - alpha r) / r  (<= 0)

    With b = 0.2, alpha in [-1, 1], r = 1: k2 = -k1 = 0.2 (e - 2) = 0.14366.
    """
    if not (r > 0 and math.isfinite(r)):
        raise ValueError(f"region half-width r must be positive and finite, found {r!r}")
    vals_hi = [b * (math.exp(-a * r) - 1 + a * r) / r for a in (alpha_lo, alpha_hi)]
    vals_lo = [-b * (math.exp(a * r) - 1 - a * r) / r for a in (alpha_lo, alpha_hi)]
    return min(0.0, *vals_lo), max(0.0, *vals_hi)


def invariant_level(P: np.ndarray, c_row: np.ndarray, r: float) -> float:
    """Largest level l with {z : z'Pz <= l} inside {|c_row z| <= r}: l = r^2 / (c P^-1 c')."""
    c = np.asarray(c_row, dtype=float).reshape(1, -1)
    return float(r**2 / (c @ np.linalg.solve(P, c.T))[0, 0])


# --------------------------------------------------------------------------- float re-check
@dataclass(frozen=True)
class FloatCheck:
    """Eigenvalue re-check of a certificate in floating point.

    Attributes
    ----------
    passed : bool
        Every matrix is symmetric to 1e-9 relative and has lambda_min >= eps / 2.
    margin : float
        Smallest eigenvalue over all matrices that must be positive definite.
    reason : str
    """

    passed: bool
    margin: float
    reason: str


def float_check(cert: Certificate) -> FloatCheck:
    """Re-check a certificate's matrices with ``numpy.linalg.eigvalsh``.

    Builds the conditions from the float data and the symmetrised solver
    values (independently of the solver's own residuals) and requires
    lambda_min >= eps / 2 for each.
    """
    if not cert.variables:
        return FloatCheck(False, math.nan, f"no solution to check ({cert.status})")
    worst, reason = math.inf, ""
    for label, M, _ in CONDITIONS[cert.kind](FloatOps, cert.data, cert.values()):
        M = np.asarray(M, dtype=float)
        scale = max(1.0, float(np.max(np.abs(M))))
        if not np.all(np.isfinite(M)):
            return FloatCheck(False, math.nan, f"{label}: non-finite entries")
        if np.max(np.abs(M - M.T)) > 1e-9 * scale:
            return FloatCheck(False, math.nan, f"{label}: not symmetric")
        lam = float(np.linalg.eigvalsh(0.5 * (M + M.T))[0])
        if lam < worst:
            worst = lam
            if lam < 0.5 * cert.eps:
                reason = f"{label}: lambda_min = {lam:.3g} < eps/2 = {0.5 * cert.eps:.3g}"
    return FloatCheck(reason == "", worst, reason)

