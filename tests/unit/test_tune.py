"""The optimisation-based design (issue 10) against independent references.

* the NLP machinery (:func:`design.tune.solve_nlp`) against LQR optima python-control
  computes, with and without an active constraint;
* the noise model against the exact sampled-data covariance of held white noise;
* the describing function against a Monte-Carlo estimate of Bussgang's gain;
* bad input and a failed design: clear messages, nothing overwritten.
"""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import control
import numpy as np
import pytest
import scipy.linalg
import scipy.optimize

from design import tune
from design.controllers import closed_loop_linear
from design.params import ConfigError, DesignParams, Study
from design.plant import build_model
from design.readings import reading_plant

# a damped double integrator and an unstable second-order plant
PLANTS = {
    "double_integrator": (np.array([[0.0, 1.0], [0.0, 0.0]]), np.array([[0.0], [1.0]])),
    "unstable": (np.array([[0.0, 1.0], [2.0, -0.5]]), np.array([[0.0], [3.0]])),
}
Q = np.diag([4.0, 1.0])
R = np.array([[0.5]])
X0 = np.eye(2)


def _lqr_cost(A: np.ndarray, B: np.ndarray, K: np.ndarray) -> float:
    """trace(P X0) for u = -K x: the LQR cost averaged over initial states of covariance X0."""
    Acl = A - B @ K
    if np.max(np.linalg.eigvals(Acl).real) >= 0:
        return math.inf
    P = scipy.linalg.solve_continuous_lyapunov(Acl.T, -(Q + K.T @ R @ K))
    return float(np.trace(P @ X0))


def _evaluate(A, B, k1_max=None):
    """z = K -> [cost, decay constraint (max Re + 0.05 <= 0), optionally K1 - k1_max <= 0]."""
    def f(z):
        K = z.reshape(1, 2)
        J = _lqr_cost(A, B, K)
        absc = float(np.max(np.linalg.eigvals(A - B @ K).real))
        g = [J if math.isfinite(J) else 1e6, absc + 0.05]
        return np.array(g if k1_max is None else g + [K[0, 0] - k1_max])
    return f


@pytest.mark.parametrize("plant", sorted(PLANTS))
def test_solve_nlp_finds_the_lqr_gain(plant):
    A, B = PLANTS[plant]
    K_ref, _, _ = control.lqr(A, B, Q, R)
    K_ref = np.asarray(K_ref).ravel()
    sol = tune.solve_nlp(_evaluate(A, B), np.array([0.0, 0.0]), np.array([100.0, 100.0]),
                         [np.array([5.0, 5.0])], lbg=np.array([-np.inf]),
                         ubg=np.array([0.0]), max_iter=200, tol=1e-10)
    assert sol.z is not None, sol.tried
    assert sol.status in tune.ACCEPTED_STATUS
    np.testing.assert_allclose(sol.z, K_ref, rtol=2e-3)
    assert sol.values[0] == pytest.approx(_lqr_cost(A, B, K_ref.reshape(1, 2)), rel=1e-6)


def test_solve_nlp_with_an_active_constraint_matches_a_one_dimensional_search():
    # cap K1 below its LQR value: the optimum sits on K1 = cap, and K2 is the best
    # K2 for that K1, which a bounded scalar search finds by another method
    A, B = PLANTS["unstable"]
    K_ref = np.asarray(control.lqr(A, B, Q, R)[0]).ravel()
    cap = 0.6 * K_ref[0]
    sol = tune.solve_nlp(_evaluate(A, B, cap), np.array([0.0, 0.0]), np.array([100.0, 100.0]),
                         [np.array([0.5 * cap, 5.0])], lbg=np.array([-np.inf, -np.inf]),
                         ubg=np.array([0.0, 0.0]), aim_ubg=np.array([0.0, -1e-6]),
                         max_iter=300, tol=1e-10)
    assert sol.z is not None, sol.tried
    one_d = scipy.optimize.minimize_scalar(lambda k2: _lqr_cost(A, B, np.array([[cap, k2]])),
                                           bounds=(0.0, 100.0), method="bounded",
                                           options={"xatol": 1e-10})
    assert sol.z[0] == pytest.approx(cap, rel=1e-4)
    assert sol.z[1] == pytest.approx(one_d.x, rel=2e-3)
    assert sol.values[0] == pytest.approx(one_d.fun, rel=1e-6)
    assert sol.values[0] > _lqr_cost(A, B, K_ref.reshape(1, 2))  # the cap costs something


