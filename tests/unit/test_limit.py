"""The limit of issue 10 (verify/study/limit.py) against closed forms and a second method.

* measurement noise, rigid link: sqrt(2 p P) derived by hand (scalar Riccati of the
  unstable pole) and 0 where the friction damps;
* measurement noise, flexible link: the Kalman filter of python-control (``control.lqe``)
  with a vanishing process noise converges to the no-process-noise formula;
* torque noise: no static state feedback that meets the torque budget beats the LQR
  limit, and a direct search comes close to it.
"""

from __future__ import annotations

import math
from dataclasses import replace

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from design.params import Study
from design.plant import build_model
from design.readings import reading_plant
from verify.study.limit import (
    KALMAN_EPS,
    lqg_rms,
    measurement_noise_limit,
    measurement_noise_limit_budget,
    torque_noise_limit,
)

STUDY = Study()
P = STUDY.simulation.noise_power


def _model(n_modes: int):
    disc = replace(STUDY.discretisation, n_modes=n_modes)
    return build_model(reading_plant(STUDY, "corrected"), STUDY.disturbance, disc)


@pytest.mark.parametrize("alpha", [-1.0, -0.3, 0.0, 0.05])
def test_rigid_measurement_limit_is_the_scalar_riccati_closed_form(alpha):
    # J theta'' = tau + (c - b alpha) theta' (eq. 18 about theta' = 0): poles 0 and
    # p = (c - b alpha) / J. Kalman filter of theta with no process noise: only the
    # unstable mode keeps an error, x = theta-component; its Riccati equation
    # 0 = 2 p X - X^2 / P gives X = 2 p P (the rate mode's gain on theta is 1).
    m = _model(0)
    d = STUDY.disturbance
    J = 1.0 / float(m.G[m.theta_dot_index])
    p = (d.c - d.b * alpha) / J
    assert p > 0  # anti-damped at these alphas (alpha < c/b = 0.1 for the paper's numbers)
    assert measurement_noise_limit(m, alpha, P) == pytest.approx(math.sqrt(2 * p * P), rel=1e-9)


def test_limit_is_zero_where_the_friction_damps():
    d = STUDY.disturbance
    m = _model(0)
    a_damped = d.c / d.b + 0.1
    stable = replace(d, alpha_max=max(d.alpha_max, a_damped + 0.1))
    m = build_model(reading_plant(STUDY, "corrected"), stable, replace(STUDY.discretisation, n_modes=0))
    assert measurement_noise_limit(m, a_damped, P) == 0.0


@pytest.mark.parametrize("alpha", [-1.0, 0.0])
def test_flexible_measurement_limit_against_python_control_kalman(alpha):
    # the no-process-noise limit of the steady Kalman error: lqe with process noise eps on
    # every state, eps -> 0; the error of the stable and marginal modes vanishes with eps
    m = _model(4)
    A = m.A(alpha)
    C = m.C[[0]]
    n = A.shape[0]
    ref = measurement_noise_limit(m, alpha, P)
    vals = []
    for eps in (1e-14, 1e-17, 1e-20):
        _, Pk, _ = control.lqe(A, np.eye(n), C, eps * np.eye(n), np.array([[P]]))
        vals.append(math.sqrt(float((C @ Pk @ C.T)[0, 0])))
    assert vals[0] > vals[1] > vals[2] > ref * (1 - 1e-6)  # decreasing to the limit from above
    assert vals[-1] == pytest.approx(ref, rel=1e-4)


def test_first_flexible_mode_is_anti_damped_and_raises_the_limit():
    # the hub friction's negative damping reaches the first flexible mode (the hub moves in
    # it): at alpha = -1 the kept-mode plant has three unstable poles, the rigid one and
    # the first mode's pair, and the limit counts all three
    m4 = _model(4)
    ev = np.linalg.eigvals(m4.A(-1.0))
    assert int(np.sum(ev.real > 1e-6)) == 3
    assert measurement_noise_limit(m4, -1.0, P) > 1.2 * measurement_noise_limit(_model(0), -1.0, P)


@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_torque_limit_is_a_lower_bound_over_static_state_feedback(alpha):
    m = _model(0)  # two states: the search below is a fair second method
    A, B, C = m.A(alpha), m.G[:, None], m.C[[0]]
    budget = 0.05
    lim, tq = torque_noise_limit(m, alpha, P, budget)
    assert tq == pytest.approx(budget, rel=1e-4)  # the budget is active

    def stats(K):
        Acl = A - B @ K.reshape(1, -1)
        if np.max(np.linalg.eigvals(Acl).real) >= 0:
            return math.inf, math.inf
        S = scipy.linalg.solve_continuous_lyapunov(Acl, -P * (B @ B.T))
        return (math.sqrt((C @ S @ C.T).item()),
                math.sqrt((K.reshape(1, -1) @ S @ K.reshape(-1, 1)).item()))

    rng = np.random.default_rng(5)
    K_lqr = np.asarray(control.lqr(A, B, C.T @ C, np.array([[1.0]]))[0]).ravel()
    feasible = []
    for _ in range(300):  # random stabilising gains within the budget never do better
        K = K_lqr * np.exp(rng.normal(0.0, 1.5, 2))
        e, t = stats(K)
        if t <= budget:
            assert e >= lim * (1 - 1e-9)
            feasible.append((e, tuple(K)))
    assert len(feasible) > 20
    # and a direct search over K with the budget as a constraint reaches it
    best = scipy.optimize.minimize(
        lambda z: stats(np.exp(z))[0] if math.isfinite(stats(np.exp(z))[0]) else 1e3,
        np.log(min(feasible)[1]), method="SLSQP",
        constraints=[{"type": "ineq", "fun": lambda z: budget - stats(np.exp(z))[1]}],
        options={"ftol": 1e-14, "maxiter": 500})
    e, t = stats(np.exp(best.x))
    assert t <= budget * (1 + 1e-6)
    assert e == pytest.approx(lim, rel=1e-3)


