"""Controllers (issue 4) against independent references.

References used: hand-derived closed-loop characteristic polynomials of the
rigid link; python-control's own interconnection of the plant, the filter
and the controller as separate blocks; a dense frequency sweep of the
closed loop for the H-infinity bound; the Hurwitz condition kd > b + c;
the sliding condition of eq. 13 evaluated on the plant equations.
"""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from design.controllers import (
    CL_OUTPUTS,
    KINDS,
    FusedFuzzy,
    closed_loop_affine,
    closed_loop_linear,
    make_controller,
)
from design.fuzzy import (
    FuzzyEstimator,
    NeuroFuzzyWeights,
    intuitive_estimator,
    optimal_estimator,
    paper_weights,
)
from design.params import DiscretisationParams, Study
from design.plant import build_model
from design.readings import READINGS, Reading, choices, get_reading
from design.simulate import Policy, RefSample

STUDY = Study()
#: Exact derivative: the closed loop is then the textbook second-order one.
STUDY_EXACT = STUDY.replace(simulation=dataclasses.replace(STUDY.simulation, derivative_tau=0.0))
RIGID = build_model(STUDY.plant, STUDY.disturbance, DiscretisationParams(n_modes=0))
FLEX2 = build_model(STUDY.plant, STUDY.disturbance, DiscretisationParams(n_elements=12, n_modes=2))
J = STUDY.plant.I_h + STUDY.plant.rho * STUDY.plant.L**3 / 3 + STUDY.plant.m * STUDY.plant.L**2
B, C = STUDY.disturbance.b, STUDY.disturbance.c
ZERO_REF = RefSample(0.0, 0.0, 0.0)


def _sorted(p):
    p = np.asarray(p, dtype=complex)
    return p[np.lexsort((p.imag, p.real))]


# --------------------------------------------------------------------------- gains
@pytest.mark.parametrize("which, dkp, dkd", [
    ("e", 1.0, 0.0), ("-theta", 1.0, 0.0), ("S", 20.0, 1.0), ("e_dot", 0.0, 1.0)])
def test_paper_hybrid_gains_hand_formula(which, dkp, dkd):
    # In the linear zone of sat: tau_s = (1 - k/phi) S with S = -theta_dot - lam theta;
    # tau_inf = K (signal); weights frozen at theta_dot = 0 (eq. 20-22).
    c = make_controller(STUDY, "paper", "hybrid", K_multiplies=which)
    p = STUDY.controller
    est = intuitive_estimator(STUDY.fuzzy)
    ks0, ki0 = paper_weights(STUDY.weighting, STUDY.fuzzy)(0.0, est(0.0))
    g = ks0 * (1 - p.k / p.boundary_layer)
    assert c.kd == pytest.approx(g + ki0 * p.K_hinf * dkd, rel=1e-12)
    assert c.kp == pytest.approx(g * p.lam + ki0 * p.K_hinf * dkp, rel=1e-12)


def test_paper_hybrid_kd_exceeds_b_plus_c():
    # Hurwitz for J s^2 + (kd - (c - b alpha)) s + kp at alpha = -1 needs kd > b + c = 0.22.
    c = make_controller(STUDY, "paper", "hybrid")
    assert c.kd > B + C and c.kp > 0


