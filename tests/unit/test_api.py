"""The public API (verify/api.py, design/lti.py) against independent references (issue 13).

References: the rigid link's closed-loop characteristic polynomial written out here
(J s^2 - (c - b alpha) s)(T s + 1) + kp (T s + 1) + kd s, scanned over alpha (the boundary
kd = b + c of the unfiltered PD); python-control's own discrete-time interconnection
(``sample_system`` + ``feedback``) for the sampled loop and its ``forced_response`` for the
discretised controller; the closed form (c - kd) / b of the alpha margin.
"""

from __future__ import annotations

import dataclasses
import math
import re
from pathlib import Path

import control
import numpy as np
import pytest

from design.lti import LinearArm, LTIController, continuous_equivalent
from design.params import Study
from design.simulate import RefSample
from verify import api

ROOT = Path(__file__).resolve().parents[2]
STUDY = Study()
D = STUDY.disturbance
J = STUDY.plant.I_h + STUDY.plant.rho * STUDY.plant.L**3 / 3 + STUDY.plant.m * STUDY.plant.L**2
RIGID = api.build_plant(n_modes=0)
KP, T_F = 1.0, 0.02  # a PD with its own derivative filter: tau = -(kp + kd s / (T s + 1)) theta_m
H = 1.0 / STUDY.simulation.sample_rate_hz


def _filtered_pd(kd: float) -> control.TransferFunction:
    return -control.tf([kd + KP * T_F, KP], [T_F, 1.0])


def _scan_continuous(kd: float, n: int = 2001) -> bool:
    """Every alpha of a fine grid: the closed loop's characteristic polynomial is Hurwitz."""
    for a in np.linspace(D.alpha_min, D.alpha_max, n):
        k = D.c - D.b * a
        p = np.polyadd(np.polymul([J, -k, 0.0], [T_F, 1.0]), np.polyadd([KP * T_F, KP], [kd, 0.0]))
        if np.max(np.roots(p).real) >= 0:
            return False
    return True


def _scan_sampled(kd: float, n: int = 401) -> bool:
    """python-control's discrete loop: ZOH plant theta/tau, ZOH controller, positive feedback."""
    Kd = control.sample_system(control.ss(_filtered_pd(kd)), H, "zoh")
    for a in np.linspace(D.alpha_min, D.alpha_max, n):
        P = control.ss([[0.0, 1.0], [0.0, (D.c - D.b * a) / J]], [[0.0], [1.0 / J]], [[1.0, 0.0]], 0.0)
        cl = control.feedback(control.sample_system(P, H, "zoh"), Kd, sign=+1)
        if np.max(np.abs(np.linalg.eigvals(cl.A))) >= 1.0:
            return False
    return True


@pytest.mark.parametrize("kd", [0.15, 0.205, 0.235, 0.3, 0.6])
def test_certify_agrees_with_a_brute_force_scan_across_kd_b_plus_c(kd):
    # the rigid link is robustly stable iff kd exceeds the largest anti-damping b + c = 0.22
    # (shifted a little by the filter); certified <=> stable on the scan, on both sides
    certs = api.certify(_filtered_pd(kd), RIGID, kinds=("robust_stability", "sampled_robust_stability"))
    assert certs["robust_stability"].holds == _scan_continuous(kd)
    assert certs["sampled_robust_stability"].holds == _scan_sampled(kd)
    assert certs.holds == (kd > D.b + D.c)
    if not certs.holds:
        assert certs["robust_stability"].reason  # says why


def test_certify_on_the_flexible_link_agrees_with_python_control_feedback():
    # kept modes N = 2: python-control closes the loop from the plant's own StateSpace
    arm = api.build_plant(n_modes=2)
    for kd, want in ((0.15, False), (0.4, True)):
        stable = all(np.max(np.linalg.eigvals(control.feedback(
            arm.linearise(a)[0, 0], control.ss(_filtered_pd(kd)), sign=+1).A).real) < 0
            for a in np.linspace(-1, 1, 201))
        assert stable == want
        assert api.certify(_filtered_pd(kd), arm, kinds=("robust_stability",)).holds == want


