"""The general supply-rate LMI (``verify.certify.lmi.supply_certificate``, condition ``"supply"``).

Every reference is independent of the supply code:

* closed-form H-infinity norms (the resonance peak 1 / (2 zeta sqrt(1 - zeta^2))
  of a second-order system; the norm of a diagonal system is the largest of its
  entries' DC gains), python-control's H-infinity norm through
  :func:`verify.certify.norms.hinf_norm`, and the separate bounded-real LMI
  :func:`verify.certify.lmi.bounded_real` (its own condition ``"bounded_real"``);
* passivity indices from the real part of the frequency response (KYP lemma:
  a stable SISO G is dissipative w.r.t. u y + nu u^2 iff Re G(jw) + nu > 0 for
  every w including infinity), in closed form;
* for the alpha-varying output: the alpha^2 term of the supply LMI, evaluated by hand
  at the vertices and at the midpoint for a fixed P;
* the exact rational re-check (:func:`verify.certify.exact.check_certificate`), against a
  perturbed P;
* for ``qsr_ifofp`` on a polytope whose C varies: the dissipation inequality at the interior
  point alpha = 0 written out by hand (no storage exists there), against the vertex certificate.
"""

from __future__ import annotations

import math
import warnings

import control
import numpy as np
import pytest

from verify.certify import exact, lmi
from verify.certify.lmi import CONDITIONS, FloatOps, NotAffineError
from verify.certify.norms import hinf_norm

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
CLARABEL = ("CLARABEL",)


# --------------------------------------------------------------------------- helpers
def _brl_supply(p: int, m: int) -> tuple[np.ndarray, np.ndarray]:
    """Pi0 = diag(-I_p, 0_m) and Pi_g = diag(0_p, I_m): s = g |u|^2 - |y|^2, g = gamma^2."""
    Pi0 = np.zeros((p + m, p + m))
    Pi0[:p, :p] = -np.eye(p)
    Pg = np.zeros((p + m, p + m))
    Pg[p:, p:] = np.eye(m)
    return Pi0, Pg


