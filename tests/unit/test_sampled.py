"""The sampled-data map of the simulated loop (verify/certify/sampled.py) against independent references.

References: the simulator itself (:func:`design.simulate.simulate`, ETDRK4 with
the real sensor and policy calls), the continuous-time linearisation
(:func:`design.controllers.closed_loop_linear`, a second method that the
sampled loop must approach as the rate grows), a discrete characteristic
polynomial built from python-control's ``c2d`` of the rigid plant and the
filter's z-transform, the controllers' own analytic linearisations
discretised by scipy's ``cont2discrete``, and 200-bit eigenvalues (python-flint).
"""

from __future__ import annotations

from dataclasses import replace

import control
import flint
import numpy as np
import pandas as pd
import pytest
import scipy.linalg
import scipy.signal

from design.controllers import closed_loop_linear, make_controller
from design.params import load_config
from design.plant import build_model
from design.sensor import derivative_filter_coefficients
from design.simulate import simulate
from verify.certify.sampled import (
    PolicyJacobian,
    plant_zoh,
    policy_jacobian,
    sampled_closed_loop,
    sampled_growth,
    sampled_initial_state,
)

STUDY = load_config("configs/paper.toml")
SIM2 = replace(STUDY.simulation, horizon_s=2.0)  # 2000 samples at 1 kHz
K2 = 2000
# The undamped link (zeta = 0, the paper's beam): the sampling effects these tests pin down
# are largest there -- at alpha = -1 the recommended design's sampled loop grows while its
# continuous-time loop decays. (With the damping assumption both decay; see the last tests.)
FLEX = build_model(STUDY.plant.undamped(), STUDY.disturbance, STUDY.discretisation)
RIGID = build_model(STUDY.plant.undamped(), STUDY.disturbance, replace(STUDY.discretisation, n_modes=0))
FLEX_DAMPED = build_model(STUDY.plant, STUDY.disturbance, STUDY.discretisation)


class PD:
    """tau = kp (r - theta_m) + kd (r_dot - theta_dot_m): linear, no state."""

    n_states = 0

    def __init__(self, kp=20.0, kd=6.0):
        self.kp, self.kd = kp, kd

    def initial_state(self, nb):
        return np.zeros((nb, 0))

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        return self.kp * (ref.r - theta_m) + self.kd * (ref.r_dot - theta_dot_m), z


class Recording:
    """Wraps a policy and keeps the controller state it is given at every sample."""

    def __init__(self, policy):
        self.policy, self.n_states, self.z = policy, policy.n_states, []

    def initial_state(self, nb):
        return self.policy.initial_state(nb)

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        self.z.append(z.copy())
        return self.policy(t, theta_m, theta_dot_m, ref, z)


class Offset:
    """Wraps a policy and subtracts a constant torque [N m]."""

    def __init__(self, policy, offset):
        self.policy, self.offset, self.n_states = policy, offset, policy.n_states

    def initial_state(self, nb):
        return self.policy.initial_state(nb)

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        tau, z_next = self.policy(t, theta_m, theta_dot_m, ref, z)
        return tau - self.offset, z_next


def _x0(model, eps):
    """A small initial state: first mode's displacement, hub rate and a modal rate."""
    x = np.zeros(model.n_states)
    x[1] = x[model.theta_dot_index] = x[model.theta_dot_index + 3] = eps
    return x