def test_discrete_controller_is_certified_as_its_continuous_equivalent():
    Kc = control.ss(_filtered_pd(0.3))
    Kd = control.sample_system(Kc, H, "zoh")
    lc, ld = LTIController(Kc, STUDY.simulation), LTIController(Kd, STUDY.simulation)
    for a, b in zip((lc.linear.Ak, lc.linear.Bk, lc.linear.Ck, lc.linear.Dk),
                    (ld.linear.Ak, ld.linear.Bk, ld.linear.Ck, ld.linear.Dk), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-8, atol=1e-10)
    assert api.certify(Kd, RIGID, kinds=("robust_stability",)).holds
    with pytest.raises(ValueError, match=r"dt = 0\.002 s; the simulation samples at 0\.001 s"):
        LTIController(control.sample_system(Kc, 2 * H, "zoh"), STUDY.simulation)
    with pytest.raises(ValueError, match="no continuous-time ZOH equivalent"):
        continuous_equivalent(np.array([[-0.5]]), np.array([[1.0]]), H)


def test_a_discrete_integrator_is_an_exact_s_0_pole_of_the_continuous_equivalent():
    # issue 19: the principal logarithm put a z = 1 pole at s = +-3.6e-12
    kp, ki, kd, Tf = 2.0, 0.5, 1.5, 0.02
    s = control.tf("s")
    Kd = control.sample_system(control.ss(-(kp + ki / s + kd * s / (Tf * s + 1))), H, "zoh")
    assert np.any(np.asarray(Kd.A) != np.eye(Kd.nstates))  # not a trivially diagonal case
    c = LTIController(Kd, STUDY.simulation)
    ev = np.linalg.eigvals(c.linear.Ak)
    assert np.sum(ev == 0.0) == 1  # exactly zero, not 1e-12
    np.testing.assert_allclose(np.sort(ev.real), [-1.0 / Tf, 0.0], rtol=1e-9, atol=0)
    # the same controller: its ZOH has the discrete transfer function (another state basis)
    back = control.sample_system(control.ss(c.linear.Ak, c.linear.Bk, c.linear.Ck, c.linear.Dk), H, "zoh")
    for w in (0.1, 3.0, 300.0):
        z = np.exp(1j * w * H)
        got = np.atleast_2d(back(z))
        assert got[0, 0] == pytest.approx(complex(Kd(z)), rel=1e-9)
        assert got[0, 1] == 0  # no gain on theta_dot_m
    assert api.certify(Kd, RIGID, kinds=("robust_stability",)).holds


def test_the_every_mode_sampled_kind_through_certify():
    h = H
    pid = control.ss([[1.0]], [[-h, 0.0]], [[0.5]], [[-2.0, -1.5]], h)  # an exact integrator
    c = api.certify(pid, kinds=("sampled_truncation_robust_stability",))[0]
    assert c.holds, c.reason
    assert "every mode" in c.claim and c.detail.tail.n_kept >= 4


def test_lti_policy_is_the_zoh_controller_python_control_simulates():
    K = control.ss([[-3.0, 1.0], [0.0, -5.0]], [[1.0, 0.5], [0.0, 2.0]], [[1.0, -1.0]], [[0.1, 0.2]])
    pol = LTIController(K, STUDY.simulation)
    rng = np.random.default_rng(4)
    y = rng.normal(size=(2, 60))
    want = np.ravel(control.forced_response(control.sample_system(K, H, "zoh"), U=y).outputs)
    z = pol.initial_state(1)
    got = []
    for k in range(60):
        tau, z = pol(k * H, y[0, k:k + 1], y[1, k:k + 1], RefSample(0.0, 0.0, 0.0), z)
        got.append(tau[0])
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    # the reference is subtracted: tau = K [theta_m - r, theta_dot_m - r_dot]
    t1, _ = pol(0.0, np.array([0.3]), np.array([0.1]), RefSample(0.3, 0.1, 0.0), pol.initial_state(1))
    assert t1[0] == 0.0


def test_alpha_margin_is_the_closed_form():
    # PD kd on theta_dot (true rate): stable while c - b alpha < kd, i.e. alpha > (c - kd) / b;
    # there J s^2 + (kd - c + b alpha) s + kp has its roots at +-j sqrt(kp / J)
    kd = 0.3
    m = api.robustness_margin(control.ss([], [], [], [[-KP, -kd]]), RIGID,
                              study={"simulation": {"derivative_tau": 0.0}}, parameters=["alpha"], tol=0.005)
    exact = -(D.c - kd) / D.b  # the scaling of [-1, 1] that reaches alpha = (c - kd) / b
    assert m.lower <= exact <= m.upper and m.upper - m.lower <= 0.005
    assert m.not_certified - m.lower <= 0.005
    assert m.destabilising["alpha"] == pytest.approx((D.c - kd) / D.b, abs=0.005)
    assert m.critical_frequency == pytest.approx(math.sqrt(KP / J), rel=1e-3)
    assert list(m.to_pandas().columns[:4]) == ["parameter", "kind", "lower", "upper"]


