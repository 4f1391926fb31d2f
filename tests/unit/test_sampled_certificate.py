"""The sampled-data covering certificates (verify/certify/sampled_certificate.py), issues 9 and 19.

References, each independent of the covering:

* a constructed family T(alpha) = r(alpha) R(phi) (R a rotation, so rho(T) = |r| in closed
  form), with r(alpha) a narrow Gaussian bump between two points of the 201-point grid: its
  enclosure, slope and curvature bound are written from the closed form of the Gaussian's
  derivatives in ball arithmetic (checked against finite differences here too);
* brute-force eigenvalues of T(alpha) on a fine grid (numpy), and of the loop with every mode
  of the FE link (its float model with all modes kept, :func:`verify.certify.sampled.sampled_closed_loop`);
* finite differences (central, and second differences at two steps that agree) of the
  simulated loop's one-sample map, against :class:`LoopFamily`'s enclosure, derivative (a block
  matrix exponential) and curvature bound;
* exact rational arithmetic (fractions.Fraction) for the covering of [-1, 1] by the cells;
* the issue's filtered PD (issue 19): stable sampled with 4 modes, unstable at 1 kHz with
  modes 5.. present (N = 5..20, converged meshes): refused with every mode.
"""

from __future__ import annotations

import math
import re
import warnings
from dataclasses import replace
from fractions import Fraction

import numpy as np
import pytest

from design import registry
from design.params import load_config
from design.plant import build_model
from verify.certify import balls, proofs, sampled_proof
from verify.certify import sampled_certificate as sc
from verify.certify.balls import ball
from verify.certify.sampled import sampled_closed_loop

warnings.filterwarnings("ignore", message="Solution may be inaccurate")
STUDY = load_config("configs/paper.toml")
LABEL = "corrected/hybrid"  # the recommended design when these tests were written (issue 9)


# --------------------------------------------------------------------------- a constructed family
class BumpFamily:
    """T(alpha) = r(alpha) R(phi), r = base + amp exp(-((alpha - a0)/w)^2); coordinates S = I.

    rho(T(alpha)) = r(alpha) (R orthogonal). d^2 r / d alpha^2 = amp g(x), x = alpha - a0,
    g = (4 x^2 / w^4 - 2 / w^2) exp(-x^2 / w^2); with u = x^2 / w^2, |g| <= (4 u + 2) e^-u / w^2,
    which decreases for u > 1/2 and is at most 4 e^-1/2 / w^2 (closed form). So the sup of
    |T''| over |alpha - c| <= r is bounded by that function at the cell point nearest a0.
    """

    def __init__(self, base: float, amp: float, a0: float = 0.005, w: float = 5e-4, phi: float = 0.3):
        self.base, self.amp, self.a0, self.w = base, amp, a0, w
        self.R = np.array([[math.cos(phi), -math.sin(phi)], [math.sin(phi), math.cos(phi)]])

    def cell_ends(self, a: float, b: float, S: np.ndarray, r: float, scale=None):
        """The covering's view (:meth:`verify.certify.sampled_certificate.SampledLoop.cell_ends`)."""
        c = a + 0.5 * (b - a)
        Ta = self.cell_bounds(a, S, 0.0)[0]
        Tb = self.cell_bounds(b, S, 0.0)[0]
        return Ta, Tb, self.cell_bounds(c, S, r)[2]

    def cell_bounds(self, a: float, S: np.ndarray, r: float, scale=None, ends=None):
        """The closed forms in ball arithmetic: T(a) = r(a) R (R's float entries, exactly),
        ||T'|| <= |r'(a)| ||R||, the curvature bound times ||R||."""
        with balls.prec():
            x = ball(a) - ball(self.a0)
            w = ball(self.w)
            g = (-(x / w) ** 2).exp()
            R = balls.bmat(self.R)
            nR = balls.norm2_upper(R)
            Tt = R * (ball(self.base) + ball(self.amp) * g)
            g1 = (abs(ball(self.amp) * (-2 * x / w**2) * g) * nR).upper()
            d = max(abs(a - self.a0) - r, 0.0)
            u = (ball(d) / w) ** 2
            gg = (4 * u + 2) * (-u).exp() if float(u.mid()) >= 0.5 else 4 * ball(-0.5).exp()
            L2 = (ball(self.amp) * gg / w**2 * nR).upper()
            return Tt, g1, L2, ball(0)

    def r(self, a: float) -> float:
        return self.base + self.amp * math.exp(-(((a - self.a0) / self.w) ** 2))

    def matrix(self, a: float) -> np.ndarray:
        return self.r(a) * self.R

    def coords(self, a: float, T: np.ndarray) -> np.ndarray:
        return np.eye(2)

    def derivative(self, a: float) -> np.ndarray:
        x = a - self.a0
        return self.amp * (-2 * x / self.w**2) * math.exp(-((x / self.w) ** 2)) * self.R

    def second(self, a: float) -> float:
        x = a - self.a0
        return self.amp * (4 * x * x / self.w**4 - 2 / self.w**2) * math.exp(-((x / self.w) ** 2))

    def curvature_bound(self, a: float, S: np.ndarray, r: float) -> float:
        d = max(abs(a - self.a0) - r, 0.0)
        u = (d / self.w) ** 2
        g = (4 * u + 2) * math.exp(-u) if u >= 0.5 else 4 * math.exp(-0.5)
        return self.amp * g / self.w**2 * (1 + 1e-12)