@pytest.mark.parametrize("reading", list(READINGS))
@pytest.mark.parametrize("kind", KINDS)
def test_linearisation_matches_finite_difference_of_policy(reading, kind):
    # Second method: differentiate the policy itself at the origin.
    ctrl = make_controller(STUDY, reading, kind)
    lin = ctrl.linear
    nb = 1
    z0 = ctrl.initial_state(nb)
    h = 1e-7

    def tau(th, td, z):
        return ctrl(0.0, np.array([th]), np.array([td]), ZERO_REF, z)

    d_th = (tau(h, 0.0, z0)[0] - tau(-h, 0.0, z0)[0]) / (2 * h)
    d_td = (tau(0.0, h, z0)[0] - tau(0.0, -h, z0)[0]) / (2 * h)
    np.testing.assert_allclose([d_th[0], d_td[0]], lin.Dk.ravel(), rtol=1e-6, atol=1e-6)
    assert tau(0.0, 0.0, z0)[0][0] == pytest.approx(lin.tau0, abs=1e-12)
    if ctrl.n_states:
        # dtau/dz = Ck; the state update is the ZOH discretisation of (Ak, Bk)
        z1 = z0 + h
        assert (tau(0.0, 0.0, z1)[0][0] - tau(0.0, 0.0, z0)[0][0]) / h == pytest.approx(
            lin.Ck[0, 0], rel=1e-6)
        Ts = ctrl.sample_period
        M = scipy.linalg.expm(np.block([[lin.Ak, lin.Bk], [np.zeros((2, 3))]]) * Ts)
        Ad, Bd = M[:1, :1], M[:1, 1:]
        zn = lambda th, td, z: tau(th, td, z)[1][0, 0]  # noqa: E731
        assert zn(0.0, 0.0, z1) / z1[0, 0] == pytest.approx(Ad[0, 0], rel=1e-9)
        assert (zn(h, 0.0, z0) - zn(-h, 0.0, z0)) / (2 * h) == pytest.approx(Bd[0, 0], rel=1e-6)
        assert (zn(0.0, h, z0) - zn(0.0, -h, z0)) / (2 * h) == pytest.approx(Bd[0, 1], rel=1e-6)


# --------------------------------------------------------------------------- closed loop
@pytest.mark.parametrize("alpha", [-1.0, 0.0, 0.1, 0.5, 1.0])
def test_rigid_closed_loop_poles_match_characteristic_polynomial(alpha):
    # J theta_ddot = tau + (c - b alpha) theta_dot, tau = -(kp theta + kd theta_dot):
    # J s^2 + (kd - (c - b alpha)) s + kp = 0.
    c = make_controller(STUDY_EXACT, "paper", "hybrid")
    a = C - B * alpha
    expected = np.roots([J, c.kd - a, c.kp])
    got = closed_loop_linear(RIGID, c, alpha).poles()
    np.testing.assert_allclose(_sorted(got), _sorted(expected), rtol=1e-9, atol=1e-12)
    # with the filter theta_dot_m = s theta / (tau_f s + 1):
    # (J s^2 - a s)(tau_f s + 1) + kd s + kp (tau_f s + 1) = 0
    cf = make_controller(STUDY, "paper", "hybrid")
    tf_ = STUDY.simulation.derivative_tau
    poly = np.polyadd(np.polymul([J, -a, 0.0], [tf_, 1.0]), [0.0, cf.kd, 0.0])
    poly = np.polyadd(poly, np.polymul([cf.kp], [tf_, 1.0]))
    np.testing.assert_allclose(_sorted(closed_loop_linear(RIGID, cf, alpha).poles()),
                               _sorted(np.roots(poly)), rtol=1e-8, atol=1e-10)


def _interconnected(model, ctrl, alpha):
    """Plant, filter and controller as separate python-control blocks, joined by name."""
    P = model.linearise(alpha, disturbance_input=True)  # inputs tau, w
    lin = ctrl.linear
    if ctrl.derivative_tau > 0:
        F = control.ss([[-1 / ctrl.derivative_tau]], [[1 / ctrl.derivative_tau]], [[1.0]], [[0.0]],
                       inputs=["theta_dot"], outputs=["theta_dot_m"], name="filter")
    else:
        F = control.ss([], [], [], [[1.0]], inputs=["theta_dot"], outputs=["theta_dot_m"],
                       name="filter")
    if lin.n_states:
        K = control.ss(lin.Ak, lin.Bk, lin.Ck, lin.Dk, inputs=["theta", "theta_dot_m"],
                       outputs=["tau"], name="ctrl")
    else:
        K = control.ss([], [], [], lin.Dk, inputs=["theta", "theta_dot_m"], outputs=["tau"],
                       name="ctrl")
    return control.interconnect([P, F, K], inplist=["w"], outlist=["theta", "tau"],
                                inputs=["w"], outputs=["theta", "tau"])


@pytest.mark.filterwarnings("ignore:Unused output")
@pytest.mark.parametrize("reading, kind", [("paper", "hybrid"), ("paper", "smc"),
                                           ("corrected", "hybrid"), ("corrected", "hinf")])
