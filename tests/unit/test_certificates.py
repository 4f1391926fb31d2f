"""Norms, LMI certificates, exact re-check and the CI gate (issue 5).

Every reference value is independent of the code under test: closed forms
(||1/(s+a)||_inf = 1/a, the resonance peak of a second-order system, the
passivity index beta + nu beta^2 of a damped oscillator, the Routh-Hurwitz
boundary), a second or third method (python-control's two H-inf methods, an
LMI bisection, the Shorten-Narendra condition for common quadratic Lyapunov
functions, Sylvester's minors vs LDL^T, a dense alpha grid of eigenvalues).
"""

from __future__ import annotations

import io
import json
import math
import re
import warnings
from dataclasses import replace
from pathlib import Path

import control
import numpy as np
import pandas as pd
import pytest
from flint import fmpq_mat
from hypothesis import given, settings
from hypothesis import strategies as st

from design.params import load_config
from design.plant import build_model, paper_eq30_tf
from verify.certify import exact, lmi, robust
from verify.certify.norms import (
    NotAsymptoticallyStableError,
    SystemDimensionError,
    hinf_norm,
    is_asymptotically_stable,
    linf_norm,
)
from verify.pipeline import gate

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
ROOT = Path(__file__).resolve().parents[2]
STUDY = load_config(ROOT / "configs" / "paper.toml")
#: The study of the reports the forgery tests edit (tests/data/reduced.toml).
RSTUDY = load_config(ROOT / "tests" / "data" / "reduced.toml")
#: The reduced study's recommended design (its committed design.json: the golden test keeps it so).
REC = tuple(json.loads((ROOT / "tests" / "data" / "reduced_tables" / "design.json").read_text())
            ["recommended"].split("/"))
CLARABEL = ("CLARABEL",)


# --------------------------------------------------------------------------- helpers
def _second_order(wn: float, zeta: float) -> control.TransferFunction:
    return control.tf([wn**2], [1.0, 2 * zeta * wn, wn**2])


def _rigid_pd(kp: float, kd: float, alpha: float, output: str = "theta_dot") -> control.StateSpace:
    """Our own PD loop on the rigid link: model.linearise + control.feedback, ideal theta_dot.

    Independent of design.controllers. Input w (external hub torque).
    """
    m = build_model(STUDY.plant, STUDY.disturbance, replace(STUDY.discretisation, n_modes=0))
    P = m.linearise(alpha, disturbance_input=True)  # inputs tau, w; outputs theta, theta_dot, ...
    K = control.ss([], [], [], [[kp, kd, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0]])
    cl = control.feedback(P, K, sign=-1)
    o = list(P.output_labels).index(output)
    return control.ss(cl.A, cl.B[:, [1]], cl.C[[o], :], cl.D[[o], [1]])


def _rigid_pd_poly(kp: float, kd: float, output: str = "theta_dot") -> lmi.Polytope:
    d = STUDY.disturbance
    lo, hi = _rigid_pd(kp, kd, d.alpha_min, output), _rigid_pd(kp, kd, d.alpha_max, output)
    return lmi.polytope(lo.A, hi.A, lo.B, lo.C, lo.D, d.alpha_min, d.alpha_max)


@pytest.fixture(scope="module")
def corrected_flex():
    """The recommended design's linearised closed loop on the 4-mode link (w -> e, w -> theta_dot)."""
    from design.controllers import closed_loop_linear, make_controller

    flex = build_model(STUDY.plant, STUDY.disturbance, STUDY.discretisation)
    ctrl = make_controller(STUDY, "corrected", "hybrid")
    d = STUDY.disturbance

    def f(a):
        return closed_loop_linear(flex, ctrl, a)

    return (lmi.polytope_from_function(f, d.alpha_min, d.alpha_max, inputs="w", outputs="e"),
            lmi.polytope_from_function(f, d.alpha_min, d.alpha_max, inputs="w",
                                       outputs="theta_dot"))


# --------------------------------------------------------------------------- norms
KNOWN_NORMS = [
    (control.tf([1], [1, 0.5]), 2.0),                      # 1/(s+a): 1/a
    (control.tf([1], [1, 10]), 0.1),
    (_second_order(3.0, 0.1), 1 / (2 * 0.1 * math.sqrt(1 - 0.1**2))),  # resonance peak
    (_second_order(1.0, 0.05), 1 / (2 * 0.05 * math.sqrt(1 - 0.05**2))),
    (control.tf([1, 2], [1, 1]), 2.0),                     # (s+2)/(s+1): |G(0)| = 2, feedthrough
    (control.ss(np.diag([-1.0, -2.0]), np.eye(2), np.diag([1.0, 3.0]), np.zeros((2, 2))), 1.5),
]


@pytest.mark.parametrize(("G", "ref"), KNOWN_NORMS)
def test_hinf_norm_three_ways_agree_with_closed_form(G, ref):
    """python-control scipy, python-control slycot and the BRL bisection all give the closed form."""
    v_scipy = hinf_norm(G, method="scipy")
    v_slycot = hinf_norm(G, method="slycot")
    v_lmi = lmi.hinf_norm_lmi(G, rtol=1e-6)
    for v in (v_scipy, v_slycot, v_lmi):
        assert v == pytest.approx(ref, rel=1e-4)


@pytest.mark.parametrize("G", [control.tf([1], [1, -1]), control.tf([1], [1, 0]),
                               control.tf([1, 0], [1, 0, 1]), paper_eq30_tf(-1.0), paper_eq30_tf(0.0),
                               paper_eq30_tf(0.1), paper_eq30_tf(1.0)])
def test_hinf_norm_refuses_systems_that_are_not_asymptotically_stable(G):
    with pytest.raises(NotAsymptoticallyStableError, match="not asymptotically stable"):
        hinf_norm(G)
    assert hinf_norm(G, on_unstable="inf") == math.inf
    assert not is_asymptotically_stable(G)