def _window(f: BumpFamily) -> tuple[float, float]:
    """Where r(alpha) >= 1 (closed form): |alpha - a0| <= w sqrt(ln(amp / (1 - base)))."""
    half = f.w * math.sqrt(math.log(f.amp / (1.0 - f.base)))
    return f.a0 - half, f.a0 + half


def _exact_cover_gaps(cells, lo: float, hi: float) -> list[tuple[float, float]]:
    """Gaps of the union of [c - r, c + r] in [lo, hi], in exact rational arithmetic."""
    iv = sorted((Fraction(c.alpha) - Fraction(c.radius), Fraction(c.alpha) + Fraction(c.radius))
                for c in cells)
    gaps, reach = [], Fraction(lo)
    for a, b in iv:
        if a > reach:
            gaps.append((float(reach), float(a)))
        reach = max(reach, b)
    if reach < Fraction(hi):
        gaps.append((float(reach), hi))
    return gaps


def _float_cover_gaps(cells, lo: float, hi: float, tol: float = 1e-14) -> list[tuple[float, float]]:
    iv = sorted((c.alpha - c.radius, c.alpha + c.radius) for c in cells)
    gaps, reach = [], lo
    for a, b in iv:
        if a > reach + tol:
            gaps.append((reach, a))
        reach = max(reach, b)
    if reach < hi - tol:
        gaps.append((reach, hi))
    return gaps


def test_the_constructed_family_is_what_it_claims():
    f = BumpFamily(0.99, 0.03)
    grid = np.linspace(-1, 1, 201)
    rho = [float(np.max(np.abs(np.linalg.eigvals(f.matrix(a))))) for a in grid]
    np.testing.assert_allclose(rho, 0.99, rtol=0, atol=1e-12)  # 0.99 at every grid point
    lo, hi = _window(f)
    assert 0.0 < lo < hi < 0.01  # the unstable window lies strictly between grid points 0 and 0.01
    assert float(np.max(np.abs(np.linalg.eigvals(f.matrix(f.a0))))) == pytest.approx(1.02, abs=1e-12)
    # derivative against a central difference, curvature bound against second differences
    for a in (f.a0 - 3e-4, f.a0 + 1e-4, f.a0 + 2e-3):
        h = 1e-7
        fd = (f.matrix(a + h) - f.matrix(a - h)) / (2 * h)
        np.testing.assert_allclose(f.derivative(a), fd, rtol=1e-6, atol=1e-6)
        r = 2e-4
        h2 = 1e-6
        fd2 = max(np.linalg.norm(f.matrix(b + h2) - 2 * f.matrix(b) + f.matrix(b - h2), 2) / h2**2
                  for b in np.linspace(a - r + h2, a + r - h2, 41))
        assert fd2 <= f.curvature_bound(a, np.eye(2), r)
        assert abs(f.second(a)) <= f.curvature_bound(a, np.eye(2), r)
        # the ball-arithmetic cell bounds the covering uses: the same closed forms, rigorous
        Tt, g1, L2, _ = f.cell_bounds(a, np.eye(2), r)
        assert np.max(np.abs(balls.mid(Tt) - f.matrix(a))) <= 1e-15
        assert np.linalg.norm(fd, 2) <= balls.upper_f(g1) * (1 + 1e-6)
        assert fd2 <= balls.upper_f(L2)


