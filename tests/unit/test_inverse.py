"""The model-inverse feedforward (design/inverse.py) against independent references.

- its zero-frequency gain is the closed-form total inertia J = I_h + rho L^3 / 3 + m L^2;
- driven along a reference that starts at rest, its torque makes the kept-mode link (the
  plant's own state equations, sampled exactly with the torque held) follow the reference to
  the sampling's O(h), where the rigid feedforward J theta_d'' leaves the flexible lag;
- its harmonic response plus its pole expansion (what the design model uses) is its own
  time-domain run;
- the design model's deterministic error with the inverse matches the simulator's (b = 0, so
  the plant is linear and the two are the same loop computed two ways).
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import casadi as ca
import control
import numpy as np
import pytest
import scipy.linalg

from design import registry
from design.inverse import inverse_feedforward
from design.lti import LTIController
from design.optimise import problem_for
from design.params import ConfigError, DisturbanceParams, SimulationParams, Study, study_from_dict
from design.plant import build_model
from design.sampled_loop import LoopGrid, loop_prediction, plant_sampling
from design.simulate import simulate
from design.tracking import TrackingController

H = 1e-3


@pytest.fixture(scope="module")
def model():
    st = Study()
    return build_model(st.plant, st.disturbance, st.discretisation)


def test_static_gain_is_the_total_inertia(model):
    p = Study().plant
    J = p.I_h + p.rho * p.L**3 / 3 + p.m * p.L**2
    inv = inverse_feedforward(model, H)
    assert inv.J_static == pytest.approx(J, rel=1e-9)
    # the direct term is what the hub alone feels with the link clamped: between I_h and J
    assert p.I_h <= inv.D < J
    # the filter's poles are the clamped link's modes: stable, lightly damped
    assert np.all(np.abs(np.linalg.eigvals(inv.Ad)) < 1.0)


def _plant_run(model, tau: np.ndarray) -> np.ndarray:
    """Hub angle of the linear link (no disturbance) under the held torque, sampled exactly."""
    n = model.n_states
    E = scipy.linalg.expm(np.block([[model.F * H, model.G[:, None] * H], [np.zeros((1, n + 1))]]))
    Ad, Bd = E[:n, :n], E[:n, n]
    x = np.zeros(n)
    th = np.empty(tau.size)
    for k, u in enumerate(tau):
        th[k] = x[0]
        x = Ad @ x + Bd * u
    return th


def test_the_link_follows_the_reference_it_was_inverted_for(model):
    t = np.arange(10001) * H
    # at rest at t = 0 (theta_d = theta_d' = theta_d'' = 0): the held torque's half-sample lag
    # then leaves the rigid mode a bounded O(h) error instead of a drift
    r, rdd = t - np.sin(t), np.sin(t)
    inv = inverse_feedforward(model, H)
    err_inv = np.max(np.abs(_plant_run(model, inv.run(rdd)) - r))
    err_rigid = np.max(np.abs(_plant_run(model, inv.J_static * rdd) - r))
    assert err_rigid > 0.02  # the first clamped mode (~3 rad/s) lags a rigid feedforward
    assert err_inv < 2e-3 and err_inv < err_rigid / 20, (err_inv, err_rigid)  # the ZOH's O(h) is left


def test_harmonics_and_poles_reproduce_the_run(model):
    inv = inverse_feedforward(model, H)
    K = 3
    V = np.zeros(K + 1, complex)
    V[1] = 0.5j  # -sin t = (j/2) e^{jt} - (j/2) e^{-jt}
    torque, poles, residues = inv.response(V)
    k = np.arange(20001)
    t = k * H
    rebuilt = sum((1.0 if m == 0 else 2.0) * (torque[m] * np.exp(1j * m * t)).real for m in range(K + 1))
    rebuilt = rebuilt + (residues[None, :] * poles[None, :] ** k[:, None]).sum(axis=1).real
    run = inv.run(-np.sin(t))
    assert np.max(np.abs(rebuilt - run)) < 1e-9 * np.max(np.abs(run))


def test_rigid_model_is_the_inertia():
    st = Study()
    rigid = build_model(st.plant, st.disturbance, replace(st.discretisation, n_modes=0))
    inv = inverse_feedforward(rigid, H)
    assert inv.n_states == 0 and inv.D == pytest.approx(st.plant.J_rigid, rel=1e-12)


def test_bad_inputs(model):
    with pytest.raises(ValueError, match="sample period h"):
        inverse_feedforward(model, 0.0)
    bad = replace(model, K=model.K + np.eye(model.K.shape[0]))
    with pytest.raises(ValueError, match="zero first row and column"):
        inverse_feedforward(bad, H)
    with pytest.raises(ConfigError, match="design.feedforward_model"):
        study_from_dict({"design": {"feedforward_model": "exact"}})


def test_the_config_chooses_the_linear_designs_feedforward():
    values = json.loads((Path(__file__).parents[1] / "data" / "reduced_tables" / "design.json").read_text())
    for fm in ("rigid", "inverse"):
        study = study_from_dict({"design": {"feedforward_model": fm}})
        for label in ("baseline/pid", "adaptive/pid"):
            ctrl = registry.build(study, label, values)
            if fm == "rigid":
                assert ctrl.inverse is None and ctrl.J_ff == study.plant.J_rigid
            else:  # the inverse of the model the design runs on, its direct term the inertia
                want = inverse_feedforward(registry.model_for(study, label), 1.0 / study.simulation.sample_rate_hz)
                assert np.array_equal(ctrl.inverse.Ad, want.Ad) and ctrl.J_ff == want.D
        prob = problem_for(study, "baseline/pid")
        assert prob.feedforward_model == fm
    assert problem_for(study, "optimised/smc").feedforward_model == "rigid"  # its own feedforward


def test_design_model_with_the_inverse_matches_the_simulator():
    dist = DisturbanceParams(a=0.2, b=0.0, c=0.02)
    sim = SimulationParams(horizon_s=10.0, metric_start_s=2.0)
    st = Study(disturbance=dist, simulation=sim)
    mdl = build_model(st.plant, dist, replace(st.discretisation, n_modes=2, n_elements=12))
    inv = inverse_feedforward(mdl, 1.0 / sim.sample_rate_hz)
    kp, ki, kd, T = 3.0, 0.5, 2.0, 0.05
    fb = LTIController(-control.tf([kd + kp * T, kp + ki * T, ki], [T, 1.0, 0.0]), sim, name="pid")
    ctrl = TrackingController(fb, "midrange", inv.D, dist, name="pid", inverse=inv)
    grid = LoopGrid.from_simulation(sim, 2.0)
    d = fb.discrete
    mats = tuple(np.asarray(m) for m in (d.A, d.B, d.C, d.D))
    ps = plant_sampling(mdl, 0.0, grid.h, st.plant.J_rigid, inverse=inv)
    pred = loop_prediction(ps, mats, grid, sim, "midrange", references=("sine",), peaks=False)
    model_mean = float(np.array(ca.Function("f", [], [pred.clean["sine"]])()["o0"]).ravel()[0])
    r = simulate(mdl, ctrl, [0.0], "sine", sim)
    sim_mean = float(np.mean(np.abs((r.theta_ref[None, :] - r.theta)[0, sim.metric_start_index:])))
    assert model_mean == pytest.approx(sim_mean, rel=2e-3)
    # and the same loop with the rigid feedforward tracks worse (what the inverse is for)
    rigid = TrackingController(fb, "midrange", st.plant.J_rigid, dist, name="pid")
    r2 = simulate(mdl, rigid, [0.0], "sine", sim)
    rigid_mean = float(np.mean(np.abs((r2.theta_ref[None, :] - r2.theta)[0, sim.metric_start_index:])))
    assert sim_mean < 0.8 * rigid_mean


def test_remembered_runs_are_the_runs_and_not_another_filters(model):
    # the design model's plant sampling asks for the inverse's run along the start-up at every
    # alpha and feedforward reading; it is remembered (design.sampled_loop._inverse_run), and
    # must be the run itself, read-only, and never another filter's or another input's
    from design import sampled_loop
    from design.sampled_loop import _INVERSE_RUNS, _inverse_run

    inv = inverse_feedforward(model, H)
    x = np.sin(np.arange(300) * 0.05)
    _INVERSE_RUNS.clear()
    out = _inverse_run(inv, x, False)
    assert np.array_equal(out, inv.run(x))
    assert _inverse_run(inv, x.copy(), False) is out  # remembered: equal input, not the same array
    assert not out.flags.writeable
    head, w = _inverse_run(inv, x, True)
    ref_head, ref_w = inv.run(x, final_state=True)
    assert np.array_equal(head, ref_head) and np.array_equal(w, ref_w)
    assert not head.flags.writeable and not w.flags.writeable
    shorter = _inverse_run(inv, x[:-1], False)  # another input: its own entry
    assert shorter is not out and np.array_equal(shorter, inv.run(x[:-1]))
    # inputs of another dtype or layout are the same numbers
    assert np.array_equal(_inverse_run(inv, x.astype(np.float32), False), inv.run(x.astype(np.float32)))
    strided = np.repeat(x, 2)[::2]
    assert _inverse_run(inv, strided, False) is out
    # filters made and dropped in a loop (CPython reuses the ids of freed objects): each its own run
    for k in range(12):
        f = inverse_feedforward(model, H * (1.0 + 0.1 * k))
        assert np.array_equal(_inverse_run(f, x, False), f.run(x))
        del f
    # a filter changed in place is a new key, not the old run
    changed = inverse_feedforward(model, H)
    before = _inverse_run(changed, x, False)
    changed.C[...] = 2.0 * changed.C
    assert np.array_equal(_inverse_run(changed, x, False), changed.run(x))
    assert not np.array_equal(changed.run(x), before)
    # bounded
    assert len(_INVERSE_RUNS) <= sampled_loop._INVERSE_RUNS_MAX
