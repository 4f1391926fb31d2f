"""Solving a certificate: the solver driver, the certificate record and the float re-check.

The solver is pinned (Clarabel) with pinned settings; any status other than
``optimal`` (``optimal_inaccurate`` included) is "not certified". A solver's
answer is only a candidate: :func:`float_check` re-checks it with
``numpy.linalg.eigvalsh`` and :func:`verify.certify.exact.exact_check` proves it in
rationals -- the proof, whatever solver found the point.

No second opinion
-----------------
SCS used to be run after Clarabel as a "second opinion". It was not one: with
the pinned settings (eps_abs = eps_rel = 1e-7, 2000 iterations) it returned
``optimal_inaccurate`` on nearly every problem of the study, and its status
changed with the SCS release (3.3.1 vs 3.3.2) and the BLAS kernel, so the
tables were not reproducible. Measured on the recommended design's kept-mode
problems (14 states, paper config), each a feasibility problem at the bound
Clarabel certified (status, wall time):

=================  ==============  ===============  ===============  ==================
problem            pinned          1e-7, 1e5 it     1e-9, 1e5 it     1e-7, 1e5, no acc.
=================  ==============  ===============  ===============  ==================
stability at t*    inaccurate 0.5  optimal 23 s     inaccurate 40 s  inaccurate 73 s
bounded-real at g  inaccurate 1.6  inaccurate 73 s  inaccurate 46 s  inaccurate 16 s
QSR at rho*        inaccurate 0.2  optimal 0.9 s    inaccurate 10 s  optimal 1.5 s
sector             optimal 0.0     optimal          optimal          optimal
=================  ==============  ===============  ===============  ==================

(eps 1e-5 reaches ``optimal`` on the bounded-real problem, but its point then
fails the exact check: a loose first-order solution is no opinion on a certificate
that holds with margin 1e-6.) No setting makes SCS reach ``optimal`` on every
problem, the ones that get there take up to 20-70 s each (the stage poses some 40
certificates, each one solve or a bisection of many), and no other installed solver
(SCIPY, HIGHS, OSQP) handles semidefinite constraints. So there is **no** second
opinion: Clarabel proposes, the exact rational check decides. Independent numbers
are checked where they belong, in the tests (the bounded-real gamma against two
H-infinity norm algorithms, passivity indices and sectors against closed forms).
A caller may still pass ``solvers=("CLARABEL", "SCS")``: the first solver with
status ``optimal`` is recorded, every status goes to ``Certificate.opinions`` (the
stage writes them to its log, not its tables).

Faults are never results: the solver runs through :func:`design.interrupts.call`
(a worker thread the main thread waits for), so SIGINT and SIGTERM interrupt a
solve within 50 ms -- never held until a minutes-long solve returns, never seen by
the solver (SCS would otherwise catch Ctrl-C itself and report ``solver_error``);
the abandoned solve's answer is never read. A Rust panic in
Clarabel (``pyo3_runtime.PanicException``, which derives from BaseException, not
Exception) becomes a ``solver_error: PanicException`` status.
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import cvxpy as cp
import numpy as np

from design import interrupts
from verify.certify.lmi.backends import CvxOps, FloatOps
from verify.certify.lmi.conditions import CONDITIONS
from verify.certify.lmi.family import Polytope

__all__ = ["SOLVERS", "DEFAULT_EPS", "SolverUnavailableError", "Certificate", "FloatCheck",
           "float_check", "solve_problem", "bisect"]

#: Solvers tried in turn (Clarabel alone: see "No second opinion" in the module docstring).
SOLVERS: tuple[str, ...] = ("CLARABEL",)
#: Default strictness margin (``CertificateParams.eps``).
DEFAULT_EPS = 1e-6
#: Settings per solver (pinned so that results do not drift with cvxpy defaults).
_SOLVER_OPTS: dict[str, dict[str, Any]] = {
    "CLARABEL": {"max_iter": 400},
    "SCS": {"max_iters": 2000, "eps_abs": 1e-7, "eps_rel": 1e-7},
}
#: Solver statuses that are a definite answer (no point in bisecting around them).
_DEFINITE = ("infeasible", "unbounded")


class SolverUnavailableError(ValueError):
    """A requested solver is unknown to cvxpy or not installed."""


def solve_problem(prob: cp.Problem, solver: str) -> str:
    """Solve ``prob`` with ``solver`` (pinned options) and return its status string.

    Solver failures are statuses (``"solver_error"``, ``"solver_error: PanicException: ..."``),
    interrupts are interrupts (see the module docstring).
    """
    try:
        # SCS installs a SIGINT handler of its own while it solves (and reports Ctrl-C as a
        # status): its signals are taken by the main thread instead (interrupts.call_masked)
        run = interrupts.call_masked if solver == "SCS" else interrupts.call
        with warnings.catch_warnings():
            # the status says it; cvxpy's "solution may be inaccurate" warning adds nothing
            warnings.simplefilter("ignore", UserWarning)
            run(prob.solve, solver=solver, **_SOLVER_OPTS.get(solver, {}))
        return str(prob.status)
    except cp.error.SolverError:
        return "solver_error"
    except (ValueError, ArithmeticError) as exc:  # pragma: no cover - defensive
        return f"solver_error: {type(exc).__name__}: {exc}"
    except BaseException as exc:
        # pyo3's PanicException (a Rust panic inside Clarabel) derives from BaseException
        if type(exc).__name__ == "PanicException":
            return f"solver_error: PanicException: {str(exc).splitlines()[0] if str(exc) else ''}"
        raise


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
    exact : dict
        Exact rational values (``fractions.Fraction`` scalars, or object arrays of them)
        of parameters whose float value in ``params`` is a rounding: the exact check
        uses these (e.g. the sector product k1 k2 of two floats).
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
    exact: Mapping[str, Any] = field(default_factory=dict)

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
    exact: Mapping[str, Any] | None = None,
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
        status = solve_problem(prob, s)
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
        reason = (f"the {kind} LMI over alpha in {poly.alpha_range} has no solution: {s} status "
                  f"{status!r}")
        return Certificate(kind, data, dict(params), {}, eps, s, status, None, bound_name,
                           tuple(opinions), reason, poly.name, poly.alpha_range, dict(exact or {}))
    s, status, value, vals = recorded
    if margin is not None and objective is None:
        value = float(margin)
    reason = ""
    if s != solvers[0]:
        reason = f"primary solver {solvers[0]} status {opinions[0][1]!r}; answer from {s}"
    return Certificate(kind, data, dict(params), vals, eps, s, status, value, bound_name,
                       tuple(opinions), reason, poly.name, poly.alpha_range, dict(exact or {}))




def _usable(c: Certificate) -> bool:
    """Solver status optimal and the float re-check passes (what the bisection trusts)."""
    return c.solver_ok and float_check(c).passed


def bisect(ok: Callable[[float], bool], good: float, bad: float, *, max_iter: int,
           stop: Callable[[float, float], bool]) -> tuple[float, float]:
    """Halve ``[good, bad]`` (``ok(good)``, not ``ok(bad)``; either order) until ``stop(good, bad)``
    or ``max_iter`` halvings: the one bisection of the package (bounds of certificates, the LMI
    H-infinity norm, :func:`verify.api.robustness_margin`).

    Examples
    --------
    >>> g, b = bisect(lambda x: x * x <= 2.0, 1.0, 2.0, max_iter=60, stop=lambda g, b: b - g < 1e-9)
    >>> round(g, 8)
    1.41421356
    """
    for _ in range(max_iter):
        if stop(good, bad):
            break
        mid = 0.5 * (good + bad)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good, bad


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
        good, bad = _bracket_min(ok, x0, step, atol)
        if good is None:
            return fixed(x0, solvers)
        good, _ = bisect(ok, good, bad, max_iter=max_iter,
                         stop=lambda g, b: g - b <= rtol * abs(g) + atol)
        return fixed(good, solvers)
    good, bad = _bracket_max(ok, x0, step, floor)
    if good is None:
        return fixed(x0 if floor is None else max(x0, floor), solvers)
    if bad is None:
        return fixed(good, solvers)
    good, _ = bisect(ok, good, bad, max_iter=max_iter,
                     stop=lambda g, b: b - g <= rtol * max(abs(g), abs(b)) + atol)
    return fixed(good, solvers)


def _bracket_min(ok: Callable[[float], bool], x0: float, step: float, atol: float):
    """(good, bad): ``ok(good)``, not ``ok(bad)``, ``bad < good``, for a bound feasible above its
    optimum, by doubling steps from ``x0``; good is None when none is found."""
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
    return good, bad


def _bracket_max(ok: Callable[[float], bool], x0: float, step: float, floor: float | None):
    """(good, bad): ``ok(good)``, not ``ok(bad)``, ``good < bad``, for a bound feasible below its
    optimum, by doubling steps from ``x0`` (not below ``floor``); good is None when none is found,
    bad is None when every value tried was feasible (good is then the largest)."""
    good = bad = None
    if ok(x0):
        good, x = x0, x0
        for _ in range(40):
            x = x + step
            if not ok(x):
                bad = x
                break
            good, step = x, 2 * step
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
    return good, bad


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
