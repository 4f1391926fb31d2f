"""The hub-beam model against independent references (issue 2)."""

from __future__ import annotations

import math

import control
import numpy as np
import pytest
from scipy.optimize import brentq

from design.params import ConfigError, DiscretisationParams, DisturbanceParams, PlantParams, Study, load_config
from design.plant import (
    build_model,
    clamped_frequencies,
    fe_matrices,
    paper_eq30_tf,
    pinned_frequencies,
    rigid_tf,
)
from verify.certify.beam_exact import clamped_exact, pinned_exact

PAPER = PlantParams()
DIST = DisturbanceParams()


def _char_roots_clamped_tip_mass(p: PlantParams, k: int) -> np.ndarray:
    """Roots of 1 + cos x cosh x + (m/rho L) x (cos x sinh x - sin x cosh x) = 0.

    Solved here, written in the form of the issue (not verify.certify.beam_exact's
    scaled form), bracketing on a fine grid and refining with brentq.
    """
    mu = p.m / (p.rho * p.L)

    def f(x):
        return (1 + np.cos(x) * np.cosh(x)
                + mu * x * (np.cos(x) * np.sinh(x) - np.sin(x) * np.cosh(x))) / np.cosh(x)

    grid = np.linspace(0.05, 20.0, 40001)
    v = f(grid)
    idx = np.nonzero(np.sign(v[:-1]) != np.sign(v[1:]))[0][:k]
    x = np.array([brentq(f, grid[i], grid[i + 1], xtol=1e-14) for i in idx])
    return x**2 * math.sqrt(p.EI / p.rho) / p.L**2


@pytest.mark.parametrize("plant", [PAPER, PlantParams(m=0.0), PlantParams(m=3.0, L=0.5)])
def test_clamped_frequencies_match_characteristic_equation(plant):
    exact = _char_roots_clamped_tip_mass(plant, 5)
    fe = clamped_frequencies(plant, 100, 5)
    np.testing.assert_allclose(fe, exact, rtol=1e-6)


def test_characteristic_equation_textbook_values():
    # Clamped-free uniform beam: beta L = 1.875104, 4.694091, 7.854757
    # (Blevins, Formulas for Natural Frequency and Mode Shape, Table 8-1).
    p = PlantParams(m=0.0, EI=1.0, rho=1.0, L=1.0)
    np.testing.assert_allclose(np.sqrt(clamped_exact(p, 3)), [1.875104, 4.694091, 7.854757], atol=2e-6)
    # Pinned-free (hub of vanishing inertia): tan x = tanh x, x = 3.926602, 7.068583.
    q = PlantParams(m=0.0, EI=1.0, rho=1.0, L=1.0, I_h=1e-12)
    np.testing.assert_allclose(np.sqrt(pinned_exact(q, 2)), [3.926602, 7.068583], atol=2e-6)
    # A very heavy hub clamps the root.
    r = PlantParams(I_h=1e6)
    np.testing.assert_allclose(pinned_exact(r, 3), clamped_exact(r, 3), rtol=1e-5)


def test_pinned_frequencies_match_boundary_determinant():
    np.testing.assert_allclose(pinned_frequencies(PAPER, 100, 5), pinned_exact(PAPER, 5), rtol=1e-6)


@pytest.mark.parametrize("kind", ["clamped", "pinned"])
def test_frequencies_converge_at_fourth_order(kind):
    # Hermite cubics: eigenvalue error O(h^{2(p+1-m)}) = O(h^4) for p = 3, m = 2.
    f = {"clamped": clamped_frequencies, "pinned": pinned_frequencies}[kind]
    exact = {"clamped": clamped_exact, "pinned": pinned_exact}[kind](PAPER, 5)
    e8, e16, e32 = (np.abs(f(PAPER, n, 5) / exact - 1) for n in (8, 16, 32))
    # modes 2-5: mode 1 is already at round-off on these meshes
    for a, b in ((e8, e16), (e16, e32)):
        order = np.log2(a[1:] / b[1:])
        assert np.all((order > 3.8) & (order < 4.3)), order
    assert np.all(e32 < e16)


