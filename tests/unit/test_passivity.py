"""The design problem's QSR condition (design.passivity) against python-control on the certified loop."""

from __future__ import annotations

from pathlib import Path

import casadi as ca
import control
import numpy as np
import pytest

from design import registry
from design.controllers import closed_loop_linear
from design.families import FAMILIES, numeric_matrices
from design.params import load_config
from design.passivity import loop_rate_matrices, qsr_floor, qsr_rows

CONFIG = Path(__file__).resolve().parents[2] / "configs" / "paper.toml"
#: A tuned PID and LQG of the paper's config (the values of tests/unit/test_study_designs.py).
VALUES = {"adaptive/pid": {"T": 0.0125394, "kd": 1.91292, "ki": 0.0423437, "kp": 2.14953, "zeta": 3.0},
          "baseline/lqg": {"q_i": 0.000402808, "rho": 2.22682e-05, "w": 0.00292705}}
RHO, NU = 0.01, 0.02


def _python_control(study, label, alpha, w):
    """Re T - rho |T|^2 + nu of T = w -> theta_dot of closed_loop_linear (the loop the certificates
    pose), by python-control's frequency response."""
    ctrl = registry.loop_of(registry.build(study, label, {"designs": {label: VALUES[label]}}))
    cl = closed_loop_linear(registry.model_for(study, label), ctrl, alpha)
    T = cl[cl.output_labels.index("theta_dot"), cl.input_labels.index("w")]
    t = control.frequency_response(T, w).complex.ravel()
    return t.real - RHO * np.abs(t) ** 2 + NU


@pytest.mark.parametrize("label", list(VALUES))
@pytest.mark.parametrize("alpha", [-1.0, 1.0])
def test_the_casadi_condition_is_python_controls_on_the_certified_loop(label, alpha):
    st = load_config(CONFIG)
    model = registry.model_for(st, label)
    fam = FAMILIES[label.split("/")[1]]
    mats = numeric_matrices(fam, VALUES[label], registry.family_context(st, label))
    Acl, Bcl, Ccl = loop_rate_matrices(model.A(alpha), model.G, model.C[0], model.C[1], mats,
                                       st.simulation.derivative_tau)
    w = np.logspace(-2, 3, 41)
    ref = _python_control(st, label, alpha, w)
    rows = np.array(ca.evalf(qsr_rows(Acl, Bcl, Ccl, RHO, NU, tuple(w)))).ravel()
    np.testing.assert_allclose(rows, ref, rtol=1e-9, atol=1e-12)
    floor, at = qsr_floor(np.array(ca.evalf(Acl)), Bcl, Ccl, RHO, NU, w)
    assert floor == pytest.approx(ref.min(), rel=1e-9) and at == w[np.argmin(ref)]


def test_the_condition_separates_the_passive_pid_from_the_lqg():
    """The PID's rate feedback keeps Re T above -nu; the LQG's Kalman filter lags near crossover
    (the screen's finding, tests/unit/test_study_designs.py), so its floor is negative there:
    python-control and design.passivity's dense floor say so alike."""
    st = load_config(CONFIG)
    w = np.logspace(-3, 4, 2801)
    for label, sign in (("adaptive/pid", 1.0), ("baseline/lqg", -1.0)):
        ref = _python_control(st, label, -1.0, w)
        model = registry.model_for(st, label)
        mats = numeric_matrices(FAMILIES[label.split("/")[1]], VALUES[label], registry.family_context(st, label))
        Acl, Bcl, Ccl = loop_rate_matrices(model.A(-1.0), model.G, model.C[0], model.C[1], mats,
                                           st.simulation.derivative_tau)
        floor, _ = qsr_floor(np.array(ca.evalf(Acl)), Bcl, Ccl, RHO, NU)
        assert floor == pytest.approx(ref.min(), rel=1e-8)
        assert sign * floor > (0.0 if sign > 0 else 0.05)


def test_the_loop_is_the_certified_one_without_the_derivative_filter_and_for_mixsyn():
    """tau_f = 0 (the rate measured directly) and a one-input numeric family (mixsyn)."""
    from dataclasses import replace

    st = load_config(CONFIG)
    st0 = replace(st, simulation=replace(st.simulation, derivative_tau=0.0))
    mix = {"w_b": 1.0, "w_u": 0.1, "w_t": 30.0}
    w = np.logspace(-2, 3, 41)
    for study, label, values in ((st0, "adaptive/pid", VALUES["adaptive/pid"]), (st0, "baseline/lqg",
                                 VALUES["baseline/lqg"]), (st, "baseline/mixsyn", mix)):
        ctrl = registry.loop_of(registry.build(study, label, {"designs": {label: values}}))
        model = registry.model_for(study, label)
        cl = closed_loop_linear(model, ctrl, -1.0)
        T = cl[cl.output_labels.index("theta_dot"), cl.input_labels.index("w")]
        t = control.frequency_response(T, w).complex.ravel()
        mats = numeric_matrices(FAMILIES[label.split("/")[1]], values, registry.family_context(study, label))
        Acl, Bcl, Ccl = loop_rate_matrices(model.A(-1.0), model.G, model.C[0], model.C[1], mats,
                                           study.simulation.derivative_tau)
        rows = np.array(ca.evalf(qsr_rows(Acl, Bcl, Ccl, RHO, NU, tuple(w)))).ravel()
        np.testing.assert_allclose(rows, t.real - RHO * np.abs(t) ** 2 + NU, rtol=1e-9, atol=1e-12)