def test_linf_norm_is_what_control_norm_returns_for_unstable_systems():
    # The hazard: control.norm(1/(s-1), 'inf') = 1.0 although the system is unstable.
    assert linf_norm(control.tf([1], [1, -1])) == pytest.approx(1.0, rel=1e-9)
    # eq. 30 plant: L-inf closed form 1/(2 sqrt(0.02 - 0.2 alpha)) for alpha < 0.1, else inf
    for a in (-1.0, -0.5, 0.0, 0.05):
        assert linf_norm(paper_eq30_tf(a)) == pytest.approx(1 / (2 * math.sqrt(0.02 - 0.2 * a)),
                                                            rel=1e-8)
    for a in (0.1, 0.5, 1.0):
        assert linf_norm(paper_eq30_tf(a)) == math.inf


def test_hinf_norm_is_decided_on_the_minimal_realisation():
    # unobservable unstable mode: the transfer function is 1/(s+1)
    sys = control.ss([[-1.0, 0.0], [0.0, 1.0]], [[1.0], [1.0]], [[1.0, 0.0]], [[0.0]])
    assert hinf_norm(sys) == pytest.approx(1.0, rel=1e-8)
    # ... but the realisation is not internally stable, which the Lyapunov LMI refuses
    cert = lmi.quadratic_stability(lmi.single_system(sys), solvers=CLARABEL)
    assert not exact.check_certificate(cert).holds


@pytest.mark.parametrize(("args", "exc", "match"), [
    (([[1.0, 2.0]], [[1.0]], [[1.0]], [[0.0]]), SystemDimensionError, "square"),
    (([[np.nan]], [[1.0]], [[1.0]], [[0.0]]), SystemDimensionError, "non-finite"),
    (([[-1.0, 0.0], [0.0, -2.0]], [[1.0]], [[1.0, 1.0]], [[0.0]]), SystemDimensionError, "rows"),
    (([[-1.0]], [[1.0]], [[1.0, 1.0]], [[0.0]]), SystemDimensionError, "columns"),
])
def test_bad_matrices_are_refused_with_a_clear_error(args, exc, match):
    with pytest.raises(exc, match=match):
        lmi.polytope(args[0], args[0], args[1], args[2], args[3], 0.0, 0.0)
    if match != "square":  # control.ss itself rejects the non-square A
        with pytest.raises((exc, ValueError)):
            hinf_norm(control.ss(*args))


def test_bad_arguments_of_the_norms():
    G = control.tf([1], [1, 1])
    with pytest.raises(ValueError, match="method"):
        hinf_norm(G, method="matlab")
    with pytest.raises(ValueError, match="continuous-time"):
        hinf_norm(control.tf([1], [1, 0.5], dt=0.1))
    with pytest.raises(TypeError, match="StateSpace"):
        hinf_norm(np.eye(2))


# --------------------------------------------------------------------------- LMIs: tightness
def test_quadratic_stability_is_tight_and_exact():
    poly = _rigid_pd_poly(12.0, 0.6)
    c = lmi.quadratic_stability(poly, solvers=CLARABEL)
    chk = exact.check_certificate(c)
    assert chk.holds and c.bound > 0
    at = lmi.quadratic_stability(poly, margin=c.bound * (1 - 1e-3), solvers=CLARABEL)
    beyond = lmi.quadratic_stability(poly, margin=c.bound * (1 + 1e-3), solvers=CLARABEL)
    assert exact.check_certificate(at).holds
    assert not exact.check_certificate(beyond).holds


