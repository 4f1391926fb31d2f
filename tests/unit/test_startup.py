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


def _jump_study(T: float = 1.0, jump: float = 1.0) -> Study:
    st = Study()
    return dataclasses.replace(st, design=dataclasses.replace(st.design, start_blend_s=T, jump_blend_s=jump))


def _stepped(su: StartUp, r: np.ndarray, rd: np.ndarray, rdd: np.ndarray) -> np.ndarray:
    """(3, n) what StartUp.step subtracts from (r, r', r''), one sample at a time."""
    z = np.zeros((1, su.n_states))
    out = np.empty((3, r.size))
    for k in range(r.size):
        a, b, c, z = su.step(z, r[k:k + 1], rd[k:k + 1], rdd[k:k + 1])
        out[:, k] = r[k] - a[0], rd[k] - b[0], rdd[k] - c[0]
    return out


@pytest.mark.parametrize("ref", ["sine", "square", "square_wave"])
def test_the_jump_blend_is_its_vectorised_offsets_and_leaves_a_smooth_sine_alone(ref):
    su = StartUp(1.0, 1e-3, 1.0)
    t = np.arange(12001) * 1e-3
    rs = reference(ref, t)
    got = _stepped(su, np.asarray(rs.r, float), np.asarray(rs.r_dot, float), np.asarray(rs.r_ddot, float))
    want = np.stack(su.offsets(rs.r, rs.r_dot))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    start = np.stack(StartUp(1.0, 1e-3).delta(t, float(rs.r[0]), float(rs.r_dot[0])))
    if ref == "sine":  # no jump: the start-up alone, to the bit
        assert np.array_equal(want, start)
        return
    # the square's edge at 10 s: the tracked reference r - delta stays continuous (no step left)
    # and is theta_d again 1 s later; before the edge only the start-up acted
    k = 10000
    tracked = rs.r - want[0]
    assert np.max(np.abs(np.diff(tracked))) < 5e-3  # 1 rad over 1 s: at most 1.875e-3 per sample
    assert abs(want[0, k] - (rs.r[k] - rs.r[k - 1])) < 1e-15  # delta starts at the jump
    assert np.all(want[:, k + 1000:] == 0) and np.array_equal(want[:, :k], start[:, :k])


def test_a_jump_inside_a_blend_continues_from_where_the_blend_was():
    """Two jumps 0.3 s apart: the second blend starts from the first one's value and rate, so the
    tracked reference keeps a continuous value and rate (a closed form: the sum of the first blend
    frozen at the second jump, both continued)."""
    h, T = 1e-3, 1.0
    su = StartUp(0.5, h, T)
    n = 3000
    t = np.arange(n) * h
    r = np.where(t >= 1.0, 1.0, 0.0) + np.where(t >= 1.3, -0.5, 0.0)
    zero = np.zeros(n)
    got = _stepped(su, r, zero, zero)
    np.testing.assert_allclose(got, np.stack(su.offsets(r, zero)), rtol=0, atol=1e-12)
    tracked_r, tracked_rd = r - got[0], -got[1]
    assert np.max(np.abs(np.diff(tracked_r))) < 3e-3
    assert np.max(np.abs(np.diff(tracked_rd))) < 2e-2
    # at the second jump delta = (first blend's value there) - 0.5, delta' = its rate
    s = 0.3 / T
    sig = s**3 * (10 - 15 * s + 6 * s * s)
    dsig = 30 * s * s * (1 - s) ** 2 / T
    assert got[0, 1300] == pytest.approx((1 - sig) * 1.0 - 0.5, abs=1e-12)
    assert got[1, 1300] == pytest.approx(-dsig * 1.0, abs=1e-12)
    assert np.all(got[:, 2300:] == 0)


def test_the_kernel_runs_the_jump_blend_as_the_numpy_loop_does():
    study = _jump_study()
    sim = dataclasses.replace(study.simulation, horizon_s=11.5)  # past the square's edge at 10 s
    alphas = np.array([-1.0, 0.0, 1.0])
    for lab in ("baseline/pid", "adaptive/pid"):
        ctrl = registry.build(study, lab, DESIGNS)
        assert ctrl.startup.n_states == 9
        model = registry.model_for(study, lab)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            got = simulate_blocks(model, [ctrl], [alphas], "square", sim, noise=True, engine="kernel")[0]
            want = simulate_blocks(model, [ctrl], [alphas], "square", sim, noise=True, engine="numpy")[0]
        for f in ("theta", "tau"):
            w = getattr(want, f)
            scale = np.sqrt(np.nanmean(w * w, axis=-1, keepdims=True))
            err = np.nanmax(np.abs(getattr(got, f) - w) / (np.abs(w) + scale))
            assert err < 2e-12, (lab, f, err)  # measured ~4e-15