def test_plant_parameter_margin_on_a_grid():
    # the rigid PD loop's stability does not depend on the tip mass: certified up to max_scale
    m = api.robustness_margin(control.ss([], [], [], [[-1.0, -0.5]]), RIGID, parameters=["m"],
                              max_scale=2.0, n_grid=2)
    assert (m.lower, m.upper, m.not_certified) == (2.0, math.inf, math.inf) and "grid" in m.method
    assert m.destabilising is None and m.critical_frequency is None


def test_linear_arm_family_gives_the_study_model_certificates():
    # the rigid link as a user's own alpha-family: the same bounded-real bound
    arm = LinearArm(lambda a: RIGID.linearise(a)[[0, 1], 0], -1.0, 1.0)
    K = _filtered_pd(0.4)
    a, b = (api.certify(K, p, kinds=("bounded_real",))[0] for p in (arm, RIGID))
    assert a.holds and b.holds
    assert a.bound == pytest.approx(b.bound, rel=1e-6)
    refused = api.certify(K, arm, kinds=("sampled_robust_stability",))[0]
    assert not refused.holds and "flexible-link model" in refused.reason


def test_simulate_accepts_custom_references_and_returns_tables_and_plots():
    K = control.ss([], [], [], [[-3.0, -1.0]])
    named = api.simulate(K, RIGID, reference="sine", alphas=[0.0, 0.5], horizon=1.0)
    own = api.simulate(K, RIGID, reference=lambda t: RefSample(np.sin(t), np.cos(t), -np.sin(t)),
                       alphas=[0.0, 0.5], horizon=1.0)
    np.testing.assert_array_equal(own.theta, named.theta)  # the same reference, given by hand
    sampled = api.simulate(K, RIGID, reference=np.sin(np.arange(1001) * H), alphas=[0.0, 0.5], horizon=1.0)
    np.testing.assert_allclose(sampled.theta, named.theta, atol=1e-6)  # derivatives by differences
    df = named.to_pandas()
    assert len(df) == 2 * 1001 and df.groupby("run").alpha.first().tolist() == [0.0, 0.5]
    np.testing.assert_array_equal(df.error.to_numpy(), (named.theta_ref - named.theta).ravel())
    fig = named.plot()
    assert len(fig.axes) == 3
    with pytest.raises(ValueError, match="needs 1001 values"):
        api.simulate(K, RIGID, reference=np.zeros(10), horizon=1.0)


@pytest.mark.parametrize("call, exc, match", [
    (lambda: api.certify(control.ss([], [], [], [[-1.0]]), RIGID, kinds=("nyquist",)), ValueError,
     r"unknown certificate kind\(s\) \['nyquist'\]"),
    (lambda: api.certify(control.ss([], [], [], [[-1.0]]), RIGID, alpha=(1.0, -1.0)), ValueError,
     "lo <= hi"),
    (lambda: api.certify(3.0, RIGID), TypeError, "controller must be"),
    (lambda: LTIController(control.ss([], [], [], [[1.0, 2.0, 3.0]]), STUDY.simulation), ValueError,
     "got 3 input"),
    (lambda: LTIController(control.tf([1.0], [1.0]), "1 kHz"), TypeError, "sim must be"),
    (lambda: LinearArm(lambda a: control.ss([[a]], [[1.0 + a]], [[1.0], [0.0]], 0), -1.0, 1.0), ValueError,
     "B depends on alpha"),
    (lambda: api.load_study(42), TypeError, "config must be"),
])
def test_bad_inputs(call, exc, match):
    with pytest.raises(exc, match=match):
        call()


# --------------------------------------------------------------------------- README and notebook
def _readme_example() -> str:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Use it as a library", 1)[1].split("\n## ", 1)[0]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_readme_library_example_runs(tmp_path, monkeypatch):
    code = _readme_example()
    assert len([ln for ln in code.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]) <= 20
    monkeypatch.chdir(tmp_path)  # it saves a figure
    import matplotlib

    matplotlib.use("Agg")
    ns: dict = {}
    exec(compile(code, "README.md", "exec"), ns)  # noqa: S102 - the README's own example
    assert "certs" in ns and ns["certs"].to_pandas().holds.all()
    assert (tmp_path / "my_arm.png").stat().st_size > 0