def test_fe_matrices_integrate_a_quadratic_exactly():
    # w = x^2 satisfies the clamped root (w = w' = 0) and is reproduced exactly
    # by Hermite cubics, so every FE integral must equal its closed form.
    p = PAPER
    fe = fe_matrices(p, 10)
    x = np.linspace(0.1, 1.0, 10)
    w = np.zeros(fe.M.shape[0])
    w[0::2], w[1::2] = x**2, 2 * x
    assert fe.coupling @ w == pytest.approx(p.rho / 4 + p.m, rel=1e-12)  # rho int x^3 + m L^3
    assert w @ fe.M @ w == pytest.approx(p.rho / 5 + p.m, rel=1e-12)  # rho int x^4 + m L^4
    assert w @ fe.K @ w == pytest.approx(4 * p.EI, rel=1e-12)  # EI int (w'')^2
    assert fe.root_curvature @ w == pytest.approx(2.0, rel=1e-12)
    assert fe.tip @ w == pytest.approx(1.0)
    assert fe.J == pytest.approx(0.5 + 0.2 / 3 + 0.6)


@pytest.mark.parametrize("alpha", [-1.0, 0.0, 0.1, 1.0])
def test_rigid_transfer_function_hand_derivation(alpha):
    m = build_model(PAPER, DIST, DiscretisationParams(n_modes=0))
    tf = control.ss2tf(m.linearise(alpha)[0, 0])
    # J s^2 theta = tau + (c - b alpha) s theta  =>  theta/tau = 1/(J s^2 + (b alpha - c) s)
    J = 0.5 + 0.2 / 3 + 0.6
    num, den = np.array(tf.num[0][0], float), np.array(tf.den[0][0], float)
    num, den = np.trim_zeros(num, "f"), np.trim_zeros(den, "f")
    np.testing.assert_allclose(num / den[0], [1 / J], rtol=1e-12)
    np.testing.assert_allclose(den / den[0], [1, (0.2 * alpha - 0.02) / J, 0], atol=1e-14)
    ref = rigid_tf(PAPER, DIST, alpha)
    assert np.allclose(np.sort_complex(ref.poles()), np.sort_complex(tf.poles()), atol=1e-12)
    # sign of the theta_dot coefficient and the anti-damped range alpha < c/b
    coeff = m.damping_coefficient(alpha)
    assert coeff == pytest.approx(0.02 - 0.2 * alpha)
    assert (coeff > 1e-15) == (alpha < 0.1 - 1e-12)
    assert (np.max(tf.poles().real) > 1e-12) == (alpha < 0.1 - 1e-12)


def test_paper_eq30_as_printed():
    for alpha in (-1.0, 0.1, 1.0):
        tf = paper_eq30_tf(alpha)
        np.testing.assert_allclose(tf.num[0][0], [1, 0])
        np.testing.assert_allclose(tf.den[0][0], [1, 0, 0.2 * alpha - 0.02])
        # s/(s^2 + 0.2 alpha - 0.02): poles +-sqrt(0.02 - 0.2 alpha): a real pair
        # of opposite sign (alpha < 0.1) or an undamped imaginary pair: never
        # asymptotically stable on [-1, 1].
        assert np.max(tf.poles().real) >= -1e-12
    np.testing.assert_allclose(np.sort(paper_eq30_tf(-1.0).poles().real), [-math.sqrt(0.22), math.sqrt(0.22)])


@pytest.mark.parametrize("alpha", [-1.0, 0.3])
def test_linearisation_is_jacobian_of_rhs(alpha):
    # second method: central finite differences of the nonlinear rhs at theta_dot = 0
    m = build_model(PAPER, DIST, DiscretisationParams(n_elements=12, n_modes=3))
    x0 = np.zeros(m.n_states)
    h = 1e-6
    J = np.column_stack([
        (m.rhs(x0 + h * e, 0.0, alpha) - m.rhs(x0 - h * e, 0.0, alpha)) / (2 * h)
        for e in np.eye(m.n_states)
    ])
    np.testing.assert_allclose(J, m.A(alpha), atol=1e-6 * np.abs(m.A(alpha)).max())
    A0, A1 = m.A_affine()
    np.testing.assert_allclose(A0 + alpha * A1, m.A(alpha), atol=1e-12)
    # at rest the only torque is the constant part a + b of d: for the rigid link
    # the hub accelerates at (a + b) / J (closed form, J = I_h + rho L^3/3 + m L^2)
    rigid = build_model(PAPER, DIST, DiscretisationParams(n_modes=0))
    assert rigid.rhs(np.zeros(2), 0.0, alpha)[1] == pytest.approx((0.2 + 0.2) / (0.5 + 0.2 / 3 + 0.6), rel=1e-12)
    assert m.offset_torque == pytest.approx(0.4)


def _undamped_frequencies(m) -> np.ndarray:
    # at alpha = c/b the linearised hub is undamped too: the oscillatory poles are
    # the system's flexible frequencies
    ev = np.linalg.eigvals(m.A(0.1))
    return np.sort(np.abs(ev.imag[ev.imag > 1e-6]))