# --------------------------------------------------------------------------- (a) the simulator
def test_map_is_the_simulator_when_the_loop_is_exactly_linear():
    # alpha = 0: d = a + b + c theta_dot is affine and the PD policy is linear, so the
    # simulated loop is exactly linear; ETDRK4 is exact for a forcing constant over the
    # step (phi1 - 3 phi2 + 4 phi3 + 2 (2 phi2 - 4 phi3) + 4 phi3 - phi2 = phi1), so the
    # two may differ by rounding only: ~1e-16 per step over 2000 steps, amplified by
    # the subtraction of the nominal run (|theta| there ~ 1e2 |perturbation|).
    x0 = _x0(FLEX, 1e-3)
    # simulate(x0) - simulate(0) cancels the response to the constant torque a + b
    r0 = simulate(FLEX, PD(), [0.0], "zero", SIM2)
    r1 = simulate(FLEX, PD(), [0.0], "zero", SIM2, x0=x0)
    T = sampled_closed_loop(FLEX, PD(), 0.0, SIM2)
    s = sampled_initial_state(FLEX, x0, SIM2)
    traj = [s]
    for _ in range(K2):
        traj.append(T @ traj[-1])
    S = np.array(traj)  # (K2 + 1, N)
    n = FLEX.n_states
    dx = (r1.x_final - r0.x_final)[0]
    assert np.linalg.norm(dx - S[-1, :n]) <= 1e-10 * np.linalg.norm(S[-1, :n])
    dth = r1.theta[0] - r0.theta[0]
    assert np.max(np.abs(dth - S[:, 0])) <= 1e-10 * np.max(np.abs(S[:, 0]))
    # the measured (filtered) rate the policy saw at sample k is entry n + 1 of s_{k+1}
    dtdm = r1.theta_dot_m[0] - r0.theta_dot_m[0]
    assert np.max(np.abs(dtdm[:-1] - S[1:, n + 1])) <= 1e-10 * np.max(np.abs(S[1:, n + 1]))


@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_map_reproduces_the_simulated_recommended_design_and_the_continuous_loop_does_not(alpha):
    # corrected hybrid, with its constant torque tau0 + a + b subtracted so that the origin
    # is an exact equilibrium of the simulated loop (the Jacobian is unchanged). The loop
    # is nonlinear (exp term, fuzzy weights), so the run from eps x0 follows T^k up to
    # O(eps) relative terms: measured 3.3e-9 at eps = 1e-5, 3.3e-10 at 1e-6, 7e-11 at
    # 1e-7 (the floor: ETDRK4 against the exact ZOH). Tolerance 3e-9 at eps = 1e-6.
    # Without the shift the nominal run settles at an offset (~1e-5 rad) where the
    # policy's Jacobian differs slightly, and the difference of the two runs follows T to
    # ~3e-7 only (see the growth-rate test below, which uses the unshifted controller).
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    Jac = policy_jacobian(ctrl)
    d = STUDY.disturbance
    shifted = Offset(ctrl, Jac.tau0 + d.a + d.b)
    x0 = _x0(FLEX, 1e-6)
    r0 = simulate(FLEX, shifted, [alpha], "zero", SIM2)
    assert np.all(r0.x_final == 0.0)  # the origin is an equilibrium
    r1 = simulate(FLEX, shifted, [alpha], "zero", SIM2, x0=x0)
    n = FLEX.n_states
    T = sampled_closed_loop(FLEX, ctrl, alpha, SIM2)
    np.testing.assert_array_equal(T, sampled_closed_loop(FLEX, shifted, alpha, SIM2))
    s_end = np.linalg.matrix_power(T, K2) @ sampled_initial_state(FLEX, x0, SIM2, n_z=1)
    err = np.linalg.norm(r1.x_final[0] - s_end[:n]) / np.linalg.norm(s_end[:n])
    assert err <= 3e-9
    # the continuous-time linearisation (ZOH ignored) is a poor model of the same run
    cl = closed_loop_linear(FLEX, ctrl, alpha)
    xc0 = np.concatenate([x0, [x0[FLEX.theta_dot_index]], [0.0]])
    xc = scipy.linalg.expm(cl.A * SIM2.horizon_s) @ xc0
    err_ct = np.linalg.norm(r1.x_final[0] - xc[:n]) / np.linalg.norm(xc[:n])
    assert err_ct > 1e4 * err


