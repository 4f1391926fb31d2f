"""The limit: the smallest rms tracking error any linear controller can reach under the noise.

The problem, stated exactly
---------------------------
Plant: the linearisation about theta_dot = 0 (eq. 18) at a given alpha, rigid or
with the kept modes (``model.A(alpha)``, torque input G). The reference is known in
advance, so a feedforward can cancel it exactly in the linear model; what remains
of the tracking error e = theta_d - theta is driven by the noise alone. alpha is
*known* to the controller (one problem per alpha): a controller that must work for
every alpha can only do worse, so the per-alpha minimum is a true lower bound for
it -- and for any nonlinear controller whose linearisation is LTI only if we stay
in the linear model, which is what "any linear time-invariant controller" means.

*Measurement noise* (``theta_m = theta + n``): n white with intensity P (the
band-limited white noise of power P has that PSD at low frequency; at the plant's
unstable pole p ~ 0.19 rad/s its PSD is P sinc^2(p Ts / 2) = 0.99997 P). There is
no process noise. The error variance of any causal estimate of theta from the
measurements bounds E[e^2] from below (e = theta_d - theta, and theta_d minus what the
controller achieves is an estimate of theta built from the measurements), and it is
attained in the limit of cheap control (the controller makes theta follow the
Kalman estimate instantly). With no process noise the Kalman error of the stable and
marginal modes decays to zero; on the unstable modes (real Schur block A_u, output
row C_u) the steady error covariance is X^-1 with ``A_u' X + X A_u = C_u' C_u / P``, so

    limit^2 = C_u X^-1 C_u',    rigid link: limit^2 = 2 p P,   p = (c - b alpha) / J,

non-zero exactly where the plant is anti-damped (alpha < c/b) and 0 elsewhere.

*Measurement noise with the torque budget* the designs must respect (rms noise torque
<= ``design.torque_rms_max``): min E[e^2] subject to E[tau^2] <= budget^2 over all
stabilising LTI controllers. In the Youla parameter both are convex quadratics, so
Lagrange duality is exact and the minimiser is the LQG controller of
E[e^2 + rho tau^2] at the rho where the budget is met (bisection on rho). The Kalman
filter needs a process noise for a stabilising Riccati solution: eps = 1e-14 P on every
state (``KALMAN_EPS``), which raises the limit by a relative ~1e-6 (measured against
eps -> 0 with the separation formula). Smaller eps is worse, not better: the estimator's
rigid-body error mode then decays at ~eps^(1/4) and the closed-loop Lyapunov equation
loses accuracy (measured: 5e-4 relative at 1e-20, 19 % at 1e-18); at 1e-14 the
closed-loop covariance and the separation formula tr(Q S) + tr(X L V L') agree to 1e-9
(tested). At rho -> 0 the budgeted limit tends to the free limit above.

*Torque noise* (a hub torque w of intensity P, theta measured exactly): the state
is reconstructible exactly, and with unlimited torque the error can be made as
small as one likes: the free limit is 0. With the torque budget the designs must
respect (rms noise torque <= ``design.torque_rms_max``) the limit is the LQR problem
min E[e^2] s.t. E[tau^2] <= budget^2 with full state information (exact because the
noise-free theta determines the state), solved by bisection on the torque weight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import scipy.linalg

from design.plant import FlexibleLink
from verify.certify.lmi.solver import bisect

__all__ = ["measurement_noise_limit", "measurement_noise_limit_budget", "lqg_rms", "torque_noise_limit",
           "rigid_closed_form", "budget_limit", "BudgetLimit", "MEAN_ABS_PER_RMS"]

#: E|e| / rms(e) of a zero-mean Gaussian, sqrt(2 / pi): the study metric (a mean |e|) of the
#: linear loop under Gaussian noise is at least this times the rms of e's noise part, because
#: the folded-normal mean E|m + s xi| is smallest at m = 0 -- so the rms limits below times this
#: factor are limits on the metric.
MEAN_ABS_PER_RMS = math.sqrt(2.0 / math.pi)

#: Process noise of the Kalman filter relative to the measurement noise (module docstring).
KALMAN_EPS = 1e-14


def rigid_closed_form(J: float, b: float, c: float, alpha: float, P: float) -> float:
    """sqrt(2 p P) with p = (c - b alpha) / J where p > 0, else 0 [rad]."""
    p = (c - b * alpha) / J
    return math.sqrt(2.0 * p * P) if p > 0 else 0.0


def measurement_noise_limit(model: FlexibleLink, alpha: float, P: float) -> float:
    """Smallest rms of e over LTI controllers, noise of intensity P on theta [rad] (module docstring).

    Raises
    ------
    ValueError
        For a non-positive noise intensity.
    """
    if not (P > 0 and math.isfinite(P)):
        raise ValueError(f"noise intensity must be > 0 and finite, got {P!r}")
    A = model.A(alpha)
    C = model.C[0]
    # strictly unstable modes only: the rigid-body eigenvalue 0 (and marginal ones) have a
    # Kalman error that decays to zero without process noise
    tol = 1e-9 * max(1.0, float(np.max(np.abs(A))))
    T, Z, k = scipy.linalg.schur(A, output="real", sort=lambda re, im: re > tol)
    if k == 0:
        return 0.0
    Au = T[:k, :k]
    Cu = C @ Z[:, :k]
    X = scipy.linalg.solve_continuous_lyapunov(Au.T, np.outer(Cu, Cu) / P)
    val = float(Cu @ np.linalg.solve(X, Cu))
    return math.sqrt(max(val, 0.0))


def lqg_rms(A: np.ndarray, B: np.ndarray, C: np.ndarray, P: float, rho: float
            ) -> tuple[float, float]:
    """(rms e [rad], rms tau [N m]) of the LQG loop minimising E[e^2 + rho tau^2].

    Plant ``x' = A x + B tau + eps``, ``theta_m = C x + n`` with n of intensity P and a
    process noise of intensity ``KALMAN_EPS * P`` on every state; e = -C x (the
    reference cancelled by feedforward). Computed from the closed loop's stationary
    covariance (plant and estimator states).
    """
    n = A.shape[0]
    S = scipy.linalg.solve_continuous_are(A.T, C.T, KALMAN_EPS * P * np.eye(n), np.array([[P]]))
    L = S @ C.T / P
    X = scipy.linalg.solve_continuous_are(A, B, C.T @ C + 1e-12 * np.eye(n), np.array([[rho]]))
    K = (B.T @ X) / rho
    # closed loop [x, x_hat], driven by the measurement noise and the tiny process noise
    Acl = np.block([[A, -B @ K], [L @ C, A - B @ K - L @ C]])
    Bn = np.vstack([np.zeros((n, 1)), L])
    W = P * (Bn @ Bn.T)
    W[:n, :n] += KALMAN_EPS * P * np.eye(n)
    Sig = scipy.linalg.solve_continuous_lyapunov(Acl, -W)
    e2 = float((C @ Sig[:n, :n] @ C.T)[0, 0])
    t2 = float((K @ Sig[n:, n:] @ K.T)[0, 0])
    return math.sqrt(max(e2, 0.0)), math.sqrt(max(t2, 0.0))



def _within_budget(evaluate, budget: float, lo: float, hi: float, rtol: float) -> tuple[float, float]:
    """``evaluate(rho) -> (rms e, rms torque)`` at the smallest torque weight rho in [lo, hi]
    whose rms torque is within ``budget`` (bisection in log rho: the torque falls as rho grows).
    Where even ``hi`` exceeds the budget, what ``hi`` gives."""
    e_hi, t_hi = evaluate(hi)
    if t_hi > budget:
        return e_hi, t_hi  # even a very expensive torque exceeds it: report what it gives
    _, u_ok = bisect(lambda u: evaluate(math.exp(u))[1] > budget, math.log(lo), math.log(hi),
                     max_iter=200, stop=lambda a, b: abs(b - a) < math.log1p(rtol))
    return evaluate(math.exp(u_ok))

def measurement_noise_limit_budget(model: FlexibleLink, alpha: float, P: float, budget: float,
                                   *, rtol: float = 1e-6) -> tuple[float, float]:
    """Smallest rms of e under measurement noise with rms control torque <= ``budget``.

    LQG (module docstring); returns ``(limit [rad], rms torque at it [N m])``. With
    ``budget = inf`` this is :func:`measurement_noise_limit` (and the torque is inf).

    Raises
    ------
    ValueError
        For a non-positive noise intensity or budget.
    """
    if not (P > 0 and math.isfinite(P)):
        raise ValueError(f"noise intensity must be > 0 and finite, got {P!r}")
    if not budget > 0:
        raise ValueError(f"torque budget must be > 0 N m, got {budget!r}")
    if math.isinf(budget):
        return measurement_noise_limit(model, alpha, P), math.inf
    A, B, C = model.A(alpha), model.G[:, None], model.C[0][None, :]

    def evaluate(rho: float) -> tuple[float, float]:
        return lqg_rms(A, B, C, P, rho)

    return _within_budget(evaluate, budget, 1e-14, 1e8, rtol)


def torque_noise_limit(model: FlexibleLink, alpha: float, P: float, budget: float,
                       *, rtol: float = 1e-6) -> tuple[float, float]:
    """Smallest rms of e with a torque noise of intensity P and rms control torque <= ``budget``.

    Full-state LQR (module docstring); returns ``(limit [rad], rms torque at it [N m])``.
    Without a budget (``budget = inf``) the limit is 0.
    """
    if not (P > 0 and math.isfinite(P)):
        raise ValueError(f"noise intensity must be > 0 and finite, got {P!r}")
    if not budget > 0:
        raise ValueError(f"torque budget must be > 0 N m, got {budget!r}")
    if math.isinf(budget):
        return 0.0, math.inf
    A = model.A(alpha)
    B = model.G[:, None]
    C = model.C[0][None, :]
    n = A.shape[0]
    # a tiny weight on every state keeps the Riccati equation well posed (modes unobservable
    # from theta are stable: structural damping)
    Q0 = C.T @ C + 1e-12 * np.eye(n)

    def evaluate(rho: float) -> tuple[float, float]:
        X = scipy.linalg.solve_continuous_are(A, B, Q0, np.array([[rho]]))
        K = (B.T @ X) / rho
        Acl = A - B @ K
        S = scipy.linalg.solve_continuous_lyapunov(Acl, -P * (B @ B.T))
        return (math.sqrt(max(float((C @ S @ C.T)[0, 0]), 0.0)),
                math.sqrt(max(float((K @ S @ K.T)[0, 0]), 0.0)))

    return _within_budget(evaluate, budget, 1e-12, 1e6, rtol)


@dataclass(frozen=True)
class BudgetLimit:
    """The alpha-known limit under both budgets (:func:`budget_limit`).

    Attributes
    ----------
    rms_e : float
        Smallest rms tracking error [rad].
    rms_tau, rms_rate : float
        The rms noise torque [N m] and hub rate [rad/s] at it.
    weights : tuple of float
        The Lagrange multipliers (torque, rate) of the budgets at the optimum.
    converged : bool
        Whether both budgets are met to 1e-3 relative with complementary slackness.
    """

    rms_e: float
    rms_tau: float
    rms_rate: float
    weights: tuple
    converged: bool


def _lqg_stats(A, B, C, Cr, P, rho_tau, rho_rate, reading) -> tuple[float, float, float]:
    """(rms e, rms tau, rms theta_dot) of the optimal LTI loop for E[e^2 + rho_tau tau^2 +
    rho_rate theta_dot^2] under measurement noise (LQG) or torque noise (full-state LQR)."""
    n = A.shape[0]
    Q = C.T @ C + rho_rate * (Cr.T @ Cr) + 1e-12 * np.eye(n)
    X = scipy.linalg.solve_continuous_are(A, B, Q, np.array([[rho_tau]]))
    K = (B.T @ X) / rho_tau
    if reading == "torque":
        S = scipy.linalg.solve_continuous_lyapunov(A - B @ K, -P * (B @ B.T))
        Sx, Su = S, S
    else:
        Sg = scipy.linalg.solve_continuous_are(A.T, C.T, KALMAN_EPS * P * np.eye(n), np.array([[P]]))
        L = Sg @ C.T / P
        Acl = np.block([[A, -B @ K], [L @ C, A - B @ K - L @ C]])
        Bn = np.vstack([np.zeros((n, 1)), L])
        W = P * (Bn @ Bn.T)
        W[:n, :n] += KALMAN_EPS * P * np.eye(n)
        Sig = scipy.linalg.solve_continuous_lyapunov(Acl, -W)
        Sx, Su = Sig[:n, :n], Sig[n:, n:]
    e2 = float((C @ Sx @ C.T)[0, 0])
    t2 = float((K @ Su @ K.T)[0, 0])
    r2 = float((Cr @ Sx @ Cr.T)[0, 0])
    return tuple(math.sqrt(max(v, 0.0)) for v in (e2, t2, r2))


def budget_limit(model: FlexibleLink, alpha: float, P: float, torque_budget: float, rate_budget: float,
                 reading: str, start: tuple | None = None) -> BudgetLimit:
    """Smallest rms of e over LTI controllers that know alpha, with the designs' two budgets.

    ``min E[e^2]`` subject to ``E[tau^2] <= torque_budget^2`` and ``E[theta_dot^2] <=
    rate_budget^2`` (rms of what the noise causes; the reference cancelled by feedforward),
    noise of intensity P on the measured angle (``reading = "theta"``: LQG) or on the hub torque
    (``"torque"``: the angle is exact, full-state LQR). In the Youla parameter the objective and
    both constraints are convex quadratics, so the Lagrange dual is exact: the optimum is the LQG
    of ``E[e^2 + r_tau tau^2 + r_rate theta_dot^2]`` at the multipliers maximising the concave
    dual function, whose gradient is the constraint residual (envelope theorem); found here by
    L-BFGS-B on the log multipliers (``start``: multipliers to start from, e.g. a neighbouring
    alpha's ``weights``).

    Raises
    ------
    ValueError
        For a non-positive intensity or budget, or an unknown reading.
    """
    if not (P > 0 and math.isfinite(P)):
        raise ValueError(f"noise intensity must be > 0 and finite, got {P!r}")
    if not (torque_budget > 0 and rate_budget > 0):
        raise ValueError(f"budgets must be > 0, got torque {torque_budget!r} N m, rate {rate_budget!r} rad/s")
    if reading not in ("theta", "torque"):
        raise ValueError(f"reading must be 'theta' or 'torque', got {reading!r}")
    import scipy.optimize

    A, B, C = model.A(alpha), model.G[:, None], model.C[0][None, :]
    Cr = model.C[1][None, :]
    B1, B2 = torque_budget**2, rate_budget**2
    cache = {}

    def stats(u):
        key = tuple(np.round(u, 12))
        if key not in cache:
            cache[key] = _lqg_stats(A, B, C, Cr, P, math.exp(u[0]), math.exp(u[1]), reading)
        return cache[key]

    def neg_dual(u):
        r1, r2 = math.exp(u[0]), math.exp(u[1])
        e, t, r = stats(u)
        q = e * e + r1 * (t * t - B1) + r2 * (r * r - B2)
        grad = np.array([r1 * (t * t - B1), r2 * (r * r - B2)])
        return -q, -grad

    # the torque budget alone first (bisection on its weight): if the rate is then within its
    # budget, that constraint is inactive and this is the optimum of the two-budget problem
    e1, t1 = _within_budget(lambda r: stats(np.log([r, 1e-14]))[:2], torque_budget, 1e-14, 1e8, 1e-5)
    r1 = [k for k, v in cache.items() if v[0] == e1 and v[1] == t1]
    if r1 and stats(np.array(r1[0]))[2] <= rate_budget:
        u = np.array(r1[0])
        e, t, r = stats(u)
        return BudgetLimit(e, t, r, (math.exp(u[0]), 0.0), bool(t <= torque_budget * (1 + 1e-3)))
    u0 = np.log(start) if start is not None else np.log([max(math.exp(np.array(r1[0])[0]), 1e-10), 1e-4]) \
        if r1 else np.log([1e-2, 1e-4])
    try:
        res = scipy.optimize.minimize(neg_dual, u0, jac=True, method="L-BFGS-B",
                                      bounds=[(math.log(1e-10), math.log(1e6))] * 2,
                                      options={"ftol": 1e-13, "gtol": 1e-12, "maxiter": 300})
    except np.linalg.LinAlgError:
        # a Riccati equation without a stabilising solution on the way: the torque budget's
        # limit stays a valid (smaller) bound; flagged as not converged
        e, t, r = stats(np.array(r1[0])) if r1 else (e1, t1, math.inf)
        return BudgetLimit(e, t, r, (math.nan, math.nan), False)
    e, t, r = stats(res.x)
    w = (math.exp(res.x[0]), math.exp(res.x[1]))
    ok = t <= torque_budget * (1 + 1e-3) and r <= rate_budget * (1 + 1e-3)
    return BudgetLimit(e, t, r, w, bool(ok))