@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_closed_loop_matches_block_interconnection(reading, kind, alpha):
    ctrl = make_controller(STUDY, reading, kind)
    ours = closed_loop_linear(FLEX2, ctrl, alpha)
    ref = _interconnected(FLEX2, ctrl, alpha)
    np.testing.assert_allclose(_sorted(ours.poles()), _sorted(ref.poles()), rtol=1e-7, atol=1e-9)
    w = np.array([0.05, 0.7, 3.0, 40.0])
    g_ours = ours(1j * w)  # (outputs, inputs, freqs)
    g_ref = ref(1j * w)
    np.testing.assert_allclose(-g_ours[0, 0], g_ref[0, 0], rtol=1e-7)   # e = -theta
    np.testing.assert_allclose(g_ours[1, 0], g_ref[1, 0], rtol=1e-7)    # tau


def test_closed_loop_outputs_and_affinity():
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    cl = closed_loop_linear(FLEX2, ctrl, 0.37)
    assert tuple(cl.output_labels) == CL_OUTPUTS and tuple(cl.input_labels) == ("w",)
    A0, A1 = closed_loop_affine(FLEX2, ctrl)
    np.testing.assert_allclose(cl.A, A0 + 0.37 * A1, atol=1e-12)
    assert np.count_nonzero(A1) > 0


@pytest.mark.parametrize("delta, stable", [(1e-6, True), (-1e-6, False)])
def test_stability_boundary_kd_equals_b_plus_c_is_tight(delta, stable):
    # tau = K S = -(K lam theta + K theta_dot): kd = K; at alpha = -1 the rigid loop is
    # J s^2 + (K - (b + c)) s + K lam: Hurwitz iff K > b + c = 0.22 (the paper's number).
    ctrl = make_controller(STUDY_EXACT, "paper", "hinf", K_multiplies="S", K_hinf=B + C + delta)
    assert ctrl.kd == pytest.approx(B + C + delta, abs=1e-15)
    re = np.max(closed_loop_linear(RIGID, ctrl, -1.0).poles().real)
    assert (re < 0) == stable
    assert abs(re) == pytest.approx(abs(delta) / (2 * J), rel=1e-6)


def test_paper_hinf_alone_unstable_for_antidamped_alpha():
    # tau = 0.22 e has no damping: J s^2 - (c - b alpha) s + 0.22, unstable iff alpha < c / b.
    ctrl = make_controller(STUDY_EXACT, "paper", "hinf")
    for alpha, unstable in ((0.05, True), (0.15, False), (-1.0, True), (1.0, False)):
        assert (np.max(closed_loop_linear(RIGID, ctrl, alpha).poles().real) > 0) == unstable


# --------------------------------------------------------------------------- H-infinity design
def _design_gamma_by_sweep(ctrl, alpha, w):
    """||T_zw|| of the design's performance output, rebuilt from closed_loop_linear."""
    rd = ctrl.reading
    cl = closed_loop_linear(RIGID, ctrl, alpha)
    G = cl(1j * w)[:, 0, :]  # (outputs, freqs)
    e, tau, theta_dot = G[0], G[1], G[3]
    v = tau + ctrl.gains["d_hat_slope0"] * theta_dot  # tau_inf = v - d_hat'(0) theta_dot
    z = np.vstack([e / rd.error_scale, v / rd.torque_scale, 1j * w * v / rd.torque_rate_scale])
    return float(np.max(np.linalg.norm(z, axis=0))) * rd.disturbance_scale