def test_bounded_real_matches_the_norm_and_is_tight():
    sys = _rigid_pd(12.0, 0.6, -1.0, output="theta")
    ref = hinf_norm(sys, method="scipy")
    poly = lmi.single_system(sys)
    c = lmi.bounded_real(poly, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    assert c.bound == pytest.approx(ref, rel=1e-4) and c.bound >= ref
    assert not exact.check_certificate(
        lmi.bounded_real(poly, gamma=c.bound * (1 - 1e-3), solvers=CLARABEL)).holds


def test_bounded_real_over_the_interval_bounds_every_member():
    poly = _rigid_pd_poly(12.0, 0.6, output="theta")
    c = lmi.bounded_real(poly, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    grid = [hinf_norm(poly.ss(a)) for a in np.linspace(-1, 1, 41)]
    assert c.bound >= max(grid)


def test_qsr_passivity_index_matches_closed_form_and_is_tight():
    # rigid PD, ideal derivative: theta_dot/w = s/(J s^2 + beta s + kp), beta = kd - c + b alpha.
    # Re(1/G) = beta, |G| <= 1/beta, so the largest rho for s = yw - rho y^2 + nu w^2 is beta + nu beta^2.
    kp, kd, nu, a = 12.0, 0.6, 1e-2, -1.0
    beta = kd - STUDY.disturbance.c + STUDY.disturbance.b * a
    poly = lmi.single_system(_rigid_pd(kp, kd, a))
    c = lmi.passivity_indices(poly, nu=nu, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    assert c.bound == pytest.approx(beta + nu * beta**2, rel=1e-3)
    assert not exact.check_certificate(
        lmi.passivity_indices(poly, nu=nu, rho=c.bound * (1 + 1e-3), solvers=CLARABEL)).holds


def test_generic_qsr_with_a_passivity_supply():
    # 1/(s+1) is strictly passive: s = y w (Q = 0, S = 1/2) with a small input excess R = 1e-3
    poly = lmi.single_system(control.tf([1], [1, 1]))
    ok = lmi.qsr_dissipativity(poly, Q=[[0.0]], S=[[0.5]], R=[[1e-3]], solvers=CLARABEL)
    assert exact.check_certificate(ok).holds
    # the same system is not dissipative w.r.t. s = -y^2 + 0.5 w^2 (gain 1 > sqrt(0.5))
    bad = lmi.qsr_dissipativity(poly, Q=[[-1.0]], S=[[0.0]], R=[[0.5]], solvers=CLARABEL)
    assert not exact.check_certificate(bad).holds
    with pytest.raises(SystemDimensionError, match="shape"):
        lmi.qsr_dissipativity(poly, Q=np.eye(2), S=[[0.5]], R=[[1.0]])


def test_symmetric_sector_is_the_inverse_norm_and_is_tight():
    sys = _rigid_pd(12.0, 0.6, -1.0)
    kappa_ref = 1.0 / hinf_norm(sys)  # = beta = 0.38 for this loop
    poly = lmi.single_system(sys)
    c = lmi.max_symmetric_sector(poly, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    assert math.sqrt(c.bound) == pytest.approx(kappa_ref, rel=1e-3)
    k = math.sqrt(c.bound) * (1 + 1e-3)
    assert not exact.check_certificate(lmi.sector_certificate(poly, -k, k, solvers=CLARABEL)).holds


def test_exp_term_sector_closed_form_and_sampling():
    b, r = 0.2, 1.0
    k1, k2 = lmi.exp_term_sector(b, r, -1.0, 1.0)
    assert k2 == pytest.approx(b * (math.e - 2), rel=1e-12)
    assert k1 == pytest.approx(-b * (math.e - 2), rel=1e-12)
    v = np.linspace(-r, r, 2001)
    v = v[v != 0]
    ratios = [b * (np.exp(-a * v) - 1 + a * v) / v for a in np.linspace(-1, 1, 201)]
    ratios = np.concatenate(ratios)
    assert ratios.max() <= k2 + 1e-12 and ratios.min() >= k1 - 1e-12
    assert ratios.max() == pytest.approx(k2, rel=1e-9)


def test_pdlf_when_no_common_quadratic_lyapunov_function_exists():
    # x'' + 0.2 x' + k x, k in [1, 100]: A1 A2 has negative real eigenvalues, so by
    # Shorten & Narendra (2x2) no common quadratic Lyapunov function exists.
    A1, A2 = np.array([[0, 1], [-1, -0.2]]), np.array([[0, 1], [-100, -0.2]])
    assert np.any((np.abs(np.linalg.eigvals(A1 @ A2).imag) < 1e-12)
                  & (np.linalg.eigvals(A1 @ A2).real < 0))
    poly = lmi.polytope(A1, A2, np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1)), 0.0, 1.0)
    assert not exact.check_certificate(lmi.quadratic_stability(poly, solvers=CLARABEL)).holds
    c = lmi.robust_stability(poly, solvers=CLARABEL)
    assert c.kind == "pdlf_stability" and exact.check_certificate(c).holds
    beyond = lmi.pdlf_stability(poly, margin=c.bound * (1 + 1e-3), solvers=CLARABEL)
    assert not exact.check_certificate(beyond).holds
    # a family satisfying Shorten-Narendra gets a common one
    B1, B2 = np.array([[0, 1], [-1, -1.0]]), np.array([[0, 1], [-2, -1.0]])
    ok = lmi.polytope(B1, B2, np.zeros((2, 1)), np.zeros((1, 2)), np.zeros((1, 1)), 0.0, 1.0)
    q = lmi.robust_stability(ok, solvers=CLARABEL)
    assert q.kind == "quadratic_stability" and exact.check_certificate(q).holds


def test_flexible_recommended_design_stability_margin_is_tight(corrected_flex):
    pe, _ = corrected_flex
    c = lmi.quadratic_stability(pe, solvers=CLARABEL)
    assert exact.check_certificate(c).holds
    assert not exact.check_certificate(
        lmi.quadratic_stability(pe, margin=c.bound * (1 + 1e-3), solvers=CLARABEL)).holds
    # and the guardian map agrees: every alpha in [-1, 1] is Hurwitz
    assert robust.robustly_hurwitz(pe.A_lo, pe.A_hi, -1.0, 1.0).stable


def test_flexible_bounded_real_is_an_upper_bound_and_tight(corrected_flex):
    pe, _ = corrected_flex
    c = lmi.bounded_real(pe, solvers=CLARABEL, start=0.02)
    assert exact.check_certificate(c).holds
    assert c.bound >= max(hinf_norm(pe.ss(a)) for a in np.linspace(-1, 1, 21))
    assert not exact.check_certificate(
        lmi.bounded_real(pe, gamma=c.bound * (1 - 1e-3), solvers=CLARABEL)).holds


# --------------------------------------------------------------------------- LMIs: bad input
def test_unstable_system_gives_no_certificate():
    poly = lmi.single_system(control.tf([1], [1, -1]))
    for c in (lmi.robust_stability(poly, solvers=CLARABEL), lmi.bounded_real(poly, solvers=CLARABEL),
              lmi.max_symmetric_sector(poly, solvers=CLARABEL)):
        assert not exact.check_certificate(c).holds


def test_infeasible_lmi_is_a_row_that_does_not_hold():
    poly = lmi.single_system(control.tf([1], [1, 1]))
    c = lmi.bounded_real(poly, gamma=0.5, solvers=CLARABEL)  # the norm is 1
    assert c.status == "infeasible" and not c.solver_ok
    chk = exact.check_certificate(c)
    assert not chk.holds and "infeasible" in chk.reason


def test_missing_solver_is_a_clear_error():
    poly = lmi.single_system(control.tf([1], [1, 1]))
    with pytest.raises(lmi.SolverUnavailableError, match="not installed"):
        lmi.quadratic_stability(poly, solvers=("NO_SUCH_SOLVER",))
    with pytest.raises(lmi.SolverUnavailableError, match="no solver"):
        lmi.bounded_real(poly, solvers=())


def test_non_affine_family_is_refused():
    def f(a):
        return control.ss([[-1.0 - a**2]], [[1.0]], [[1.0]], [[0.0]])

    with pytest.raises(lmi.NotAffineError, match="not affine"):
        lmi.polytope_from_function(f, -1.0, 1.0)


def test_bad_polytope_arguments():
    A = -np.eye(2)
    with pytest.raises(SystemDimensionError, match="B must have 3 rows"):
        lmi.polytope(A, -np.eye(3), np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 0, 1)
    with pytest.raises(ValueError, match="lo <= hi"):
        lmi.polytope(A, A, np.ones((2, 1)), np.ones((1, 2)), np.zeros((1, 1)), 1, 0)
    with pytest.raises(ValueError, match="eps"):
        lmi.quadratic_stability(lmi.single_system(control.tf([1], [1, 1])), eps=0.0)


# --------------------------------------------------------------------------- exact re-check
def test_exact_check_passes_on_a_holding_certificate_and_fails_when_perturbed():
    poly = _rigid_pd_poly(12.0, 0.6, output="theta")
    c = lmi.bounded_real(poly, solvers=CLARABEL)
    assert exact.exact_check(c).passed
    # perturbation 1: claim a gamma 1 % below the certified one
    tighter = lmi.Certificate(**{**c.__dict__, "variables": {**c.variables,
                                                              "gamma": c.bound * 0.99}})
    assert not exact.exact_check(tighter).passed
    # perturbation 2: make P indefinite along its weakest direction
    P = np.asarray(c.variables["P"])
    w, V = np.linalg.eigh(P)
    Pbad = P - 1.01 * w[0] * np.outer(V[:, 0], V[:, 0]) * 2
    bad = lmi.Certificate(**{**c.__dict__, "variables": {**c.variables, "P": Pbad}})
    res = exact.exact_check(bad)
    assert not res.passed and "pivot" in res.reason
    # perturbation 3: the system the certificate is about, made unstable by one entry
    A_lo = np.array(c.data["A_lo"], dtype=float)
    A_lo[-1, -1] += 10.0
    moved = lmi.Certificate(**{**c.__dict__, "data": {**c.data, "A_lo": A_lo}})
    assert not exact.exact_check(moved).passed


def test_exact_check_of_a_certificate_without_solution():
    poly = lmi.single_system(control.tf([1], [1, 1]))
    c = lmi.bounded_real(poly, gamma=0.5, solvers=CLARABEL)
    r = exact.exact_check(c)
    assert not r.passed and "no solution" in r.reason


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(-20, 20), min_size=9, max_size=9), st.integers(1, 5))
def test_ldl_and_sylvester_agree_on_integer_matrices(entries, shift):
    L = np.array(entries, dtype=float).reshape(3, 3)
    spd = L @ L.T + shift * np.eye(3)              # positive definite by construction
    ind = L @ L.T - (np.trace(L @ L.T) + shift) * np.eye(3)  # negative definite by construction
    for M, want in ((spd, True), (ind, False)):
        Q = exact.rational_matrix(M)
        ok, _ = exact.is_positive_definite(Q)
        minors = exact.leading_minors(Q)
        assert ok is want
        assert all(m > 0 for m in minors) is want