def test_cover_refuses_a_family_unstable_only_between_grid_points():
    f = BumpFamily(0.99, 0.03)
    lo, hi = _window(f)
    res = sc.cover(f, -1.0, 1.0, 1e-3)
    assert not res.holds
    named = [float(x) for x in re.findall(r"alpha (?:=|in \[)\s*([-+0-9.eE]+)", res.reason)]
    assert named and abs(named[0] - f.a0) < 0.005, res.reason  # names a cell near the window
    # soundness: no certified cell reaches into the window where rho(T) >= 1
    assert all(c.alpha + c.radius < lo for c in res.cells)
    assert all(c.exact == "pass" for c in res.cells)
    # and what was certified is gap-free from -1 up to the last cell
    assert not _float_cover_gaps(res.cells, -1.0, res.cells[-1].alpha + res.cells[-1].radius)


def test_cover_accepts_a_stable_bump_with_exact_checks():
    f = BumpFamily(0.99, 0.005)  # peak 0.995 < 1 (closed form)
    res = sc.cover(f, -1.0, 1.0, 1e-3)
    assert res.holds, res.reason
    assert all(c.exact == "pass" for c in res.cells)
    assert not _float_cover_gaps(res.cells, -1.0, 1.0)
    # brute force: every cell's delta bounds the distance of T(a) from the interpolation of the
    # cell's end maps (the vertex check's hypothesis), and rho(T(a)) < 1 there
    for c in res.cells:
        Ta, Tb = f.matrix(c.lo), f.matrix(c.hi)
        for t in np.linspace(0.0, 1.0, 7):
            a = c.lo + t * (c.hi - c.lo)
            assert np.linalg.norm(f.matrix(a) - ((1 - t) * Ta + t * Tb), 2) <= c.delta
            assert float(np.max(np.abs(np.linalg.eigvals(f.matrix(a))))) < 1.0
    assert res.max_spectral_radius <= 0.995 + 1e-12
    assert res.n_cells > 5  # the bump forces small cells (the count is reported)


def test_cover_refuses_when_the_required_decay_rate_is_not_met():
    f = BumpFamily(0.99, 0.0)
    h = 1e-3
    sigma = -math.log(0.99) / h  # rho(T) = 0.99 = exp(-sigma h): the decay-rate boundary
    assert sc.cover(f, -1.0, 1.0, h, decay_rate=0.9 * sigma).holds
    res = sc.cover(f, -1.0, 1.0, h, decay_rate=1.01 * sigma)
    assert not res.holds and "margin" in res.reason


# --------------------------------------------------------------------------- the simulated loop
@pytest.fixture(scope="module")
def loop():
    ctrl = registry.build(STUDY, LABEL)
    model = registry.model_for(STUDY, LABEL)
    return model, ctrl, sc.LoopFamily(model, ctrl, STUDY.simulation)


def test_loop_family_matrix_is_the_sampled_closed_loop(loop):
    model, ctrl, fam = loop
    for a in (-1.0, 0.3):
        T = sampled_closed_loop(model, ctrl, a, STUDY.simulation)  # the float map, FD Jacobian
        np.testing.assert_allclose(fam.matrix(a), T, rtol=0, atol=1e-9 * np.max(np.abs(T)))
        Tb = fam.enclose(a)  # the ball map: the float one to the FD Jacobian's error, tight radii
        assert np.max(np.abs(balls.mid(Tb) - T)) <= 1e-9 * np.max(np.abs(T))
        assert max(float(Tb[i, j].rad()) for i in range(T.shape[0]) for j in range(T.shape[1])) < 1e-12


def test_loop_family_cell_ends_bound_the_interpolation_error(loop):
    # the vertex check's hypothesis, by brute force: between the cell's ends the map is within
    # L2 (b - a)^2 / 8 of their interpolation (in the cell's coordinates), L2 the curvature bound
    _, _, fam = loop
    for a, b in ((-1.0, -0.6), (-0.2, 0.3), (0.5, 1.0)):
        c = 0.5 * (a + b)
        S = fam.coords(c, fam.matrix(c))
        Ta, Tb, L2 = fam.cell_ends(a, b, S, 0.5 * (b - a) * (1 + 1e-15))
        assert np.max(np.abs(balls.mid(Ta) - np.linalg.solve(S, fam.matrix(a) @ S))) <= 1e-9
        bound = balls.upper_f(L2) * (b - a) ** 2 / 8
        Fa, Fb = (np.linalg.solve(S, fam.matrix(x) @ S) for x in (a, b))
        worst = max(np.linalg.norm(np.linalg.solve(S, fam.matrix(a + t * (b - a)) @ S)
                                   - ((1 - t) * Fa + t * Fb), 2) for t in np.linspace(0, 1, 9))
        assert 0 < worst <= bound