@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_the_simulator_grows_at_the_predicted_rate(alpha):
    # Start the runs along the slowest eigenvector of T and read its amplitude after 2 s
    # through the left eigenvector, from the simulated states (plant, last measured
    # angle and rate, controller state). The simulator shows the sampled-data growth
    # (alpha = -1: +1.96e-5 1/s, unstable) within 4e-10 1/s (measured); the continuous
    # abscissa (-9.9e-5 1/s at alpha = -1) would be ~1e-4 1/s off.
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    n = FLEX.n_states
    T = sampled_closed_loop(FLEX, ctrl, alpha, SIM2)
    lam, V = np.linalg.eig(T)
    i = int(np.argmax(np.abs(lam)))
    lam_l, W = np.linalg.eig(T.T)
    w = W[:, int(np.argmin(np.abs(lam_l - lam[i])))]
    x0 = np.real(V[:n, i])
    x0 *= 1e-5 / np.max(np.abs(x0))
    p0, p1 = Recording(ctrl), Recording(ctrl)
    r0 = simulate(FLEX, p0, [alpha], "zero", SIM2)
    r1 = simulate(FLEX, p1, [alpha], "zero", SIM2, x0=x0)

    def s_end(r, p):
        return np.concatenate([r.x_final[0], [r.theta_m[0, K2 - 1], r.theta_dot_m[0, K2 - 1]],
                               p.z[K2][0]])

    ds = s_end(r1, p1) - s_end(r0, p0)
    s0 = sampled_initial_state(FLEX, x0, SIM2, n_z=1)
    measured = np.log(abs(w @ ds) / abs(w @ s0)) / SIM2.horizon_s
    predicted = sampled_growth(FLEX, ctrl, [alpha], SIM2)[0]
    assert predicted == pytest.approx(np.log(abs(lam[i])) * 1000.0, abs=1e-12)
    assert measured == pytest.approx(predicted, abs=1e-8)
    ct = np.max(np.linalg.eigvals(closed_loop_linear(FLEX, ctrl, alpha).A).real)
    assert abs(ct - predicted) > 1e-5
    if alpha == -1.0:
        assert measured > 1e-5 > 0 > ct


# --------------------------------------------------------------------------- (b) fast sampling
@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_growth_tends_to_the_continuous_abscissa_as_the_rate_grows(alpha):
    # ZOH and the discrete filter perturb the poles by O(h): the deviation from the
    # continuous-time spectral abscissa falls 4x per 4x rate, and the Richardson limit
    # of the two highest rates is the continuous value (4.3e-4 1/s apart at 1 kHz).
    ctrl = make_controller(STUDY, "corrected", "smc")  # static: no rate in its gains
    ct = np.max(np.linalg.eigvals(closed_loop_linear(FLEX, ctrl, alpha).A).real)
    rates = (1e3, 4e3, 16e3, 64e3)
    sims = [replace(STUDY.simulation, sample_rate_hz=f, horizon_s=1.0) for f in rates]
    # the controller is built for each rate (the sample period has one owner, the simulation)
    # (a 1 s horizon starts the metric at 0.1 s: no start-up trajectory, which must end before it)
    nostart = replace(STUDY.design, start_blend_s=0.0, jump_blend_s=0.0)
    g = np.array([sampled_growth(FLEX, make_controller(STUDY.replace(simulation=sim, design=nostart), "corrected", "smc"),
                                 [alpha], sim)[0] for sim in sims])
    dev = g - ct
    assert abs(dev[0]) > 1e-4  # the effect is not negligible at the study's rate
    ratios = dev[:-1] / dev[1:]
    assert np.all((ratios > 3.8) & (ratios < 4.3)), ratios
    richardson = (4.0 * g[-1] - g[-2]) / 3.0
    assert abs(richardson - ct) < 1e-3 * abs(dev[0])


