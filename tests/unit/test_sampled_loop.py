"""The design model of the sampled loop against the simulator (an independent implementation).

With b = 0 the disturbance is linear (d = a + c theta_dot), so the simulated plant is the model's
plant exactly and every prediction must match the simulation: the deterministic responses to
rounding and quadrature, the held-noise statistics within their sampling error.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import casadi as ca
import control
import numpy as np
import pytest
import scipy.integrate

from design.lti import LTIController
from design.params import DisturbanceParams, SimulationParams, Study
from design.plant import build_model
from design.sampled_loop import LoopGrid, _folded_mean, loop_prediction, plant_sampling
from design.simulate import simulate
from design.tracking import TrackingController


def _pid(kp=8.0, ki=2.0, kd=4.0, T=0.05, z=0.8):
    A = np.array([[0, 0, 0], [0, 0, 1 / T], [ki / T, -1 / T, -2 * z / T]])
    B = np.array([[1, 0], [0, 0], [kp / T, kd / T]])
    return control.ss(A, B, [[0, -1, 0]], np.zeros((1, 2)))


@pytest.fixture(scope="module")
def linear_study():
    dist = DisturbanceParams(a=0.2, b=0.0, c=0.02)
    sim = SimulationParams(horizon_s=10.0, metric_start_s=2.0)
    st = Study(disturbance=dist, simulation=sim)
    model = build_model(st.plant, dist, replace(st.discretisation, n_modes=2, n_elements=12))
    fb = LTIController(_pid(), sim, name="pid")
    ctrl = TrackingController(fb, "midrange", st.plant.J_rigid, dist, name="pid")
    grid = LoopGrid.from_simulation(sim, 2.0)
    ps = plant_sampling(model, 0.0, grid.h, st.plant.J_rigid)
    d = fb.discrete
    mats = tuple(np.asarray(m) for m in (d.A, d.B, d.C, d.D))
    pred = loop_prediction(ps, mats, grid, sim, "midrange")
    # every number at once (one evaluation of the graph)
    names = ["clean_sine", "clean_square", "rms_e", "rms_tau", "metric"]
    exprs = [pred.clean["sine"], pred.clean["square"], pred.noise["theta"]["rms_e"],
             pred.noise["theta"]["rms_tau"], pred.metric[("sine", "theta")]]
    vals = ca.Function("f", [], exprs)()
    values = {n: float(np.array(v).ravel()[0]) for n, v in zip(names, vals.values(), strict=True)}
    return st, model, ctrl, values


@pytest.mark.parametrize("ref", ["sine", "square"])
def test_deterministic_part_matches_the_simulator(linear_study, ref):
    st, model, ctrl, pred = linear_study
    r = simulate(model, ctrl, [0.0, 0.0], ref, st.simulation)
    e = (r.theta_ref[None, :] - r.theta)[0, st.simulation.metric_start_index:]
    sim_mean = float(np.mean(np.abs(e)))
    # quadrature of the model's grid (every 40th sample, refined after jumps): 0.2 %
    assert pred[f"clean_{ref}"] == pytest.approx(sim_mean, rel=2e-3)


def test_held_noise_statistics_match_a_monte_carlo(linear_study):
    st, model, ctrl, pred = linear_study
    n = 160
    seeds = 900 + np.arange(n)
    alphas = np.zeros(n)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        clean = simulate(model, ctrl, alphas, "sine", st.simulation)
        noisy = simulate(model, ctrl, alphas, "sine", st.simulation, noise=True, seeds=seeds)
    k0 = st.simulation.metric_start_index
    de = (noisy.theta - clean.theta)[:, k0:]
    dt = (noisy.tau - clean.tau)[:, k0:]
    # per run the window holds ~80 noise values (0.1 s holds): the run-to-run spread of a run's
    # mean square is ~ sqrt(2 / 80); over 160 runs the pooled estimate is within ~1.3 % (1 sigma)
    for sim_sq, model_rms in ((np.mean(de**2, axis=1), pred["rms_e"]),
                              (np.mean(dt**2, axis=1), pred["rms_tau"])):
        est = math.sqrt(float(np.mean(sim_sq)))
        se = 0.5 * float(np.std(sim_sq)) / math.sqrt(n) / float(np.mean(sim_sq))  # relative, of the rms
        assert abs(model_rms / est - 1.0) < 4 * se + 0.01


def test_metric_with_noise_matches_a_monte_carlo(linear_study):
    st, model, ctrl, pred = linear_study
    n = 160
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        noisy = simulate(model, ctrl, np.zeros(n), "sine", st.simulation, noise=True, seeds=1900 + np.arange(n))
    k0 = st.simulation.metric_start_index
    m = np.mean(np.abs(noisy.theta_ref[None, k0:] - noisy.theta[:, k0:]), axis=1)
    se = float(np.std(m)) / math.sqrt(n)
    assert abs(pred["metric"] - float(np.mean(m))) < 4 * se + 1e-3 * float(np.mean(m))


@pytest.mark.parametrize("m, s", [(0.0, 0.1), (0.05, 0.1), (-0.3, 0.05), (1.0, 1e-3)])
def test_folded_normal_mean_is_the_integral(m, s):
    ref, _ = scipy.integrate.quad(lambda x: abs(x) * math.exp(-(x - m) ** 2 / (2 * s * s)) / (s * math.sqrt(2 * math.pi)),
                                  m - 12 * s, m + 12 * s, points=[0.0] if abs(m) < 12 * s else None, limit=200)
    assert float(_folded_mean(ca.DM(m), ca.DM(s * s))) == pytest.approx(ref, rel=1e-9)


def test_grid_weights_sum_to_one_and_refine_after_jumps():
    g = LoopGrid(h=1e-3, hold=100, start=2000, end=20000)
    k, w = g.points((10000, 20000))
    assert math.isclose(float(np.sum(w)), 1.0, rel_tol=1e-12)
    assert {9999, 10000, 10001, 20000} <= set(k.tolist())
    # constant f: exact; linear f on a piece: exact (trapezoid plus half ends)
    f = np.where(k < 10000, 1.0 + 1e-4 * k, 3.0)
    exact = np.mean(np.where(np.arange(2000, 20001) < 10000, 1.0 + 1e-4 * np.arange(2000, 20001), 3.0))
    assert float(np.dot(w, f)) == pytest.approx(exact, rel=1e-12)


def test_the_sines_noise_loop_takes_ds_slope_averaged_along_the_sine():
    """Closed form: along theta_d' = cos t the mean of d'(theta_d') = c - b alpha exp(-alpha cos t)
    is c - b alpha I_0(alpha) (scipy's Bessel function, an independent computation)."""
    import scipy.linalg
    import scipy.special

    st = Study()
    model = build_model(st.plant, st.disturbance, replace(st.discretisation, n_modes=2, n_elements=12))
    d, h = st.disturbance, 1e-3
    for alpha in (-1.0, -0.3, 0.0, 0.8):
        ps = plant_sampling(model, alpha, h, st.plant.J_rigid)
        A = model.A(alpha)
        A[:, model.theta_dot_index] += model.G * (d.c - d.b * alpha * scipy.special.i0(alpha) - d.slope(alpha))
        n = A.shape[0]
        E = scipy.linalg.expm(np.block([[A * h, model.G[:, None] * h], [np.zeros((1, n + 1))]]))
        np.testing.assert_allclose(ps.Ad_sine, E[:n, :n], rtol=0, atol=1e-13)
        np.testing.assert_allclose(ps.Bd_sine, E[:n, n], rtol=0, atol=1e-13)
    # at alpha = 0 the slope is c along any motion: the two loops are one
    ps0 = plant_sampling(model, 0.0, h, st.plant.J_rigid)
    np.testing.assert_array_equal(ps0.Ad_sine, ps0.Ad)


def test_the_sines_noise_rate_is_predicted_where_the_slope_at_rest_misses_it():
    """An LQG of the study's family at alpha = -1 under the torque noise along the sine (d's slope
    varies by e^2 over the period): the nonlinear simulation's rms noise rate (64 seeds, noisy
    minus noise-free runs) against the design model's. Measured: 0.0800 rad/s simulated (standard
    error 3.7 %), 0.0730 with the slope averaged along the sine (-8.8 %), 0.0639 with the loop at
    rest (-20 %): the average halves the error, it does not remove it (the slope's variation
    within the period is not in the model)."""
    from design import registry
    from design.optimise import predict, problem_for

    st = Study()
    sim = replace(st.simulation, noise_on="torque")
    st = replace(st, simulation=sim)
    lab = "baseline/lqg"
    values = {"q_i": 4.0e-4, "rho": 1.6e-4, "w": 4.1e-3}
    ctrl = registry.build(st, lab, {"designs": {lab: values}})
    model = registry.model_for(st, lab)
    p = predict(problem_for(st, lab, values), values, model, sim, [-1.0], st.plant.J_rigid)[-1.0]
    n = 64
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        clean = simulate(model, ctrl, np.full(n, -1.0), "sine", sim)
        noisy = simulate(model, ctrl, np.full(n, -1.0), "sine", sim, noise=True, seeds=4100 + np.arange(n))
    k0 = sim.metric_start_index
    ms = np.mean((noisy.theta_dot - clean.theta_dot)[:, k0:] ** 2, axis=1)
    est = math.sqrt(float(np.mean(ms)))
    se = 0.5 * float(np.std(ms)) / math.sqrt(n) / float(np.mean(ms))
    avg, rest = p["rms_rate_sine_torque"], p["rms_rate_torque"]
    assert abs(avg / est - 1.0) < abs(rest / est - 1.0) - 0.05  # closer than the loop at rest, clearly
    assert abs(avg / est - 1.0) < 0.09 + 2 * se
