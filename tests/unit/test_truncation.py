"""The truncation-robust certificates and the residual bound (verify/certify/truncation.py), issue 9.

References, each independent of the code under test:

* brute force: the closed loop with many more modes (N + 20 on a fine mesh) and its
  eigenvalues over an alpha grid (numpy), for "the certificate covers the omitted modes";
* the KYP lemma in the frequency domain: the kept loop is dissipative w.r.t.
  v y_r + nu v^2 only if Re Y(jw) + nu > 0 for every w and alpha, Y the transfer function
  v -> y_r (python-control's frequency response), and its limit at w -> inf, the feedthrough
  -(c - b alpha) (the hub anti-damping, by hand from eq. 18);
* the sum rule sum_i theta_i^2 = (M^-1)_00 (mass-normalised modes; second method: a direct
  inverse of the FE mass matrix) and its continuum value 1/I_h; theta_0^2 = 1/J (rigid mode);
* Rayleigh-Ritz (FE frequencies bound the continuum's from above), interlacing with the
  clamped modes (one constraint, theta = 0), and the pinned characteristic determinant in the
  sinh/cosh basis evaluated in 256-bit ball arithmetic (python-flint arb), a second
  formulation of :func:`verify.certify.beam_exact.pinned_exact`;
* the FE participations and frequencies of *all* modes of a fine mesh, for the tail sum;
* python-control for the controller's rate impedance Z(jw) in Proposition 1, and eigenvalues
  of a model built here on another mesh for the computed growth rates;
* the issue's own measurement table (issue 9) for the truncation table's spectral abscissae.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import control
import flint
import numpy as np
import pytest

from design import registry
from design.controllers import RESIDUAL_OUTPUT, closed_loop_linear
from design.params import DiscretisationParams, load_config
from design.plant import _hub_beam, build_model, fe_matrices, pinned_modes, resolution_error
from verify.certify import lmi
from verify.certify import truncation as tr
from verify.certify.beam_exact import clamped_exact, pinned_exact
from verify.certify.exact import check_certificate
from verify.certify.norms import hinf_norm

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
STUDY = load_config("configs/paper.toml")  # zeta = 0.005 modal (the corrected reading's assumption)
STUDY0 = replace(STUDY, plant=STUDY.plant.undamped())
LABEL = "corrected/hybrid"  # the recommended design when these tests were written (issue 9)
D = STUDY.disturbance
GRID = np.linspace(D.alpha_min, D.alpha_max, 41)
PI0 = np.array([[0.0, 0.5], [0.5, 0.0]])  # v y_r over [y_r; v]
PNU = np.array([[0.0, 0.0], [0.0, 1.0]])  # nu v^2
BIG = DiscretisationParams(n_elements=96, n_modes=24)  # N + 20 modes on a fine mesh


def _abscissa(model, ctrl, grid=GRID) -> np.ndarray:
    return np.array([float(np.max(np.linalg.eigvals(closed_loop_linear(model, ctrl, a).A).real))
                     for a in grid])


def _port(model, ctrl, a) -> control.StateSpace:
    """Y(s): v -> y_r of the kept loop at alpha."""
    s = closed_loop_linear(model, ctrl, a, residual_port=True)
    i, o = list(s.input_labels).index("v"), list(s.output_labels).index(RESIDUAL_OUTPUT)
    return control.ss(s.A, s.B[:, [i]], s.C[[o], :], s.D[[o], [i]])


@pytest.fixture(scope="module")
def ctrl():
    return registry.build(STUDY, LABEL)


@pytest.fixture(scope="module")
def model():
    return registry.model_for(STUDY, LABEL)


@pytest.fixture(scope="module")
def certs(model, ctrl):
    return {c.kind: c for c in tr.certify(model, ctrl)}


@pytest.fixture(scope="module")
def port_poly(model, ctrl):
    return lmi.polytope_from_function(lambda a: closed_loop_linear(model, ctrl, a, residual_port=True),
                                      D.alpha_min, D.alpha_max, inputs=["v"],
                                      outputs=[RESIDUAL_OUTPUT], io_affine=True)


# --------------------------------------------------------------------------- 1. both ways
def test_certificate_refuses_the_recommended_design_without_damping():
    ctrl0 = registry.build(STUDY0, LABEL)
    model0 = registry.model_for(STUDY0, LABEL)
    assert model0.plant.zeta == 0.0
    rows = tr.certify(model0, ctrl0)
    assert [r.kind for r in rows] == list(tr.KINDS)
    for r in rows:
        assert not r.holds
        assert "does not hold" in r.text and "no structural damping" in r.text and "zeta=0" in r.text
        assert r.residual.delta == 0.0
    # the reason is genuine: the kept loop needs an index nu > 0 at high frequency (KYP), and a
    # lossless residual has index 0: Re Y(jw) -> -(c - b alpha_min) < 0 at alpha = -1
    Y = _port(model0, ctrl0, D.alpha_min)
    assert float(np.real(Y(1j * 1e7))) == pytest.approx(-(D.c - D.b * D.alpha_min), rel=1e-4)


def test_certificate_refuses_a_clamped_basis_model(ctrl):
    # the residual of a clamped-mode Ritz model is not the omitted modes: no proof is possible
    m = build_model(STUDY.plant, D, replace(STUDY.discretisation, basis="clamped"))
    r = tr.certify(m, ctrl, ("robust_stability",))[0]
    assert not r.holds and "clamped basis" in r.text


def test_certificate_accepts_the_damped_design_and_its_n12_loop_is_stable_with_margin(certs, ctrl):
    for kind in tr.KINDS:
        c = certs[kind]
        assert c.holds, c.text
        assert c.checked is not None and c.checked.exact.passed
        assert "zeta=0.005 modal" in c.text
    # independent: the N = 12 loop (mesh resolving mode 12) by eigenvalues over alpha
    m12 = build_model(STUDY.plant, D, DiscretisationParams(n_elements=72, n_modes=12))
    assert resolution_error(STUDY.plant, 72, 12) < 1e-4
    sa = _abscissa(m12, ctrl)
    assert float(np.max(sa)) < -0.02  # margin: measured -0.0295 (the slow mode, at alpha = -1)


def test_truncation_bounded_real_gamma_bounds_the_big_models_norm(certs, ctrl):
    gamma = certs["bounded_real"].value
    big = build_model(STUDY.plant, D, BIG)
    for a in (D.alpha_min, 0.0, D.alpha_max):
        s = closed_loop_linear(big, ctrl, a)
        we = control.ss(s.A, s.B[:, [0]], s.C[[0], :], s.D[[0], [0]])
        assert hinf_norm(we) < gamma  # python-control on 24 modes, under the certified bound


def test_robust_stability_index_is_tight(certs, port_poly):
    nu_star = certs["robust_stability"].value
    for f, ok in ((1 + 1e-2, True), (1 - 1e-2, False)):
        c = lmi.supply_certificate(port_poly, PI0, {"nu": PNU}, fixed={"nu": nu_star * f})
        assert check_certificate(c).holds is ok, (f, c.status)


def test_needed_index_is_the_hub_anti_damping_at_alpha_min(certs, model, ctrl, port_poly):
    nu_star = certs["robust_stability"].value
    anti = D.c - D.b * D.alpha_min  # 0.22 N m s/rad: the hub anti-damping at alpha = -1
    assert nu_star == pytest.approx(anti, rel=1e-4)
    # why: the feedthrough of v -> y_r is -(c - b alpha) (the derivative filter makes the
    # controller strictly proper in v), so the (2,2) block of the negated supply LMI is
    # nu - (c - b alpha) whatever P is: below `anti` no P exists at alpha = alpha_min
    np.testing.assert_allclose(port_poly.D, [[-anti]], rtol=1e-12)
    # KYP in the frequency domain: nu* = sup over alpha and w of -Re Y(jw), reached as w -> inf
    w = np.logspace(-2, 7, 2000)
    need = max(float(np.max(-np.real(_port(model, ctrl, a)(1j * w)))) for a in GRID[::4])
    assert need <= nu_star and need == pytest.approx(anti, rel=1e-5)


# --------------------------------------------------------------------------- the residual port
def _residual_modes(plant, ne: int, N: int, M: int):
    """Modes N+1..M of the FE model as a state space u -> theta_R' (q'' + 2 z w q' + w^2 q = theta_i u)."""
    w, V = pinned_modes(plant, ne, M)
    k = M - N
    A, B, C = np.zeros((2 * k, 2 * k)), np.zeros((2 * k, 1)), np.zeros((1, 2 * k))
    for j, i in enumerate(range(N + 1, M + 1)):
        z = plant.zeta  # modal damping
        A[2 * j, 2 * j + 1] = 1.0
        A[2 * j + 1, 2 * j], A[2 * j + 1, 2 * j + 1] = -w[i] ** 2, -2 * z * w[i]
        B[2 * j + 1, 0] = C[0, 2 * j + 1] = V[0, i]
    return A, B, C


@pytest.mark.parametrize("tau_f", [0.01, 0.0])
@pytest.mark.parametrize("zeta", [0.005, 0.0])
def test_residual_port_closed_by_the_omitted_modes_is_the_big_model(tau_f, zeta):
    # Second method: the N = 10 loop on the same mesh has exactly the kept loop's port closed by
    # modes 5..10 (v = R(s)(-y_r)); eigenvalues and the response w -> total hub rate must agree.
    st = replace(STUDY, simulation=replace(STUDY.simulation, derivative_tau=tau_f))
    c = registry.build(st, LABEL)
    plant = replace(STUDY.plant, zeta=zeta)
    ne, N, M = 40, 4, 10
    kept = build_model(plant, D, DiscretisationParams(n_elements=ne, n_modes=N))
    big = build_model(plant, D, DiscretisationParams(n_elements=ne, n_modes=M))
    AR, BR, CR = _residual_modes(plant, ne, N, M)
    for a in (D.alpha_min, 0.4):
        P = closed_loop_linear(kept, c, a, residual_port=True)
        iv, iw = list(P.input_labels).index("v"), list(P.input_labels).index("w")
        oy, ot = list(P.output_labels).index(RESIDUAL_OUTPUT), list(P.output_labels).index("theta_dot")
        Bv, Cy, Dyv = P.B[:, [iv]], P.C[[oy], :], P.D[oy, iv]
        Acl = np.block([[P.A, Bv @ CR], [-BR @ Cy, AR - Dyv * BR @ CR]])
        Bcl = np.vstack([P.B[:, [iw]], -BR * P.D[oy, iw]])
        Ccl = np.hstack([P.C[[ot], :], P.D[ot, iv] * CR])
        Bg = closed_loop_linear(big, c, a)
        e1 = np.linalg.eigvals(Acl)
        e2 = np.linalg.eigvals(Bg.A)
        assert len(e1) == len(e2)
        assert max(float(np.min(np.abs(e2 - x))) / max(1.0, abs(x)) for x in e1) < 1e-10
        G1 = control.ss(Acl, Bcl, Ccl, [[P.D[ot, iw]]])
        G2 = control.ss(Bg.A, Bg.B[:, [0]], Bg.C[[3], :], Bg.D[[3], [0]])
        for wf in (0.3, 50.0, 700.0):
            assert complex(G1(1j * wf)) == pytest.approx(complex(G2(1j * wf)), rel=1e-8)


# --------------------------------------------------------------------------- 2. the residual bound
@pytest.mark.parametrize("ne", [10, 24, 40])
def test_sum_rule_of_the_hub_participations(ne):
    p = STUDY.plant
    w, V = pinned_modes(p, ne, 2 * ne)  # every FE mode, rigid included
    assert V.shape == (1 + 2 * ne, 1 + 2 * ne)
    total = float(np.sum(V[0] ** 2))
    M, _ = _hub_beam(fe_matrices(p, ne))
    assert total == pytest.approx(float(np.linalg.inv(M)[0, 0]), rel=1e-9)  # (M^-1)_00, direct inverse
    assert total <= 1.0 / p.I_h  # the continuum's 1/I_h bounds the FE sum
    assert 1.0 / p.I_h - total < 5e-6 * (10 / ne) ** 2  # converges to it with the mesh
    assert V[0, 0] ** 2 == pytest.approx(1.0 / p.J_rigid, rel=1e-12)  # rigid mode: 1/J


def _pinned_det_arb(p, x: float) -> flint.arb:
    """Pinned boundary determinant in the sin, cos, sinh, cosh basis, 256-bit balls.

    y = A sin + B cos + C sinh + D cosh (beta x); y(0) = 0, EI y''(0) + I_h w^2 y'(0) = 0,
    y''(L) = 0, EI y'''(L) + m w^2 y(L) = 0, divided by EI beta^k (q = I_h beta^3 / rho,
    mu = m beta / rho).
    """
    old = flint.ctx.prec
    flint.ctx.prec = 256
    try:
        X = flint.arb(x)
        b = X / p.L
        q = flint.arb(p.I_h) * b**3 / flint.arb(p.rho)
        mu = flint.arb(p.m) * b / flint.arb(p.rho)
        s, c, sh, ch = X.sin(), X.cos(), X.sinh(), X.cosh()
        rows = [[0, 1, 0, 1], [q, -1, q, 1], [-s, -c, sh, ch],
                [-c + mu * s, s + mu * c, ch + mu * sh, sh + mu * ch]]
        return flint.arb_mat(rows).det()
    finally:
        flint.ctx.prec = old


def test_pinned_exact_roots_against_a_second_formulation_in_ball_arithmetic():
    p = STUDY.plant
    w = pinned_exact(p, 10)
    x = np.sqrt(w / math.sqrt(p.EI / p.rho)) * p.L  # beta L of each root
    for xk in x:
        lo, hi = _pinned_det_arb(p, xk * (1 - 1e-11)), _pinned_det_arb(p, xk * (1 + 1e-11))
        assert (lo < 0 and hi > 0) or (lo > 0 and hi < 0)  # a certified sign change: a root there


@pytest.mark.parametrize("case", ["quanser", "no_tip", "heavy_tip"])
def test_pinned_exact_on_other_links(case):
    base = STUDY.plant
    p = {"quanser": load_config("configs/quanser_rfl.toml").plant, "no_tip": replace(base, m=0.0),
         "heavy_tip": replace(base, m=2e3)}[case]
    w = pinned_exact(p, 8)
    x = np.sqrt(w / math.sqrt(p.EI / p.rho)) * p.L
    for xk in x:  # a certified root of the sinh/cosh determinant at each
        lo, hi = _pinned_det_arb(p, xk * (1 - 1e-10)), _pinned_det_arb(p, xk * (1 + 1e-10))
        assert (lo < 0 and hi > 0) or (lo > 0 and hi < 0)
    cl = clamped_exact(p, 9)
    assert np.all(cl[:8] <= w * (1 + 1e-12)) and np.all(w <= cl[1:] * (1 + 1e-12))  # interlacing
    w_fe = pinned_modes(p, 60, 8)[0][1:]
    assert np.all(w <= w_fe * (1 + 1e-7))  # Rayleigh-Ritz, up to the float floor of the FE solve
    np.testing.assert_allclose(w_fe, w, rtol=5e-5)


@pytest.mark.parametrize("N", [0, 4, 8])
def test_omega_next_rayleigh_ritz_and_interlacing(N):
    p = STUDY.plant
    rb = tr.residual_bound(p, N, 24)
    w_fe24 = float(pinned_modes(p, 24, N + 1)[0][N + 1])
    # the enclosure's lower end; the float eigen-solve is itself good to ~1e-8 relative (below)
    assert rb.omega_next == pytest.approx(w_fe24, rel=1e-8)
    w_exact = float(pinned_exact(p, N + 1)[N])
    # Rayleigh-Ritz: every FE mesh's omega_{N+1} is above the continuum's, and converges to it.
    # The float eigen-solve of the FE model is itself good to ~1e-8 relative for the lowest mode
    # only (96 elements put mode 1 at 4.6338917520 against the exact 4.6338917696, confirmed by
    # the ball-arithmetic determinant: K spans ~1e10), hence the allowance and the coarse meshes.
    errs = []
    for ne in (12, 24, 48):
        w_fe = float(pinned_modes(p, ne, N + 1)[0][N + 1])
        assert w_exact <= w_fe * (1 + 1e-8)
        errs.append(w_fe - w_exact)
    assert float(pinned_modes(p, 96, N + 1)[0][N + 1]) == pytest.approx(w_exact, rel=1e-5)
    if N > 0:  # above the float floor the FE error falls with the mesh (h^4 for Hermite cubics)
        assert errs[0] > errs[1] > errs[2] > 0
    # interlacing (hub released = one constraint removed): clamped_{N+1} <= pinned_{N+1} <= clamped_{N+2}
    cl = clamped_exact(p, N + 2)
    assert cl[N] <= w_exact <= cl[N + 1]


@pytest.mark.parametrize("N", [4, 8])
def test_fe_tail_is_below_the_proven_bound(N):
    p = STUDY.plant
    z = p.zeta
    ne = 24
    rb = tr.residual_bound(p, N, ne)
    w, V = pinned_modes(p, ne, 2 * ne)  # every mode of the mesh, by the float eigen-solver
    th2 = V[0] ** 2
    tail = float(np.sum(th2[N + 1:] / (2 * z * w[N + 1:])))  # 1/delta of the FE residual itself
    assert tail <= 1.0 / rb.delta <= tail * (1 + 1e-5)  # proven, and tight (6 printed digits)
    assert float(np.sum(th2[N + 1:])) <= rb.participation_sum <= float(np.sum(th2[N + 1:])) * (1 + 1e-5)
    # the sum rule of earlier versions is a far weaker proof (issue 19: ~7800 times at N = 4)
    assert rb.tail_estimate == pytest.approx(1 / p.I_h - 1 / p.J_rigid, rel=1e-15)
    assert rb.delta > 1000 * rb.delta_estimate
    assert rb.delta_estimate == pytest.approx(2 * z * rb.omega_next / rb.tail_estimate, rel=1e-12)


def test_delta_is_linear_in_zeta_for_modal_damping():
    p = STUDY.plant
    ds = {z: tr.residual_bound(replace(p, zeta=z), 4).delta for z in (1e-4, 1e-3, 5e-3, 2e-2)}
    ratios = [d / z for z, d in ds.items()]
    np.testing.assert_allclose(ratios, ratios[0], rtol=1e-5)  # up to the 6 printed digits
    assert tr.residual_bound(p.undamped(), 4).delta == 0.0
    # Kelvin-Voigt: zeta_i = zeta omega_i / omega_1, the float eigen-solve's sum as the reference
    kv = replace(p, damping_model="kelvin_voigt")
    rb = tr.residual_bound(kv, 4)
    w, V = pinned_modes(kv, 24, 48)
    w1 = float(pinned_modes(kv, 24, 1)[0][1])
    zk = np.minimum(kv.zeta * w[5:] / w1, 1 - 1e-9)
    want = 1.0 / float(np.sum(V[0, 5:] ** 2 / (2 * zk * w[5:])))
    assert want * (1 - 1e-5) <= rb.delta <= want
    assert "Kelvin-Voigt" in rb.damping


def test_residual_bound_bad_input():
    with pytest.raises(ValueError, match="n_modes must be >= 0"):
        tr.residual_bound(STUDY.plant, -1)


# --------------------------------------------------------------------------- 3. brute force
@pytest.mark.parametrize("zeta", [0.005, 0.001])
def test_big_model_is_stable_wherever_the_certificate_for_n4_holds(zeta, ctrl):
    plant = replace(STUDY.plant, zeta=zeta)
    model = build_model(plant, D, STUDY.discretisation)
    rs = tr.certify(model, ctrl, ("robust_stability",))[0]
    assert rs.holds, rs.text
    big = build_model(plant, D, BIG)
    assert float(np.max(_abscissa(big, ctrl))) < 0.0


def test_tiny_damping_is_now_certified_and_the_big_model_is_stable(ctrl):
    # zeta = 1e-4: with the sum rule delta was 0.0988 < nu* = 0.22 (refused, issue 9); every FE mode
    # enclosed gives delta ~ 770: certified, and the 24-mode loop is indeed stable (max Re < -0.01 1/s)
    plant = replace(STUDY.plant, zeta=1e-4)
    model = build_model(plant, D, STUDY.discretisation)
    rs = tr.certify(model, ctrl, ("robust_stability",))[0]
    assert rs.holds, rs.text
    assert rs.residual.delta_estimate < D.c - D.b * D.alpha_min < rs.residual.delta
    big = build_model(plant, D, BIG)
    assert float(np.max(_abscissa(big, ctrl))) < -0.01


def test_damping_below_the_margin_is_refused_naming_why(ctrl):
    # zeta = 1e-9: below this design's damping margin (its modes 6.. grow at ~2e-6 1/s undamped,
    # damped at zeta omega_6 ~ 9e-7 1/s here); the refusal names a condition and an alpha, never a
    # bare solver status, and the 24-mode loop is unstable there (justified)
    plant = replace(STUDY.plant, zeta=1e-9)
    model = build_model(plant, D, STUDY.discretisation)
    rs = tr.certify(model, ctrl, ("robust_stability",))[0]
    why = rs.text.split("does not hold")[1]
    assert not rs.holds and "alpha =" in why
    assert not why.strip(": ").startswith("the supply LMI")  # not only the solver's status
    big = build_model(plant, D, BIG)
    assert float(np.max(_abscissa(big, ctrl))) > 0.0


def test_undamped_big_model_is_indeed_unstable(ctrl):
    # zeta = 0 is refused (test above); the refusal is justified: N + 20 modes, unstable at alpha = -1
    big = build_model(STUDY.plant.undamped(), D, BIG)
    sa = _abscissa(big, ctrl, np.array([D.alpha_min, 0.0]))
    assert sa[0] > 1e-6  # issue 9 measured +1.98e-6 1/s (mode 6, 861 rad/s)


# --------------------------------------------------------------------------- 6. Proposition 1
def _rate_impedance_control(ctrl):
    """Z(s) = K(s)/s with K: theta_m -> -tau, from python-control (filter s/(tau_f s + 1))."""
    lin = ctrl.linear
    Gk = control.ss(lin.Ak, lin.Bk, lin.Ck, lin.Dk)
    F = control.tf([1.0, 0.0], [ctrl.derivative_tau, 1.0])
    K = -(Gk[0, 0] + Gk[0, 1] * F)
    return lambda s: complex(K(s)) / s


@pytest.fixture(scope="module")
def growth(ctrl):
    return {z: tr.growth_by_mode(STUDY, ctrl, replace(STUDY.plant, zeta=z), D.alpha_min, 10)
            for z in (0.0, 0.005)}


@pytest.mark.parametrize("zeta", [0.0, 0.005])
def test_proposition_1_prediction_matches_the_eigenvalues_for_high_modes(growth, zeta):
    df = growth[zeta]
    hi = df[df["mode"] >= 5]
    rel = np.abs(hi.growth_computed_1_s - hi.growth_predicted_1_s) / np.abs(hi.growth_computed_1_s)
    assert float(rel.max()) < 0.03  # measured 1.9 % at mode 5, zeta = 0; < 1e-7 at zeta = 0.005


def test_proposition_1_inputs_from_independent_computations(growth, ctrl):
    df = growth[0.0]
    Z = _rate_impedance_control(ctrl)
    for _, row in df.iterrows():
        assert row.re_Z == pytest.approx(Z(1j * row.omega_rad_s).real, rel=1e-9)
    # computed growth rates: eigenvalues of a loop built here on another mesh
    m = build_model(STUDY.plant.undamped(), D, DiscretisationParams(n_elements=150, n_modes=10))
    ev = np.linalg.eigvals(closed_loop_linear(m, ctrl, D.alpha_min).A)
    for _, row in df[df["mode"] >= 5].iterrows():
        lam = ev[int(np.argmin(np.abs(ev - 1j * row.omega_rad_s)))]
        assert lam.real == pytest.approx(row.growth_computed_1_s, rel=1e-3)


def test_proposition_1_undamped_modes_grow_from_mode_6(growth):
    df = growth[0.0]
    g = dict(zip(df["mode"], df["growth_computed_1_s"], strict=True))
    i0 = min(i for i in g if all(g[j] > 0 for j in g if j >= i))
    assert i0 == 6  # modes 6.. grow (issue 9: N = 6 is the first unstable truncation)
    assert g[5] < 0
    d5 = growth[0.005]
    assert float(d5["growth_computed_1_s"].max()) < 0  # zeta = 0.005 damps every mode


# --------------------------------------------------------------------------- the table
def test_truncation_table_against_the_issue_measurements(ctrl):
    df = tr.truncation_table(STUDY, {LABEL: ctrl}, {"corrected": STUDY.plant.undamped()}, modes=(4, 6),
                             n_grid=41, sampled=False)
    assert list(df.columns) == tr.TRUNCATION_COLUMNS
    r4, r6 = df.iloc[0], df.iloc[1]
    # issue 9's table: N = 4 max Re -9.885e-5, stable; N = 6 +1.98e-6, unstable for alpha in [-1, -0.544]
    assert r4.max_re_1_s == pytest.approx(-9.885e-5, rel=1e-3) and r4.unstable_alpha == "none"
    assert r6.max_re_1_s == pytest.approx(1.98e-6, rel=1e-2) and r6.unstable_alpha.startswith("[-1, -0.5")
    assert r4.omega_N_rel_error < 1e-6 and r6.omega_N_rel_error < 1e-6
    # the refined maximum is at least the grid maximum of our own scan
    m6 = build_model(STUDY.plant.undamped(), D, DiscretisationParams(n_elements=int(r6.n_elements),
                                                                      n_modes=6))
    assert r6.max_re_1_s >= float(np.max(_abscissa(m6, ctrl))) - 1e-15


def test_the_recommended_designs_certified_damping_is_within_3x_of_its_true_margin():
    # issue 19: with the sum rule the optimised hybrid was refused below zeta = 8e-4 while its
    # 16-mode loop is stable down to zeta = 5.1e-5; every FE mode enclosed brings the two together.
    # The design values are those of the default report (any values give a design to test).
    values = {"gain": 1.05883, "hinf_scale": 0.286558, "k_ratio": 15.2187, "lam": 0.920382,
              "observer_bandwidth": 15.7651, "g_eq": 1.0}
    ctrl = registry.build(STUDY, "optimised/hybrid", {"designs": {"optimised/hybrid": values}})
    plant = registry.plant_for(STUDY, "optimised/hybrid")
    steps = 6  # a bracket of relative width (5e-3 / 1e-8)^(1/64) = 1.23
    cert, true = tr.damping_margins(STUDY, ctrl, plant, 4, steps=steps)
    width = (plant.zeta / 1e-8) ** (1 / 2**steps)
    assert 3e-5 < true < 1e-4  # the issue's bisection: 5.1e-5
    assert cert >= true / width  # sound: nothing is certified where the loop is unstable
    assert cert <= 3 * true  # and tight
