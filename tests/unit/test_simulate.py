"""The closed-loop simulator (design/simulate.py) against independent references (issue 4).

References: scipy's DOP853 at rtol = atol = 1e-12 on ``model.rhs`` (a second
integrator of the same closed loop), the closed-form phi-functions, the
closed-form ramp response of the derivative filter, the escape time found by
an event of DOP853, and the statistics of the noise model.
"""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from design.expint import phi_vectors
from design.params import (
    ConfigError,
    DiscretisationParams,
    DisturbanceParams,
    PlantParams,
    SimulationParams,
)
from design.plant import build_model
from design.simulate import REFERENCES, RefSample, reference, simulate

MODEL4 = build_model(discretisation=DiscretisationParams(n_modes=4))
REQUIRED_TOL = 1e-6  # issue 4: final state after 20 s agrees with DOP853 to 1e-6


class PD:
    """tau = kp (r - theta_m) + kd (r_dot - theta_dot_m); per-run gains allowed."""

    n_states = 0

    def __init__(self, kp=20.0, kd=6.0):
        self.kp = np.asarray(kp, dtype=float)
        self.kd = np.asarray(kd, dtype=float)

    def initial_state(self, nb):
        return np.zeros((nb, 0))

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        return self.kp * (ref.r - theta_m) + self.kd * (ref.r_dot - theta_dot_m), z


class Constant:
    """tau = value for every run (value may be an array)."""

    n_states = 0

    def __init__(self, value=0.0):
        self.value = value

    def initial_state(self, nb):
        return np.zeros((nb, 0))

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        return np.broadcast_to(np.asarray(self.value, dtype=float), theta_m.shape).copy(), z


def _dop853_closed_loop(model, policy, alphas, sim, ref_name):
    """The same sampled closed loop, integrated interval by interval by DOP853.

    Sensor without noise: theta_m = theta; theta_dot_m from the filter
    tau_f y' + y = (theta_k - theta_{k-1}) / h over each interval (solved in
    closed form), started at the true theta_dot; or the true theta_dot when
    tau_f = 0. Runs are stacked into one ODE.
    """
    alphas = np.asarray(alphas, dtype=float)
    nb, n, tdi = alphas.size, model.n_states, model.theta_dot_index
    h = 1.0 / sim.sample_rate_hz
    n_steps = round(sim.horizon_s * sim.sample_rate_hz)
    x = np.zeros((nb, n))
    z = policy.initial_state(nb)
    y = x[:, tdi].copy()
    th_prev = x[:, 0].copy()
    for k in range(n_steps):
        t = k * h
        if sim.derivative_tau > 0 and k > 0:
            slope = (x[:, 0] - th_prev) / h
            y = slope + (y - slope) * math.exp(-h / sim.derivative_tau)
        tdm = y if sim.derivative_tau > 0 else x[:, tdi].copy()
        th_prev = x[:, 0].copy()
        tau, z = policy(t, x[:, 0].copy(), tdm, reference(ref_name, t), z)

        def f(_t, v, tau=tau):
            return model.rhs(v.reshape(nb, n), tau, alphas).ravel()

        sol = solve_ivp(f, (t, t + h), x.ravel(), method="DOP853", rtol=1e-12, atol=1e-12)
        assert sol.success
        x = sol.y[:, -1].reshape(nb, n)
    return x


# --------------------------------------------------------------------------- integrator
@pytest.mark.parametrize("z", [0.0, 1e-9, -0.3, 2.5, -40.0])
def test_phi_vectors_match_closed_forms(z):
    # phi_1 = (e^z - 1)/z, phi_2 = (e^z - 1 - z)/z^2, phi_3 = (e^z - 1 - z - z^2/2)/z^3;
    # phi_k(0) = 1/k!. Diagonal A: phi_k(A) b = phi_k(a_i) b_i.
    a = np.array([z, 0.5 * z, 0.0])
    b = np.array([1.0, -2.0, 3.0])
    E, P = phi_vectors(np.diag(a), b, 3)

    def phis(x):
        if abs(x) < 1e-3:  # series, to avoid cancellation
            return [sum(x**j / math.factorial(j + k) for j in range(12)) for k in (1, 2, 3)]
        e = math.exp(x)
        return [(e - 1) / x, (e - 1 - x) / x**2, (e - 1 - x - x**2 / 2) / x**3]

    expect = np.array([[phis(ai)[k] * bi for ai, bi in zip(a, b, strict=True)] for k in range(3)])
    np.testing.assert_allclose(E, np.diag(np.exp(a)), rtol=1e-13, atol=1e-15)
    np.testing.assert_allclose(P, expect, rtol=1e-12)