def test_hinf_gamma_rechecked_by_frequency_sweep():
    ctrl = make_controller(STUDY_EXACT, "corrected", "hinf")
    d = ctrl.hinf
    assert d.certified and d.status == "optimal" and d.max_lmi_eig < 0
    w = np.logspace(-3, 4, 40001)
    for alpha, g_vertex in zip((STUDY.disturbance.alpha_max, STUDY.disturbance.alpha_min),
                               d.vertex_gamma, strict=True):
        assert np.max(closed_loop_linear(RIGID, ctrl, alpha).poles().real) < 0
        g_sweep = _design_gamma_by_sweep(ctrl, alpha, w)
        assert g_sweep == pytest.approx(g_vertex, rel=1e-4)
        assert g_sweep <= d.gamma * (1 + 1e-9)
    # the common Lyapunov matrix makes the bound hold inside the interval too
    for alpha in (-0.5, 0.0, 0.3):
        assert _design_gamma_by_sweep(ctrl, alpha, w) <= d.gamma * (1 + 1e-9)
    # closed-loop poles of the design lie in the disk |s| <= pole_radius
    for p in d.vertex_poles:
        assert np.all(np.abs(p) <= ctrl.reading.pole_radius * (1 + 1e-6))


def test_hinf_torque_rate_penalty_bounds_the_gain():
    # A cheaper torque rate buys a higher gain and a smaller gamma (monotone trade-off).
    a = make_controller(STUDY, "corrected", "hinf")
    b = make_controller(STUDY, "corrected", "hinf", torque_rate_scale=4.0)
    assert b.hinf.certified and b.hinf.kp > a.hinf.kp and b.hinf.gamma < a.hinf.gamma


# --------------------------------------------------------------------------- sliding surface
def test_printed_smc_law_algebra():
    ctrl = make_controller(STUDY, "paper", "smc")
    lam, k, phi = STUDY.controller.lam, STUDY.controller.k, STUDY.controller.boundary_layer
    th = np.array([0.0, 0.01, -0.3, 0.2])
    td = np.array([0.0, 0.1, 0.5, -2.0])
    ref = RefSample(0.1, 0.2, -0.3)
    S = (0.2 - td) + lam * (0.1 - th)
    expected = S - k * np.clip(S / phi, -1, 1)
    np.testing.assert_allclose(ctrl(0.0, th, td, ref, ctrl.initial_state(4))[0], expected, rtol=1e-14)
    assert np.any(np.abs(S) < phi) and np.any(np.abs(S) > phi)


def test_equivalent_smc_law_algebra_and_eq17():
    ctrl = make_controller(STUDY, "corrected", "smc")
    est = optimal_estimator(STUDY.fuzzy, STUDY.disturbance, "minimax").estimator
    lam = STUDY.controller.lam
    # eq. 17 recomputed on a dense grid straight from eq. 4/28
    td = np.linspace(-1, 1, 20001)
    al = np.linspace(-1, 1, 201)
    d = STUDY.disturbance.a + B * np.exp(-al[None, :] * td[:, None]) + C * td[:, None]
    sup_grid = np.max(np.abs(d - est(td)[:, None]))
    assert sup_grid <= ctrl.gains["sup_estimation_error"] + 1e-9
    assert ctrl.gains["sup_estimation_error"] <= sup_grid + 1e-6
    k = ctrl.gains["k"]
    assert k == pytest.approx(1.2 * ctrl.gains["sup_estimation_error"], rel=1e-12)
    phi = ctrl.gains["phi"]
    assert phi == pytest.approx(k / (lam * J), rel=1e-12)
    th = np.array([0.0, 0.001, -0.3])
    tdm = np.array([0.05, 0.0, 0.7])
    ref = RefSample(0.2, -0.1, 0.4)
    e, ed = 0.2 - th, -0.1 - tdm
    S = ed + lam * e
    expected = J * (0.4 + lam * ed) - est(tdm) + k * np.clip(S / phi, -1, 1)
    np.testing.assert_allclose(ctrl(0.0, th, tdm, ref, ctrl.initial_state(3))[0], expected, rtol=1e-13)


@settings(max_examples=200, deadline=None)
@given(theta_dot=st.floats(-1.0, 1.0), alpha=st.floats(-1.0, 1.0),
       S=st.one_of(st.floats(0.05, 50.0), st.floats(-50.0, -0.05)),
       r_dot=st.floats(-1.0, 1.0), r_ddot=st.floats(-1.0, 1.0))