def test_the_charpoly_pd_test_agrees_with_bareiss_and_with_eigenvalues():
    # three methods on the same integer matrices: the sign pattern of the exact characteristic
    # polynomial, Sylvester's criterion by fraction-free elimination, and float eigenvalues (on
    # matrices whose smallest eigenvalue is far from 0 in relative terms)
    from flint import fmpz_mat

    rng = np.random.default_rng(7)
    seen = {True: 0, False: 0}
    for trial in range(300):
        n = int(rng.integers(1, 30))
        X = rng.integers(-2**20, 2**20, size=(n, n))
        S = X @ X.T  # PSD, PD when X has full rank
        shift = int(rng.integers(-2**38, 2**38)) if trial % 3 else 0
        A = [[int(S[i, j]) + (shift if i == j else 0) for j in range(n)] for i in range(n)]
        got = exact.symmetric_integer_pd(A)
        assert got == (exact._integer_bareiss_count([r[:] for r in A]) == n)
        lam = np.linalg.eigvalsh(np.array(A, dtype=float))
        if abs(lam[0]) > 1e-6 * abs(lam).max():
            assert got == (lam[0] > 0)
        seen[got] += 1
    assert min(seen.values()) > 50  # both verdicts exercised
    # singular positive semidefinite and one zero eigenvalue: not definite
    assert not exact.symmetric_integer_pd([[1, 1], [1, 1]])
    assert not exact.symmetric_integer_pd(fmpz_mat([[0, 0], [0, 3]]))
    assert exact.symmetric_integer_pd([[2, -1, 0], [-1, 2, -1], [0, -1, 2]])
    assert exact.symmetric_integer_pd([])


def test_is_positive_definite_rejects_an_asymmetric_matrix():
    Q = fmpq_mat([[2, 1], [0, 2]])
    ok, why = exact.is_positive_definite(Q)
    assert not ok and "symmetric" in why


def test_rationalisation_is_exact_or_rounded_as_stated():
    x = np.array([[0.1, 1 / 3], [1 / 3, 2.0]])
    Q = exact.rational_matrix(x)
    assert float(Q[0, 0]) == 0.1 and Q[0, 0] == exact.to_fmpq(0.1)
    R = exact.rational_matrix(x, bits=10, symmetric=True)
    assert R[0, 1] == R[1, 0]
    assert abs(float(R[0, 1]) - 1 / 3) <= 2.0 ** (math.floor(math.log2(2.0)) - 10)
    with pytest.raises(ValueError, match="non-finite"):
        exact.rational_matrix(np.array([[np.inf]]))


# --------------------------------------------------------------------------- robust stability
def test_guardian_map_agrees_with_a_dense_grid():
    d = STUDY.disturbance
    for kp, kd in ((12.0, 0.6), (1.0, 0.21), (1.0, 0.23)):
        lo, hi = _rigid_pd(kp, kd, d.alpha_min), _rigid_pd(kp, kd, d.alpha_max)
        v = robust.robustly_hurwitz(lo.A, hi.A, d.alpha_min, d.alpha_max)
        grid = [np.max(np.linalg.eigvals(lo.A + s * (hi.A - lo.A)).real) < 0
                for s in np.linspace(0, 1, 401)]
        assert v.stable == all(grid)
    # the boundary of the rigid ideal-derivative PD loop is kd = b + c = 0.22 (Routh)
    assert not robust.robustly_hurwitz(_rigid_pd(1.0, 0.2199, -1).A, _rigid_pd(1.0, 0.2199, 1).A,
                                       -1, 1).stable
    assert robust.robustly_hurwitz(_rigid_pd(1.0, 0.2201, -1).A, _rigid_pd(1.0, 0.2201, 1).A,
                                   -1, 1).stable


def test_routh_gain_set_against_eigenvalues_with_derivative_filter():
    # J s^3 tau + ... closed form boundary vs eigenvalues just inside and outside it
    J, b, c, tau = STUDY.plant.J_rigid, 0.2, 0.02, 0.01
    iv, _ = robust.rigid_pd_gain_set(J, b, c, -1.0, 1.0, tau, kp=(0.0, 20.0), kd=(0.0, 1.0))
    assert iv.lo > 0.22 and iv.hi == math.inf  # K S reading: kp = 20 K, kd = K

    def poles(K, alpha):
        beta = c - b * alpha
        return np.roots([J * tau, J - beta * tau, K - beta + 20 * K * tau, 20 * K])

    for K, want in ((iv.lo * (1 - 1e-6), False), (iv.lo * (1 + 1e-6), True)):
        worst = max(np.max(poles(K, a).real) for a in np.linspace(-1, 1, 201))
        assert bool(worst < 0) == want


