"""The disturbance d(theta_dot; alpha) and its linearisation: one definition, every consumer (issue 13).

Reference: eq. 4 / 28 written out here with ``math.exp``; the slope by a central
difference of that formula. Every consumer (plant, simulator forcing, fuzzy design grid,
tuning residual) is checked against it on random inputs.
"""

from __future__ import annotations

import dataclasses
import math

import casadi as ca
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from design.params import DiscretisationParams, DisturbanceParams, SimulationParams, Study
from design.plant import build_model

D = DisturbanceParams()
floats = st.floats(-3.0, 3.0)
alphas = st.floats(-1.0, 1.0)


def _eq4(td: float, alpha: float, p: DisturbanceParams = D) -> float:
    return p.a + p.b * math.exp(-alpha * td) + p.c * td  # paper eq. 4, 28


@settings(max_examples=100, deadline=None)
@given(floats, alphas)
def test_torque_is_eq4(td, alpha):
    assert float(D.torque(td, alpha)) == pytest.approx(_eq4(td, alpha), rel=1e-14, abs=1e-15)
    # the casadi namespace gives the same function (what symbolic consumers use)
    x, a = ca.SX.sym("x"), ca.SX.sym("a")
    f = ca.Function("d", [x, a], [D.torque(x, a, ca)])
    assert float(f(td, alpha)) == pytest.approx(_eq4(td, alpha), rel=1e-14, abs=1e-15)


@pytest.mark.parametrize("alpha", [-1.0, -0.3, 0.0, 0.1, 1.0])
def test_slope_and_offset_are_the_linearisation_at_rest(alpha):
    h = 1e-6
    fd = (_eq4(h, alpha) - _eq4(-h, alpha)) / (2 * h)
    assert D.slope(alpha) == pytest.approx(fd, rel=1e-8)
    s0, s1 = D.slope_affine()
    assert s0 + alpha * s1 == pytest.approx(D.slope(alpha), rel=1e-15)
    assert D.offset == pytest.approx(_eq4(0.0, alpha), rel=1e-15)
    assert D.slope(-1.0) == pytest.approx(D.b + D.c)  # the most anti-damping end: 0.22


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**31), st.integers(1, 50))
def test_simulator_forcing_is_d_minus_its_linear_part(seed, nb):
    # the simulator integrates x' = (F + c G e_td') x + G forcing, forcing written in place
    from design.simulate import _held_forcing

    rng = np.random.default_rng(seed)
    al, y, tau = rng.uniform(-1, 1, nb), rng.uniform(-3, 3, nb), rng.normal(size=nb)
    forcing, hold = _held_forcing(D, al)
    hold(tau)
    out = np.empty(nb)
    forcing(y, out)
    want = np.array([_eq4(yi, ai) - D.c * yi + ti for yi, ai, ti in zip(y, al, tau, strict=True)])
    np.testing.assert_allclose(out, want, rtol=1e-13, atol=1e-14)
    np.testing.assert_array_equal(out, D.held_forcing(tau, y, al))  # the same operations


def test_simulator_forcing_without_the_exponential_term():
    from design.simulate import _held_forcing

    p = dataclasses.replace(D, b=0.0)
    forcing, hold = _held_forcing(p, np.array([0.5, -1.0]))
    hold(np.array([1.0, 2.0]))
    out = np.empty(2)
    forcing(np.array([3.0, -3.0]), out)
    np.testing.assert_array_equal(out, [1.0 + p.a, 2.0 + p.a])


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 2**31))
def test_plant_rhs_uses_eq4(seed):
    rng = np.random.default_rng(seed)
    m = build_model(discretisation=DiscretisationParams(n_elements=8, n_modes=2))
    x, tau, alpha = rng.normal(size=m.n_states), float(rng.normal()), float(rng.uniform(-1, 1))
    want = m.F @ x + m.G * (tau + _eq4(x[m.theta_dot_index], alpha))
    np.testing.assert_allclose(m.rhs(x, tau, alpha), want, rtol=1e-12, atol=1e-12)
    # and its linearisation at rest: A(alpha) = F + G slope(alpha) e_td'
    A = m.F.copy()
    A[:, m.theta_dot_index] += m.G * (D.c - D.b * alpha)
    np.testing.assert_allclose(m.A(alpha), A, rtol=1e-15, atol=0)


def test_fuzzy_grid_and_tuning_residual_use_eq4():
    from design.fuzzy import disturbance_grid
    from design.tune import disturbance_residual

    td, al = np.linspace(-1, 1, 7), np.linspace(-1, 1, 5)
    want = np.array([[_eq4(t, a) for a in al] for t in td])
    np.testing.assert_allclose(disturbance_grid(D, td, al), want, rtol=1e-14)

    class NoEstimate:  # the residual with no estimator is d itself
        estimator = None

    np.testing.assert_allclose(disturbance_residual(Study(), NoEstimate(), 0.3, td),
                               [_eq4(t, 0.3) for t in td], rtol=1e-14)


# --------------------------------------------------------------------------- one owner of h and tau_f
def test_simulator_refuses_a_controller_built_for_another_rate():
    from design.controllers import make_controller
    from design.simulate import simulate

    study = Study()
    ctrl = make_controller(study, "corrected", "hinf")  # its state is discretised at 1 kHz
    model = build_model(study.plant, study.disturbance, DiscretisationParams(n_modes=0))
    slow = dataclasses.replace(study.simulation, sample_rate_hz=500.0, horizon_s=0.1)
    with pytest.raises(ValueError, match=r"sample period of 0\.001 s, but simulation\.sample_rate_hz = 500 Hz"):
        simulate(model, ctrl, [0.0], "sine", slow)
    other_tau = dataclasses.replace(study.simulation, derivative_tau=0.02, horizon_s=0.1)
    with pytest.raises(ValueError, match=r"derivative filter tau_f of 0\.01 s, but simulation\.derivative_tau = 0\.02 s"):
        simulate(model, ctrl, [0.0], "sine", other_tau)
    # built from the same section, it runs
    ok = make_controller(study.replace(simulation=slow), "corrected", "hinf")
    assert not simulate(model, ok, [0.0], "sine", slow).diverged.any()


def test_sampled_map_refuses_a_controller_built_for_another_rate():
    from design.controllers import make_controller
    from verify.certify.sampled import sampled_closed_loop

    study = Study()
    ctrl = make_controller(study, "corrected", "hinf")
    model = build_model(study.plant, study.disturbance, DiscretisationParams(n_modes=0))
    with pytest.raises(ValueError, match="sample period"):
        sampled_closed_loop(model, ctrl, 0.0, SimulationParams(sample_rate_hz=2000.0))