# --------------------------------------------------------------------------- (c) closed form
@pytest.mark.parametrize("alpha", [-1.0, 0.5])
@pytest.mark.parametrize("which", ["pd", "corrected_smc"])
def test_rigid_link_matches_the_discrete_characteristic_polynomial(alpha, which):
    # Rigid link J theta_ddot = tau + (c - b alpha) theta_dot (linearised), ZOH by
    # python-control: P(z) = N/D. Filter theta_dot_m = F(z) theta with
    # F = b_f (z - 1) / (z - a_f) (from y_k = a_f y_k-1 + b_f (u_k - u_k-1)); law
    # tau = -(kp + kd F) theta. Closed loop: D (z - a_f) + N (kp (z - a_f) + kd b_f (z - 1)) = 0,
    # degree 3; T (4 x 4, the extra state theta_m,k-1) has these roots and 0.
    if which == "pd":
        policy, kp, kd = PD(20.0, 6.0), 20.0, 6.0
    else:
        policy = make_controller(STUDY, "corrected", "smc")
        kp, kd = -policy.linear.Dk[0]  # its own analytic linearisation
    sim = STUDY.simulation
    h = 1.0 / sim.sample_rate_hz
    J, d = STUDY.plant.J_rigid, STUDY.disturbance
    Pz = control.c2d(control.tf([1.0], [J, -(d.c - d.b * alpha), 0.0]), h, "zoh")
    N, D = np.ravel(Pz.num[0][0]), np.ravel(Pz.den[0][0])
    fa, fb = derivative_filter_coefficients(h, sim.derivative_tau)
    char = (np.polyadd(np.polymul(D, [1.0, -fa]),
                       np.polymul(N, np.polyadd(kp * np.array([1.0, -fa]), kd * fb * np.array([1.0, -1.0])))))
    expect = np.sort_complex(np.concatenate([np.roots(char), [0.0]]))
    got = np.sort_complex(np.linalg.eigvals(sampled_closed_loop(RIGID, policy, alpha, sim)))
    np.testing.assert_allclose(got, expect, atol=1e-9)
    g = sampled_growth(RIGID, policy, [alpha], sim)[0]
    assert g == pytest.approx(np.max(np.log(np.abs(np.roots(char)))) * sim.sample_rate_hz, rel=1e-8)


def test_rigid_link_without_filter_matches_c2d_state_space():
    # derivative_tau = 0: the policy sees the true theta_dot; T = Phi - Gam [kp, kd]
    # with (Phi, Gam) from python-control's c2d of the state-space plant.
    sim = replace(STUDY.simulation, derivative_tau=0.0)
    alpha = -1.0
    P = control.c2d(control.ss(RIGID.A(alpha), RIGID.G[:, None], np.eye(2), 0.0),
                    1.0 / sim.sample_rate_hz, "zoh")
    expect = np.asarray(P.A) - np.asarray(P.B) @ np.array([[20.0, 6.0]])
    np.testing.assert_allclose(sampled_closed_loop(RIGID, PD(), alpha, sim), expect,
                               rtol=1e-12, atol=1e-14)


# --------------------------------------------------------------------------- the pieces
@pytest.mark.parametrize("label", ["paper/hybrid", "paper/smc", "paper/hinf", "corrected/hybrid",
                                   "corrected/smc", "corrected/hinf"])
def test_policy_jacobian_is_the_zoh_of_the_controllers_own_linearisation(label):
    # Controller.linear is derived analytically in make_controller (continuous-time state
    # equation); the policy advances its state by the exact discretisation, so the
    # finite-difference Jacobian of the call must equal cont2discrete(..., "zoh") of it.
    reading, kind = label.split("/")
    ctrl = make_controller(STUDY, reading, kind)
    L = ctrl.linear
    Jac = policy_jacobian(ctrl)
    np.testing.assert_allclose(Jac.tau[:2], L.Dk[0], rtol=1e-8, atol=1e-10)
    assert Jac.tau0 == pytest.approx(L.tau0, abs=1e-12)
    if L.n_states:
        Ad, Bd, *_ = scipy.signal.cont2discrete((L.Ak, L.Bk, L.Ck, L.Dk), ctrl.sample_period, "zoh")
        np.testing.assert_allclose(Jac.tau[2:], L.Ck[0], rtol=1e-8)
        np.testing.assert_allclose(Jac.z, np.hstack([Bd, Ad]), rtol=1e-8, atol=1e-12)
    else:
        assert Jac.z.shape == (0, 2)