def test_gain_set_locates_a_known_interval():
    ivs, tol = robust.gain_set(lambda k: 0.3 < k < 2.5, np.linspace(-5, 5, 21), rtol=1e-10)
    assert len(ivs) == 1 and tol < 1e-8
    assert ivs[0].lo == pytest.approx(0.3, abs=1e-8) and ivs[0].hi == pytest.approx(2.5, abs=1e-8)
    assert robust.format_set([]) == "empty"


# --------------------------------------------------------------------------- gate
@pytest.fixture(scope="module")
def default_report(tmp_path_factory):
    """A copy of the committed report of configs/paper.toml (``reports/``: its tables and proofs,
    as ``make report`` left them): the gate tests below judge what the repository claims."""
    import shutil

    out = tmp_path_factory.mktemp("default_report") / "r"
    shutil.copytree(ROOT / "reports" / "tables", out / "tables")
    return out


@pytest.fixture(scope="module")
def forge_report(reduced_report):
    """The reduced study's report, to copy and forge (the gate's rules are the same on any study)."""
    return reduced_report


def test_gate_on_the_default_configuration(default_report):
    """Every required certificate holds, is proved, and the table says so."""
    from verify.study.required import COLUMNS, required_set

    df = pd.read_csv(default_report / gate.TABLE, dtype=str, keep_default_na=False)
    assert list(df.columns) == COLUMNS
    req = df[df["required"] == "yes"]
    rec = json.loads((default_report / "tables" / "design.json").read_text())["recommended"]
    assert set(zip(req["kind"], req["reading"] + "/" + req["controller"], strict=True)) == required_set(rec)
    assert (req["holds"] == "yes").all()
    # the paper's own certificates are rows that do not hold
    paper = df[df["kind"].isin(["paper_eq26", "paper_eq30"])]
    assert len(paper) == 2 and (paper["holds"] == "no").all()
    # every holding row has its proof, and nothing else does
    held = {proofs_path(r) for _, r in df[df["holds"] == "yes"].iterrows()}
    on_disk = {str(p.relative_to(default_report)) for p in (default_report / "tables" / "proofs").glob("*.json")}
    assert held == on_disk
    # no solver diagnostics in the table: no second opinion, no float margins to many digits
    assert not df["solver"].str.contains("second opinion").any()
    assert df.loc[df["holds"] == "yes", "margin"].map(lambda m: len(m.split("e")[0].replace(".", "")
                                                                     .lstrip("0")) <= 3).all()
    eq26 = pd.read_csv(default_report / "tables" / "eq26.csv")
    assert eq26["counter_example"].any()
    buf = io.StringIO()
    assert gate.verify_report(STUDY, default_report, stream=buf, cache=GATE_CACHE) == 0, buf.getvalue()


def test_gate_on_tables_alone(default_report):
    """The table-level rules of the gate (no artefacts needed to fail these)."""
    df = pd.read_csv(default_report / gate.TABLE, dtype=str, keep_default_na=False)
    # the table's flags are no evidence: without the proofs' findings every holding row fails
    assert gate.evaluate(df, stream=io.StringIO()) == 1
    held = df[df["holds"] == "yes"]
    rec = json.loads((default_report / "tables" / "design.json").read_text())["recommended"]
    proved = gate.Findings({}, checked=set(held["kind"] + "|" + held["reading"] + "/" + held["controller"]),
                           recommended=rec)
    assert gate.evaluate(df, stream=io.StringIO(), problems=proved) == 0
    first = df.index[df["required"] == "yes"][0]
    broken = df.copy()
    broken.loc[first, "holds"] = "no"
    buf = io.StringIO()
    assert gate.evaluate(broken, stream=buf, problems=proved) == 1 and "FAIL" in buf.getvalue()
    assert gate.evaluate(df[df["required"] == "no"], stream=io.StringIO(), problems=proved) == 1
    assert gate.evaluate(df.drop(columns=["margin"]), stream=io.StringIO(), problems=proved) == 1


# --------------------------------------------------------------------------- forged reports
GATE_CACHE: dict = {}
REQ_BRL = ("truncation_bounded_real", *REC)
REQ_CIRCLE = ("truncation_circle_sector", *REC)
SAMPLED = ("sampled_robust_stability", *REC)
EVERY = ("sampled_truncation_robust_stability", *REC)
KEPT_BRL = ("bounded_real", *REC)
KEPT_QSR = ("qsr_passivity", *REC)
KEPT_CIRCLE = ("circle_sector", *REC)
OTHER_BRL = ("bounded_real", "corrected", "hybrid")


def proofs_path(r) -> str:
    from verify.certify.rows import proof_path

    return proof_path(r["kind"], r["reading"], r["controller"])


class Report:
    """A copy of the default report to forge: its table, artefacts and cells, read and written back."""

    def __init__(self, root):
        self.root = root
        self.df = pd.read_csv(root / gate.TABLE, dtype=str, keep_default_na=False)
        self.cells = pd.read_csv(root / gate.CELLS, dtype=str, keep_default_na=False)

    def i(self, row) -> int:
        kind, reading, ctrl = row
        m = self.df.index[(self.df["kind"] == kind) & (self.df["reading"] == reading)
                          & (self.df["controller"] == ctrl)]
        assert len(m) == 1, row
        return m[0]

    def path(self, row):
        from verify.certify.rows import proof_path

        return self.root / proof_path(*row)

    def art(self, row) -> dict:
        from verify.certify import proofs

        return proofs.loads(self.path(row).read_bytes())

    def put(self, row, art: dict, *, text: bool = True) -> None:
        """Write an artefact back and (``text``) re-render the table's text from its fields."""
        from verify.certify import claims, proofs

        self.path(row).write_bytes(proofs.dumps(art))
        if text:
            self.df.loc[self.i(row), "certificate"] = claims.render(row[0], art["text"])

    def save(self) -> None:
        from verify.common.io import canonical_csv

        (self.root / gate.TABLE).write_bytes(canonical_csv(self.df))
        (self.root / gate.CELLS).write_bytes(canonical_csv(self.cells))