@pytest.mark.parametrize("lab", ["baseline/pid", "adaptive/pid"])
def test_the_design_model_predicts_the_noise_free_square_with_the_jump_blend(lab):
    """The design model (the blend's inputs as a tail after the start-up) against the nonlinear
    simulation at alpha = 0: measured 3.8e-4 (baseline/pid) and 4.6e-4 (adaptive/pid) relative;
    the model without the blend is off by more than 50 % (the blend halves the square's error)."""
    study = _jump_study()
    values = DESIGNS["designs"][lab]
    p = problem_for(study, lab, values)
    assert p.startup is not None and p.startup.jump_T == 1.0
    model = registry.model_for(study, lab)
    pred = predict(p, values, model, study.simulation, [0.0], study.plant.J_rigid)[0.0]["clean_square"]
    ctrl = registry.build(study, lab, DESIGNS)
    res = simulate_blocks(model, [ctrl], [np.array([0.0])], "square", study.simulation, noise=False)[0]
    t = np.arange(res.theta.shape[1]) / study.simulation.sample_rate_hz
    e = reference("square", t).r - res.theta[0]
    sim = float(np.mean(np.abs(e[t >= study.simulation.metric_start])))
    p0 = dataclasses.replace(p, startup=StartUp(p.startup.T, p.startup.h))
    pred0 = predict(p0, values, model, study.simulation, [0.0], study.plant.J_rigid)[0.0]["clean_square"]
    assert abs(pred - sim) <= 1e-3 * sim
    assert pred0 > 1.5 * sim


def test_a_jump_blend_without_a_start_up_is_refused():
    with pytest.raises(ConfigError, match="design.jump_blend_s = 1 s needs design.start_blend_s > 0"):
        _jump_study(0.0, 1.0)
    with pytest.raises(ConfigError, match="design.jump_blend_s"):
        _jump_study(1.0, -0.5)
    with pytest.raises(ValueError, match="startup.jump_T must be >= 0"):
        StartUp(1.0, 1e-3, float("nan"))
    assert start_up(_jump_study(1.0, 0.0)).n_states == 3


def test_the_offsets_at_mid_period_are_the_blend_between_its_samples():
    """``offsets(mid=True)`` (the design model's quadrature points): the sine's is the start-up at
    t + h/2 to the bit; on the square each mid-period rate lies between its samples' to O(h^2)
    (|delta^(3)| <= 60 / T^3, so 60 h^2 / 8 = 7.5e-6 here), except the period that ends at the
    jump, whose mid point belongs to the blend before it."""
    h = 1e-3
    su = StartUp(1.0, h, 1.0)
    t = np.arange(12001) * h
    sine = reference("sine", t)
    mid = su.offsets(sine.r, sine.r_dot, mid=True)
    want = StartUp(1.0, h).delta(t + 0.5 * h, 0.0, 1.0)
    assert all(np.array_equal(a, b) for a, b in zip(mid, want, strict=True))
    sq = reference("square", t)
    d1 = su.offsets(sq.r, sq.r_dot)[1]
    d1m = su.offsets(sq.r, sq.r_dot, mid=True)[1]
    avg = 0.5 * (d1[:-1] + d1[1:])
    gap = np.abs(d1m[:-1] - avg)
    k_jump = 10000
    assert gap[k_jump - 1] == pytest.approx(abs(avg[k_jump - 1]), abs=1e-12)  # the blend starts at k_jump
    gap[k_jump - 1] = 0.0
    assert np.max(gap) < 7.5e-6
    assert np.max(np.abs(d1m[k_jump:k_jump + 1000])) > 1.0  # the blend moves at up to 1.875 rad/s


def test_the_tail_response_is_the_loop_run_sample_by_sample():
    """design.sampled_loop._tail_response (the blend's and the learning's inputs after the
    start-up) against x_(k+1) = A x_k + B u_k run from rest at K, with all three inputs in use,
    a stretch of zero input before the first (skipped) and after the last, and uneven gaps."""
    import casadi as ca

    from design.sampled_loop import _tail_response

    rng = np.random.default_rng(7)
    n, K = 6, 40
    A = rng.normal(size=(n, n))
    A *= 0.97 / max(abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n, 3))
    c = rng.normal(size=(1, n))
    tail = np.zeros((3, 300))
    tail[:, 120:260] = rng.normal(size=(3, 140))
    tail[1, 200:] = 0.0  # the rate input ends earlier
    ks = np.unique(np.concatenate([[K, K + 1], K + np.sort(rng.choice(np.arange(2, 420), 60, replace=False))]))

    class Loop:
        pass

    loop = Loop()
    loop.A, loop.c_e, loop.n = ca.DM(A), ca.DM(c), n
    loop.b_ref, loop.b_refdot, loop.b_torque = (ca.DM(B[:, [i]]) for i in range(3))
    got = np.asarray(ca.evalf(_tail_response(loop, tail, K, ks))).ravel()
    x = np.zeros(n)
    want = {}
    for k in range(K, int(ks.max()) + 1):
        want[k] = float((c @ x)[0])
        j = k - K
        u = tail[:, j] if j < tail.shape[1] else np.zeros(3)
        x = A @ x + B @ u
    np.testing.assert_allclose(got, [want[k] for k in ks.tolist()], rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(got)) > 0.1


def test_a_sample_rate_too_low_for_the_absolute_threshold_does_not_see_the_sine_jump():
    # at 20 Hz the sine's trapezoid residual (h^3 / 12 = 1e-5 rad) exceeds 1e-6 rad
    su = StartUp(1.0, 0.05, 1.0)
    assert su.jump_tol == pytest.approx(100 * 0.05**3)
    t = np.arange(400) * 0.05
    sine = reference("sine", t)
    start = StartUp(1.0, 0.05).delta(t, 0.0, 1.0)
    assert all(np.array_equal(a, b) for a, b in zip(su.offsets(sine.r, sine.r_dot), start, strict=True))
    assert StartUp(1.0, 1e-3, 1.0).jump_tol == 1e-6