def test_readme_discrete_recipe_runs():
    # the README's recipe as written (its first lines: the others name your own K_continuous, Ad, ...)
    section = (ROOT / "README.md").read_text().split("## Use it as a library", 1)[1].split("\n## ", 1)[0]
    recipe = re.findall(r"```python\n(.*?)```", section, re.S)[1].splitlines()[:3]
    ns = {"control": control, "arm": RIGID, "kp": 6.0, "ki": 2.0, "kd": 1.5}
    exec(compile("\n".join(recipe), "README.md", "exec"), ns)  # noqa: S102 - the README's own recipe
    K = ns["K"]
    assert K.dt == H
    res = api.simulate(K, RIGID, reference="step", alphas=[-1.0, 1.0], horizon=15.0)
    assert not res.diverged.any() and np.max(np.abs(res.error[:, -1])) < 2e-3  # the integral at work
    with pytest.raises(TypeError):
        control.tf("z", dt=H)  # what the README says fails in python-control 0.10.2


def test_example_notebook_executes(tmp_path):
    # in the test extra (requirements.lock): missing is a broken venv, not a reason to skip
    import jupytext
    import nbclient
    nb = jupytext.read(ROOT / "examples" / "certify_your_controller.md")
    nbclient.NotebookClient(nb, timeout=600, kernel_name="python3",
                            resources={"metadata": {"path": str(ROOT)}}).execute()
    outputs = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert any("image/png" in o.get("data", {}) for o in outputs)  # the plot
    text = "".join(o.get("text", "") + str(o.get("data", {}).get("text/plain", "")) for o in outputs)
    assert "robust_stability" in text  # the certificate table


def test_api_may_import_both_but_design_never_imports_it():
    import ast

    for path in (ROOT / "design").glob("*.py"):
        tree = ast.parse(path.read_text())
        mods = [n.module or "" for n in ast.walk(tree) if isinstance(n, ast.ImportFrom)]
        mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
        assert not [m for m in mods if m.split(".")[0] == "verify"], path.name
    assert dataclasses.is_dataclass(api.LoopCertificate)


def test_study_controller_and_its_lti_linearisation_get_the_same_certificate():
    # a registry label is certified through its linearisation; wrapping that linearisation as
    # a python-control system must give the same bounded-real bound (the two paths agree)
    from design import registry

    ctrl = registry.build(STUDY, "corrected/hybrid")
    lin = ctrl.linear
    K = control.ss(lin.Ak, lin.Bk, lin.Ck, lin.Dk)
    a, b = (api.certify(c, RIGID, kinds=("bounded_real",))[0] for c in ("corrected/hybrid", K))
    assert a.holds and b.holds and a.controller == "corrected/hybrid"
    assert a.bound == pytest.approx(b.bound, rel=1e-6)


@pytest.mark.parametrize("label", ["adaptive/pid", "baseline/pid"])
def test_a_tracking_design_is_certified_through_its_feedback_as_the_stage_does(label):
    # baseline/* and adaptive/* feed the reference forward: the loop is closed by their LTI
    # feedback alone. certify() must pose the sampled kind on that feedback, as the stage
    # does (design.registry.build_loop): the API's certificate is the committed table's row,
    # cell for cell
    import json

    import pandas as pd

    from design import registry
    from design.params import load_config

    study = load_config(ROOT / "configs" / "paper.toml")
    designs = json.loads((ROOT / "reports" / "tables" / "design.json").read_text())
    kind = "sampled_robust_stability"
    c = api.certify(label, api.build_plant(study), study=study, kinds=(kind,), designs=designs)[0]
    reading, name = label.split("/")
    tables = ROOT / "reports" / "tables"
    rows = pd.read_csv(tables / "certificates.csv", dtype=str, keep_default_na=False)
    row = rows[(rows["kind"] == kind) & (rows["controller"] == name) & (rows["reading"] == reading)]
    cells = pd.read_csv(tables / "sampled_cells.csv")
    cells = cells[(cells["kind"] == kind) & (cells["controller"] == name) & (cells["reading"] == reading)]
    assert len(row) == 1 and row["holds"].iloc[0] == "yes"
    assert c.holds, c.reason
    assert c.detail.n_cells == len(cells) and c.margin == pytest.approx(float(row["margin"].iloc[0]), rel=1e-9)
    assert [x.margin for x in c.detail.cells] == pytest.approx(list(cells["margin"]), rel=1e-9)
    assert c.controller == registry.build(study, label, designs).name