def test_policy_with_a_kink_near_the_origin_is_refused():
    class Kink(PD):
        def __call__(self, t, theta_m, theta_dot_m, ref, z):
            # sat with a boundary layer of 1.5 FD_STEP: central differences at h and 2h
            # see slopes 1 and 0.75
            return -np.clip(theta_m, -1.5e-6, 1.5e-6) - theta_dot_m, z

    with pytest.raises(ValueError, match="not smooth"):
        policy_jacobian(Kink())


def test_plant_zoh_is_the_integral_of_the_matrix_exponential():
    # Gam = int_0^h exp(A s) ds G by 2001-point Simpson quadrature of scipy's expm
    h, alpha = 1e-3, -0.3
    Phi, Gam = plant_zoh(FLEX, alpha, h)
    A = FLEX.A(alpha)
    np.testing.assert_allclose(Phi, scipy.linalg.expm(A * h), rtol=1e-13, atol=1e-15)
    s = np.linspace(0.0, h, 2001)
    vals = np.array([scipy.linalg.expm(A * si) @ FLEX.G for si in s])
    from scipy.integrate import simpson
    np.testing.assert_allclose(Gam, simpson(vals, x=s, axis=0), rtol=1e-9, atol=1e-15)


def test_growth_eigenvalues_agree_with_200_bit_arithmetic():
    # LAPACK's eigenvalues of T against python-flint's at 200 bits: the accuracy quoted
    # in sampled_growth (~1e-12 1/s at 1 kHz).
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    T = sampled_closed_loop(FLEX, ctrl, -1.0, STUDY.simulation)
    old = flint.ctx.prec
    try:
        flint.ctx.prec = 200
        E = flint.acb_mat([[flint.acb(float(v)) for v in row] for row in T]).eig(algorithm="approx")
        top = max(float(abs(e).mid()) for e in E)
    finally:
        flint.ctx.prec = old
    g = sampled_growth(FLEX, ctrl, [-1.0], STUDY.simulation)[0]
    assert g == pytest.approx(np.log(top) * 1000.0, abs=1e-11)
    assert g > 0  # the recommended design's sampled loop grows at alpha = -1


def test_initial_state_reproduces_the_simulators_first_filter_output():
    x0 = _x0(FLEX, 0.3)
    s0 = sampled_initial_state(FLEX, x0, STUDY.simulation)
    T = sampled_closed_loop(FLEX, PD(), 0.0, STUDY.simulation)
    s1 = T @ s0
    n = FLEX.n_states
    assert s1[n] == x0[0] and s1[n + 1] == pytest.approx(x0[FLEX.theta_dot_index], rel=1e-14)


def test_bad_arguments():
    ctrl = PD()
    with pytest.raises(TypeError, match="FlexibleLink"):
        sampled_closed_loop("model", ctrl, 0.0, STUDY.simulation)
    with pytest.raises(TypeError, match="SimulationParams"):
        sampled_growth(FLEX, ctrl, [0.0], {"sample_rate_hz": 1000})
    with pytest.raises(ValueError, match="alpha"):
        sampled_closed_loop(FLEX, ctrl, 1.5, STUDY.simulation)
    with pytest.raises(ValueError, match="step"):
        policy_jacobian(ctrl, step=0.0)
    with pytest.raises(ValueError, match="non-empty 1-D"):
        sampled_growth(FLEX, ctrl, [], STUDY.simulation)
    with pytest.raises(ValueError, match="controller states"):
        sampled_closed_loop(FLEX, ctrl, 0.0, STUDY.simulation,
                            jacobian=PolicyJacobian(np.zeros(3), np.zeros((1, 3)), 0.0))
    with pytest.raises(TypeError, match="policy"):
        policy_jacobian(object())
    with pytest.raises(ValueError, match="x0"):
        sampled_initial_state(FLEX, np.zeros(3), STUDY.simulation)