def test_equivalent_smc_satisfies_sliding_condition(theta_dot, alpha, S, r_dot, r_ddot):
    # Rigid plant J theta_ddot = tau + d; outside the layer S dS/dt <= -(k - |d - d_hat|)|S| / J < 0
    # (eq. 13), for |theta_dot| within the estimator's universe. Inputs are built valid: theta
    # is chosen so that the surface takes the drawn value S.
    ctrl = make_controller(STUDY_EXACT, "corrected", "smc")
    lam, k = STUDY.controller.lam, ctrl.gains["k"]
    ed = r_dot - theta_dot
    e = (S - ed) / lam
    th = 0.3 - e
    ref = RefSample(0.3, r_dot, r_ddot)
    tau = ctrl(0.0, np.array([th]), np.array([theta_dot]), ref, ctrl.initial_state(1))[0][0]
    d = STUDY.disturbance.a + B * np.exp(-alpha * theta_dot) + C * theta_dot
    theta_ddot = (tau + d) / J
    S_dot = r_ddot - theta_ddot + lam * ed
    margin = (k - ctrl.gains["sup_estimation_error"]) / J
    assert S * S_dot <= -margin * abs(S) * (1 - 1e-9)


# --------------------------------------------------------------------------- protocol, readings
def test_policy_protocol_and_shapes():
    for reading in READINGS:
        for kind in KINDS:
            c = make_controller(STUDY, reading, kind)
            assert isinstance(c, Policy)
            z = c.initial_state(5)
            assert z.shape == (5, c.n_states)
            tau, z2 = c(0.0, np.zeros(5), np.zeros(5), RefSample(1.0, 0.0, 0.0), z)
            assert tau.shape == (5,) and z2.shape == z.shape
    assert make_controller(STUDY, "corrected", "hybrid").n_states == 1
    assert make_controller(STUDY, "paper", "hybrid").n_states == 0


def test_readings_table_states_what_the_built_controllers_use():
    # the readings table (tables/readings.csv) is documentation that can drift: each number it
    # states is checked against the controller actually built from that reading
    ks = {name: make_controller(STUDY, name, "hybrid") for name in READINGS}
    for name, rd in READINGS.items():
        ch = {c.parameter: c.value for c in choices(rd, STUDY.controller)}
        ctrl = ks[name]
        used = {"paper": {"k", "boundary_layer", "K_hinf", "K_multiplies"},
                "corrected": {"switching_margin", "boundary_layer", "pole_radius", "error_scale",
                              "torque_rate_scale", "hinf_feedforward"}}[name]
        assert used <= set(ch)
        assert float(ch["lam"]) == pytest.approx(ctrl.gains["lam"], rel=1e-6)
        assert ch["normalise_weights"] == str(ctrl.weights.normalise)
        assert ch["estimator"] == rd.estimator
        if name == "paper":
            assert float(ch["k"]) == pytest.approx(ctrl.gains["k"], rel=1e-6)
            assert float(ch["boundary_layer"]) == pytest.approx(ctrl.gains["phi"], rel=1e-6)
            assert float(ch["K_hinf"]) == pytest.approx(ctrl.gains["K"], rel=1e-6)
            # K multiplies e = r - theta: the H-inf branch's linear gain on theta is -K
            hinf = make_controller(STUDY, name, "hinf")
            assert ch["K_multiplies"] == "e"
            np.testing.assert_allclose(hinf.linear.Dk, [[-ctrl.gains["K"], 0.0]])
            np.testing.assert_array_equal(ctrl.estimator.consequents,
                                          intuitive_estimator(STUDY.fuzzy).consequents)
        else:
            # k = (1 + margin) sup|d - d_hat| (eq. 17), phi = k / (lam J_hat) (balance)
            margin = ctrl.gains["k"] / ctrl.gains["sup_estimation_error"] - 1.0
            assert float(ch["switching_margin"]) == pytest.approx(margin, rel=1e-5)
            assert ctrl.gains["phi"] == pytest.approx(ctrl.gains["k"] / (ctrl.gains["lam"] * J), rel=1e-12)
            assert ch["hinf_feedforward"] == str(ctrl.reading.hinf_feedforward)
            for key in ("error_scale", "torque_rate_scale", "pole_radius"):  # "0.02 rad" etc.
                assert float(ch[key].split()[0]) == pytest.approx(getattr(ctrl.hinf.spec, key), rel=1e-6)
            np.testing.assert_array_equal(
                ctrl.estimator.consequents,
                optimal_estimator(STUDY.fuzzy, STUDY.disturbance, "minimax").estimator.consequents)