def test_loop_family_curvature_bound_bounds_second_differences(loop):
    _, _, fam = loop
    r = 0.1
    for c in (-0.85, 0.0, 0.85):
        T = fam.matrix(c)
        S = fam.coords(c, T)
        Si = np.linalg.inv(S)
        bound = balls.upper_f(fam.curvature_bound(c, S, r))
        worst = 0.0
        for a in np.linspace(c - r / 2, c + r / 2, 5):
            d2 = []
            for h in (0.05, 0.025):  # two steps that agree: the difference is not rounding noise
                d2.append(np.linalg.norm(Si @ (fam.matrix(a + h) - 2 * fam.matrix(a)
                                               + fam.matrix(a - h)) @ S, 2) / h**2)
            assert d2[0] == pytest.approx(d2[1], rel=1e-3)
            worst = max(worst, d2[1])
        assert 0 < worst <= bound


@pytest.fixture(scope="module")
def damped_certificate(loop):
    model, ctrl, _ = loop
    return sc.certify_sampled_loop(model, ctrl, STUDY.simulation)


def test_recommended_design_sampled_certificate_holds_on_the_damped_link(damped_certificate):
    res = damped_certificate
    assert res.holds, res.reason
    assert res.alpha_lo == -1.0 and res.alpha_hi == 1.0
    assert all(c.exact == "pass" and c.margin > 0 for c in res.cells)
    assert 0.99 < res.max_spectral_radius < 1.0
    assert res.n_cells < 600
    assert "exactly" not in res.source  # the hybrid: its design formula, fuzzy slopes in balls
    assert "ball arithmetic" in res.source


def test_cells_cover_the_interval_without_gaps(damped_certificate):
    res = damped_certificate
    assert not _float_cover_gaps(res.cells, -1.0, 1.0)
    centres = [c.alpha for c in res.cells]
    assert centres == sorted(centres)
    assert all(c.radius > 0 for c in res.cells)


def test_cells_cover_the_interval_in_exact_arithmetic(damped_certificate):
    res = damped_certificate
    assert _exact_cover_gaps(res.cells, -1.0, 1.0) == []


def test_brute_force_spectral_radius_below_one_where_certified(loop, damped_certificate):
    model, ctrl, fam = loop
    # an independent look: eigenvalues of the one-sample map at points between the cell centres
    pts = np.concatenate([[c.alpha + 0.5 * c.radius for c in damped_certificate.cells[::7]], [-1.0, 1.0]])
    rho = [float(np.max(np.abs(np.linalg.eigvals(fam.matrix(a))))) for a in pts]
    assert max(rho) < 1.0


def test_recommended_design_sampled_certificate_refuses_the_undamped_link(loop):
    _, ctrl, _ = loop
    undamped = build_model(STUDY.plant.undamped(), STUDY.disturbance, STUDY.discretisation)
    res = sc.certify_sampled_loop(undamped, ctrl, STUDY.simulation)
    assert not res.holds
    assert "spectral radius" in res.reason or "no cell" in res.reason
    # the refusal is justified: the undamped sampled loop is unstable at alpha = -1
    T = sampled_closed_loop(undamped, ctrl, -1.0, STUDY.simulation)
    assert float(np.max(np.abs(np.linalg.eigvals(T)))) > 1.0


def test_a_sample_rate_below_nyquist_of_the_top_mode_is_refused(loop):
    model, ctrl, _ = loop
    sim = replace(STUDY.simulation, sample_rate_hz=100.0)  # pi f_s = 314 rad/s < omega_4 = 331 rad/s
    assert model.omega_modes[-1] > math.pi * 100.0
    res = sc.certify_sampled_loop(model, ctrl, sim)
    assert not res.holds and "Nyquist" in res.reason and res.n_cells == 0


def test_bad_cover_arguments():
    f = BumpFamily(0.5, 0.0)
    with pytest.raises(ValueError, match="lo <= hi"):
        sc.cover(f, 1.0, -1.0, 1e-3)
    with pytest.raises(ValueError, match="decay_rate"):
        sc.cover(f, -1.0, 1.0, 1e-3, decay_rate=-1.0)