def _scale_matrix(m: dict, f) -> dict:
    """An encoded matrix with every numerator mapped by ``f`` (integers)."""
    return {**m, "rows": [" ".join(str(f(int(x))) for x in row.split(" ")) for row in m["rows"]]}


def _f_status(rep):
    k = rep.i(REQ_BRL)
    rep.df.loc[k, ["solver_status", "float_check", "exact_check"]] = [
        "infeasible", "fail: no solution", "fail: no solution to check"]


def _f_delete_and_promote(rep):
    rep.df = rep.df.drop(index=rep.i(REQ_CIRCLE))
    rep.df.loc[rep.i(KEPT_CIRCLE), "required"] = "yes"


def _f_promote(rep):
    rep.df.loc[rep.i(KEPT_BRL), "required"] = "yes"


def _f_relabel_kind(rep):
    rep.df.loc[rep.i(REQ_BRL), "kind"] = "truncation_qsr_passivity"


def _f_duplicate(rep):
    rep.df = pd.concat([rep.df, rep.df.loc[[rep.i(KEPT_BRL)]]], ignore_index=True)


def _f_gamma_text(rep):
    k = rep.i(REQ_BRL)
    g = rep.art(REQ_BRL)["text"]["gamma"]
    rep.df.loc[k, "certificate"] = rep.df.loc[k, "certificate"].replace(f"gamma = {g}", "gamma = 0.01")


def _f_margin_table(rep):
    rep.df.loc[rep.i(REQ_BRL), "margin"] = "0.5"


def _f_exact_count(rep):
    rep.df.loc[rep.i(REQ_BRL), "exact_check"] = "pass (5 matrices)"


def _f_failing_holds(rep):
    # a kept-mode LMI row that does not hold (so has no artefact), flagged as holding
    k = rep.df.index[(rep.df.holds == "no") & rep.df.kind.isin(["robust_stability", "bounded_real",
                                                                 "qsr_passivity", "circle_sector"])][0]
    rep.df.loc[k, ["holds", "solver_status", "float_check", "exact_check"]] = [
        "yes", "optimal", "pass", "pass (3 matrices)"]


def _f_missing(rep):
    rep.path(REQ_BRL).unlink()


def _f_garbage(rep):
    rep.path(REQ_BRL).write_text("{not json")


def _f_P(rep):
    a = rep.art(REQ_BRL)
    piece = a["proofs"]["main"]["pieces"][0]
    piece["values"]["P"] = _scale_matrix(piece["values"]["P"], lambda x: -x)
    rep.put(REQ_BRL, a, text=False)


def _f_gamma_consistent(rep):
    from fractions import Fraction

    from verify.certify import bounds, proofs

    a = rep.art(REQ_BRL)
    g = bounds.down(float(bounds.parse(a["text"]["gamma"])) / 2, 8)
    a["text"]["gamma"] = g.text
    for piece in a["proofs"]["main"]["pieces"]:
        piece["values"]["g"] = proofs.q_text(Fraction(g.value) ** 2)
    rep.put(REQ_BRL, a)


def _f_margin_consistent(rep):
    a = rep.art(REQ_BRL)
    a["margin"] = "1/10"
    rep.put(REQ_BRL, a, text=False)
    rep.df.loc[rep.i(REQ_BRL), "margin"] = "0.1"


def _f_another_controller(rep):
    # the corrected design's (true) bounded-real proof, filed as the optimised one's
    a = rep.art(OTHER_BRL)
    a["row"] = {**a["row"], "reading": KEPT_BRL[1], "controller": KEPT_BRL[2],
                "model": rep.df.loc[rep.i(KEPT_BRL), "model"]}
    rep.put(KEPT_BRL, a)
    rep.df.loc[rep.i(KEPT_BRL), ["margin", "exact_check"]] = rep.df.loc[rep.i(OTHER_BRL),
                                                                        ["margin", "exact_check"]].values


def _f_artefact_kind(rep):
    a = rep.art(REQ_BRL)
    a["row"]["kind"] = "bounded_real"
    rep.put(REQ_BRL, a, text=False)


def _f_model_relabel(rep):
    a = rep.art(REQ_BRL)
    n = RSTUDY.discretisation.n_modes  # the forged reports are the reduced study's
    assert f"N={n}" in a["row"]["model"]
    a["row"]["model"] = a["row"]["model"].replace(f"N={n}", "N=12")
    rep.put(REQ_BRL, a, text=False)
    rep.df.loc[rep.i(REQ_BRL), "model"] = a["row"]["model"]


def _f_data_more_stable(rep):
    # B scaled by 1/2: a smaller gain, so the proof still passes -- for another system
    a = rep.art(KEPT_BRL)
    piece = a["proofs"]["main"]["pieces"][0]
    piece["data"]["B"] = {**piece["data"]["B"], "den": str(2 * int(piece["data"]["B"]["den"]))}
    rep.put(KEPT_BRL, a, text=False)


def _f_nu(rep):
    a = rep.art(KEPT_QSR)
    a["proofs"]["main"]["pieces"][0]["values"]["nu"] = "1"  # a larger input excess: an easier supply
    rep.put(KEPT_QSR, a, text=False)


def _f_residual_index(rep):
    # delta, the v^2 weight of the residual's supply, ten times the proven index: an easier LMI
    a = rep.art(REQ_BRL)
    for piece in a["proofs"]["main"]["pieces"]:
        m = piece["values"]["Pi_lam"]
        last = m["rows"][-1].split(" ")
        last[-1] = str(10 * int(last[-1]))
        m["rows"][-1] = " ".join(last)
    rep.put(REQ_BRL, a, text=False)


def _f_sector(rep):
    from fractions import Fraction

    from verify.certify import proofs

    a = rep.art(KEPT_CIRCLE)
    a["text"]["k1"], a["text"]["k2"] = "-0.1", "0.1"
    v = a["proofs"]["main"]["pieces"][0]["values"]
    v["k1k2"], v["k1pk2"] = proofs.q_text(Fraction(-1, 100)), "0"
    rep.put(KEPT_CIRCLE, a)


