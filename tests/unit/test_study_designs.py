"""The study's tuned designs: building them from their values, the recommendation rule, the limits."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from design import registry
from design.adaptive import AdaptiveController
from design.controllers import closed_loop_linear
from design.params import Study
from design.tracking import TrackingController

PID = {"kp": 1.8, "ki": 0.036, "kd": 2.1, "T": 0.0172, "zeta": 3.0}
DESIGNS = {"designs": {"baseline/pid": PID, "adaptive/pid": PID}, "recommended": "adaptive/pid"}


@pytest.mark.parametrize("label, cls", [("baseline/pid", TrackingController), ("adaptive/pid", AdaptiveController)])
def test_linear_designs_build_and_close_a_stable_loop(label, cls):
    st = Study()
    ctrl = registry.build(st, label, DESIGNS)
    assert isinstance(ctrl, cls) and ctrl.name == label
    model = registry.model_for(st, label)
    for a in (-1.0, 0.0, 1.0):
        A = closed_loop_linear(model, ctrl, a).A
        assert np.max(np.linalg.eigvals(A).real) < 0


def test_a_design_without_values_names_the_stage_to_run():
    with pytest.raises(ValueError, match="design stage"):
        registry.build(Study(), "baseline/lqg", DESIGNS)


def test_the_recommendation_is_the_smallest_mean_worst_cell_among_designs_with_the_fewest_divergences():
    from verify.study.design_check import recommend

    rows = []
    for lab, base, div in (("a", 0.05, 0), ("b", 0.04, 1), ("c", 0.06, 0)):
        for ref in ("sine", "square"):
            for non in ("theta", "torque"):
                for i, al in enumerate((-1.0, 0.0, 1.0)):
                    rows.append({"design": lab, "reference": ref, "noise_on": non, "alpha": al,
                                 "diverged": div if i == 0 else 0, "metric_sim": base + 0.01 * i})
    best, scores = recommend(pd.DataFrame(rows))
    # b scores best but diverged once: a, the best of those that never diverge, is recommended
    assert best == "a" and scores["a"] == pytest.approx(0.07) and scores["b"] == pytest.approx(0.06)
    # when every design diverged somewhere, the fewest divergences first, then the score
    rows = [{**r, "diverged": int(r["diverged"] or (r["design"] != "b" and r["alpha"] >= 0.0))} for r in rows]
    best, _ = recommend(pd.DataFrame(rows))
    counts = pd.DataFrame(rows).groupby("design").diverged.sum()
    assert counts["a"] == counts["c"] == 8 and counts["b"] == 4 and best == "b"


def test_a_design_that_fails_the_certificate_screen_is_not_recommended():
    from verify.study.design_check import ranked, recommend

    rows = []
    for lab, base, screen in (("a", 0.05, "holds"), ("b", 0.04, "fails: truncation_qsr_passivity"),
                              ("c", 0.06, "not screened")):
        for ref in ("sine", "square"):
            for non in ("theta", "torque"):
                for i, al in enumerate((-1.0, 0.0, 1.0)):
                    rows.append({"design": lab, "reference": ref, "noise_on": non, "alpha": al, "diverged": 0,
                                 "metric_sim": base + 0.01 * i, "certificate_screen": screen})
    assert ranked(pd.DataFrame(rows)) == ["b", "a", "c"]
    best, scores = recommend(pd.DataFrame(rows))
    # b scores best but fails the screen: a, the next, passes it and is recommended
    assert best == "a" and scores["b"] < scores["a"] < scores["c"]
    # when no design passes, the screen decides nothing: the ranking does
    best, _ = recommend(pd.DataFrame([{**r, "certificate_screen": "fails: truncation_circle_sector"}
                                      for r in rows]))
    assert best == "b"


#: A tuned PID and LQG of the paper's config (optima of a design-stage run with the 2 s start-up;
#: the LQG's are baseline/lqg's in the committed study).
SCREEN_PID = {"T": 0.0125394, "kd": 1.91292, "ki": 0.0423437, "kp": 2.14953, "zeta": 3.0}
SCREEN_LQG = {"q_i": 0.000402808, "rho": 2.22682e-05, "w": 0.00292705}


def _qsr_frequency_floor(model, ctrl, alpha: float) -> float:
    """min over a frequency grid of Re T(jw) + nu for T = w -> theta_dot of the linearised loop (nu = 0.02,
    the QSR supply's): negative means no rho > 0 makes Re T - rho |T|^2 + nu >= 0 (the KYP lemma's
    frequency-domain form of the LMI), so no QSR certificate with rho > 0 can exist."""
    import control

    cl = closed_loop_linear(model, ctrl, alpha)
    T = cl[cl.output_labels.index("theta_dot"), cl.input_labels.index("w")]
    w = np.logspace(-3, 4, 4000)
    return float(np.min(np.real(control.frequency_response(T, w).complex).ravel())) + 0.02


def test_the_certificate_screen_agrees_with_the_frequency_domain_qsr_condition():
    from design.params import load_config
    from verify.study.screen import certificate_screen

    st = load_config(Path(__file__).resolve().parents[2] / "configs" / "paper.toml")
    designs = {"designs": {"adaptive/pid": SCREEN_PID, "adaptive/lqg": SCREEN_LQG}, "recommended": "adaptive/pid"}
    pid = registry.build(st, "adaptive/pid", designs)
    lqg = registry.build(st, "adaptive/lqg", designs)
    assert st.certificates.qsr_nu == 0.02
    # the LQG's loop is not passive from w to theta_dot even with the allowance nu, with the kept modes
    # or with twice as many: the screen (the link with every omitted mode) must refuse it
    for n in (st.discretisation.n_modes, 2 * st.discretisation.n_modes):
        assert _qsr_frequency_floor(registry.model_for(st, "adaptive/lqg", n_modes=n), lqg, -1.0) < 0
    assert certificate_screen(st, "adaptive/lqg", lqg) == "truncation_qsr_passivity"
    # the PID's (rate feedback) is, at both ends of the interval, and its screen holds
    model = registry.model_for(st, "adaptive/pid")
    assert min(_qsr_frequency_floor(model, pid, a) for a in (-1.0, 1.0)) > 0
    assert certificate_screen(st, "adaptive/pid", pid) == ""


def test_two_budget_limit_is_the_torque_limit_when_the_rate_budget_is_slack():
    from verify.study.limit import budget_limit, measurement_noise_limit_budget

    st = Study()
    m = registry.model_for(st, "baseline/pid")
    b = budget_limit(m, -1.0, 1e-3, 2.0, 10.0, "theta")
    ref = measurement_noise_limit_budget(m, -1.0, 1e-3, 2.0, rtol=1e-6)[0]
    assert b.converged and b.rms_e == pytest.approx(ref, rel=1e-4)
    # a tighter rate budget can only raise the limit
    tight = budget_limit(m, -1.0, 1e-3, 2.0, 0.5 * b.rms_rate, "theta")
    assert tight.rms_e >= b.rms_e * (1 - 1e-6)


def test_mixsyn_family_gives_a_loop_that_decays_faster_than_its_shift():
    from design.families import MIXSYN, MIXSYN_SHIFT, FamilyContext, numeric_matrices

    st = Study()
    m = registry.model_for(st, "baseline/mixsyn")
    ctx = FamilyContext.of(m, 0.0, 1e-3, 1e-3, st.plant.J_rigid)
    A, B, C, D = numeric_matrices(MIXSYN, {"w_b": 1.0, "w_u": 0.1, "w_t": 30.0}, ctx)
    rigid = registry.model_for(st, "baseline/mixsyn", n_modes=0)
    Ap, G, ct = rigid.A(0.0), rigid.G[:, None], rigid.C[0][None, :]
    Acl = np.block([[Ap + G @ D @ ct, G @ C], [B @ ct, A]])
    # the nominal rigid loop: every pole left of -shift (the synthesis shifted the plant by it)
    assert np.max(np.linalg.eigvals(Acl).real) < -0.99 * MIXSYN_SHIFT


def test_the_rechecks_standard_error_is_the_spread_of_repeated_rechecks():
    # design_check.csv's *_rel_se columns: the standard error of a re-check's estimate from its own runs.
    # Independent reference: the spread of that estimate over many repeated re-checks of n runs.
    from verify.pipeline.stages.design import relative_standard_error

    rng = np.random.default_rng(5)
    n, reps = 16, 20000
    # per-run rms of a noise signal with ~20 independent values per run (its mean square is chi^2_20 / 20)
    rms_runs = 0.03 * np.sqrt(rng.chisquare(20, size=(reps, n)) / 20)
    est = np.sqrt(np.mean(rms_runs**2, axis=1))
    spread = est.std() / est.mean()
    se = np.array([relative_standard_error(r, rms=True) for r in rms_runs[:2000]])
    assert np.mean(se) == pytest.approx(spread, rel=0.05)
    # the mean of per-run metrics (folded-normal-like, positive and skewed)
    metric_runs = np.abs(rng.normal(0.02, 0.05, size=(reps, n)))
    est = metric_runs.mean(axis=1)
    se = np.array([relative_standard_error(r, rms=False) for r in metric_runs[:2000]])
    assert np.mean(se) == pytest.approx(est.std() / est.mean(), rel=0.05)
    assert np.isnan(relative_standard_error(np.array([0.1]), rms=True))


@pytest.mark.parametrize("report", ["reports", "reports/quanser_rfl"])
def test_every_committed_design_ran_its_optimiser_to_its_tolerances(report):
    # issue 18: "IPOPT run to its tolerance (Solve_Succeeded) -- or the KKT residual and the
    # reason in design.csv". The committed studies' designs each end converged (IPOPT's
    # Solve_Succeeded, or Nelder-Mead's own tolerances for the derivative-free mixsyn), or they
    # are no design at all, with the reason (the Quanser hybrid meets no point of its constraints)
    df = pd.read_csv(Path(__file__).resolve().parents[2] / report / "tables" / "design.csv")
    status = df[df["quantity"] == "solver_status"]
    assert len(status) >= 3
    for _, row in status.iterrows():
        assert row["note"].startswith(("Solve_Succeeded", "Nelder-Mead converged", "no design: ")), \
            (row["design"], row["note"])