@pytest.mark.parametrize("args, kwargs, match", [
    (("paperr", "smc"), {}, "unknown reading 'paperr'"),
    (("paper", "pid"), {}, "unknown controller kind 'pid'"),
    (("paper", "hybrid"), {"Kinf": 2.0}, "unknown override.*'Kinf'"),
    (("corrected", "hybrid"), {"K_hinf": 2.0}, "'K_hinf' not used by reading 'corrected'"),
    (("corrected", "smc"), {"k": 1.0}, "'k' not used by reading 'corrected'"),
    (("paper", "hybrid"), {"lam": -1.0}, "controller.lam"),
    (("paper", "hybrid"), {"K_multiplies": "x"}, "controller.K_multiplies"),
    (("corrected", "hinf"), {"pole_radius": 0.0}, "reading.pole_radius"),
    (("corrected", "hinf"), {"normalise_weights": 1}, "reading.normalise_weights"),
])
def test_bad_inputs(args, kwargs, match):
    with pytest.raises(ValueError, match=match):
        make_controller(STUDY, *args, **kwargs)


def test_bad_inputs_readings_and_alpha():
    with pytest.raises(ValueError, match="unknown reading 'x'"):
        get_reading("x")
    with pytest.raises(ValueError, match="unknown reading field"):
        get_reading("paper", colour=1)
    with pytest.raises(ValueError, match="reading.smc_law"):
        Reading("r", "magic", "config", "config", "static", False, "intuitive", False)
    with pytest.raises(ValueError, match="need smc_law='equivalent'"):
        get_reading("paper", switching_gain="eq17")
    ctrl = make_controller(STUDY, "paper", "hybrid")
    with pytest.raises(ValueError, match="alpha"):
        closed_loop_linear(RIGID, ctrl, 2.0)


# --------------------------------------------------------------------------- fused fuzzy path
@pytest.mark.parametrize("reading", list(READINGS))
def test_fused_fuzzy_matches_separate_estimator_and_weights(reading):
    ctrl = make_controller(STUDY, reading, "hybrid")
    fused = FusedFuzzy.build(ctrl.estimator, ctrl.weights)
    assert fused is not None and fused.shift_free
    x = np.concatenate([np.linspace(-3, 3, 2001), ctrl.estimator.centres, [-1e300, 1e300]])
    dh, ks, ki = fused(x)
    ks_ref, ki_ref = ctrl.weights(x, ctrl.estimator(x))
    np.testing.assert_allclose(dh, ctrl.estimator(x), rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ks, ks_ref, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(ki, ki_ref, rtol=1e-12, atol=1e-14)


def test_fused_fuzzy_falls_back_to_max_shift_for_narrow_sets():
    # sigma = 0.002 rad/s on centres 1/3 apart: midway memberships are exp(-3472), below 1e-200
    c = np.linspace(-1, 1, 7)
    est = FuzzyEstimator(c, np.full(7, 0.002), np.array([0.7, 0.7, 0.5, 0.5, 0.5, 0.3, 0.3]), -1, 1)
    wts = NeuroFuzzyWeights(c, np.full(7, 0.002), np.array([20.0, 20, 20, 0, 20, 20, 20]),
                            np.array([0.0, 0, 0, 20, 0, 0, 0]), -1, 1, normalise=True)
    fused = FusedFuzzy.build(est, wts)
    assert fused is not None and not fused.shift_free
    x = np.linspace(-1.2, 1.2, 1001)
    dh, ks, ki = fused(x)
    assert np.all(np.isfinite(dh)) and np.all(np.isfinite(ks))
    np.testing.assert_allclose(dh, est(x), rtol=1e-12)
    np.testing.assert_allclose(ks, wts(x, est(x))[0], rtol=1e-12, atol=1e-15)
    # different sets: no fusion
    other = NeuroFuzzyWeights(c, np.full(7, 0.1), wts.omega_s, wts.omega_i, -1, 1)
    assert FusedFuzzy.build(est, other) is None
