"""The rate observer (design/observer.py) against independent references.

* its discretisation against scipy's zero-order-hold ``cont2discrete``;
* on the rigid link it models exactly, its estimate converges to the true state at the
  rate its poles set;
* the sampled loop the simulator runs tends to the continuous-time linearisation the
  optimiser and the certificates use as the sample rate grows.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import scipy.signal

from design import tune
from design.controllers import closed_loop_linear
from design.observer import ObserverParams, _observer_matrices, observe
from design.params import Study
from design.plant import build_model
from design.readings import reading_plant
from verify.certify.sampled import sampled_closed_loop

STUDY = Study()
VALUES = dict(STUDY.design.start_map)


@pytest.mark.parametrize("bandwidth, damping", [(10.0, 1 / math.sqrt(2)), (80.0, 0.4), (0.5, 2.0)])
def test_discretisation_is_scipy_zoh(bandwidth, damping):
    ctrl = tune.build_tuned(STUDY, "smc", {**VALUES, "observer_bandwidth": bandwidth})
    obs = observe(ctrl.inner, ObserverParams(bandwidth, damping))
    A, B = _observer_matrices(obs.observer)
    Ad, Bd, *_ = scipy.signal.cont2discrete((A, B, np.eye(2), np.zeros((2, 2))),
                                            ctrl.sample_period, method="zoh")
    np.testing.assert_allclose(obs._phi, Ad, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(obs._gam, Bd, rtol=1e-12, atol=1e-14)
    l1, l2 = obs.observer.gains
    # error poles s^2 + l1 s + l2 at omega_o with the given damping
    poles = np.linalg.eigvals(A)
    assert np.prod(poles).real == pytest.approx(bandwidth**2, rel=1e-12)
    assert -np.sum(poles).real == pytest.approx(2 * damping * bandwidth, rel=1e-12)


def test_bad_observer_parameters_are_named():
    with pytest.raises(ValueError, match="observer bandwidth"):
        ObserverParams(0.0)
    with pytest.raises(ValueError, match="observer damping"):
        ObserverParams(5.0, -1.0)


def _estimate_error(rate_hz: float, seconds: float = 2.0) -> tuple[float, float]:
    """(start error, max error over the last half of ``seconds``) of the observer on the
    rigid link it models.

    Plant: J theta'' = tau with the observer's own J and a ZOH torque; the observer reads
    theta at each sample and holds it over the period (its discretisation).
    """
    w0 = 20.0
    st = STUDY.replace(simulation=replace(STUDY.simulation, sample_rate_hz=rate_hz))
    ctrl = tune.build_tuned(st, "smc", {**VALUES, "observer_bandwidth": w0})
    h, J = ctrl.sample_period, ctrl.J_hat
    Pd, Gd, *_ = scipy.signal.cont2discrete((np.array([[0.0, 1.0], [0.0, 0.0]]),
                                             np.array([[0.0], [1.0 / J]]), np.eye(2),
                                             np.zeros((2, 1))), h, method="zoh")
    x, z = np.array([0.3, -0.5]), np.zeros(2)
    err0, late = float(np.linalg.norm(x - z)), 0.0
    n = int(round(seconds / h))
    for k in range(n):
        tau = math.sin(3.0 * k * h)  # a known, smooth torque
        z = ctrl._phi @ z + ctrl._gam @ np.array([x[0], tau / J])
        x = Pd @ x + Gd[:, 0] * tau
        if k >= n // 2:
            late = max(late, float(np.linalg.norm(x - z)))
    return err0, late


def test_estimate_converges_to_a_floor_of_order_one_sample():
    # the error decays at the observer's rate (exp(-zeta w0 t), 7e-7 after 1 s) down to the
    # floor the held measurement leaves: theta moves by ~h theta_dot within a sample, so the
    # floor is O(h) and a 4x faster rate cuts it ~4x
    e0, e1 = _estimate_error(1000.0)
    _, e4 = _estimate_error(4000.0)
    assert e1 < 2e-3 * e0
    assert 3.0 < e1 / e4 < 5.0


@pytest.mark.parametrize("kind", ["smc", "hybrid"])
def test_sampled_loop_tends_to_the_continuous_linearisation(kind):
    # spectral abscissa of the sampled loop, log|eig| / h, against the continuous-time
    # linearisation: the difference is O(h) (one sample of delay, ZOH) and shrinks with h
    model = build_model(reading_plant(STUDY, "corrected"), STUDY.disturbance,
                        replace(STUDY.discretisation, n_modes=1))
    vals = VALUES if kind == "hybrid" else {k: v for k, v in VALUES.items() if k != "hinf_scale"}
    gaps = []
    for rate in (1000.0, 4000.0, 16000.0):
        st = STUDY.replace(simulation=replace(STUDY.simulation, sample_rate_hz=rate))
        ctrl = tune.build_tuned(st, kind, vals)
        ct = np.linalg.eigvals(closed_loop_linear(model, ctrl, -1.0).A)
        T = sampled_closed_loop(model, ctrl, -1.0, st.simulation)
        ev = np.linalg.eigvals(T)
        ev = ev[np.abs(ev) > 1e-12]
        sampled = float(np.max(np.log(np.abs(ev)))) * rate
        gaps.append(abs(sampled - float(np.max(ct.real))))
    assert gaps[1] < 0.5 * gaps[0] and gaps[2] < 0.5 * gaps[1]
    assert gaps[2] < 1e-2