def test_solve_nlp_reports_an_infeasible_problem():
    # K1 <= -1 is outside the box K1 >= 0: no feasible point, and every start says why
    A, B = PLANTS["double_integrator"]
    sol = tune.solve_nlp(_evaluate(A, B, -1.0), np.array([0.0, 0.0]), np.array([100.0, 100.0]),
                         [np.array([5.0, 5.0]), np.array([1.0, 2.0])],
                         lbg=np.array([-np.inf, -np.inf]), ubg=np.array([0.0, 0.0]), max_iter=30)
    assert sol.z is None and sol.values is None
    assert len(sol.tried) == 2
    assert all(v >= 1.0 - 1e-6 for _, _, v in sol.tried)  # K1 >= 0 misses K1 <= -1 by >= 1


# --------------------------------------------------------------------------- noise model
def test_shaping_filter_has_the_held_noise_variance_and_dc_density():
    Ts, P = 0.1, 1e-3
    A, B, C = tune.noise_shaping(Ts)
    X = scipy.linalg.solve_continuous_lyapunov(A, -P * B @ B.T)
    assert (C @ X @ C.T).item() == pytest.approx(P / Ts, rel=1e-12)
    # spectral density at omega = 0: |C (-A)^-1 B|^2 P
    assert (np.abs(C @ np.linalg.solve(-A, B)) ** 2 * P).item() == pytest.approx(P, rel=1e-12)


def _held_noise_variance(A, B, C, D, Ts, sigma2, n_sub=400):
    """Exact time-averaged stationary variance of y = C x + D u, x' = A x + B u, u held over Ts.

    u is constant on each interval with variance sigma2, independent between intervals.
    x at the sample instants: Sigma = Ad Sigma Ad' + Bd sigma2 Bd'; within an interval,
    x(t_k + s) = e^{As} x_k + Gamma(s) u_k with x_k independent of u_k.
    """
    n = A.shape[0]

    def gamma(s):
        M = scipy.linalg.expm(np.block([[A, B], [np.zeros((1, n + 1))]]) * s)
        return M[:n, :n], M[:n, n:]

    Ad, Bd = gamma(Ts)
    Sig = scipy.linalg.solve_discrete_lyapunov(Ad, sigma2 * Bd @ Bd.T)
    s_grid = (np.arange(n_sub) + 0.5) * Ts / n_sub  # midpoint rule
    tot = 0.0
    for s in s_grid:
        E, G = gamma(s)
        Xs = E @ Sig @ E.T + sigma2 * G @ G.T
        tot += (C @ Xs @ C.T + 2.0 * sigma2 * (C @ G) @ D.T + sigma2 * D @ D.T).item()
    return tot / n_sub


@pytest.fixture(scope="module")
def paper():
    return Study()


@pytest.mark.parametrize("reading, channel", [("theta", "n"), ("torque", "w")])
@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_covariance_model_against_exact_held_noise_response(paper, reading, channel, alpha):
    # the loop the optimiser sees, at its start point: the variance of the error e from the
    # shaping-filter model (what linear_cost uses) against the exact sampled-data covariance
    # of Simulink's held noise. The spectra agree to O((omega Ts)^2) below 2/Ts, where this
    # loop's error bandwidth lies; design.tune documents the model as within 15 %.
    study = paper
    model = build_model(reading_plant(study, "corrected"), study.disturbance, study.discretisation)
    ctrl = tune.build_tuned(study, "hybrid", dict(study.design.start_map))
    Ts, P = study.simulation.noise_sample_time, study.simulation.noise_power
    spec = replace(study.design, noise_readings=(reading,))
    lc = tune.linear_cost(study, ctrl, model, spec, alphas=np.array([alpha]))
    cl = closed_loop_linear(model, ctrl, alpha, noise_input=True)
    ie, j = cl.output_labels.index("e"), cl.input_labels.index(channel)
    exact = _held_noise_variance(cl.A, cl.B[:, [j]], cl.C[[ie]], cl.D[[ie]][:, [j]], Ts, P / Ts,
                                 n_sub=100)
    assert lc["rows"][0]["var_e"] == pytest.approx(exact, rel=0.15)


def test_covariance_model_is_exact_for_a_slow_loop():
    # for a loop much slower than the hold (a Ts << 1), both give P / (2 a): the
    # shaping filter and the hold are both white noise of density P there
    a, Ts, P = 0.05, 0.1, 1e-3
    A, B, C, D = np.array([[-a]]), np.array([[1.0]]), np.array([[1.0]]), np.array([[0.0]])
    exact = _held_noise_variance(A, B, C, D, Ts, P / Ts)
    As, Bs, Cs = tune.noise_shaping(Ts)
    Aa = np.block([[A, B @ Cs], [np.zeros((1, 1)), As]])
    Ba = np.vstack([np.zeros((1, 1)), Bs])
    X = scipy.linalg.solve_continuous_lyapunov(Aa, -P * Ba @ Ba.T)
    assert exact == pytest.approx(P / (2 * a), rel=3e-3)
    assert X[0, 0] == pytest.approx(P / (2 * a * (1 + a * Ts / 2)), rel=1e-12)  # closed form
    assert X[0, 0] == pytest.approx(exact, rel=3e-3)