def test_a_dip_between_the_design_frequencies_is_exchanged_in_until_the_dense_check_holds(monkeypatch):
    """With rho_min = 0.8 the reduced study's PID must lower its |T| peak near 6 rad/s; on a
    3-frequency design grid that misses it, the optimum dips there, the dense check finds it and
    its neighbourhood joins the grid. The result holds on python-control's dense grid too."""
    import tomllib

    import design.optimise as opt
    from design.params import study_from_dict

    raw = tomllib.loads((CONFIG.parents[1] / "tests" / "data" / "reduced.toml").read_text())
    raw["design"]["qsr_rho_min"] = 0.8
    st = study_from_dict(raw)
    lab = "baseline/pid"
    monkeypatch.setattr(opt, "FREQUENCIES", (0.01, 1.0, 100.0))
    d = opt.solve(opt.problem_for(st, lab), registry.model_for(st, lab), st.simulation, st.plant.J_rigid)
    assert d.status == "Solve_Succeeded" and "qsr_passivity" in d.active and d.exchanges >= 1
    assert any(n.startswith("QSR frequency grid + ") for n in d.notes)
    nu = st.certificates.qsr_nu
    assert min(p["qsr_floor"] for p in d.predictions.values()) >= -1e-4 * nu
    ctrl = registry.loop_of(registry.build(st, lab, {"designs": {lab: d.values}}))
    cl = closed_loop_linear(registry.model_for(st, lab), ctrl, st.disturbance.alpha_min)
    T = cl[cl.output_labels.index("theta_dot"), cl.input_labels.index("w")]
    t = control.frequency_response(T, np.logspace(-3, 4, 2801)).complex.ravel()
    assert np.min(t.real - 0.8 * np.abs(t) ** 2 + nu) >= -1e-4 * nu


def test_the_designs_of_the_reduced_study_meet_the_condition_python_control_measures(reduced_build, reduced_study):
    """The linear designs the reduced study tuned (its tables/design.json): tables/design.csv's
    qsr_floor is the floor python-control measures on the certified loop at alpha_min (where d's
    slope c - b alpha, the hub's anti-damping, is largest), and it is >= 0 (imposed)."""
    import json

    import pandas as pd

    st = reduced_study
    designs = json.loads((reduced_build / "tables" / "design.json").read_text())
    table = pd.read_csv(reduced_build / "tables" / "design.csv")
    rho, nu = st.design.qsr_rho_min, st.certificates.qsr_nu
    w = np.logspace(-3, 4, 2801)
    linear = [lab for lab in designs["designs"] if lab.startswith(("baseline/", "adaptive/"))]
    assert linear
    for lab in linear:
        row = table[(table.design == lab) & (table.quantity == "qsr_floor")]
        assert len(row) == 1 and "; imposed)" in row.note.iloc[0]
        ctrl = registry.loop_of(registry.build(st, lab, designs))
        model = registry.model_for(st, lab)
        floors = []
        for a in (st.disturbance.alpha_min, st.disturbance.alpha_max):
            cl = closed_loop_linear(model, ctrl, a)
            T = cl[cl.output_labels.index("theta_dot"), cl.input_labels.index("w")]
            t = control.frequency_response(T, w).complex.ravel()
            floors.append(float(np.min(t.real - rho * np.abs(t) ** 2 + nu)))
        assert floors[0] == pytest.approx(float(row.value.iloc[0]), rel=1e-4, abs=1e-9)
        assert min(floors) >= -1e-4 * nu


def test_the_condition_is_imposed_per_family_and_a_bad_switch_is_named():
    import tomllib

    from design.optimise import problem_for
    from design.params import ConfigError, study_from_dict

    st = load_config(CONFIG)
    assert problem_for(st, "adaptive/pid").qsr_imposed
    lqg = problem_for(st, "baseline/lqg")
    assert lqg.qsr == (st.design.qsr_rho_min, st.certificates.qsr_nu) and not lqg.qsr_imposed
    assert problem_for(st, "optimised/smc").qsr == ()
    raw = tomllib.loads(CONFIG.read_text())
    raw["design"]["lqg"] = {"qsr": True}
    assert problem_for(study_from_dict(raw), "baseline/lqg").qsr_imposed
    raw["design"]["lqg"] = {"qsr": 1}
    with pytest.raises(ConfigError, match=r"design\.lqg\.qsr must be true or false"):
        study_from_dict(raw)


@pytest.mark.parametrize("A", [np.array([[-1.0, 1.0], [0.0, -1.0]]),      # defective: the direct solves
                               np.array([[-1.0, 1.0], [0.0, -1.0 - 1e-3]])])  # nearly: either path
def test_the_dense_floor_is_the_closed_form_for_a_double_pole(A):
    """T(s) = 1 / ((s + 1)(s + 1 + eps)) (eps = 0 or 1e-3): Re T - rho |T|^2 + nu in closed form."""
    w = np.logspace(-2, 2, 801)
    eps = -1.0 - A[1, 1]
    t = 1.0 / ((1j * w + 1.0) * (1j * w + 1.0 + eps))
    ref = t.real - 0.3 * np.abs(t) ** 2 + 0.05
    floor, at = qsr_floor(A, np.array([[0.0], [1.0]]), np.array([[1.0, 0.0]]), 0.3, 0.05, w)
    assert floor == pytest.approx(ref.min(), rel=1e-9) and at == w[np.argmin(ref)]
