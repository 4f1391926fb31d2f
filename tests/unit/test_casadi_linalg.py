"""The casadi matrix functions against scipy (an independent implementation) and finite differences."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
import scipy.linalg

from design.casadi_linalg import care, dlyap, expm, matrix_power, spectral_abscissa, spectral_radius, zoh


@pytest.mark.parametrize("scale", [0.01, 1.0, 30.0, 300.0])
def test_expm_matches_scipy(scale):
    rng = np.random.default_rng(1)
    M = rng.standard_normal((6, 6)) * scale
    E = np.array(expm(M, float(np.abs(M).sum(axis=0).max())))
    ref = scipy.linalg.expm(M)
    assert np.max(np.abs(E - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))


def test_zoh_matches_the_augmented_exponential():
    rng = np.random.default_rng(2)
    A, B, h = rng.standard_normal((4, 4)), rng.standard_normal((4, 2)), 1e-3
    Ad, Bd = zoh(A, B, h, norm_bound=10.0)
    E = scipy.linalg.expm(np.block([[A, B], [np.zeros((2, 6))]]) * h)
    assert np.allclose(np.array(Ad), E[:4, :4], rtol=0, atol=1e-14)
    assert np.allclose(np.array(Bd), E[:4, 4:], rtol=0, atol=1e-14)


def test_dlyap_matches_scipy_for_a_slow_loop():
    # spectral radius 1 - 1e-5: the doubling must still converge
    rng = np.random.default_rng(3)
    Q, _ = np.linalg.qr(rng.standard_normal((5, 5)))
    A = Q @ np.diag([1 - 1e-5, 0.9, -0.5, 0.3, 0.0]) @ Q.T
    W = np.eye(5)
    X = np.array(dlyap(A, W, doublings=40))
    ref = scipy.linalg.solve_discrete_lyapunov(A, W)
    assert np.max(np.abs(X - ref)) <= 1e-9 * np.max(np.abs(ref))


def test_care_matches_scipy():
    rng = np.random.default_rng(4)
    A, B = rng.standard_normal((6, 6)), rng.standard_normal((6, 2))
    Q, R = np.eye(6), np.diag([1.0, 0.3])
    X = np.array(care(A, B, Q, R))
    ref = scipy.linalg.solve_continuous_are(A, B, Q, R)
    assert np.max(np.abs(X - ref)) <= 1e-10 * np.max(np.abs(ref))


def test_matrix_power():
    rng = np.random.default_rng(5)
    A = rng.standard_normal((3, 3)) / 3
    for k in (0, 1, 7, 100):
        assert np.allclose(np.array(matrix_power(A, k)), np.linalg.matrix_power(A, k), rtol=1e-12, atol=1e-15)


@pytest.mark.parametrize("which", ["radius", "abscissa"])
def test_eigenvalue_derivative_is_the_finite_difference(which):
    rng = np.random.default_rng(6)
    A0 = rng.standard_normal((5, 5))
    X = ca.MX.sym("A", 5, 5)
    fun = spectral_radius if which == "radius" else spectral_abscissa
    J = np.array(ca.Function("J", [X], [ca.jacobian(fun(X), X)])(A0)).reshape(5, 5, order="F")

    def f(A):
        lam = np.linalg.eigvals(A)
        return float(np.max(np.abs(lam) if which == "radius" else lam.real))

    G = np.zeros((5, 5))
    eps = 1e-7
    for i in range(5):
        for j in range(5):
            Ap, Am = A0.copy(), A0.copy()
            Ap[i, j] += eps
            Am[i, j] -= eps
            G[i, j] = (f(Ap) - f(Am)) / (2 * eps)
    assert np.max(np.abs(G - J)) < 1e-6
