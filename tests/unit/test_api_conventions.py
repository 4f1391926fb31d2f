"""The API in python-control's and MATLAB's idiom (issue 21 items 1, 2, 4).

References: the TOML files themselves (read with tomllib) for the study an arm carries;
python-control's own ``feedback`` for which sign of K closes a stable loop, and its
``sample_system`` + ``feedback`` for the discrete loops; the gains as written for the
input names; the recorded arrays recombined by hand (numpy) for the ``TimeResponseData``
names and the step metrics; the frequency response evaluated directly,
``C (j w I - A)^-1 B + D``, and python-control's H-infinity norm for the bounded-real bounds.
"""

from __future__ import annotations

import tomllib
import warnings
from pathlib import Path

import control
import numpy as np
import pytest

from design.controllers import closed_loop_linear
from design.lti import LTIController
from design.params import Study
from design.simulate import RefSample
from verify import api

ROOT = Path(__file__).resolve().parents[2]
STUDY = Study()
D = STUDY.disturbance
J = STUDY.plant.J_rigid
H = 1.0 / STUDY.simulation.sample_rate_hz
RIGID = api.build_plant(n_modes=0)
KP, KD, T_F = 1.0, 0.5, 0.02


def _pd_python_control_habit() -> control.TransferFunction:
    """A PD written for u = K (r - y): kp + kd s / (T s + 1), positive."""
    return control.tf([KD + KP * T_F, KP], [T_F, 1.0])


ALPHAS = np.linspace(-1, 1, 41)


def _stable_by_python_control(K, alphas=ALPHAS) -> bool:
    """The API's loop tau = K theta_m is python-control's positive feedback of K around the plant."""
    for a in alphas:
        P = control.ss([[0.0, 1.0], [0.0, D.slope(a) / J]], [[0.0], [1.0 / J]], [[1.0, 0.0]], 0.0)
        if np.max(np.linalg.eigvals(control.feedback(P, control.ss(K), sign=+1).A).real) >= 0:
            return False
    return True


# --------------------------------------------------------------------------- 1. the arm carries its study
def test_the_arm_remembers_its_study_and_an_explicit_study_wins():
    cfg = tomllib.loads((ROOT / "configs" / "quanser_rfl.toml").read_text())
    arm = api.build_plant(ROOT / "configs" / "quanser_rfl.toml", n_modes=0)
    assert isinstance(arm, api.Arm) and arm.study.name == "quanser_rfl"
    assert arm.study.discretisation.n_modes == 0 and arm.study.plant == arm.plant
    r = 0.0044847047  # the config's torque scale
    K = -control.tf([0.6 * r + 2 * r * 0.01, 2 * r], [0.01, 1])
    own = api.certify(K, arm, kinds=("qsr_passivity",))[0]
    assert own.holds, own.reason
    assert f"nu = {cfg['certificates']['qsr_nu']}" in own.claim  # 4.459602, not the paper's 0.02
    assert own.eps == cfg["certificates"]["eps"]
    paper = api.certify(K, arm, study=Study(), kinds=("qsr_passivity",))[0]
    assert "nu = 0.02" in paper.claim and paper.eps == 1e-6


def test_simulate_and_margin_use_the_arms_sample_rate():
    study = api.load_study({"simulation": {"sample_rate_hz": 500.0}, "discretisation": {"n_modes": 0}})
    arm = api.build_plant(study)
    K = control.ss([], [], [], [[-KP, -KD]])
    res = api.simulate(K, arm, reference="step", horizon=0.1)
    assert res.time[1] - res.time[0] == pytest.approx(1 / 500.0)
    c = api.certify(K, arm, kinds=("sampled_robust_stability",))[0]
    assert c.holds and "at 500 Hz" in c.claim
    assert "at 1000 Hz" in api.certify(K, arm, study=Study(), kinds=("sampled_robust_stability",))[0].claim
    assert "500 Hz" in repr(arm)


def test_linearize_is_linearise():
    a, b = RIGID.linearize(0.3), RIGID.linearise(0.3)
    for m in ("A", "B", "C", "D"):
        np.testing.assert_array_equal(getattr(a, m), getattr(b, m))


