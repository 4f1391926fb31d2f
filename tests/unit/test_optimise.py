"""The design optimiser: its solver path on a problem with a known optimum, and its contract."""

from __future__ import annotations

import casadi as ca
import control
import numpy as np

from design.casadi_linalg import dlyap
from design.optimise import ipopt_minimise


def test_ipopt_through_the_lyapunov_machinery_finds_the_lqr_gain():
    # discrete LQR of a sampled double integrator: min over K of trace(P), P the cost-to-go of
    # x+ = (A - B K) x from x0 ~ N(0, I); the optimum is control.dlqr's gain (Riccati, a second method)
    h = 0.1
    A = np.array([[1.0, h], [0.0, 1.0]])
    B = np.array([[0.5 * h * h], [h]])
    Q, R = np.diag([1.0, 0.1]), np.array([[0.5]])
    K_ref, _, _ = control.dlqr(A, B, Q, R)
    k = ca.MX.sym("k", 1, 2)
    Acl = A - ca.mtimes(B, k)
    P = dlyap(Acl.T, Q + ca.mtimes([k.T, R, k]), doublings=30)
    x, status, iters, kkt = ipopt_minimise(ca.trace(P), ca.MX.zeros(0, 1), ca.vec(k), np.array([1.0, 1.0]),
                                           np.full(2, 0.01), np.full(2, 100.0), np.zeros(0), np.zeros(0),
                                           tol=1e-12)
    assert status == "Solve_Succeeded"
    assert np.allclose(x, np.ravel(K_ref), rtol=1e-6)
    assert kkt["dual_infeasibility"] < 1e-8