def test_matches_dop853_after_20s_nonlinear_n4():
    # Issue 4: the final state after 20 s agrees with DOP853 (rtol = atol = 1e-12)
    # on the same closed loop to 1e-6; alpha = -1 (anti-damped), 0.1, 1.
    alphas = [-1.0, 0.1, 1.0]
    sim = SimulationParams()  # 1 kHz, 20 s, filtered derivative tau_f = 0.01 s
    ours = simulate(MODEL4, PD(), alphas, "sine", sim)
    ref = _dop853_closed_loop(MODEL4, PD(), alphas, sim, "sine")
    err = np.abs(ours.x_final - ref).max(axis=1)
    print("max |x_ours - x_dop853| at 20 s per alpha:", dict(zip(alphas, err, strict=True)))
    assert not ours.diverged.any()
    assert np.all(err < REQUIRED_TOL)
    # Regression tripwire, far below the requirement: ETDRK4 measured ~1e-11.
    assert np.all(err < 1e-9)


def test_substeps_match_dop853_at_low_sample_rate():
    # 100 Hz with max_step_s = 1 ms: ten ETDRK4 sub-steps per held torque.
    sim = SimulationParams(sample_rate_hz=100.0, horizon_s=2.0, derivative_tau=0.0)
    pol = PD(kp=5.0, kd=2.0)
    ours = simulate(MODEL4, pol, [-1.0, 1.0], "square", sim)
    ref = _dop853_closed_loop(MODEL4, pol, [-1.0, 1.0], sim, "square")
    assert np.abs(ours.x_final - ref).max() < 1e-9


def test_converges_as_modes_are_added():
    # Modal truncation: the closed-loop response with N = 1..5 modes approaches
    # the N = 6 response, and the gap shrinks with every mode added.
    sim = SimulationParams(horizon_s=10.0)
    runs = {N: simulate(build_model(discretisation=DiscretisationParams(n_modes=N)), PD(),
                        [0.1], "sine", sim) for N in range(1, 7)}
    gaps = {name: [np.abs(getattr(runs[N], name) - getattr(runs[6], name)).max()
                   for N in range(1, 6)] for name in ("theta", "theta_dot", "tip")}
    print("max gap to N = 6 for N = 1..5:", gaps)
    for name, g in gaps.items():
        assert all(a > b for a, b in zip(g, g[1:], strict=False)), (name, g)
    assert gaps["theta"][-1] < 1e-8 and gaps["tip"][-1] < 1e-7
    assert gaps["theta"][0] > 1e-6  # one mode is visibly not enough: the test can fail


# --------------------------------------------------------------------------- divergence
def test_divergence_detected_at_escape_time_without_warnings():
    # Zero torque, alpha = -1: d = a + b exp(theta_dot) + c theta_dot escapes in
    # finite time. DOP853 with an event at |theta_dot| = 20 rad/s gives the
    # escape time up to the ~exp(-20) / (2 b) = 5e-9 s still left from there
    # (DOP853 itself stops near 32 rad/s). The run must be flagged within two
    # samples after it (no fixed-step method resolves a blow-up inside its step:
    # the step containing it may still return a finite state), with no
    # NaN/overflow warning and the other runs untouched.
    sim = SimulationParams(horizon_s=10.0)

    def ev(t, x):
        return abs(x[MODEL4.theta_dot_index]) - 20.0

    ev.terminal = True
    sol = solve_ivp(lambda t, x: MODEL4.rhs(x, 0.0, -1.0), (0.0, 10.0), np.zeros(MODEL4.n_states),
                    method="DOP853", rtol=1e-12, atol=1e-12, events=ev)
    t_escape = float(sol.t_events[0][0])
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(MODEL4, PD(kp=[0.0, 20.0, 20.0], kd=[0.0, 6.0, 6.0]), [-1.0, -1.0, 1.0],
                       "sine", sim, noise=True, seeds=[1, 2, 3])
    assert res.diverged.tolist() == [True, False, False]
    h = 1.0 / sim.sample_rate_hz
    assert t_escape - 1e-9 <= res.t_diverged[0] < t_escape + 2 * h + 1e-6
    assert np.isnan(res.t_diverged[1:]).all()
    k = int(round(res.t_diverged[0] * sim.sample_rate_hz))
    for name in ("theta", "theta_m", "theta_dot", "theta_dot_m", "tau", "tip", "noise"):
        arr = getattr(res, name)
        assert np.isfinite(arr[0, :k]).all() and np.isnan(arr[0, k:]).all(), name
        assert np.isfinite(arr[1:]).all(), name
    assert np.isfinite(res.x_final).all()
    assert abs(res.x_final[0, MODEL4.theta_dot_index]) <= sim.theta_dot_max