# --------------------------------------------------------------------------- the stage rows
def test_damping_makes_the_sampled_loop_decay():
    # the same controller on the damped link: every sampled and continuous rate is negative
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    grid = np.linspace(-1.0, 1.0, 21)
    assert np.all(sampled_growth(FLEX_DAMPED, ctrl, grid, STUDY.simulation) < -1e-3)
    assert np.all(sampled_growth(FLEX, ctrl, grid, STUDY.simulation)[:3] > 0)


def test_sampled_rows_agree_with_their_table_and_a_failed_controller_is_a_row(monkeypatch):
    from verify.pipeline.stages import certificates as sc

    real = sc.registry.build

    def fake(study, label, designs=None):
        if label == "corrected/hinf":
            raise RuntimeError("H-infinity synthesis not certified: status 'solver error'")
        return real(study, label, designs)

    monkeypatch.setattr(sc.registry, "build", fake)
    small = replace(STUDY, simulation=STUDY.simulation)
    rows, table, cells = sc.sampled_rows(small)
    df = pd.DataFrame(rows, columns=sc.COLUMNS)
    # the kept-mode kind for every controller, the every-mode kind (issue 19) for the full set
    # (no design.json: the recommended design's rows are there and say what is missing)
    ctrls, full = sc.controllers(None), sc.full_set(None)
    assert len(df) == len(ctrls) + len(full) and list(table.columns) == sc.SAMPLED_COLUMNS
    every = df[df.kind == "sampled_truncation_robust_stability"]
    assert set(every.reading + "/" + every.controller) == set(full)
    assert set(df.kind) == {"sampled_robust_stability", "sampled_truncation_robust_stability"}
    assert len(table) == len(ctrls) * sc.SAMPLED_N_ALPHA
    for r in df.itertuples():
        t = table[(table.controller == r.controller) & (table.reading == r.reading)]
        if r.reading == "corrected" and r.controller == "hinf":
            assert r.holds == "no" and "not certified" in r.certificate
            assert t.growth_rate_1_s.isna().all()
            continue
        # the proof can only hold where the grid shows no growth; where the grid shows
        # growth the proof must refuse
        if (t.growth_rate_1_s >= 0).any():
            assert r.holds == "no"
        if r.holds == "yes":
            c = cells[(cells.controller == r.controller) & (cells.reading == r.reading) & (cells.kind == r.kind)]
            assert (c.exact_check == "pass").all() and len(c) > 0
            lo = (c.alpha - c.radius).min()
            hi = (c.alpha + c.radius).max()
            assert lo <= -1.0 + 1e-12 and hi >= 1.0 - 1e-12
            # consecutive cells touch: the union is the whole interval
            ends = np.sort(np.c_[c.alpha - c.radius, c.alpha + c.radius], axis=0)
            assert np.all(ends[1:, 0] <= ends[:-1, 1] + 1e-12)
    rec = df[(df.reading == "corrected") & (df.controller == "hybrid")]
    assert len(rec) == 2 and (rec.holds == "yes").all() and (rec.required == "no").all()  # required: optimised
    opt = df[(df.reading == "optimised") & (df.controller == "hybrid")]
    assert len(opt) == 2 and (opt.holds == "no").all() and (opt.required == "yes").all()
    assert opt.certificate.str.contains("design values").all()
    paper = df[df.reading == "paper"]
    assert (paper.holds == "no").all()  # the undamped link at 1 kHz
