"""The controller's exact one-sample map (verify/certify/linearise.py) and the FE modes' enclosures
(verify/certify/fe_modes.py), issue 19.

References, each independent of the code under test:

* the policy itself, differentiated by Richardson-extrapolated central differences
  (:func:`verify.certify.sampled.policy_jacobian`, error ~1e-10): every study controller's exact map
  lies within that of it;
* casadi's automatic derivative of the same eq. 11 / eq. 20-22 (``casadi_function``), a
  second method for the fuzzy slopes;
* the float eigen-solver of the FE link (:func:`design.plant.pinned_modes`, scipy) and a
  direct inverse of its mass matrix for the sum rule.
"""

from __future__ import annotations

import warnings

import casadi as ca
import control
import numpy as np
import pytest

from design import registry
from design.lti import LTIController
from design.params import load_config
from design.plant import _hub_beam, fe_matrices, pinned_modes
from verify.certify import balls
from verify.certify.fe_modes import fe_modes
from verify.certify.linearise import NoExactLinearisation, exact_linearisation, fuzzy_taylor
from verify.certify.sampled import policy_jacobian

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
STUDY = load_config("configs/paper.toml")
LABELS = ("paper/hybrid", "paper/hybrid_K2", "paper/smc", "paper/hinf", "corrected/hybrid",
          "corrected/smc", "corrected/hinf")
# the optimised designs' values as tests/data's reduced study found them would do as well: any
# values give an observed controller to linearise
DESIGNS = {"designs": {
    "optimised/hybrid": {"gain": 1.05883, "hinf_scale": 0.286558, "k_ratio": 15.2187, "lam": 0.920382,
                         "observer_bandwidth": 15.7651, "g_eq": 0.5},
    "optimised/smc": {"gain": 1.07685, "k_ratio": 17.2374, "lam": 0.922857, "observer_bandwidth": 13.2378,
                      "g_eq": 0.5}},
    "recommended": "optimised/hybrid"}


def _fd(ctrl):
    J = policy_jacobian(ctrl)
    return J.tau, J.z


def _exact(ctrl):
    L = exact_linearisation(ctrl)
    A, B, C, D = L.floats()
    tau = np.concatenate([D[0], C[0]])
    z = np.hstack([B, A]) if A.size else np.zeros((0, 2))
    rad = max([float(M[i, j].rad()) for M in (L.A, L.B, L.C, L.D) for i in range(M.nrows())
               for j in range(M.ncols())] + [0.0])
    return tau, z, rad, L


@pytest.mark.parametrize("label", LABELS + ("optimised/hybrid", "optimised/smc"))
def test_the_exact_map_of_every_study_controller_is_its_jacobian(label):
    ctrl = registry.build(STUDY, label, DESIGNS)
    tau_fd, z_fd = _fd(ctrl)
    tau, z, rad, L = _exact(ctrl)
    np.testing.assert_allclose(tau, tau_fd, rtol=1e-9, atol=1e-9)  # the FD Jacobian's own error
    np.testing.assert_allclose(z, z_fd, rtol=1e-9, atol=1e-9)
    assert rad < 1e-25  # 128-bit balls: the enclosure is far tighter than the FD's error
    assert "ball arithmetic" in L.source


def test_an_lti_controller_is_taken_exactly_integrator_included():
    h = 1.0 / STUDY.simulation.sample_rate_hz
    K = control.ss([[1.0, h], [0.0, 0.5]], [[-h, 0.0], [0.1, 0.0]], [[0.3, -0.2]], [[-2.0, -1.5]], h)
    c = LTIController(K, STUDY.simulation)
    L = exact_linearisation(c)
    assert L.source == "its discrete-time matrices, exactly"
    A, B, C, D = L.floats()
    np.testing.assert_array_equal(A, K.A)  # the z = 1 pole stays exactly 1
    np.testing.assert_array_equal(B, K.B)
    np.testing.assert_array_equal(C, K.C)
    np.testing.assert_array_equal(D, K.D)
    assert all(float(M[i, j].rad()) == 0 for M in (L.A, L.B, L.C, L.D) for i in range(M.nrows())
               for j in range(M.ncols()))