def test_diverged_run_does_not_change_the_others():
    sim = SimulationParams(horizon_s=8.0)
    full = simulate(MODEL4, PD(kp=[0.0, 20.0, 10.0], kd=[0.0, 6.0, 3.0]), [-1.0, -1.0, 0.5],
                    "square", sim, noise=True, seeds=[7, 8, 9])
    alone = simulate(MODEL4, PD(kp=[20.0, 10.0], kd=[6.0, 3.0]), [-1.0, 0.5],
                     "square", sim, noise=True, seeds=[8, 9])
    assert full.diverged.tolist() == [True, False, False]
    for name in ("theta", "theta_m", "theta_dot_m", "tau", "tip", "x_final"):
        np.testing.assert_allclose(getattr(full, name)[1:], getattr(alone, name), rtol=0,
                                   atol=1e-12, err_msg=name)


def test_huge_and_nonfinite_torque_count_as_divergence():
    sim = SimulationParams(horizon_s=0.5)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = simulate(MODEL4, Constant([1e9, np.inf, 1.0]), [0.0, 0.0, 0.0], "zero", sim)
    assert res.diverged.tolist() == [True, True, False]
    assert res.t_diverged[1] == 0.0  # non-finite torque at the first sample
    assert 0.0 < res.t_diverged[0] <= 0.01
    np.testing.assert_array_equal(res.x_final[1], np.zeros(MODEL4.n_states))


