"""The design that learns alpha: the estimator converges where the reference excites alpha, holds
its prior where it does not, and never leaves the interval."""

from __future__ import annotations

import control
import numpy as np
import pytest

from design.adaptive import AdaptiveController, EKFParams, ekf_history
from design.lti import LTIController
from design.params import SimulationParams, Study
from design.plant import build_model
from design.simulate import simulate


@pytest.fixture(scope="module")
def adaptive():
    st = Study()
    sim = SimulationParams(horizon_s=20.0)
    model = build_model(st.plant, st.disturbance, st.discretisation)
    kp, ki, kd, T, z = 1.8, 0.035, 2.1, 0.0175, 3.0
    A = np.array([[0, 0, 0], [0, 0, 1 / T], [ki / T, -1 / T, -2 * z / T]])
    B = np.array([[1, 0], [0, 0], [kp / T, kd / T]])
    fb = LTIController(control.ss(A, B, [[0, -1, 0]], np.zeros((1, 2))), sim, name="pid")
    ekf = EKFParams(st.plant.J_rigid, 1e-3, sim.noise_power, sim.power_of("torque"))
    return st, sim, model, AdaptiveController(fb, st.plant.J_rigid, st.disturbance, ekf, name="adaptive/pid")


@pytest.mark.parametrize("alpha", [-1.0, -0.4, 0.6])
def test_alpha_hat_converges_on_a_noise_free_sine(adaptive, alpha):
    st, sim, model, ctrl = adaptive
    r = simulate(model, ctrl, [alpha, alpha], "sine", sim)
    h = ekf_history(ctrl, r.theta_m, r.tau)
    assert not r.diverged.any()
    # without noise the estimate settles within 0.15 s/rad of alpha and stays in the interval: the
    # rigid model has no flexible modes, whose damping the hub feels as a little extra rate
    # torque -- which the estimate takes for alpha's (measured bias up to 0.11 at alpha = -0.4)
    assert abs(h["alpha_hat"][0, -1] - alpha) < 0.15
    assert np.all((h["alpha_hat"] >= -1.0) & (h["alpha_hat"] <= 1.0))
    assert h["reset"].sum() == 0


def test_a_reference_at_rest_does_not_excite_alpha(adaptive):
    st, sim, model, ctrl = adaptive
    r = simulate(model, ctrl, [-1.0, -1.0], "zero", sim)
    h = ekf_history(ctrl, r.theta_m, r.tau)
    # the hub never moves: d's sensitivity to alpha, -b theta_dot exp(-alpha theta_dot), is 0, so
    # the estimate holds its prior (the midpoint) and its uncertainty stays (nothing was learnt)
    assert np.max(np.abs(h["alpha_hat"][0])) < 1e-6
    assert h["sigma"][0, -1] > 0.99 * h["sigma"][0, 0]


def test_the_square_pulse_excites_alpha_only_at_its_edges(adaptive):
    st, sim, model, ctrl = adaptive
    r = simulate(model, ctrl, [-1.0, -1.0], "square", sim)
    h = ekf_history(ctrl, r.theta_m, r.tau)
    fs = sim.sample_rate_hz
    ah = h["alpha_hat"][0]
    # between the edges the hub rests and the estimate holds ...
    assert abs(ah[int(9.9 * fs)] - ah[int(6.0 * fs)]) < 0.02
    # ... the edges (the hub swings at up to 2 rad/s) move it towards alpha
    assert abs(ah[-1] - (-1.0)) < abs(ah[0] - (-1.0))


def test_history_reproduces_the_policy_feedforward(adaptive):
    st, sim, model, ctrl = adaptive
    r = simulate(model, ctrl, [0.3, 0.3], "sine", SimulationParams(horizon_s=2.0))
    h = ekf_history(ctrl, r.theta_m, r.tau)
    # the recorded torque = feedback + J r'' - d(r'; alpha_hat): with the history's alpha_hat,
    # J r'' - d(r'; alpha_hat) must be what the policy added (to rounding)
    from design.simulate import reference

    ref = reference("sine", r.t)
    ff = ctrl.J_ff * ref.r_ddot - st.disturbance.torque(ref.r_dot, h["alpha_hat"][0])
    fb_only = r.tau[0] - ff
    # the feedback alone is LTI in the error: re-run it on the recorded error
    z = np.zeros((1, ctrl.feedback.n_states))
    out = []
    for k in range(r.t.size):
        rk = reference("sine", r.t[k])
        tau_k, z = ctrl.feedback(0.0, r.theta_m[:1, k], r.theta_dot_m[:1, k], rk, z)
        out.append(tau_k[0])
    assert np.max(np.abs(np.array(out) - fb_only)) < 1e-9


def test_with_the_model_inverse_the_estimator_sees_the_rigid_feedforwards_torque(adaptive):
    """With the model-inverse feedforward the estimator's input is the torque the rigid
    feedforward would have commanded (module docstring of design.adaptive): the replay, given the
    reference, must reproduce the run's own alpha_hat -- read back from the recorded torque, which
    is feedback + inverse(r'') - d(r'; alpha_hat) -- and without the reference it is refused."""
    from design.inverse import inverse_feedforward
    from design.simulate import reference

    st, sim, model, base = adaptive
    inv = inverse_feedforward(model, 1e-3)
    ctrl = AdaptiveController(base.feedback, inv.D, st.disturbance, base.ekf, name="adaptive/pid", inverse=inv)
    r = simulate(model, ctrl, [-0.7, -0.7], "sine", SimulationParams(horizon_s=4.0))
    with pytest.raises(ValueError, match="needs the runs' reference"):
        ekf_history(ctrl, r.theta_m, r.tau)
    h = ekf_history(ctrl, r.theta_m, r.tau, reference="sine", fs=1000.0)
    ref = reference("sine", r.t)
    z = np.zeros((1, ctrl.feedback.n_states))
    fb = []
    for k in range(r.t.size):
        tau_k, z = ctrl.feedback(0.0, r.theta_m[:1, k], r.theta_dot_m[:1, k], reference("sine", r.t[k]), z)
        fb.append(tau_k[0])
    minus_d = r.tau[0] - np.array(fb) - inv.run(np.asarray(ref.r_ddot))
    assert np.max(np.abs(minus_d + st.disturbance.torque(ref.r_dot, h["alpha_hat"][0]))) < 1e-9
    # and the estimate moved towards alpha (the rigid model reads the hub consistently)
    assert abs(h["alpha_hat"][0, -1] + 0.7) < abs(h["alpha_hat"][0, 0] + 0.7)
