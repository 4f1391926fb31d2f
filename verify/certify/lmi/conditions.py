"""The conditions of every LMI certificate, written once for every arithmetic backend.

Each builder ``f(ops, data, values) -> [(label, matrix, role)]`` returns the
matrices that must be positive definite; ``role`` is ``"pos"`` (P, multipliers:
>= eps I) or ``"neg"`` (a negated LMI: >= t I, t the margin). ``data`` are the
system matrices of a :class:`~verify.certify.lmi.family.Polytope` (``Polytope.data()``),
``values`` the fixed parameters and decision variables. The same code poses the
cvxpy problem (:class:`~verify.certify.lmi.backends.CvxOps`), re-checks the solution in
floats (:class:`~verify.certify.lmi.backends.FloatOps`) and proves it in exact rationals
(:class:`verify.certify.exact.ExactOps`).

Vertex sufficiency
------------------
Every condition is posed at the two alpha vertices. For fixed decision
variables each matrix must then be *convex* in alpha (in the Loewner order)
for the vertex conditions to imply it on the whole interval. A(alpha) and B(alpha)
enter affinely; where C or D vary too, the supply's output weight Q enters as
C'QC, whose alpha^2 coefficient is -[C1 D1]'Q[C1 D1] in the negated LMI:
:func:`_check_convex_in_alpha` refuses a supply unless ``[C1 D1]' Q [C1 D1] <= 0``
(C1, D1 the alpha-slopes of C, D), which holds trivially when Q vanishes on
the varying outputs (the supplies of :mod:`verify.certify.truncation`).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from verify.certify.lmi.family import NotAffineError
from verify.certify.norms import SystemDimensionError

__all__ = ["CONDITIONS", "vertex_systems"]


def _sym_t(M):
    return M.T


def vertex_systems(ops, d) -> list[tuple[Any, Any, Any, Any]]:
    """(A, B, C, D) at each distinct vertex, in the coordinates z = T^-1 x.

    ``T^-1`` is the exact rational inverse in the exact backend.
    """
    T = ops.const(d["T"])
    Ti = ops.inv(d["T"])
    out = []
    for A_key, sfx in (("A_lo", ""), ("A_hi", "_hi")):
        A = Ti @ ops.const(d[A_key]) @ T
        B = Ti @ ops.const(d.get("B" + sfx, d["B"]))
        C = ops.const(d.get("C" + sfx, d["C"])) @ T
        D = ops.const(d.get("D" + sfx, d["D"]))
        out.append((A, B, C, D))
    same = (bool(np.array_equal(np.asarray(d["A_lo"]), np.asarray(d["A_hi"])))
            and not any(k in d for k in ("B_hi", "C_hi", "D_hi")))
    return out[:1] if same else out


def _slopes_cd(d) -> np.ndarray | None:
    """[C1 D1] = [C_hi - C_lo, D_hi - D_lo] (floats), or None if C and D are constant."""
    if "C_hi" not in d and "D_hi" not in d:
        return None
    C = np.asarray(d["C"], dtype=float)
    D = np.asarray(d["D"], dtype=float)
    C1 = np.asarray(d.get("C_hi", C), dtype=float) - C
    D1 = np.asarray(d.get("D_hi", D), dtype=float) - D
    return np.hstack([C1, D1])


def _as_float(x) -> np.ndarray:
    """A float copy of a backend value (numpy array, exact QMat, or scalar)."""
    m = getattr(x, "m", None)
    if m is not None:  # verify.certify.exact.QMat
        return np.array([[float(m[i, j]) for j in range(m.ncols())] for i in range(m.nrows())])
    return np.asarray(x, dtype=float)


def _check_convex_in_alpha(d, Q_float: np.ndarray) -> None:
    W = _slopes_cd(d)
    if W is None:
        return
    H = W.T @ Q_float @ W
    if H.size and float(np.max(np.linalg.eigvalsh(0.5 * (H + H.T)))) > 0.0:
        raise NotAffineError("the supply weights the alpha-dependent outputs with Q not <= 0: "
                             "the condition is not convex in alpha, vertices would not suffice")


def _cond_quadratic(ops, d, z):
    P = z["P"]
    out = [("P", P, "pos")]
    for i, (A, *_) in enumerate(vertex_systems(ops, d)):
        out.append((f"-(A'P+PA) at vertex {i}", -(_sym_t(A) @ P + P @ A), "neg"))
    return out


def _cond_pdlf(ops, d, z):
    if any(k in d for k in ("B_hi", "C_hi", "D_hi")):
        raise NotAffineError("pdlf_stability needs constant B, C, D")
    verts = vertex_systems(ops, d)
    A_lo, A_hi = verts[0][0], verts[-1][0]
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
    P, g = z["P"], z["gamma"]
    m, p = np.asarray(d["B"]).shape[1], np.asarray(d["C"]).shape[0]
    out = [("P", P, "pos")]
    for i, (A, B, C, D) in enumerate(vertex_systems(ops, d)):
        M = ops.bmat([
            [_sym_t(A) @ P + P @ A, P @ B, _sym_t(C)],
            [_sym_t(B) @ P, -g * ops.eye(m), _sym_t(D)],
            [C, D, -g * ops.eye(p)],
        ])
        out.append((f"-BRL at vertex {i}", -M, "neg"))
    return out


def _qsr_blocks(ops, d, z, Q, S, R, label: str = "QSR"):
    P = z["P"]
    out = [("P", P, "pos")]
    for i, (A, B, C, D) in enumerate(vertex_systems(ops, d)):
        M11 = _sym_t(A) @ P + P @ A - _sym_t(C) @ Q @ C
        M12 = P @ B - _sym_t(C) @ S - _sym_t(C) @ Q @ D
        M22 = -(_sym_t(D) @ Q @ D + _sym_t(D) @ S + _sym_t(S) @ D + R)
        M = ops.bmat([[M11, M12], [_sym_t(M12), M22]])
        out.append((f"-{label} at vertex {i}", -M, "neg"))
    return out


def _cond_qsr(ops, d, z):
    _check_convex_in_alpha(d, _as_float(z["Q"]))
    return _qsr_blocks(ops, d, z, ops.const(z["Q"]), ops.const(z["S"]), ops.const(z["R"]))


def _cond_qsr_ifofp(ops, d, z):
    m, p = np.asarray(d["B"]).shape[1], np.asarray(d["C"]).shape[0]
    if m != p:
        raise SystemDimensionError(f"passivity needs as many outputs as inputs, found {p} and {m}")
    rho = z["rho"]
    if ("C_hi" in d or "D_hi" in d) and isinstance(rho, (int, float)) and rho < 0:
        raise NotAffineError("rho < 0 with an alpha-dependent output: not convex in alpha")
    if ("C_hi" in d or "D_hi" in d) and hasattr(rho, "numerator") and rho < 0:  # exact rational
        raise NotAffineError("rho < 0 with an alpha-dependent output: not convex in alpha")
    _check_convex_in_alpha(d, -np.eye(p))  # Q = -rho I, rho >= 0 (checked above)
    Q = -rho * ops.eye(p)
    S = 0.5 * ops.eye(p)
    R = z["nu"] * ops.eye(m)
    return _qsr_blocks(ops, d, z, Q, S, R)


def _cond_sector_q(ops, d, z):
    return _cond_sector(ops, d, {**z, "k1k2": -z["q"], "k1pk2": 0.0})


def _cond_sector(ops, d, z):
    if "C_hi" in d or "D_hi" in d:
        raise NotAffineError("sector certificate needs a constant C and D")
    P = z["P"]
    k12, ks = z["k1k2"], z["k1pk2"]
    out = [("P", P, "pos")]
    for i, (A, B, C, _) in enumerate(vertex_systems(ops, d)):
        M11 = _sym_t(A) @ P + P @ A - k12 * (_sym_t(C) @ C)
        M12 = P @ B + ks * (0.5 * _sym_t(C))
        M = ops.bmat([[M11, M12], [_sym_t(M12), -1.0 * ops.eye(1)]])
        out.append((f"-sector LMI at vertex {i}", -M, "neg"))
    return out


def supply_matrix(ops, z) -> Any:
    """The supply weight Pi = Pi0 + sum_k z[k] Pi_k over [y; u] (see :func:`_cond_supply`)."""
    Pi = ops.const(z["Pi0"])
    for key in sorted(z):
        if key.startswith("Pi_"):
            Pi = Pi + z[key[3:]] * ops.const(z[key])
    return Pi


def _cond_supply(ops, d, z):
    """Dissipativity w.r.t. s(u, y) = [y; u]' Pi [y; u], Pi affine in scalar variables.

    ``Pi0`` (constant) and ``Pi_<name>`` (coefficient of the scalar ``<name>``,
    a fixed parameter or a decision variable) are (p+m) x (p+m) symmetric;
    ``pos_<name>`` marks a scalar multiplier that must be > 0 (>= eps).
    """
    p, m = np.asarray(d["C"]).shape[0], np.asarray(d["B"]).shape[1]
    Pi = supply_matrix(ops, z)
    if Pi.shape != (p + m, p + m):
        raise SystemDimensionError(f"supply Pi must be {(p + m, p + m)}, found {Pi.shape}")
    # convexity in alpha of the output weight: every term's Q block (floats)
    Qf = _as_float(z["Pi0"])[:p, :p].copy()
    for key in z:
        if key.startswith("Pi_"):
            Qk = _as_float(z[key])[:p, :p]
            if np.any(Qk):
                # a variable's Q term: convexity must hold for every sign the variable
                # may take; only multipliers marked positive keep their sign
                if ("pos_" + key[3:]) not in z:
                    _check_convex_in_alpha(d, Qk)
                    _check_convex_in_alpha(d, -Qk)
                else:
                    _check_convex_in_alpha(d, Qk)
    _check_convex_in_alpha(d, Qf)
    Q, S, R = Pi[:p, :p], Pi[:p, p:], Pi[p:, p:]
    out = _qsr_blocks(ops, d, z, Q, S, R, label="supply LMI")
    for key in sorted(z):
        if key.startswith("pos_"):
            name = key[4:]
            out.insert(1, (f"multiplier {name}", z[name] * ops.eye(1), "pos"))
    return out


#: Condition builders: ``kind -> f(ops, data, values) -> [(label, matrix, role)]``.
CONDITIONS: dict[str, Callable] = {
    "quadratic_stability": _cond_quadratic,
    "pdlf_stability": _cond_pdlf,
    "bounded_real": _cond_brl,
    "qsr": _cond_qsr,
    "qsr_ifofp": _cond_qsr_ifofp,
    "sector": _cond_sector,
    "sector_q": _cond_sector_q,
    "supply": _cond_supply,
}