# --------------------------------------------------------------------------- sensor, noise
def test_noise_is_seeded_and_reproducible():
    sim = SimulationParams(horizon_s=2.0)
    a = simulate(MODEL4, PD(), [0.0, 0.5], "sine", sim, noise=True, seeds=[3, 4])
    b = simulate(MODEL4, PD(), [0.0, 0.5], "sine", sim, noise=True, seeds=[3, 4])
    c = simulate(MODEL4, PD(), [0.0, 0.5], "sine", sim, noise=True, seeds=[3, 5])
    for name in ("theta", "theta_m", "tau", "noise", "x_final"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    np.testing.assert_array_equal(a.noise[0], c.noise[0])
    assert not np.array_equal(a.noise[1], c.noise[1])
    assert not np.array_equal(a.theta[1], c.theta[1])
    # Default seeds: SeedSequence(sim.seed).spawn(nb), so run i's noise depends
    # on sim.seed and i only, not on the batch size; another sim.seed differs.
    d3 = simulate(MODEL4, PD(), [0.0, 0.0, 0.0], "sine", sim, noise=True)
    d2 = simulate(MODEL4, PD(), [0.0, 0.0], "sine", sim, noise=True)
    np.testing.assert_array_equal(d3.noise[:2], d2.noise)
    assert not np.array_equal(d3.noise[0], d3.noise[1])
    e = simulate(MODEL4, PD(), [0.0], "sine", SimulationParams(horizon_s=2.0, seed=1), noise=True)
    assert not np.array_equal(e.noise[0], d2.noise[0])


class Recorder(PD):
    """PD that keeps what it saw and returned."""

    def __init__(self):
        super().__init__()
        self.seen = []

    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        tau, z = super().__call__(t, theta_m, theta_dot_m, ref, z)
        self.seen.append((t, theta_m.copy(), theta_dot_m.copy(), ref.r, tau))
        return tau, z


@pytest.mark.parametrize("noise_on", ["theta", "torque"])
def test_records_are_what_the_policy_saw_and_returned(noise_on):
    pol = Recorder()
    res = simulate(MODEL4, pol, [0.0, 0.7], "square", SimulationParams(horizon_s=0.5,
                   noise_on=noise_on), noise=True)
    t, thm, tdm, r, tau = (np.array(v) for v in zip(*pol.seen, strict=True))
    np.testing.assert_array_equal(t, res.t)
    np.testing.assert_array_equal(thm.T, res.theta_m)
    np.testing.assert_array_equal(tdm.T, res.theta_dot_m)
    np.testing.assert_array_equal(r, res.theta_ref)
    applied = tau.T + (res.noise if noise_on == "torque" else 0.0)
    np.testing.assert_array_equal(applied, res.tau)
    with pytest.raises(ValueError, match="read-only"):
        pol.seen.clear()
        simulate(MODEL4, Mutator(), [0.0], "sine", SimulationParams(horizon_s=0.01))


class Mutator(PD):
    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        theta_m[:] = 0.0
        return super().__call__(t, theta_m, theta_dot_m, ref, z)


def test_noise_off_measures_the_true_angle():
    res = simulate(MODEL4, PD(), [0.2], "sine", SimulationParams(horizon_s=1.0))
    np.testing.assert_array_equal(res.theta_m, res.theta)
    np.testing.assert_array_equal(res.noise, 0.0)


def test_theta_noise_statistics_and_hold():
    # Band-limited white noise (Simulink): held over Ts, variance P / Ts.
    sim = SimulationParams(horizon_s=20.0)  # P = 1e-3, Ts = 0.1 s -> variance 0.01 rad^2
    nb = 20
    res = simulate(MODEL4, PD(), np.zeros(nb), "sine", sim, noise=True)
    np.testing.assert_allclose(res.theta_m - res.theta, res.noise, rtol=0, atol=1e-15)
    held = res.noise[:, :-1].reshape(nb, 200, 100)  # 200 hold windows of 100 samples
    np.testing.assert_array_equal(held, held[:, :, :1] * np.ones((1, 1, 100)))
    v = held[:, :, 0].ravel()  # 4000 independent N(0, 0.01) samples
    target = sim.noise_power / sim.noise_sample_time
    # Sample variance of n Gaussians: relative s.d. sqrt(2/n) = 2.2 %; allow 5 s.d.
    assert abs(v.var() / target - 1) < 5 * math.sqrt(2 / v.size)
    assert abs(v.mean()) < 5 * math.sqrt(target / v.size)


def test_torque_noise_statistics():
    sim = SimulationParams(horizon_s=10.0, noise_on="torque", noise_sample_time=1e-3,
                           noise_power=1e-5)
    res = simulate(MODEL4, Constant(0.0), np.zeros(4), "zero", sim, noise=True)
    np.testing.assert_array_equal(res.theta_m, res.theta)
    np.testing.assert_array_equal(res.tau, res.noise)
    v = res.noise.ravel()  # 4 x 10001 independent samples, variance 1e-2
    assert abs(v.var() / 1e-2 - 1) < 5 * math.sqrt(2 / v.size)


def test_filtered_derivative_of_a_ramp_is_exact():
    # Rigid link, no disturbance, no torque, theta_dot(0) = 1: theta = t exactly.
    # tau_f y' + y = theta_dot started at y(0) = 1 stays at 1 (closed form), and
    # the discrete filter is exact for a ramp.
    model = build_model(PlantParams(), DisturbanceParams(a=0.0, b=0.0, c=0.0),
                        DiscretisationParams(n_modes=0))
    res = simulate(model, Constant(0.0), [0.0], "zero", SimulationParams(horizon_s=1.0),
                   x0=[0.0, 1.0])
    np.testing.assert_allclose(res.theta[0], res.t, rtol=0, atol=1e-12)
    np.testing.assert_allclose(res.theta_dot_m[0], 1.0, rtol=0, atol=1e-9)


def test_filtered_derivative_lag_matches_continuous_filter():
    # A unit ramp fed to tau_f y' + y = u' from rest: y(t) = 1 - exp(-t / tau_f)
    # (closed form); the discrete filter must hit it at every sample.
    from design.sensor import derivative_filter_coefficients

    h, tau_f = 1e-3, 0.01
    a, b = derivative_filter_coefficients(h, tau_f)
    t = np.arange(200) * h
    y = np.zeros_like(t)
    for k in range(1, t.size):
        y[k] = a * y[k - 1] + b * (t[k] - t[k - 1])
    np.testing.assert_allclose(y, 1.0 - np.exp(-t / tau_f), rtol=0, atol=1e-13)


def test_true_rate_measured_when_derivative_tau_is_zero():
    res = simulate(MODEL4, PD(), [0.3], "sine", SimulationParams(horizon_s=1.0, derivative_tau=0.0))
    np.testing.assert_array_equal(res.theta_dot_m, res.theta_dot)


def test_record_every_decimates():
    sim = SimulationParams(horizon_s=1.0)
    full = simulate(MODEL4, PD(), [0.1, -0.4], "sine", sim)
    dec = simulate(MODEL4, PD(), [0.1, -0.4], "sine", sim, record_every=10)
    np.testing.assert_array_equal(dec.t, full.t[::10])
    for name in ("theta", "tau", "tip", "theta_ref"):
        np.testing.assert_array_equal(getattr(dec, name), getattr(full, name)[..., ::10])
    np.testing.assert_array_equal(dec.x_final, full.x_final)


# --------------------------------------------------------------------------- references
def test_references():
    assert set(REFERENCES) >= {"sine", "square", "step", "zero"}
    s = reference("sine", 0.5)
    assert isinstance(s, RefSample)
    assert (s.r, s.r_dot, s.r_ddot) == (math.sin(0.5), math.cos(0.5), -math.sin(0.5))
    t = np.array([0.0, 9.999, 10.0, 19.999, 20.0, 30.0])
    np.testing.assert_array_equal(reference("square", t).r, [1, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(reference("square_wave", t).r, [1, 1, -1, -1, 1, -1])
    np.testing.assert_array_equal(reference("square", t).r_dot, 0.0)
    assert reference("step", 3.0).r == 1.0 and reference("zero", 3.0).r == 0.0


# --------------------------------------------------------------------------- bad input
def _past_validation(sim: SimulationParams, **values) -> SimulationParams:
    """``sim`` with ``values`` set past its validation (load_config refuses them; the simulator's
    own guard is what is tested)."""
    for k, v in values.items():
        object.__setattr__(sim, k, v)
    return sim


class WrongShape(PD):
    def __call__(self, t, theta_m, theta_dot_m, ref, z):
        return np.zeros(theta_m.size + 1), z


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(alphas=[0.0, 1.5]), r"alphas\[1\] must be finite and in \[-1, 1\]"),
        (dict(alphas=[np.nan]), r"alphas\[0\]"),
        (dict(alphas=[[0.0, 0.1]]), r"alphas must be a non-empty 1-D array"),
        (dict(alphas=[]), r"alphas must be a non-empty 1-D array"),
        (dict(reference="triangle"), r"reference must be one of"),
        (dict(seeds=[1, 2, 3]), r"seeds must have shape \(2,\)"),
        (dict(seeds=[1.0, 2.0]), r"seeds must be integers"),
        (dict(seeds=[1, -2]), r"seeds must be >= 0"),
        (dict(x0=np.zeros(3)), r"x0 must have shape \(10,\) or \(2, 10\)"),
        (dict(x0=np.full(10, np.nan)), r"x0 must be finite"),
        (dict(x0=np.r_[2e4, np.zeros(9)]), r"x0 must lie inside the divergence bounds"),
        (dict(record_every=0), r"record_every must be an integer >= 1"),
        (dict(sim=SimulationParams(horizon_s=0.0015)), r"horizon_s must be a positive whole"),
        (dict(sim=_past_validation(SimulationParams(), noise_sample_time=1e-4), noise=True),
         r"noise_sample_time"),
        (dict(policy=WrongShape()), r"policy returned tau of shape \(3,\)"),
    ],
)
def test_bad_inputs(kwargs, match):
    args = dict(model=MODEL4, policy=PD(), alphas=[0.0, 0.1], reference="sine",
                sim=SimulationParams(horizon_s=0.01))
    args.update(kwargs)
    with pytest.raises(ValueError, match=match):
        simulate(**args)


