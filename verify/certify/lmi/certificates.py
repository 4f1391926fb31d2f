"""The certificates: robust stability, bounded-real, dissipativity, sector, general supply.

Each function poses one certificate over a :class:`~verify.certify.lmi.family.Polytope`
(its conditions are in :data:`verify.certify.lmi.conditions.CONDITIONS`), solves it
(:mod:`verify.certify.lmi.solver`) and returns the :class:`~verify.certify.lmi.solver.Certificate`
candidate, which the caller re-checks exactly (:func:`verify.certify.exact.check_certificate`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from fractions import Fraction
from typing import Any

import numpy as np

from verify.certify.lmi.family import NotAffineError, Polytope, single_system
from verify.certify.lmi.solver import (
    DEFAULT_EPS,
    SOLVERS,
    Certificate,
    _optimise,
    _solve,
    _usable,
    bisect,
)
from verify.certify.norms import SystemDimensionError

__all__ = ["unstable_vertex", "quadratic_stability", "pdlf_stability", "robust_stability",
           "bounded_real", "hinf_norm_lmi", "qsr_dissipativity", "passivity_indices",
           "sector_certificate", "max_symmetric_sector", "supply_certificate"]


def _statuses(c: Certificate) -> str:
    """``"CLARABEL: optimal"`` (every solver tried, statuses only), else the status."""
    return "; ".join(f"{s}: {st}" for s, st, _ in c.opinions) or c.status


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
        Tried in turn (default :data:`verify.certify.lmi.SOLVERS`: Clarabel alone).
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
    # statuses only: the solvers' objective values are diagnostics (Certificate.opinions)
    reason = (f"no common quadratic Lyapunov function ({_statuses(q)}) and no "
              f"parameter-dependent one ({_statuses(p)})")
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
    return bisect(feasible, hi, lo, max_iter=max_iter, stop=lambda g, b: g - b <= rtol * g)[0]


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
    # with C or D varying in alpha, -rho C'C is convex in alpha only for rho >= 0: the vertices
    # prove nothing about the interior otherwise
    io_var = "C_hi" in poly.data() or "D_hi" in poly.data()
    if io_var and rho is not None and rho < 0:
        raise NotAffineError(f"rho = {rho!r} < 0 with an alpha-dependent output: the QSR condition is "
                             "not convex in alpha (vertices would not suffice)")

    def fixed(r: float, slv) -> Certificate:
        if io_var and r < 0:
            raise NotAffineError(f"rho = {r!r} < 0 with an alpha-dependent output is not certifiable "
                                 "by vertices")
        c = _solve("qsr_ifofp", poly, variables={"P": (n, n)}, params={"nu": nu, "rho": float(r)},
                   objective=None, extra=None, eps=eps, solvers=slv, margin=eps)
        return Certificate(**{**c.__dict__, "bound": float(r) if c.solver_ok else None,
                              "bound_name": "rho"})

    if rho is not None:
        return fixed(float(rho), solvers)

    def direct(slv) -> Certificate:
        extra = (lambda v: [v["rho"] <= 1e6, v["rho"] >= 0]) if io_var else (lambda v: [v["rho"] <= 1e6])
        return _solve("qsr_ifofp", poly, variables={"P": (n, n), "rho": ()}, params={"nu": nu},
                      objective=("max", "rho"), extra=extra, eps=eps, solvers=slv)

    return _optimise(fixed, direct, "max", start if start is not None else 0.1, solvers,
                     floor=0.0 if io_var else None)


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
    # the floats k1 * k2 and k1 + k2 are roundings: the exact check uses the exact ones, so it
    # proves the sector [k1, k2] itself
    c = _solve("sector", poly, variables={"P": (n, n)},
               params={"k1k2": k1 * k2, "k1pk2": k1 + k2},
               objective=None, extra=None, eps=eps, solvers=solvers, margin=eps,
               exact={"k1k2": Fraction(k1) * Fraction(k2), "k1pk2": Fraction(k1) + Fraction(k2)})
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


def _supply_params(poly: Polytope, Pi0, terms: dict, fixed: dict, variables: tuple, positive) -> dict:
    """The supply condition's parameters (``Pi0``, ``Pi_<name>``, ``pos_<name>`` flags and the fixed
    scalars), each weight checked: the right shape, finite, exactly symmetric."""
    p, m = poly.C.shape[0], poly.B.shape[1]
    unknown = sorted(set(terms) - set(fixed) - set(variables))
    if unknown:
        raise ValueError(f"supply terms {unknown} are neither fixed nor variables")
    if set(positive) - set(variables):
        raise ValueError(f"positive must name variables, found {sorted(set(positive) - set(variables))}")
    mats = {"Pi0": np.asarray(Pi0, dtype=float)}
    for k, M in terms.items():
        mats[f"Pi_{k}"] = np.asarray(M, dtype=float)
    for k, M in mats.items():
        if M.shape != (p + m, p + m):
            raise SystemDimensionError(f"supply {k} must have shape {(p + m, p + m)}, found {M.shape}")
        if not np.all(np.isfinite(M)) or np.max(np.abs(M - M.T), initial=0.0) > 0:
            raise ValueError(f"supply {k} must be finite and exactly symmetric")
    return {**mats, **{f"pos_{k}": 1.0 for k in positive}, **fixed}


def supply_certificate(
    poly: Polytope,
    Pi0,
    terms: Mapping[str, np.ndarray] | None = None,
    *,
    fixed: Mapping[str, float] | None = None,
    variables: Sequence[str] = (),
    positive: Sequence[str] = (),
    objective: tuple[str, str] | None = None,
    upper: Mapping[str, float] | None = None,
    eps: float = DEFAULT_EPS,
    solvers: Sequence[str] = SOLVERS,
    start: float | None = None,
    exact: Mapping[str, Any] | None = None,
) -> Certificate:
    """Dissipativity w.r.t. the supply ``s = [y; u]' Pi [y; u]``, ``Pi = Pi0 + sum_k v_k Pi_k``.

    Finds P >= eps I (and the scalar ``variables``) with the supply LMI <= -eps I
    at both vertices (kind ``"supply"``, :mod:`verify.certify.lmi.conditions`), i.e. a
    storage V = z'Pz with dV/dt < s(u, y) for every alpha in the interval.

    Parameters
    ----------
    poly : Polytope
        ``p`` outputs y, ``m`` inputs u; B, C, D may vary with alpha where the
        supply keeps the condition convex in alpha.
    Pi0 : array_like, (p + m, p + m)
        Constant part of the supply weight (symmetric).
    terms : mapping name -> array_like, (p + m, p + m)
        Coefficient matrix of each scalar ``name`` (a ``fixed`` value or a variable).
    fixed : mapping name -> float
        Values of the non-variable scalars.
    variables : sequence of str
        Scalars that are decision variables.
    positive : sequence of str
        Variables that must be >= eps (multipliers).
    objective : ("min" | "max", name), optional
        Optimise one variable; None: a feasibility problem with margin eps.
    upper : mapping name -> float, optional
        Upper bounds on variables (keeps an optimisation bounded).
    start : float, optional
        Starting value for the bisection fallback of an objective.
    exact : mapping, optional
        Exact rational values of parameters (``Pi0``, a ``Pi_<name>`` or a ``fixed``
        scalar) whose float value is a rounding (:attr:`Certificate.exact`).

    Returns
    -------
    Certificate
        ``bound`` is the optimised variable (its value at a certificate actually
        found, see :func:`verify.certify.lmi.solver._optimise`).
    """
    fixed = {k: float(v) for k, v in (fixed or {}).items()}
    variables = tuple(variables)
    params = _supply_params(poly, Pi0, dict(terms or {}), fixed, variables, positive)

    def solve_with(params_extra: dict, var_names: tuple, obj, slv, margin):
        shapes = {"P": (poly.n, poly.n), **{k: () for k in var_names}}
        bounded = {k: b for k, b in (upper or {}).items() if k in var_names}
        return _solve("supply", poly, variables=shapes, params={**params, **params_extra}, objective=obj,
                      extra=lambda v: [v[k] <= b for k, b in bounded.items()], eps=eps, solvers=slv,
                      margin=margin, exact=exact)

    if objective is None:
        c = solve_with({}, variables, None, solvers, eps)
        return Certificate(**{**c.__dict__, "bound": None, "bound_name": ""})
    sense, name = objective
    if name not in variables:
        raise ValueError(f"objective variable {name!r} is not among the variables {variables}")
    others = tuple(v for v in variables if v != name)

    def fixed_at(val: float, slv) -> Certificate:
        c = solve_with({name: float(val)}, others, None, slv, eps)
        return Certificate(**{**c.__dict__, "bound": float(val) if c.solver_ok else None,
                              "bound_name": name})

    def direct(slv) -> Certificate:
        return solve_with({}, variables, (sense, name), slv, None)

    return _optimise(fixed_at, direct, sense, start if start is not None else 1.0, solvers)