# --------------------------------------------------------------------------- 2. sign convention
def test_python_control_sign_is_named_as_the_likely_mistake():
    K = _pd_python_control_habit()
    assert not _stable_by_python_control(K) and _stable_by_python_control(-K)
    wrong = api.certify(K, RIGID, kinds=("robust_stability", "bounded_real"))
    assert not wrong.holds
    for c in wrong:
        assert c.reason.startswith("likely a sign mistake: the loop is unstable with K")
        assert "u = K (r - y)" in c.reason and "pass -K" in c.reason
    assert wrong.sign_hint and "pass -K" in repr(wrong)
    right = api.certify(-K, RIGID, kinds=("robust_stability", "bounded_real"))
    assert right.holds and right.sign_hint == ""


def test_no_sign_hint_when_neither_sign_stabilises():
    # no control: the anti-damping c - b alpha > 0 at alpha = -1 makes K and -K = 0 unstable alike
    K = control.ss([], [], [], [[0.0]])
    assert not _stable_by_python_control(K)
    c = api.certify(K, RIGID, kinds=("robust_stability",))[0]
    assert not c.holds and "sign" not in c.reason


def test_a_run_that_diverges_with_the_wrong_sign_warns():
    K = _pd_python_control_habit()
    with pytest.warns(api.SignConventionWarning, match=r"diverged: likely a sign mistake.*pass -K"):
        res = api.simulate(K, RIGID, reference="step", alphas=[-1.0, 0.0], horizon=10.0)
    assert res.diverged.any() and res.notes and "pass -K" in res.notes[0]
    assert "note: likely a sign mistake" in repr(res)
    with warnings.catch_warnings():
        warnings.simplefilter("error", api.SignConventionWarning)
        ok = api.simulate(-K, RIGID, reference="step", alphas=[-1.0, 0.0], horizon=10.0)
    assert not ok.diverged.any() and ok.notes == ()


def test_inputs_are_read_by_name():
    kp, kd = 2.0, 0.7
    swapped = control.ss([], [], [], [[-kd, -kp]], inputs=["theta_dot_m", "theta_m"])
    plain = control.ss([], [], [], [[-kp, -kd]])
    a, b = (LTIController(k, STUDY.simulation) for k in (swapped, plain))
    np.testing.assert_array_equal(a.linear.Dk, [[-kp, -kd]])  # the gains as written, by name
    assert a.inputs == ("theta_dot_m", "theta_m") and b.inputs == ("theta_m", "theta_dot_m")
    y = np.array([0.3, -0.2]), np.array([0.1, 0.5])
    tau, _ = a(0.0, *y, RefSample(0.0, 0.0, 0.0), a.initial_state(2))
    np.testing.assert_allclose(tau, -kp * y[0] - kd * y[1], rtol=1e-15)
    ca, cb = (api.certify(k, RIGID, kinds=("bounded_real",))[0] for k in (swapped, plain))
    assert ca.holds and ca.bound == pytest.approx(cb.bound, rel=1e-9)
    rate_only = LTIController(control.ss([], [], [], [[-kd]], inputs=["theta_dot_m"]), STUDY.simulation)
    np.testing.assert_array_equal(rate_only.linear.Dk, [[0.0, -kd]])


@pytest.mark.parametrize("K, match", [
    (control.ss([], [], [], [[1.0]], inputs=["e"]), r"controller input 'e' is not a measurement"),
    (control.ss([], [], [], [[1.0, 2.0]], inputs=["theta_m", "theta"]), "same measurement twice"),
    (control.ss([], [], [], [[1.0, 2.0]], inputs=["u[0]", "rate"]), r"controller input 'u\[0\]'"),
    (control.tf([1.0], [1.0, 0.5], dt=True), r"dt = True .* dt = 0\.001 s"),
    ((control.tf("z") - 1) / control.tf("z"), r"dt = True"),  # control.tf("z") has dt = True
])
def test_misnamed_inputs_and_an_unspecified_period_are_refused(K, match):
    with pytest.raises(ValueError, match=match):
        LTIController(K, STUDY.simulation)
    with pytest.raises(ValueError, match=match):
        api.certify(K, RIGID, kinds=("robust_stability",))


# --------------------------------------------------------------------------- discrete controllers
def _sampled_loop_stable(K, alphas=ALPHAS) -> bool:
    """python-control's discrete loop: ZOH plant theta/tau with the discrete K, positive feedback."""
    for a in alphas:
        P = control.ss([[0.0, 1.0], [0.0, D.slope(a) / J]], [[0.0], [1.0 / J]], [[1.0, 0.0]], 0.0)
        cl = control.feedback(control.sample_system(P, H, "zoh"), control.ss(K), sign=+1)
        if np.max(np.abs(np.linalg.eigvals(cl.A))) >= 1.0:
            return False
    return True