@pytest.mark.parametrize(
    "field, value",
    [("sample_rate_hz", 0.0), ("sample_rate_hz", np.nan), ("horizon_s", -1.0),
     ("max_step_s", 0.0), ("theta_dot_max", 0.0), ("theta_max", np.inf)],
)
def test_bad_simulation_params(field, value):
    with pytest.raises(ConfigError, match=f"simulation.{field}"):
        SimulationParams(**{field: value})


def test_reference_rejects_nan_time():
    with pytest.raises(ValueError, match="reference time t must be finite"):
        reference("sine", [0.0, np.nan])


@pytest.mark.parametrize(("reading", "kind", "alpha"), [
    ("paper", "hybrid", -1.0), ("paper", "smc", 1.0), ("corrected", "hybrid", -1.0),
])
def test_study_controllers_match_dop853(reading, kind, alpha):
    # The same 1e-6 requirement with the controllers the study actually runs
    # (saturation, fuzzy weights, the synthesised H-inf state), not only a PD law.
    from design.controllers import make_controller
    from design.params import Study

    study = Study()
    model = build_model(study.plant, study.disturbance, study.discretisation)
    ctrl = make_controller(study, reading, kind)
    sim = SimulationParams(horizon_s=20.0)
    ours = simulate(model, ctrl, [alpha], "sine", sim)
    ref = _dop853_closed_loop(model, ctrl, [alpha], sim, "sine")
    assert not ours.diverged.any()
    assert np.abs(ours.x_final - ref).max() < REQUIRED_TOL