def test_clamped_basis_converges_to_pinned_frequencies():
    # the clamped assumed modes are a Ritz basis of the free-hub system: its first
    # frequency converges from above as N grows (minimax principle)
    plant = PAPER.undamped()
    wp = pinned_frequencies(plant, 40, 3)
    errs = []
    for N in (1, 2, 4):
        m = build_model(plant, DIST, DiscretisationParams(n_elements=40, n_modes=N, basis="clamped"))
        errs.append(_undamped_frequencies(m)[0] / wp[0] - 1)
    assert errs[0] > errs[1] > errs[2] > 0
    assert errs[2] < 1e-7


@pytest.mark.parametrize("N", [1, 3, 6])
def test_pinned_basis_keeps_exact_fe_modes(N):
    # the pinned basis spans the FE model's first N + 1 modes, so the reduced
    # model's frequencies are the FE model's (not approximations of them), and
    # with damping every kept mode has exactly the assumed damping ratio
    plant = PAPER.undamped()
    m = build_model(plant, DIST, DiscretisationParams(n_elements=40, n_modes=N))
    np.testing.assert_allclose(_undamped_frequencies(m), pinned_frequencies(plant, 40, N), rtol=1e-10)
    damped = build_model(PlantParams(zeta=0.02), DIST, DiscretisationParams(n_elements=40, n_modes=N))
    ev = np.linalg.eigvals(damped.A(0.1))
    ev = ev[ev.imag > 1e-6]
    np.testing.assert_allclose(np.sort(-ev.real / np.abs(ev)), 0.02, rtol=1e-9)


def test_root_moment_output_satisfies_hub_equation():
    # eq. 10: I_h theta_ddot = tau + d + EI w_xx(0, t); the model's root-moment
    # output comes from FE curvature, theta_ddot from the coupled mass matrix.
    # Undamped: the root-moment output is the elastic moment only.
    m = build_model(PAPER.undamped(), DIST, DiscretisationParams(n_elements=40, n_modes=8))
    x = np.zeros(m.n_states)
    x[1], x[m.theta_dot_index + 1] = 0.01, 0.3
    tau, alpha = 0.1, 0.1
    thdd = m.rhs(x, tau, alpha)[m.theta_dot_index]
    lhs = PAPER.I_h * thdd - tau - m.disturbance_torque(x[m.theta_dot_index], alpha)
    assert (m.C @ x)[3] == pytest.approx(lhs, rel=1e-3)


@pytest.mark.parametrize("alpha", [-1.0, 0.05, 1.0])
def test_rigid_model_matches_the_hand_derived_rigid_link(alpha):
    # N = 0 is the same code as the flexible model; its theta/tau must be the rigid link of
    # eq. 8 by hand: J theta'' = tau + (c - b alpha) theta', J = I_h + rho L^3 / 3 + m L^2
    # (from the paper's numbers, not PlantParams.J_rigid), i.e. 1 / (J s^2 - (c - b alpha) s);
    # the disturbance input w enters exactly like tau
    m = build_model(PAPER, DIST, DiscretisationParams(n_modes=0))
    J = 0.5 + 0.2 * 1.0**3 / 3 + 0.6 * 1.0**2  # paper eq. 27: I_h, rho, L, m
    assert (PAPER.I_h, PAPER.rho, PAPER.L, PAPER.m) == (0.5, 0.2, 1.0, 0.6)
    k = DIST.c - DIST.b * alpha
    sys = m.linearise(alpha, disturbance_input=True)
    for w in (0.03, 0.7, 11.0):
        s = 1j * w
        want = 1.0 / (J * s**2 - k * s)
        G = sys(s)
        assert G[0, 0] == pytest.approx(want, rel=1e-12)  # theta / tau
        assert G[1, 0] == pytest.approx(s * want, rel=1e-12)  # theta_dot / tau
        assert G[0, 1] == pytest.approx(want, rel=1e-12)  # theta / w
        assert abs(G[2, 0]) == 0.0 and abs(G[3, 0]) == 0.0  # no tip deflection, no root moment


def test_quanser_config_reproduces_its_published_frequency():
    s = load_config("configs/quanser_rfl.toml")
    # the config derives EI from a 3 Hz clamped first mode
    assert clamped_frequencies(s.plant, 60, 1)[0] / (2 * math.pi) == pytest.approx(3.0, rel=1e-6)
    assert s.plant.rho * s.plant.L == pytest.approx(0.065, rel=1e-6)