KP_I, KI, KD_I = 6.0, 2.0, 1.5


def _discrete_pid_recipe() -> control.TransferFunction:
    """The module docstring's recipe: backward-difference PID (poles z = 1 and z = 0)."""
    z = control.tf([1, 0], [1], dt=H)  # control.tf("z", dt=H) raises TypeError in 0.10.2
    return -(KP_I + KI * H * z / (z - 1) + KD_I * (z - 1) / (H * z))


def test_the_discrete_recipe_needs_the_working_spelling_of_z():
    with pytest.raises(TypeError):
        control.tf("z", dt=H)  # what the recipe warns against (python-control 0.10.2)
    K = _discrete_pid_recipe()
    assert K.dt == H and sorted(np.round(np.abs(K.poles()), 12)) == [0.0, 1.0]


def test_discrete_pid_recipe_simulates_and_its_integral_removes_the_offset():
    K = _discrete_pid_recipe()
    assert _sampled_loop_stable(K)
    res = api.simulate(K, RIGID, reference="step", alphas=[-1.0, 0.0, 1.0], horizon=15.0)
    assert not res.diverged.any()
    # at rest the disturbance is the constant a + b = 0.4 N m: the PD alone settles where
    # kp (theta - theta_d) = a + b, an error theta_d - theta = -(a + b) / kp = -0.067 rad; the
    # integral removes it
    assert np.max(np.abs(res.error[:, -1])) < 2e-3
    z = control.tf([1, 0], [1], dt=H)
    pd_only = api.simulate(-(KP_I + KD_I * (z - 1) / (H * z)), RIGID, reference="step", alphas=[0.0],
                           horizon=15.0)
    assert pd_only.error[0, -1] == pytest.approx(-(D.a + D.b) / KP_I, abs=1e-3)


def test_discrete_pid_recipe_continuous_kinds_say_why_they_cannot_be_posed():
    # a pole at z = 0 has no continuous-time ZOH equivalent: those kinds do not apply, and say so
    certs = api.certify(_discrete_pid_recipe(), RIGID, kinds=("robust_stability", "bounded_real"))
    for c in certs:
        assert not c.holds and "no continuous-time ZOH equivalent" in c.reason


def test_discrete_pid_recipe_sampled_certificate_holds():
    K = _discrete_pid_recipe()
    assert _sampled_loop_stable(K)
    c = api.certify(K, RIGID, kinds=("sampled_robust_stability",))[0]
    assert c.holds, c.reason


def _tustin_pid() -> control.TransferFunction:
    Kc = -(KP_I + KI * control.tf([1], [1, 0]) + KD_I * control.tf([1, 0], [0.01, 1]))
    return control.c2d(Kc, H, "tustin")


@pytest.mark.parametrize("kind", [
    "robust_stability", "bounded_real",
    "sampled_robust_stability",
])
def test_a_stable_tustin_pid_is_certified(kind):
    K = _tustin_pid()
    assert _sampled_loop_stable(K)
    c = api.certify(K, RIGID, kinds=(kind,))[0]
    assert c.holds, c.reason
    res = api.simulate(K, RIGID, reference="step", alphas=[-1.0, 1.0], horizon=5.0)
    assert not res.diverged.any()


# --------------------------------------------------------------------------- 4. results that print
def test_bounded_real_has_a_lower_and_an_upper_bound():
    K = -_pd_python_control_habit()
    c = api.certify(K, RIGID, kinds=("bounded_real",))[0]
    assert c.holds and c.upper == c.bound and c.lower <= c.upper
    # the lower bound is attained: sigma_max of T_we at (critical alpha, frequency), evaluated directly
    sys = closed_loop_linear(RIGID, LTIController(K, STUDY.simulation), c.critical_alpha)[0, 0]
    A, B, C_, D_ = (np.asarray(m) for m in (sys.A, sys.B, sys.C, sys.D))
    w = c.critical_frequency
    g = abs((C_ @ np.linalg.solve(1j * w * np.eye(A.shape[0]) - A, B) + D_)[0, 0])
    assert g == pytest.approx(c.lower, rel=1e-9)
    # the upper bound bounds python-control's norm at every alpha of a fine grid
    for a in np.linspace(-1, 1, 41):
        s = closed_loop_linear(RIGID, LTIController(K, STUDY.simulation), a)[0, 0]
        assert np.max(np.linalg.eigvals(s.A).real) < 0
        assert control.norm(s, "inf") <= c.bound
    assert "lower bound" in repr(c) and "gamma = " in repr(c)