# --------------------------------------------------------------------------- blocks
def _same_layout_and_bits(a, b, name):
    a, b = np.asarray(a), np.asarray(b)
    assert a.shape == b.shape and a.strides == b.strides, name
    np.testing.assert_array_equal(a, b, err_msg=name)  # NaN == NaN here


@pytest.mark.parametrize("noise", [False, True])
def test_simulate_blocks_is_each_block_alone_bit_for_bit(noise):
    # Reference: separate simulate() calls. Blocks of different sizes, one run that
    # diverges (zero gains, alpha = -1), a stateful controller next to stateless ones.
    from design.controllers import make_controller
    from design.params import Study
    from design.simulate import simulate_blocks

    study = Study()
    sim = SimulationParams(horizon_s=4.0)  # the zero-gain run escapes at 3.5 s
    pols = [PD(kp=[0.0, 20.0, 20.0], kd=[0.0, 6.0, 6.0]), make_controller(study, "corrected", "hybrid"),
            make_controller(study, "paper", "hybrid"), PD(kp=5.0, kd=2.0)]
    alphas = [[-1.0, -1.0, 1.0], np.linspace(-1.0, 1.0, 7), [0.5, -0.2], np.repeat([0.0, 1.0], 3)]
    # one engine for both (a study controller alone would take the compiled loop, the mixed
    # batch the numpy loop: the two agree to rounding, tests/unit/test_kernel.py)
    blocks = simulate_blocks(MODEL4, pols, alphas, "square", sim, noise=noise, engine="numpy")
    assert blocks[0].diverged[0] and not blocks[0].diverged[2]
    for pol, a, got in zip(pols, alphas, blocks, strict=True):
        alone = simulate(MODEL4, pol, a, "square", sim, noise=noise, engine="numpy")
        for f in dataclasses.fields(alone):
            _same_layout_and_bits(getattr(alone, f.name), getattr(got, f.name), f.name)
        assert (got.theta_m is got.theta) == (alone.theta_m is alone.theta)


