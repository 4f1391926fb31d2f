"""The study's tuned designs: building them from their values, the recommendation rule, the limits."""

from __future__ import annotations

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