# --------------------------------------------------------------------------- every mode (issue 19)
def _lti(K):
    from design.lti import LTIController

    return LTIController(K, STUDY.simulation, name="lti")


def _pid(kp: float, kd: float, ki: float):
    """A hand-written discrete PID: z+ = z + h (-theta_m), tau = ki z - kp theta_m - kd theta_dot_m."""
    import control

    h = 1.0 / STUDY.simulation.sample_rate_hz
    return _lti(control.ss([[1.0]], [[-h, 0.0]], [[ki]], [[-kp, -kd]], h))


@pytest.fixture(scope="module")
def arm():
    return build_model(STUDY.plant, STUDY.disturbance, STUDY.discretisation)


def test_the_issues_pd_is_refused_with_every_mode_though_its_kept_loop_holds(arm):
    import control

    from design.params import DiscretisationParams

    kp, kd, T = 5.0, 904.2, 0.005  # issue 19: tau = -(kp + kd s / (T s + 1)) theta_m
    pd = _lti(-control.tf([kd + kp * T, kp], [T, 1]))
    assert sc.certify_sampled_loop(arm, pd, STUDY.simulation).holds  # 4 kept modes: the gap
    every = sc.certify_sampled_truncation(arm, pd, STUDY.simulation)
    assert not every.holds and "spectral radius" in every.reason, every.reason
    a = float(re.search(r"alpha = ([-+0-9.eE]+)", every.reason).group(1))
    assert -1.0 <= a <= -0.939  # where the issue measured the instability
    # justified: the 1 kHz loop with modes 5..16 present, converged mesh, is unstable there
    big = build_model(STUDY.plant, STUDY.disturbance, DiscretisationParams(n_elements=64, n_modes=16))
    assert float(np.max(np.abs(np.linalg.eigvals(sampled_closed_loop(big, pd, a, STUDY.simulation))))) > 1.0


def test_a_discrete_pid_with_an_exact_integrator_holds_where_stable(arm):
    pid = _pid(2.0, 1.5, 0.5)
    A = pid.discrete.A
    assert A.shape == (1, 1) and A[0, 0] == 1.0  # the integrator: z = 1 exactly
    for res in (sc.certify_sampled_loop(arm, pid, STUDY.simulation),
                sc.certify_sampled_truncation(arm, pid, STUDY.simulation)):
        assert res.holds, res.reason
        assert res.source == "its discrete-time matrices, exactly"
    # the same PID with ten times the integral action is unstable: refused, naming where
    bad = _pid(2.0, 1.5, 5.0)
    T = sampled_closed_loop(arm, bad, -1.0, STUDY.simulation)
    assert float(np.max(np.abs(np.linalg.eigvals(T)))) > 1.0
    res = sc.certify_sampled_truncation(arm, bad, STUDY.simulation)
    assert not res.holds and "spectral radius" in res.reason and "alpha = " in res.reason


def test_a_slow_integrator_beside_the_rigid_pole_is_certified_in_its_modal_basis():
    # the backward-difference PID of the API's recipe on the rigid arm: its loop has three poles
    # within 2e-3 of z = 1 (the integrator's and the arm's), so the modal basis has condition
    # ~7e5, while in the plant's own basis T is so far from normal that its Lyapunov matrix has
    # norm ~1e14 and no cell can be proved; the certificate must pick the modal basis anyway
    import control

    from design.lti import LTIController

    h = 1.0 / STUDY.simulation.sample_rate_hz
    rigid = build_model(STUDY.plant, STUDY.disturbance, replace(STUDY.discretisation, n_modes=0))
    z = control.tf([1, 0], [1], dt=h)
    pid = LTIController(-(1.5 + 1.0 * h * z / (z - 1) + 1.5 * (z - 1) / (h * z)), STUDY.simulation)
    res = sc.certify_sampled_loop(rigid, pid, STUDY.simulation)
    assert res.holds, res.reason
    assert _exact_cover_gaps(res.cells, -1.0, 1.0) == []
    proof, _ = sampled_proof.proof_of(res, res.plant_coords)
    assert proofs.check_cells(proof).passed
    sampled_proof.recheck(sampled_proof.KIND, STUDY, rigid, pid, proof)
    # a second method: the float spectral radius on a grid finer than the cells, below one
    fam = sc.LoopFamily(rigid, pid, STUDY.simulation)
    radii = [float(np.max(np.abs(np.linalg.eigvals(fam.matrix(a))))) for a in np.linspace(-1, 1, 401)]
    assert 0.999 < max(radii) < 1.0
    # the basis chosen is the ill-conditioned modal one, not the identity the old rule fell back
    # to: in the identity the Lyapunov budget is below 1e-12 (what refused the PID before)
    from verify.certify.lmi.family import _real_modal_basis

    T = fam.matrix(-1.0)
    modal = _real_modal_basis(T)
    assert np.linalg.cond(modal) > fam.COND_MAX and np.array_equal(fam.coords(-1.0, T), modal)
    assert sc._coords_score(T, np.eye(T.shape[0])) < 1e-12 < sc._coords_score(T, modal)


