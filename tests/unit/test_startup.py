"""The start-up trajectory (design/startup.py): its boundary conditions against the closed form,
the compiled kernel against the numpy loop, and the design model against the simulation."""

from __future__ import annotations

import dataclasses
import json
import warnings
from pathlib import Path

import numpy as np
import pytest

from design import registry
from design.optimise import predict, problem_for
from design.params import ConfigError, Study
from design.simulate import reference, simulate_blocks
from design.startup import StartUp, start_up

DESIGNS = json.loads((Path(__file__).resolve().parents[1] / "data" / "reduced_tables" / "design.json")
                     .read_text())


def _study(T: float) -> Study:
    st = Study()
    return dataclasses.replace(st, design=dataclasses.replace(st.design, start_blend_s=T))


@pytest.mark.parametrize("r0, rd0", [(0.0, 1.0), (1.0, 0.0), (-0.3, 0.7)])
def test_the_trajectory_leaves_rest_and_is_theta_d_from_T_on(r0, rd0):
    su = StartUp(1.0, 1e-3)
    t = np.linspace(0.0, 1.5, 3001)
    d0, d1, d2 = su.delta(t, r0, rd0)
    # r = theta_d - delta starts at rest at 0 for theta_d(0) = r0, theta_d'(0) = rd0
    assert d0[0] == pytest.approx(r0, abs=1e-15) and d1[0] == pytest.approx(rd0, abs=1e-15)
    assert np.all(d0[t >= 1.0] == 0) and np.all(d1[t >= 1.0] == 0) and np.all(d2[t >= 1.0] == 0)
    # the derivatives are those of delta (central differences of the closed form, O(dt^2); not
    # across T, where delta is C^2 but its third derivative jumps)
    dt = t[1] - t[0]
    inner = np.abs(t - 1.0) > 2.5 * dt
    inner[[0, -1]] = False
    np.testing.assert_allclose(np.gradient(d0, dt)[inner], d1[inner], atol=2e-5)
    np.testing.assert_allclose(np.gradient(d1, dt)[inner], d2[inner], atol=2e-4)
    # continuous at T to second order (the quintic smoothstep): no jump into theta_d
    k = np.searchsorted(t, 1.0)
    # half a step before T: delta = O(dt^3), delta' = O(dt^2), delta'' = O(dt)
    assert abs(d0[k - 1]) < 1e-8 and abs(d1[k - 1]) < 1e-5 and abs(d2[k - 1]) < 0.1


def test_a_start_up_longer_than_the_metrics_start_is_refused():
    with pytest.raises(ConfigError, match="start_blend_s = 3 s must be at most the metric's start"):
        _study(3.0)
    with pytest.raises(ConfigError, match="design.start_blend_s"):
        _study(-1.0)
    assert start_up(_study(0.0)) is None


@pytest.mark.parametrize("ref", ["sine", "square"])
def test_the_kernel_runs_the_start_up_as_the_numpy_loop_does(ref):
    study = _study(1.0)
    sim = dataclasses.replace(study.simulation, horizon_s=3.0)
    alphas = np.array([-1.0, 0.0, 1.0])
    for lab in ("baseline/pid", "adaptive/pid"):
        ctrl = registry.build(study, lab, DESIGNS)
        assert ctrl.startup is not None
        model = registry.model_for(study, lab)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            got = simulate_blocks(model, [ctrl], [alphas], ref, sim, noise=True, engine="kernel")[0]
            want = simulate_blocks(model, [ctrl], [alphas], ref, sim, noise=True, engine="numpy")[0]
        for f in ("theta", "tau"):
            w = getattr(want, f)
            scale = np.sqrt(np.nanmean(w * w, axis=-1, keepdims=True))
            err = np.nanmax(np.abs(getattr(got, f) - w) / (np.abs(w) + scale))
            assert err < 2e-12, (lab, f, err)  # test_kernel.py's bound (measured here ~2e-15)


def test_the_hub_follows_the_start_up_not_theta_d_before_T():
    study = _study(1.0)
    sim = dataclasses.replace(study.simulation, horizon_s=1.0)
    ctrl = registry.build(study, "baseline/pid", DESIGNS)
    res = simulate_blocks(registry.model_for(study, "baseline/pid"), [ctrl], [np.array([0.0])], "sine", sim,
                          noise=False)[0]
    t = np.arange(res.theta.shape[1]) / sim.sample_rate_hz
    r = reference("sine", t).r - StartUp(1.0, 1e-3).delta(t, 0.0, 1.0)[0]
    # r through the model inverse: within 0.03 rad (the midrange feedforward is not d at alpha = 0),
    # where theta_d is up to 0.27 rad ahead
    assert np.max(np.abs(res.theta[0] - r)) < 0.04
    assert np.max(np.abs(res.theta[0] - reference("sine", t).r)) > 0.2


@pytest.mark.parametrize("ref", ["sine", "square"])
def test_the_design_model_predicts_the_noise_free_metric_with_the_start_up(ref):
    """The design model (design/sampled_loop.py, start-up by superposition) against the nonlinear
    simulation at alpha = 0, where the linearisation is exact to first order along the reference:
    measured agreement 4e-5 relative on the sine, 2e-4 on the square (baseline/pid, the committed
    design)."""
    study = _study(1.0)
    lab = "baseline/pid"
    values = DESIGNS["designs"][lab]
    p = problem_for(study, lab, values)
    assert p.startup is not None
    model = registry.model_for(study, lab)
    pred = predict(p, values, model, study.simulation, [0.0], study.plant.J_rigid)[0.0][f"clean_{ref}"]
    ctrl = registry.build(study, lab, DESIGNS)
    res = simulate_blocks(model, [ctrl], [np.array([0.0])], ref, study.simulation, noise=False)[0]
    t = np.arange(res.theta.shape[1]) / study.simulation.sample_rate_hz
    e = reference(ref, t).r - res.theta[0]
    sim = float(np.mean(np.abs(e[t >= study.simulation.metric_start])))
    # without the start-up the model gives a different number: the test can tell
    p0 = dataclasses.replace(p, startup=None)
    pred0 = predict(p0, values, model, study.simulation, [0.0], study.plant.J_rigid)[0.0][f"clean_{ref}"]
    assert abs(pred - sim) <= 1e-3 * sim
    assert abs(pred0 - sim) > 0.03 * sim


def test_a_start_up_as_long_as_the_metrics_start_is_modelled():
    """The config allows T up to the metric's start (2 s): the design model must take it (its
    inputs end at the first sample where delta is 0, here the metric's first)."""
    study = _study(2.0)
    lab = "baseline/pid"
    values = DESIGNS["designs"][lab]
    p = problem_for(study, lab, values)
    pred = predict(p, values, registry.model_for(study, lab), study.simulation, [0.0], study.plant.J_rigid)
    assert np.isfinite(pred[0.0]["clean_sine"]) and np.isfinite(pred[0.0]["clean_square"])