def _passivity_supply(nu_sign: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """SISO: Pi0 = [[0, 1/2], [1/2, 0]] (u y) and Pi_nu = [[0, 0], [0, nu_sign]] (nu u^2)."""
    return np.array([[0.0, 0.5], [0.5, 0.0]]), np.array([[0.0, 0.0], [0.0, nu_sign]])


def _gamma_of(cert) -> float:
    assert cert.solver_ok, cert.reason
    return math.sqrt(cert.bound)


def _second_order(wn: float, z: float) -> control.StateSpace:
    return control.ss(control.tf([wn**2], [1.0, 2 * z * wn, wn**2]))


# --------------------------------------------------------------------------- bounded-real supply
@pytest.mark.parametrize("wn,z", [(3.0, 0.2), (1.0, 0.05)])
def test_bounded_real_supply_gives_the_norm_three_ways(wn, z):
    G = _second_order(wn, z)
    ref = 1.0 / (2 * z * math.sqrt(1 - z * z))  # closed form: resonance peak of wn^2/(s^2+2 z wn s+wn^2)
    poly = lmi.single_system(G)
    Pi0, Pg = _brl_supply(1, 1)
    c = lmi.supply_certificate(poly, Pi0, {"g": Pg}, variables=["g"], objective=("min", "g"),
                               upper={"g": 1e8}, solvers=CLARABEL, start=1.0)
    gamma_supply = _gamma_of(c)
    gamma_brl = lmi.bounded_real(poly, solvers=CLARABEL).bound  # second LMI, its own condition
    gamma_pc = hinf_norm(G)  # python-control (third method)
    assert gamma_pc == pytest.approx(ref, rel=1e-6)
    assert gamma_supply >= ref * (1 - 1e-6)  # a certified bound is an upper bound
    assert gamma_supply == pytest.approx(ref, rel=2e-3)
    assert gamma_supply == pytest.approx(gamma_brl, rel=2e-3)
    assert exact.check_certificate(c).holds


def test_bounded_real_supply_is_tight_on_a_mimo_system():
    # diag(1/(s+1), 2/(s+4)): ||G||_inf = max(1, 1/2) = 1 (closed form: each entry peaks at w = 0)
    G = control.ss(np.diag([-1.0, -4.0]), np.eye(2), np.diag([1.0, 2.0]), np.zeros((2, 2)))
    assert hinf_norm(G) == pytest.approx(1.0, rel=1e-6)
    poly = lmi.single_system(G)
    Pi0, Pg = _brl_supply(2, 2)
    for f, ok in ((1.01, True), (0.99, False)):
        c = lmi.supply_certificate(poly, Pi0, {"g": Pg}, fixed={"g": (1.0 * f) ** 2}, solvers=CLARABEL)
        assert exact.check_certificate(c).holds is ok, (f, c.status)


# --------------------------------------------------------------------------- passivity supply
def test_passivity_supply_on_a_positive_real_system_and_its_tight_index():
    # G = (s + 2)/(s + 1): Re G(jw) = (2 + w^2)/(1 + w^2) in (1, 2], inf = 1 at w -> inf
    # (closed form), so u y - nu u^2 is a supply exactly for nu < 1 (input-strict passivity index 1)
    G = control.ss(control.tf([1.0, 2.0], [1.0, 1.0]))
    poly = lmi.single_system(G)
    Pi0, Pnu = _passivity_supply(-1.0)
    c = lmi.supply_certificate(poly, Pi0, {"nu": Pnu}, fixed={"nu": 0.0}, solvers=CLARABEL)
    assert exact.check_certificate(c).holds  # passive (u y)
    for nu, ok in ((0.99, True), (1.01, False)):
        c = lmi.supply_certificate(poly, Pi0, {"nu": Pnu}, fixed={"nu": nu}, solvers=CLARABEL)
        assert exact.check_certificate(c).holds is ok, (nu, c.status)
    best = lmi.supply_certificate(poly, Pi0, {"nu": Pnu}, variables=["nu"], objective=("max", "nu"),
                                  upper={"nu": 10.0}, solvers=CLARABEL, start=0.5)
    assert best.bound == pytest.approx(1.0, rel=1e-2) and best.bound < 1.0


def test_passivity_supply_on_a_non_passive_system_fails_and_its_shortage_is_the_closed_form():
    # G = 1/(s + 1)^2: Re G(jw) = (1 - w^2)/(1 + w^2)^2, minimum -1/8 at w^2 = 3 (closed form):
    # not passive; dissipative w.r.t. u y + nu u^2 exactly for nu > 1/8
    G = control.ss(control.tf([1.0], [1.0, 2.0, 1.0]))
    w = np.linspace(0, 20, 200001)
    assert float(np.min(np.real(G(1j * w)))) == pytest.approx(-1 / 8, rel=1e-6)  # second look
    poly = lmi.single_system(G)
    Pi0, Pnu = _passivity_supply(+1.0)
    for nu, ok in ((1e-3, False), (0.125 * 0.99, False), (0.125 * 1.01, True)):
        c = lmi.supply_certificate(poly, Pi0, {"nu": Pnu}, fixed={"nu": nu}, solvers=CLARABEL)
        assert exact.check_certificate(c).holds is ok, (nu, c.status)
    need = lmi.supply_certificate(poly, Pi0, {"nu": Pnu}, variables=["nu"], objective=("min", "nu"),
                                  upper={"nu": 10.0}, solvers=CLARABEL, start=1.0)
    assert need.bound == pytest.approx(0.125, rel=1e-2) and need.bound > 0.125


# --------------------------------------------------------------------------- alpha-varying B, C, D
def _varying_output_poly() -> lmi.Polytope:
    """x' = -x + u, y = (1 + alpha) x, alpha in [0, 1]: ||G_alpha||_inf = 1 + alpha (closed form)."""
    def fn(a):
        return control.ss([[-1.0]], [[1.0]], [[1.0 + a]], [[0.0]])
    return lmi.polytope_from_function(fn, 0.0, 1.0, io_affine=True, name="y = (1+alpha) x")


def test_polytope_from_function_with_io_affine_interpolates_every_matrix():
    def fn(a):  # B, C, D all affine in alpha
        return control.ss([[-2.0 + a, 1.0], [0.0, -3.0]], [[1.0], [a]], [[1.0 + 2 * a, -a]], [[0.5 * a]])
    with pytest.raises(NotAffineError, match="depends on alpha"):
        lmi.polytope_from_function(fn, -1.0, 1.0)  # io_affine=False refuses varying B, C, D
    poly = lmi.polytope_from_function(fn, -1.0, 1.0, io_affine=True)
    assert poly.io_varies and poly.B_hi is not None and poly.C_hi is not None and poly.D_hi is not None
    rng = np.random.default_rng(0)
    for a in rng.uniform(-1, 1, 5):
        want = fn(a)
        for got, ref in zip(poly.matrices(a), (want.A, want.B, want.C, want.D), strict=True):
            np.testing.assert_allclose(got, ref, rtol=0, atol=1e-14)
    # a C quadratic in alpha is not affine, with or without io_affine
    with pytest.raises(NotAffineError, match="not affine"):
        lmi.polytope_from_function(lambda a: control.ss([[-1.0]], [[1.0]], [[1.0 + a * a]], [[0.0]]),
                                   -1.0, 1.0, io_affine=True)


def test_supply_with_positive_output_weight_on_a_varying_output_is_refused():
    poly = _varying_output_poly()
    Pi = np.array([[1.0, 0.0], [0.0, 0.5]])  # Q = +1 on the alpha-dependent output
    with pytest.raises(NotAffineError, match="not convex in alpha"):
        lmi.supply_certificate(poly, Pi, solvers=CLARABEL)
    # a variable with a Q term of either sign is refused too (its sign is not known) ...
    Pq = np.array([[-1.0, 0.0], [0.0, 0.0]])
    with pytest.raises(NotAffineError):
        lmi.supply_certificate(poly, np.diag([0.0, 1.0]), {"q": Pq}, variables=["q"],
                               solvers=CLARABEL)
    # ... but a positive multiplier of a Q <= 0 term is accepted (below)


def test_why_q_positive_must_be_refused_vertices_pass_and_the_midpoint_fails():
    # Independent of the code's check: for x' = -x + u, y = c x and P = p = 1, the negated
    # supply LMI with Pi = diag(1, r), s = c^2 x^2 + r u^2, is [[2p + c^2, -p], [-p, r]] (by hand:
    # -(2 p (-x^2 + x u) - c^2 x^2 - r u^2)). With C(alpha) = alpha on [-1, 1] and r = 0.4 it is positive definite at
    # alpha = +-1 (det 3 * 0.4 - 1 = 0.2) and not at alpha = 0 (det 0.8 - 1 = -0.2):
    # the vertices do not prove the interior when Q > 0.
    for c, ok in ((-1.0, True), (1.0, True), (0.0, False)):
        poly = lmi.single_system(control.ss([[-1.0]], [[1.0]], [[c]], [[0.0]]), coords="none")
        vals = {"P": np.array([[1.0]]), "Pi0": np.diag([1.0, 0.4])}
        conds = CONDITIONS["supply"](FloatOps, poly.data(), vals)
        M = [m for lab, m, _ in conds if "supply LMI" in lab][0]
        np.testing.assert_allclose(M, [[2 + c * c, -1.0], [-1.0, 0.4]], atol=1e-14)
        assert (float(np.linalg.eigvalsh(M)[0]) > 0) is ok


def test_supply_with_nonpositive_output_weight_on_a_varying_output_is_accepted():
    poly = _varying_output_poly()
    Pi0, Pg = _brl_supply(1, 1)  # Q = -1 <= 0: convex in alpha
    c = lmi.supply_certificate(poly, Pi0, {"g": Pg}, variables=["g"], objective=("min", "g"),
                               upper={"g": 1e6}, solvers=CLARABEL, start=1.0)
    gamma = _gamma_of(c)
    ref = max(hinf_norm(poly.ss(a)) for a in np.linspace(0.0, 1.0, 11))  # python-control; = 2 at alpha = 1
    assert ref == pytest.approx(2.0, rel=1e-6)
    assert gamma >= ref * (1 - 1e-6) and gamma == pytest.approx(2.0, rel=2e-3)
    assert exact.check_certificate(c).holds
    # tight: a fixed gamma 1 % below the worst member fails, 1 % above holds
    for f, ok in ((1.01, True), (0.99, False)):
        cf = lmi.supply_certificate(poly, Pi0, {"g": Pg}, fixed={"g": (2.0 * f) ** 2}, solvers=CLARABEL)
        assert exact.check_certificate(cf).holds is ok
    # a positive multiplier on a Q <= 0 term is accepted as well
    cm = lmi.supply_certificate(poly, np.diag([0.0, 4.5]), {"lam": np.diag([-1.0, 0.0])},
                                variables=["lam"], positive=["lam"], upper={"lam": 10.0},
                                solvers=CLARABEL)
    assert exact.check_certificate(cm).holds  # lam = 1 works: 4.5 u^2 - y^2 with gamma = 2 < 2.12


def test_supply_over_an_alpha_interval_bounds_every_member():
    # A(alpha) = [[0, 1], [-4, -(1 + alpha)]], alpha in [0, 1]: the BRL supply's gamma bounds
    # every member's norm (python-control on a grid)
    def fn(a):
        return control.ss([[0.0, 1.0], [-4.0, -(1.0 + a)]], [[0.0], [1.0]], [[4.0, 0.0]], [[0.0]])
    poly = lmi.polytope_from_function(fn, 0.0, 1.0)
    Pi0, Pg = _brl_supply(1, 1)
    c = lmi.supply_certificate(poly, Pi0, {"g": Pg}, variables=["g"], objective=("min", "g"),
                               upper={"g": 1e6}, solvers=CLARABEL, start=1.0)
    gamma = _gamma_of(c)
    worst = max(hinf_norm(fn(a)) for a in np.linspace(0, 1, 21))
    # zeta = 1/4 at alpha = 0: peak 1/(2 zeta sqrt(1 - zeta^2)) = 2.0656 (closed form)
    assert worst == pytest.approx(1 / (2 * 0.25 * math.sqrt(1 - 0.0625)), rel=1e-6)
    assert gamma >= worst * (1 - 1e-6)
    assert exact.check_certificate(c).holds


# --------------------------------------------------------------------------- exact re-check
def test_exact_check_of_a_supply_certificate_passes_and_fails_when_p_is_perturbed():
    G = _second_order(3.0, 0.2)
    ref = 1.0 / (2 * 0.2 * math.sqrt(1 - 0.04))  # closed form
    poly = lmi.single_system(G)
    Pi0, Pg = _brl_supply(1, 1)
    c = lmi.supply_certificate(poly, Pi0, {"g": Pg}, fixed={"g": (ref * 1.01) ** 2}, solvers=CLARABEL)
    chk = exact.check_certificate(c)
    assert chk.holds and chk.exact.n_matrices == 2  # P and the supply LMI
    P = np.asarray(c.variables["P"])
    w, V = np.linalg.eigh(P)
    # perturbation 1: P indefinite along its weakest direction -> the "P" matrix fails
    Pbad = P - 2.02 * w[0] * np.outer(V[:, 0], V[:, 0])
    bad = lmi.Certificate(**{**c.__dict__, "variables": {**c.variables, "P": Pbad}})
    r = exact.exact_check(bad)
    assert not r.passed and r.reason.startswith("P:")
    # perturbation 2: P > 0 but scaled 10x -> the storage no longer fits the supply
    big = lmi.Certificate(**{**c.__dict__, "variables": {**c.variables, "P": 10.0 * P}})
    assert float(np.linalg.eigvalsh(10 * P)[0]) > 0
    r = exact.exact_check(big)
    assert not r.passed and "supply LMI" in r.reason
    # perturbation 3: the claimed gamma^2 lowered below the norm
    low = lmi.Certificate(**{**c.__dict__, "params": {**c.params, "g": (ref * 0.99) ** 2}})
    assert not exact.exact_check(low).passed


def test_bad_supply_arguments_are_refused():
    poly = lmi.single_system(control.tf([1.0], [1.0, 1.0]))
    Pi0, Pg = _brl_supply(1, 1)
    with pytest.raises(ValueError, match="neither fixed nor variables"):
        lmi.supply_certificate(poly, Pi0, {"g": Pg}, solvers=CLARABEL)
    with pytest.raises(ValueError, match="symmetric"):
        lmi.supply_certificate(poly, np.array([[0.0, 1.0], [0.0, 0.0]]), solvers=CLARABEL)
    with pytest.raises(ValueError, match="shape"):
        lmi.supply_certificate(poly, np.eye(3), solvers=CLARABEL)
    with pytest.raises(ValueError, match="positive must name variables"):
        lmi.supply_certificate(poly, Pi0, {"g": Pg}, fixed={"g": 1.0}, positive=["g"], solvers=CLARABEL)
    with pytest.raises(ValueError, match="objective variable"):
        lmi.supply_certificate(poly, Pi0, {"g": Pg}, fixed={"g": 1.0}, objective=("min", "g"),
                               solvers=CLARABEL)


def _unstable_varying_output_poly() -> lmi.Polytope:
    """x' = x + u (A = 1, unstable), y = alpha x, alpha in [-1, 1] (C varies: -1 -> 1)."""
    return lmi.polytope([[1.0]], [[1.0]], [[1.0]], [[-1.0]], [[0.0]], -1.0, 1.0, C_hi=[[1.0]])


def test_ifofp_supply_with_negative_rho_is_false_in_the_interior():
    # Reference by hand: at alpha = 0 the output is 0, the supply s = y u - rho y^2 + nu u^2 is
    # nu u^2, and V = p x^2 gives V' - s = 2 p x^2 + 2 p x u - nu u^2 > 0 at u = 0 for every p > 0:
    # no storage proves dissipativity at alpha = 0, whatever rho is.
    for p in (1e-3, 1.0, 1e3):
        M0 = np.array([[2 * p, p], [p, -1.0]])  # V' - s at alpha = 0, nu = 1
        assert float(np.linalg.eigvalsh(M0)[-1]) > 0
    # at the vertices alpha = +-1, rho = -10 leaves room: [[2p + rho, p -+ 1/2], [., -1]] < 0 at p = 1
    for a in (-1.0, 1.0):
        Mv = np.array([[2 * 1.0 + (-10.0) * a * a, 1.0 - a / 2], [1.0 - a / 2, -1.0]])
        assert float(np.linalg.eigvalsh(Mv)[-1]) < 0


@pytest.mark.parametrize("rho", [-10.0, None])
def test_ifofp_with_varying_output_and_negative_rho_is_not_certified(rho):
    poly = _unstable_varying_output_poly()
    try:
        c = lmi.passivity_indices(poly, nu=1.0, rho=rho, solvers=CLARABEL)
    except NotAffineError:
        return  # refused: correct
    assert not exact.check_certificate(c).holds  # today: holds (rho = -10, or the maximum -0.25)