def test_a_policy_without_a_one_sample_map_is_refused():
    class Opaque:
        n_states = 0
        sample_period = 1e-3
        derivative_tau = 0.01

        def initial_state(self, nb):
            return np.zeros((nb, 0))

        def __call__(self, t, th, td, ref, z):
            return -th - td, z

    with pytest.raises(NoExactLinearisation, match="no exact one-sample map"):
        exact_linearisation(Opaque())


@pytest.mark.parametrize("reading", ["paper", "corrected"])
def test_fuzzy_slopes_against_casadis_automatic_derivative(reading):
    ctrl = registry.build(STUDY, f"{reading}/hybrid")
    est, wts = ctrl.estimator, ctrl.weights
    tay = fuzzy_taylor(est, wts)
    x = ca.SX.sym("x")
    f = est.casadi_function()
    d_hat = f(x)
    ks, ki = wts.casadi_function()(x, d_hat)
    fn = ca.Function("j", [x], [d_hat, ca.jacobian(d_hat, x), ks, ca.jacobian(ks, x), ki, ca.jacobian(ki, x)])
    want = [float(v) for v in fn(0.0)]
    got = [tay["d_hat"][0], tay["d_hat"][1], tay["k_s"][0], tay["k_s"][1], tay["k_i"][0], tay["k_i"][1]]
    for g, w in zip(got, want, strict=True):
        assert float(g.mid()) == pytest.approx(w, rel=1e-12, abs=1e-14)
        assert float(g.rad()) < 1e-25


# --------------------------------------------------------------------------- the FE modes
@pytest.mark.parametrize("ne", [8, 24])
def test_fe_mode_enclosures_contain_the_float_eigen_solve(ne):
    p = STUDY.plant
    m = fe_modes(p, ne)
    assert m.n == 1 + 2 * ne
    w, V = pinned_modes(p, ne, 2 * ne)
    for i in range(1, m.n):
        # the float solver is good to ~1e-8 relative at the low end (K spans ~1e10): within that
        assert float(m.omega(i).mid()) == pytest.approx(w[i], rel=1e-8)
        assert float(m.theta2[i].mid()) == pytest.approx(V[0, i] ** 2, rel=1e-6, abs=1e-16)
        assert float(m.omega2[i].rad()) < 1e-6 * float(m.omega2[i].mid())
    assert all(m.omega2[i] < m.omega2[i + 1] for i in range(1, m.n - 1))  # ordered, proved
    M, _ = _hub_beam(fe_matrices(p, ne))
    assert float(m.total) == pytest.approx(float(np.linalg.inv(M)[0, 0]), rel=1e-12)  # the sum rule
    s = sum((m.theta2[i] for i in range(m.n)), balls.ball(0))
    assert s.contains(m.total) or abs(float(s.mid()) - float(m.total)) < 1e-9  # theta_i^2 sum to it


def test_fe_tail_sums_are_rigorous_and_tight():
    p = STUDY.plant
    m = fe_modes(p, 24)
    w, V = pinned_modes(p, 24, 48)
    for K in (4, 10, 20):
        tail = float(np.sum(V[0, K + 1:] ** 2))
        t = m.tail_sum(K)
        assert float(t.mid()) == pytest.approx(tail, rel=1e-6)
        mob = float(np.sum(V[0, K + 1:] ** 2 / (2 * p.zeta * w[K + 1:])))
        assert float(m.tail_mobility(K).mid()) == pytest.approx(mob, rel=1e-6)
    # the damping is applied per call, the enclosure is shared
    from dataclasses import replace

    m0 = fe_modes(replace(p, zeta=0.0), 24)
    assert m0.omega2 is m.omega2 and float(m0.zeta(3).mid()) == 0.0