def _f_gain(rep):
    a = rep.art(KEPT_QSR)
    a["text"]["gain"] = "1"
    rep.put(KEPT_QSR, a)


def _f_kappa(rep):
    a = rep.art(KEPT_CIRCLE)
    del a["proofs"]["kappa"]
    rep.put(KEPT_CIRCLE, a, text=False)


def _sampled_consistent(rep, a, row=SAMPLED):
    from verify.certify import bounds, proofs
    from verify.certify.rows import cell_table

    cells = a["proofs"]["main"]["cells"]
    a["text"]["cells"] = str(len(cells))
    a["margin"] = proofs.q_text(min(proofs.fraction(proofs.q_value(c["margin"])) for c in cells))
    rep.put(row, a)
    k = rep.i(row)
    rep.df.loc[k, "exact_check"] = f"pass ({len(cells)} cells)"
    rep.df.loc[k, "margin"] = bounds.down(proofs.fraction(proofs.q_value(a["margin"])), 3).text
    mine = ((rep.cells["controller"] == "hybrid") & (rep.cells["reading"] == "optimised")
            & (rep.cells["kind"] == row[0]))
    new = cell_table("hybrid", "optimised", cells, row[0]).astype(str)
    rep.cells = pd.concat([rep.cells[~mine], new], ignore_index=True)