def test_certificates_print_as_summaries():
    K = -_pd_python_control_habit()
    certs = api.certify(K, RIGID)
    text = repr(certs)
    assert text.splitlines()[0] == "Certificates of 'lti' on rigid, alpha in [-1, 1] s/rad: 5 of 5 hold"
    assert len(text.splitlines()) == 1 + len(api.DEFAULT_KINDS)
    assert "<table>" in certs._repr_html_() and "bounded_real" in certs._repr_html_()
    rs, br, samp = certs["robust_stability"], certs["bounded_real"], certs["sampled_robust_stability"]
    assert "Lyapunov" in rs.bound_meaning and "decays" in rs.bound_meaning
    # a bound optimised to the edge: margin ~ eps by construction, said so
    assert 0 < br.margin < 10 * br.eps and "not a near miss" in br.margin_text
    # the sampled kind proves |z| < 1; it has no bound (not "0.0 decay_rate")
    assert samp.bound is None and samp.bound_name == "" and "unit circle" in samp.claim
    assert "holds for 'lti'" in repr(rs) and "proves:" in repr(rs)


def test_simresult_has_python_controls_names():
    K = control.ss([], [], [], [[-3.0, -1.0]])
    res = api.simulate(K, RIGID, reference="sine", alphas=[0.0, 0.5], horizon=1.0, noise=True, seeds=[1, 2])
    assert res.time is res.t and res.ntraces == 2
    assert res.outputs.shape == (5, 2, res.t.size) and res.inputs.shape == (2, 2, res.t.size)
    lab = res.output_labels
    for name, arr in (("theta", res.theta), ("tau", res.tau), ("theta_dot", res.theta_dot),
                      ("tip_deflection", res.tip)):
        np.testing.assert_array_equal(res.outputs[lab.index(name)], arr)
    np.testing.assert_array_equal(res.outputs[lab.index("e")], res.theta_ref[None] - res.theta)
    np.testing.assert_array_equal(res.error, res.theta_ref[None] - res.theta)
    np.testing.assert_array_equal(res.controller_input, res.theta_m - res.theta_ref[None])
    np.testing.assert_array_equal(res.inputs[0], np.broadcast_to(res.theta_ref, res.theta.shape))
    np.testing.assert_array_equal(res.inputs[1], res.noise)
    assert res.states is None
    tr = res.to_timeresponse()
    assert isinstance(tr, control.TimeResponseData) and tr.ntraces == 2
    np.testing.assert_array_equal(tr.outputs[lab.index("theta")], res.theta)
    assert list(tr.output_labels) == list(lab)
    assert "2 run(s) of 1 s" in repr(res) and "<table" in res._repr_html_()


def test_plot_shows_any_recorded_signal():
    import matplotlib

    matplotlib.use("Agg")
    res = api.simulate(control.ss([], [], [], [[-3.0, -1.0]]), RIGID, horizon=0.5)
    fig = res.plot(["theta", "theta_dot", "tip", "controller_input"])
    assert [ax.get_ylabel() for ax in fig.axes] == [res.PLOTTABLE[s] for s in
                                                   ("theta", "theta_dot", "tip", "controller_input")]
    assert len(res.plot().axes) == 3
    with pytest.raises(ValueError, match="cannot be plotted"):
        res.plot(["omega"])


def test_step_info_against_the_recorded_response():
    K = -_pd_python_control_habit()
    res = api.simulate(K, RIGID, reference="step", alphas=[0.0, 1.0], horizon=15.0)
    info = res.step_info()
    for i in range(2):
        y, t = res.theta[i], res.t
        assert info.Peak[i] == pytest.approx(np.max(y), rel=1e-12)
        assert info.PeakTime[i] == pytest.approx(t[np.argmax(y)], abs=1e-12)
        assert info.Overshoot[i] == pytest.approx(100 * (np.max(y) - 1.0), rel=1e-9)
        k10, k90 = np.flatnonzero(y >= 0.1)[0], np.flatnonzero(y >= 0.9)[0]
        assert info.RiseTime[i] == pytest.approx(t[k90] - t[k10], abs=1e-12)
    track = res.tracking_info()
    np.testing.assert_allclose(track.rms_error, np.sqrt(np.mean((1.0 - res.theta) ** 2, axis=1)), rtol=1e-12)
    with pytest.raises(ValueError, match="step_info needs a reference"):
        api.simulate(K, RIGID, reference="sine", horizon=0.1).step_info()