def test_linearise_rejects_alpha_outside_range():
    m = build_model()
    with pytest.raises(ValueError, match=r"alpha must be in \[-1, 1\]"):
        m.linearise(1.5)
    with pytest.raises(ValueError, match="alpha must be finite"):
        m.linearise(float("nan"))


# ----------------------------------------------------------------- tip deflection of a tracked motion
@pytest.mark.parametrize("EI, rho, m, L", [(2.0, 0.2, 0.6, 1.0), (0.10332, 0.1706, 0.0, 0.381), (5.0, 0.5, 1.5, 1.2)])
def test_tip_for_slow_hub_motion_is_the_static_cantilever_deflection(EI, rho, m, L):
    # theta = sin(w t), w -> 0: the link is a cantilever (clamped at the hub) loaded by its own
    # inertia, q(x) = rho x theta_dd, and the tip mass, m L theta_dd; Euler-Bernoulli statics give
    # the tip deflection theta_dd (m L^4 / (3 EI) + 11 rho L^5 / (120 EI)) (linearly varying load)
    model = build_model(PlantParams(EI=EI, rho=rho, m=m, L=L), DisturbanceParams(),
                        DiscretisationParams(n_elements=48, n_modes=6))
    w = 1e-3
    static = w**2 * (m * L**4 / (3 * EI) + 11 * rho * L**5 / (120 * EI))
    assert model.tip_for_hub_motion(w) == pytest.approx(static, rel=1e-5)


def test_tip_for_hub_motion_resonates_at_the_clamped_modes_and_is_zero_for_the_rigid_link():
    study = Study()
    model = build_model(study.plant, study.disturbance, DiscretisationParams(n_elements=48, n_modes=4))
    w1 = 3.044683659  # first clamped-hub mode of the paper's link [rad/s] (characteristic equation)
    assert model.tip_for_hub_motion(0.99 * w1) > 20 * model.tip_for_hub_motion(0.5 * w1)
    rigid = build_model(study.plant, study.disturbance, DiscretisationParams(n_elements=48, n_modes=0))
    assert rigid.tip_for_hub_motion(1.0) == 0.0
    with pytest.raises(ValueError, match="omega"):
        model.tip_for_hub_motion(-1.0)


@pytest.mark.parametrize("n", [1, 2, 3, 24, 49])
def test_fe_assembly_is_the_element_loop_bit_for_bit(n):
    # the assembly adds the even elements, then the odd ones: the same sums as the textbook loop
    from design.plant import _GW, _GX, _hermite

    p = PlantParams(EI=1.7, rho=0.23, m=0.55)
    fe = fe_matrices(p, n)
    h = p.L / n
    ndof = 2 * (n + 1)
    M, K, cpl = np.zeros((ndof, ndof)), np.zeros((ndof, ndof)), np.zeros(ndof)
    Ng, Nxx = _hermite(_GX, h)
    for e in range(n):
        idx = slice(2 * e, 2 * e + 4)
        M[idx, idx] += p.rho * h * (Ng.T * _GW) @ Ng
        K[idx, idx] += p.EI * h * (Nxx.T * _GW) @ Nxx
        cpl[idx] += p.rho * h * (Ng.T * _GW) @ (e * h + h * _GX)
    tip = np.zeros(ndof)
    tip[-2] = 1.0
    M += p.m * np.outer(tip, tip)
    cpl += p.m * p.L * tip
    assert np.array_equal(fe.M, M[2:, 2:]) and np.array_equal(fe.K, K[2:, 2:])
    assert np.array_equal(fe.coupling, cpl[2:])
    assert not fe.M.flags.writeable  # cached: shared by every caller


def test_a_model_built_without_the_mesh_check_is_the_checked_model():
    disc = DiscretisationParams(n_elements=24, n_modes=4)
    a = build_model(PAPER, DIST, disc)
    b = build_model(PlantParams(I_h=0.5), DIST, disc, check_resolution=False)
    for f in ("M", "D", "K", "omega_modes", "tip_row"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    with pytest.raises(ConfigError, match="resolves mode 4"):
        build_model(PAPER, DIST, DiscretisationParams(n_elements=5, n_modes=4))
    build_model(PAPER, DIST, DiscretisationParams(n_elements=5, n_modes=4), check_resolution=False)


def test_the_hub_row_and_column_are_scipys_block_diag():
    import scipy.linalg

    from design.plant import _after_zero

    rng = np.random.default_rng(3)
    for n in (0, 1, 4, 49):
        B = rng.standard_normal((n, n))
        got = _after_zero(B)
        want = scipy.linalg.block_diag(0.0, B)
        assert got.shape == want.shape == (n + 1, n + 1) and got.dtype == want.dtype
        assert np.array_equal(got, want)