@pytest.fixture(scope="module")
def every_mode(loop):
    model, ctrl, _ = loop
    return model, ctrl, sc.certify_sampled_truncation(model, ctrl, STUDY.simulation)


def test_every_mode_certificate_holds_and_its_cells_check(every_mode):
    model, ctrl, res = every_mode
    assert res.holds, res.reason
    t = res.tail
    assert t.n_kept >= model.n_modes and t.n_modes == 2 * model.n_elements
    assert t.s_r > 0 and float(t.omega_m) > 2 * math.pi * STUDY.simulation.sample_rate_hz  # kept to 2 x Nyquist
    assert _exact_cover_gaps(res.cells, -1.0, 1.0) == []
    assert all(c.exact == "pass" and c.tail is not None for c in res.cells)
    # brute force: the loop with every FE mode kept (no tail bound), between the cell centres
    from verify.certify.fe_modes import fe_modes
    from verify.certify.linearise import exact_linearisation

    modes = fe_modes(model.plant, model.n_elements)
    full = sc.SampledLoop(sc.modal_plant(modes, modes.n - 1, model.disturbance), exact_linearisation(ctrl),
                          STUDY.simulation)
    pts = [c.alpha + 0.5 * c.radius for c in res.cells[::5]] + [-1.0, 1.0]
    assert max(float(np.max(np.abs(np.linalg.eigvals(full.matrix(a))))) for a in pts) < 1.0


def test_every_mode_artefact_is_proved_and_a_widened_interval_is_refused(every_mode):
    import copy

    model, ctrl, res = every_mode
    proof, margin = sampled_proof.proof_of(res, res.plant_coords)
    assert proofs.check_cells(proof).passed
    sampled_proof.recheck(sampled_proof.TAIL_KIND, STUDY, model, ctrl, proof)  # about this study
    # one cell's interval widened (its radius and its upper end): the gate refuses it
    bad = copy.deepcopy(proof)
    c = bad["cells"][1]
    c["radius"] = proofs.q_text(proofs.q_value(c["radius"]) * 2)
    with pytest.raises(sampled_proof.ProofMismatch, match="delta is below"):
        sampled_proof.recheck(sampled_proof.TAIL_KIND, STUDY, model, ctrl, bad)
    assert len(proof["cells"]) >= 2
    bad = copy.deepcopy(proof)
    bad["cells"][0]["hi"] = bad["cells"][1]["hi"]
    with pytest.raises(sampled_proof.ProofMismatch, match="does not contain|does not start"):
        sampled_proof.recheck(sampled_proof.TAIL_KIND, STUDY, model, ctrl, bad)
    # a tail constant understated: the exact check fails (or, if it still passes, the study's refutes it)
    bad = copy.deepcopy(proof)
    bad["cells"][1]["tail"]["d"] = "1"
    assert not proofs.check_cells(bad).passed
    bad = copy.deepcopy(proof)
    t = bad["cells"][1]["tail"]
    t["b"] = proofs.q_text(proofs.q_value(t["b"]) / 2)
    assert proofs.check_cells(bad).passed  # still a consistent small gain ...
    with pytest.raises(sampled_proof.ProofMismatch, match="constants"):
        sampled_proof.recheck(sampled_proof.TAIL_KIND, STUDY, model, ctrl, bad)  # ... not the study's
    # the tail facts claimed better than the study's FE link
    bad = copy.deepcopy(proof)
    bad["tail_facts"]["s_r"] = proofs.q_text(proofs.q_value(bad["tail_facts"]["s_r"]) / 2)
    with pytest.raises(sampled_proof.ProofMismatch, match="tail facts"):
        sampled_proof.recheck(sampled_proof.TAIL_KIND, STUDY, model, ctrl, bad)