def _f_cell_gap(rep):
    a = rep.art(SAMPLED)
    cells = a["proofs"]["main"]["cells"]
    del cells[len(cells) // 2]
    _sampled_consistent(rep, a)


def _f_cell_delta(rep):
    from fractions import Fraction

    from verify.certify import proofs

    a = rep.art(SAMPLED)
    c = a["proofs"]["main"]["cells"][1]
    c["delta"] = proofs.q_text(proofs.fraction(proofs.q_value(c["delta"])) * Fraction(1, 2))
    _sampled_consistent(rep, a)


def _f_cell_T(rep):
    # a cell whose T~ is another matrix (scaled: spectral radius smaller, proof easier)
    a = rep.art(SAMPLED)
    c = a["proofs"]["main"]["cells"][-1]
    c["T_hi"] = {**c["T_hi"], "den": str(2 * int(c["T_hi"]["den"]))}
    _sampled_consistent(rep, a)


def _f_every_mode_widened(rep):
    # one interval widened: a cell of the every-mode certificate claims twice its radius
    from verify.certify import proofs

    a = rep.art(EVERY)
    c = a["proofs"]["main"]["cells"][1]
    c["radius"] = proofs.q_text(proofs.q_value(c["radius"]) * 2)
    _sampled_consistent(rep, a, EVERY)


def _f_every_mode_tail(rep):
    # the tail claimed weaker coupled than the study's FE link (still a consistent small gain)
    from verify.certify import proofs

    a = rep.art(EVERY)
    t = a["proofs"]["main"]["cells"][1]["tail"]
    t["c"] = proofs.q_text(proofs.q_value(t["c"]) / 2)
    _sampled_consistent(rep, a, EVERY)


def _f_cells_table(rep):
    m = rep.cells.index[(rep.cells["controller"] == "hybrid") & (rep.cells["reading"] == "optimised")
                        & (rep.cells["kind"] == SAMPLED[0])][0]
    rep.cells.loc[m, "margin"] = "0.9"


FORGERIES = [
    ("solver status and re-checks failed, holds kept", _f_status, "says it holds but its checks do not"),
    ("required row deleted, another promoted", _f_delete_and_promote, "appears 0 time"),
    ("non-required row marked required", _f_promote, "marked required but is not in"),
    ("required row relabelled as another kind", _f_relabel_kind, "appears 0 time|appears 2 times"),
    ("a row duplicated", _f_duplicate, "appears 2 times"),
    ("gamma edited in the table text", _f_gamma_text, "not the one its proof renders"),
    ("margin edited in the table", _f_margin_table, "margin 0.5 is not the proved one"),
    ("exact_check count edited", _f_exact_count, "exact_check 'pass \\(5 matrices\\)'"),
    ("a failing row says it holds", _f_failing_holds, "has no proof artefact"),
    ("proof artefact deleted", _f_missing, "is missing"),
    ("proof artefact not JSON", _f_garbage, "not JSON"),
    ("decision matrix P edited", _f_P, "exact check fails"),
    ("gamma halved in table and proof", _f_gamma_consistent, "exact check fails"),
    ("margin raised in table and proof", _f_margin_consistent, "exact check fails"),
    ("another controller's proof filed here", _f_another_controller, "the model's|not the study's model's"),
    ("proof relabelled as another kind", _f_artefact_kind, "it is about"),
    ("model relabelled in table and proof", _f_model_relabel, "names the model"),
    ("QSR input excess nu changed", _f_nu, "nu is not the study's value"),
    ("residual index delta inflated", _f_residual_index, "Pi_lam is not the study's value"),
    ("sector narrowed in text and proof", _f_sector, "does not contain the exponential term's"),
    ("L2 gain understated", _f_gain, "not what rho implies"),
    ("kappa printed without its proof", _f_kappa, "prints kappa without its proof"),
    ("sampled cell removed (gap)", _f_cell_gap, "does not start where"),
    ("sampled cell delta halved", _f_cell_delta, "exact check fails|delta is below what the study"),
    ("sampled cell T~ replaced", _f_cell_T, "exact check fails|delta is below what the study"),
    ("every-mode cell interval widened", _f_every_mode_widened, "delta is below what the study"),
    ("every-mode tail constant understated", _f_every_mode_tail, "tail's constants b, c, d are below"),
    ("cells table edited", _f_cells_table, "sampled_cells.csv"),
]


@pytest.mark.parametrize(("what", "forge", "match"), FORGERIES, ids=[f[0] for f in FORGERIES])
def test_gate_fails_on_a_forged_report(forge_report, tmp_path, what, forge, match):
    import re
    import shutil

    dst = tmp_path / "forged"
    shutil.copytree(forge_report, dst)
    rep = Report(dst)
    forge(rep)
    rep.save()
    buf = io.StringIO()
    code = gate.verify_report(RSTUDY, dst, stream=buf, cache=GATE_CACHE)
    out = buf.getvalue()
    assert code == 1, f"{what}: the gate passed\n{out}"
    assert re.search(match, out), f"{what}: expected /{match}/ in\n{out}"


def test_a_proof_whose_data_were_edited_is_judged_on_the_studys_data(forge_report, tmp_path):
    """B halved in the artefact (still provable there): the gate proves it on the study's B instead.

    The proof's P and gamma are the stage's, which hold for the study's loop: the claim is
    true and is accepted -- the edited data are not what is judged. (A false claim posed on
    edited data is refused: tests/unit/test_gate_forgeries.py.)
    """
    import shutil

    dst = tmp_path / "edited"
    shutil.copytree(forge_report, dst)
    rep = Report(dst)
    _f_data_more_stable(rep)
    rep.save()
    buf = io.StringIO()
    assert gate.verify_report(RSTUDY, dst, stream=buf, cache=GATE_CACHE) == 0, buf.getvalue()[-3000:]


def test_check_with_a_refreshed_stamp_still_fails(forge_report, tmp_path):
    """The issue's case: the table forged and the stage's stamp refreshed to match it."""
    import hashlib
    import json
    import shutil

    from verify.__main__ import main

    dst = tmp_path / "forged"
    shutil.copytree(forge_report, dst)
    rep = Report(dst)
    _f_gamma_text(rep)
    rep.save()
    stamp = dst / ".stamps" / "certificates.json"
    st = json.loads(stamp.read_text())
    for rel in st["outputs"]:  # the forger refreshes every hash and the seal, so the runner sees no change
        st["outputs"][rel] = hashlib.sha256((dst / rel).read_bytes()).hexdigest()
    from verify.pipeline import runner as pipeline

    st["seal"] = pipeline._seal(pipeline.stage_key(pipeline.STAGES["certificates"], RSTUDY, dst), "certificates",
                                st["outputs"])
    stamp.write_text(json.dumps(st, indent=1, sort_keys=True) + "\n")
    before = (dst / gate.TABLE).read_bytes()
    assert main(["check", "--config", str(ROOT / "tests" / "data" / "reduced.toml"), "--out", str(dst)]) == 1
    assert (dst / gate.TABLE).read_bytes() == before  # the stage did not run again: the gate caught it


def test_stage_turns_a_missing_solver_into_rows_that_do_not_hold(monkeypatch):
    from design.controllers import make_controller
    from verify.pipeline.stages import certificates as sc

    monkeypatch.setattr(lmi, "SOLVERS", ("NO_SUCH_SOLVER", "SCS"))
    rigid = build_model(STUDY.plant, STUDY.disturbance, replace(STUDY.discretisation, n_modes=0))
    ctrl = make_controller(STUDY, "paper", "smc")
    rows = sc._kept_mode_rows(STUDY, rigid, "rigid", "paper/smc", ctrl, full=True)
    assert len(rows) == 4
    assert all(r["holds"] == "no" and "not installed" in r["certificate"] for r in rows)
    assert list(rows[0]) == sc.COLUMNS


def test_unbuildable_controller_gives_failed_rows_and_a_failing_gate(monkeypatch):
    # A synthesis that is not certified (as for a plant it was not scaled for)
    # must surface as rows with holds = no, never as a crash, and fail the gate.
    import io

    import verify.pipeline.stages.certificates as sc
    from design.params import study_from_dict
    from verify.pipeline.gate import evaluate

    real = sc.registry.build

    def fake(study, label, designs=None):
        if label.startswith("corrected/"):
            raise RuntimeError("H-infinity synthesis not certified: status 'solver error'")
        return real(study, label, designs)

    monkeypatch.setattr(sc.registry, "build", fake)
    study = study_from_dict({"discretisation": {"n_elements": 6, "n_modes": 1}})
    rows = pd.DataFrame(sc.certificate_rows(study))
    corr = rows[rows.reading == "corrected"]
    assert len(corr) > 0 and (corr.holds == "no").all()
    assert corr.certificate.str.contains("could not be built").all()
    # each failed row names the exception, and the failure stays with the controllers that
    # failed: the paper reading's rows are computed (no "could not be built") and were solved
    assert corr.certificate.str.contains("RuntimeError: H-infinity synthesis not certified").all()
    paper = rows[rows.reading == "paper"]
    assert len(paper) > 0 and not paper.certificate.str.contains("could not be built").any()
    kept = paper[~paper.kind.str.startswith("truncation_")]  # (truncation: refused, no damping)
    assert len(kept) > 0 and (kept.solver != "n/a").all()
    from verify.study.required import REQUIRED_KINDS

    req = rows[rows.required == "yes"]
    assert len(req) == sum(k.startswith("truncation_") for k in REQUIRED_KINDS)
    assert evaluate(rows[sc.COLUMNS].astype(str), stream=io.StringIO()) == 1


def test_proof_artefacts_are_deterministic_and_prove_their_rows():
    """Two runs of the same rows write the same bytes; each artefact re-checks on its own."""
    from design.controllers import make_controller
    from verify.certify import proofs
    from verify.pipeline.stages import certificates as sc

    rigid = build_model(STUDY.plant, STUDY.disturbance, replace(STUDY.discretisation, n_modes=0))
    ctrl = make_controller(STUDY, "corrected", "smc")
    a, b = {}, {}
    rows_a = sc._kept_mode_rows(STUDY, rigid, "rigid", "corrected/smc", ctrl, full=True, out=a)
    rows_b = sc._kept_mode_rows(STUDY, rigid, "rigid", "corrected/smc", ctrl, full=True, out=b)
    assert rows_a == rows_b and a == b
    held = [r for r in rows_a if r["holds"] == "yes"]
    assert len(a) == len(held) >= 3
    for data in a.values():
        art = proofs.loads(data)
        assert proofs.check_artefact(art).passed
        # every number of a proof is an exact rational (or a row of integers): no decimals
        assert all(re.fullmatch(r"-?\d+(/\d+)?|(-?\d+ )*-?\d+|[a-z_]+", leaf)
                   for leaf in _leaves(art["proofs"])), "a proof holds something not exact"


def _leaves(obj):
    if isinstance(obj, dict):
        for v in obj.values():
            yield from _leaves(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _leaves(v)
    elif isinstance(obj, str):
        yield obj
    elif obj is not None:
        yield str(obj)