# --------------------------------------------------------------------------- describing function
@pytest.mark.parametrize("ratio", [0.3, 1.0, 3.0])
def test_equivalent_gain_is_bussgangs_gain(ratio):
    # Bussgang: for Gaussian S, the best linear fit of k sat(S/phi) is E[S f(S)] / E[S^2]
    k, phi = 2.0, 0.5
    sigma = phi * ratio
    S = np.random.default_rng(3).normal(0.0, sigma, 2_000_000)
    mc = float(np.mean(S * k * np.clip(S / phi, -1, 1)) / np.mean(S * S))
    g = tune.equivalent_gain({"gain": k / phi}, sigma, phi)
    assert g == pytest.approx(mc, rel=3e-3)


def test_equivalent_gain_limits():
    k, phi = 2.0, 1e-9
    sigma = 0.1
    # relay: k sqrt(2/pi) / sigma; linear zone (sigma -> 0): k / phi
    assert tune.equivalent_gain({"gain": k / phi}, sigma, phi) == pytest.approx(
        k * math.sqrt(2 / math.pi) / sigma, rel=1e-6)
    assert tune.equivalent_gain({"gain": 4.0}, 1e-9, 0.5) == 4.0
    assert tune.equivalent_gain({"gain": 4.0}, 0.0, 0.5) == 4.0


# --------------------------------------------------------------------------- bad input, failure
@pytest.mark.parametrize("kw, words", [
    ({"torque_rms_max": 0.0}, ["design.torque_rms_max", "(0, inf]"]),
    ({"torque_peak_max": -1.0}, ["design.torque_peak_max", "(0, inf]"]),
    ({"bounds": (("lam", 5.0, 10.0),)}, ["design.start.lam", "design.bounds.lam", "[5, 10]"]),
    ({"bounds": (("foo", 1.0, 2.0),)}, ["foo", "design.bounds", "known"]),
    ({"max_iter": 0}, ["design.max_iter", "[1, 10000]"]),
    ({"noise_readings": ("wind",)}, ["design.noise_readings", "theta", "torque"]),
])
def test_design_section_rejects_bad_input(kw, words):
    with pytest.raises(ConfigError) as exc:
        replace(DesignParams(), **kw)
    for w in words:
        assert w in str(exc.value)


def test_infeasible_design_problem_is_a_named_error(paper):
    # an rms noise torque below what any stabilising design can reach: infeasible
    spec = replace(paper.design, torque_rms_max=1e-9, max_iter=3, extra_starts=0, n_alpha=2,
                   n_alpha_constraint=2, noise_readings=("theta",))
    with pytest.raises(tune.DesignError, match=r"no feasible point of the smc design"):
        tune.optimise(paper, "smc", spec=spec)


def test_unstable_start_is_a_named_error(paper):
    # the smallest gains of the box at alpha = -1, where the friction is anti-damping
    start = (("lam", 0.2), ("k_ratio", 1.0), ("gain", 0.05), ("observer_bandwidth", 0.5))
    spec = replace(paper.design, start=start, max_iter=3, extra_starts=0, n_alpha=2,
                   n_alpha_constraint=2)
    model = build_model(reading_plant(paper, "corrected"), paper.disturbance, paper.discretisation)
    ctrl = tune.build_tuned(paper, "smc", dict(start))
    assert np.max(np.linalg.eigvals(closed_loop_linear(model, ctrl, -1.0).A).real) > 0
    with pytest.raises(tune.DesignError, match=r"not stable with margin .* design\.start"):
        tune.optimise(paper, "smc", spec=spec)


def test_failed_design_leaves_the_previous_outputs(tmp_path: Path, monkeypatch, paper):
    import verify.stages.design as stage
    from design.optimise import DesignError
    from verify.pipeline import run_stage

    def fail(*args, **kwargs):
        raise DesignError("IPOPT found no feasible point of the smc design problem (test)")

    monkeypatch.setattr(stage, "_designs", fail)
    tables = tmp_path / "tables"
    tables.mkdir()
    before = {n: f"previous {n}\n" for n in ("design.json", "design.csv", "design_check.csv")}
    for n, text in before.items():
        (tables / n).write_text(text)
    with pytest.raises(DesignError, match="no feasible point"):
        run_stage("design", paper, tmp_path, force=True, log=lambda s: None)
    for n, text in before.items():
        assert (tables / n).read_text() == text
    assert not list(tmp_path.rglob("*.tmp*"))
