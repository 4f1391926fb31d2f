"""LMI certificates in cvxpy for an affine family of linear systems (a package).

Modules: :mod:`~verify.certify.lmi.family` (the polytope of systems), :mod:`~verify.certify.lmi.conditions`
(every LMI, written once for every arithmetic backend), :mod:`~verify.certify.lmi.backends`,
:mod:`~verify.certify.lmi.solver` (solver driver, certificate record, float re-check),
:mod:`~verify.certify.lmi.certificates` (one function per certificate) and
:mod:`~verify.certify.lmi.sector` (the sector of the paper's exponential term). Everything
public is re-exported here.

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
``supply``
    Dissipativity w.r.t. a general quadratic supply s = [y; u]' Pi [y; u] whose
    weight Pi is affine in scalar parameters and decision variables (multipliers,
    gamma^2, indices); B, C, D may vary with alpha where the condition stays
    convex in alpha (:mod:`verify.certify.lmi.conditions`). The truncation-robust
    certificates (:mod:`verify.certify.truncation`) are of this kind.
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
Clarabel alone (no second opinion: :mod:`verify.certify.lmi.solver` says why); any status other than ``optimal``
(including ``optimal_inaccurate``) is "not certified". A solver's answer is
only a candidate: :func:`float_check` and :func:`verify.certify.exact.exact_check`
re-check it, and a certificate holds only when the exact check passes.

The conditions of each certificate are written once, in :data:`CONDITIONS`,
as functions of an arithmetic backend; the same code builds the cvxpy
constraints, the float re-check and the exact rational re-check.
"""

from verify.certify.lmi.backends import CvxOps, FloatOps
from verify.certify.lmi.certificates import (
    bounded_real,
    hinf_norm_lmi,
    max_symmetric_sector,
    passivity_indices,
    pdlf_stability,
    qsr_dissipativity,
    quadratic_stability,
    robust_stability,
    sector_certificate,
    supply_certificate,
    unstable_vertex,
)
from verify.certify.lmi.conditions import CONDITIONS, supply_matrix, vertex_systems
from verify.certify.lmi.family import (
    AFFINE_RTOL,
    NotAffineError,
    Polytope,
    coordinates,
    polytope,
    polytope_from_function,
    single_system,
)
from verify.certify.lmi.sector import Sector, exp_term_sector, exp_term_sector_exact, invariant_level, printed_sector
from verify.certify.lmi.solver import (
    DEFAULT_EPS,
    SOLVERS,
    Certificate,
    FloatCheck,
    SolverUnavailableError,
    float_check,
    solve_problem,
)

__all__ = [
    "SOLVERS",
    "DEFAULT_EPS",
    "AFFINE_RTOL",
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
    "CvxOps",
    "vertex_systems",
    "supply_matrix",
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
    "supply_certificate",
    "exp_term_sector",
    "exp_term_sector_exact",
    "printed_sector",
    "Sector",
    "invariant_level",
    "float_check",
    "FloatCheck",
    "solve_problem",
]