def test_simulate_blocks_rejects_mismatched_input():
    from design.simulate import simulate_blocks

    sim = SimulationParams(horizon_s=0.01)
    with pytest.raises(ValueError, match="one alpha array per policy"):
        simulate_blocks(MODEL4, [PD(), PD()], [[0.0, 0.1]], "sine", sim)
    with pytest.raises(ValueError, match="policy 1 returned tau of shape"):
        simulate_blocks(MODEL4, [PD(), WrongShape()], [[0.0, 0.1], [0.2, 0.3]], "sine", sim)


# --------------------------------------------------------------------------- one plant per run
@pytest.mark.parametrize("grouped", [False, True])
def test_simulate_plants_matches_each_plant_alone_to_rounding(grouped):
    # Reference: simulate() on each run's own plant (one GEMM per step there, stacked
    # per-plant products here: the same arithmetic summed in another order). Plants of
    # different stiffness, tip mass and damping; two blocks with different policies (the
    # same plant list in both: the grouped layout; or not); noise with explicit seeds; one
    # run (zero gains, alpha = -1) that escapes at 3.5 s.
    from design.controllers import make_controller
    from design.params import Study
    from design.simulate import simulate_plants

    study = Study()
    sim = SimulationParams(horizon_s=4.0)
    plants = [build_model(PlantParams(EI=ei, m=m, zeta=z), discretisation=DiscretisationParams(n_modes=4))
              for ei, m, z in ((2.0, 0.6, 0.0), (1.7, 0.7, 0.01), (2.3, 0.5, 0.02))]
    if grouped:
        pols = [make_controller(study, "corrected", "hybrid"), PD(kp=[20.0, 0.0, 20.0], kd=[6.0, 0.0, 6.0])]
        models = [plants, plants]
        alphas = [[0.3, -0.5, 1.0], [0.2, -1.0, 0.5]]
        seeds = [np.array([11, 12, 13]), np.array([14, 15, 16])]
    else:
        pols = [make_controller(study, "corrected", "hybrid"), PD(kp=[20.0, 0.0], kd=[6.0, 0.0])]
        models = [plants, [plants[1], plants[0]]]
        alphas = [[0.3, -0.5, 1.0], [0.2, -1.0]]
        seeds = [np.array([11, 12, 13]), np.array([14, 15])]
    got = simulate_plants(models, pols, alphas, "sine", sim, noise=True, seeds=seeds)
    assert got[1].diverged.tolist()[:2] == [False, True]
    for i, (ms, pol) in enumerate(zip(models, pols, strict=True)):
        for j, m in enumerate(ms):
            one = PD(kp=pol.kp[j], kd=pol.kd[j]) if isinstance(pol, PD) else pol
            alone = simulate(m, one, [alphas[i][j]], "sine", sim, noise=True, seeds=seeds[i][j:j + 1])
            assert got[i].diverged[j] == alone.diverged[0]
            if alone.diverged[0]:
                assert got[i].t_diverged[j] == alone.t_diverged[0]
                continue
            scale = np.max(np.abs(alone.x_final))
            np.testing.assert_allclose(got[i].x_final[j], alone.x_final[0], rtol=0, atol=1e-11 * scale)
            np.testing.assert_allclose(got[i].theta[j], alone.theta[0], rtol=0, atol=1e-11)
            np.testing.assert_allclose(got[i].tau[j], alone.tau[0], rtol=0, atol=1e-9)
            np.testing.assert_array_equal(got[i].noise[j], alone.noise[0])  # same stream, exactly


def test_simulate_plants_rejects_mismatched_plants():
    from design.simulate import simulate_plants

    sim = SimulationParams(horizon_s=0.01)
    m2 = build_model(discretisation=DiscretisationParams(n_modes=2))
    with pytest.raises(ValueError, match="block 0: 1 plants for 2 alphas"):
        simulate_plants([[MODEL4]], [PD()], [[0.0, 0.1]], "sine", sim)
    with pytest.raises(ValueError, match="plant 1 has 2 modes"):
        simulate_plants([[MODEL4, m2]], [PD()], [[0.0, 0.1]], "sine", sim)
    with pytest.raises(TypeError, match="plant 0 must be a FlexibleLink"):
        simulate_plants([["x"]], [PD()], [[0.0]], "sine", sim)