@pytest.mark.parametrize("n_modes, alpha, rho", [(0, -1.0, 1e-3), (0, 0.0, 1.0), (2, -1.0, 1e-2)])
def test_lqg_loop_cost_is_the_separation_formula(n_modes, alpha, rho):
    # two methods for the optimal LQG cost E[e^2 + rho tau^2]: the closed-loop covariance
    # (lqg_rms) and the separation formula tr(Q S) + tr(X L V L') with python-control's
    # Kalman filter (lqe) and regulator (lqr)
    m = _model(n_modes)
    A, B, C = m.A(alpha), m.G[:, None], m.C[[0]]
    n = A.shape[0]
    e, t = lqg_rms(A, B, C, P, rho)
    Q = C.T @ C + 1e-12 * np.eye(n)
    # slycot's Hamiltonian solver refuses some near-marginal problems; scipy's generalised-
    # eigenvalue solver accepts them (the formula, not the solver, is the second method)
    L, S, _ = control.lqe(A, np.eye(n), C, KALMAN_EPS * P * np.eye(n), np.array([[P]]), method="scipy")
    K, X, _ = control.lqr(A, B, Q, np.array([[rho]]))
    J = float(np.trace(Q @ S) + np.trace(X @ L @ np.array([[P]]) @ L.T))
    assert e**2 + rho * t**2 == pytest.approx(J, rel=1e-8)


def test_budget_limit_between_the_free_limit_and_a_cheaper_budget():
    m = _model(4)
    free = measurement_noise_limit(m, -1.0, P)
    b2, t2 = measurement_noise_limit_budget(m, -1.0, P, 2.0)
    b05, t05 = measurement_noise_limit_budget(m, -1.0, P, 0.5)
    assert t2 == pytest.approx(2.0, rel=1e-4) and t05 == pytest.approx(0.5, rel=1e-4)
    assert free < b2 < b05  # less torque, more error; never below the free limit
    big, _ = measurement_noise_limit_budget(m, -1.0, P, 1e3)
    assert big == pytest.approx(free, rel=1e-3)


def test_budget_limit_beats_random_observer_based_controllers_within_budget():
    # any observer-based controller (gains K, L) meeting the budget does no better
    m = _model(0)
    A, B, C = m.A(-1.0), m.G[:, None], m.C[[0]]
    lim, _ = measurement_noise_limit_budget(m, -1.0, P, 0.3)
    rng = np.random.default_rng(11)
    K0 = np.asarray(control.lqr(A, B, C.T @ C, np.array([[1.0]]))[0])
    L0 = np.asarray(control.lqe(A, np.eye(2), C, 1e-6 * np.eye(2), np.array([[P]]))[0])
    n_ok = 0
    for _ in range(400):
        K = K0 * np.exp(rng.normal(0, 1.5, K0.shape))
        L = L0 * np.exp(rng.normal(0, 1.5, L0.shape))
        Acl = np.block([[A, -B @ K], [L @ C, A - B @ K - L @ C]])
        if np.max(np.linalg.eigvals(Acl).real) >= 0:
            continue
        Bn = np.vstack([np.zeros((2, 1)), L])
        Sig = scipy.linalg.solve_continuous_lyapunov(Acl, -P * Bn @ Bn.T)
        e = math.sqrt((C @ Sig[:2, :2] @ C.T).item())
        t = math.sqrt((K @ Sig[2:, 2:] @ K.T).item())
        if t <= 0.3:
            n_ok += 1
            assert e >= lim * (1 - 1e-6)
    assert n_ok > 20


def test_limit_rejects_bad_input():
    m = _model(0)
    with pytest.raises(ValueError, match="noise intensity"):
        measurement_noise_limit(m, 0.0, 0.0)
    with pytest.raises(ValueError, match="torque budget"):
        torque_noise_limit(m, 0.0, P, 0.0)
    assert torque_noise_limit(m, 0.0, P, math.inf) == (0.0, math.inf)
    with pytest.raises(ValueError, match="torque budget"):
        measurement_noise_limit_budget(m, 0.0, P, -1.0)
